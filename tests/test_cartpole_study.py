"""The Cartpole study (§8.4): the quick version runs end to end through FIT (with a cheap
feedback supervisor in the fast suite, with iLQR in the slow one), its OGD learner steps on the
newest iteration only, bad arguments fail clearly."""

import dataclasses
import json
import os
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax import envs
from fitjax.analysis import cartpole_study, regret
from fitjax.analysis.cartpole_study import QUICK, StudyConfig, make_ogd_learner
from fitjax.core.buffer import buffer_add, buffer_init
from fitjax.protocols import check_learner
from fitjax.supervisor.ilqr import ILQR, ILQRInfo, ILQRSupervisor, zero_actions

# The learner only needs the task's sizes and action bounds.
TASK = SimpleNamespace(observation_size=4, action_size=1, action_low=np.array([-3.0]), action_high=np.array([3.0]))


class FeedbackSupervisor(ILQRSupervisor):
    """The study's ψ_i = clip(raw(s) + b_i) with a fixed linear feedback as ``raw`` in place of
    iLQR's first action: like iLQR's, a deterministic function of the state, but it compiles in
    a fraction of the time (the iLQR study runs in the slow suite)."""

    def __init__(self, env, config: StudyConfig):
        super().__init__(env, config.ilqr, bias_scale=config.bias_scale, clip=config.clip_labels, report_actions=True)
        gain = jnp.asarray([[0.5, 8.0, 0.3, 1.0]], jnp.float32)
        zero = jnp.zeros((), jnp.float32)

        def solve(obs, init_actions):
            plan = jnp.broadcast_to(jnp.clip(gain @ obs, self.low, self.high), init_actions.shape)
            h, a = init_actions.shape
            info = ILQRInfo(zero, zero, jnp.zeros(config.ilqr.iterations), zero, jnp.int32(0), None, None)
            return plan, info._replace(states=jnp.zeros((h + 1, obs.shape[-1])), gains=jnp.zeros((h, a, obs.shape[-1])))

        self.ilqr = ILQR(solve=solve, policy=lambda params, obs, key: solve(obs, zero_actions(env, config.ilqr))[0][0])


@pytest.fixture(scope="module", params=["feedback", pytest.param("ilqr", marks=pytest.mark.slow)])
def quick_run(request, tmp_path_factory):
    """One quick study, shared by the tests below (one trace and compile): with the feedback
    stand-in through ``run_study``, and with iLQR through the CLI."""
    out = str(tmp_path_factory.mktemp("cartpole_study"))
    if request.param == "ilqr":
        assert cartpole_study.main(["--out", out, "--quick"]) == 0
    else:
        supervisor = FeedbackSupervisor(cartpole_study.study_env(QUICK), QUICK)
        cartpole_study.run_study(QUICK, out, supervisor=supervisor)
    with open(os.path.join(out, "results.json")) as fh:
        return out, json.load(fh)


def test_quick_study_writes_figures_and_json(quick_run):
    out, res = quick_run
    for name in ("fig3a_regret.png", "fig3b_late_learners.png", "results.json"):
        assert os.path.getsize(os.path.join(out, name)) > 1000
    assert res["figures"] == ["fig3a_regret.png", "fig3b_late_learners.png"]  # relative to out
    n = QUICK.iterations
    assert len(res["regret"]) == len(res["bound"]) == len(res["f"]) == len(res["learner_return"]) == n
    assert set(res["late_learners"]) == set(res["late_learners_summary"]) == {str(s) for s in QUICK.starts}
    for s, v in res["late_learners"].items():
        assert len(v) == n - int(s) + 1 and all(np.isfinite(v))
    assert res["settings"]["iterations"] == n
    assert all(np.isfinite(res["regret"])) and all(np.isfinite(res["learner_return"]))


def test_quick_study_regret_below_theorem1_as_stated(quick_run):
    _, res = quick_run
    assert res["assumption_checks"] and all(res["assumption_checks"].values())
    assert res["assumptions_hold"] and res["regret_below_bound"] and res["bound_holds"]
    assert np.all(np.asarray(res["regret"]) <= np.asarray(res["bound"]))
    assert res["growth_exponent"] < 1.0
    # FIT's θ_i are exactly projected OGD replayed on the stored data, iteration by iteration
    assert res["online_vs_offline_ogd_max_abs_diff"] < 1e-5
    # Clipped labels: the measured f_i is at most the bias gap c/√i − c/√N, and 0 at N.
    f, i = np.asarray(res["f"]), np.arange(1, QUICK.iterations + 1)
    gap = QUICK.bias_scale * (1 / np.sqrt(i) - 1 / np.sqrt(QUICK.iterations))
    assert np.all(f <= gap + 1e-5) and f[-1] == pytest.approx(0.0, abs=1e-6)
    assert f[0] > 0.1
    c = res["constants"]
    assert c["D"] == pytest.approx(2 * QUICK.radius)
    assert c["delta"] == pytest.approx(6.0)  # action box [-3, 3]
    # α = λ from the ridge (≤ the measured strong convexity); ridge gradient ≤ λ·radius on K
    assert c["alpha"] == c["ridge"] == QUICK.ridge <= c["alpha_measured"]
    assert c["ridge_grad"] == pytest.approx(QUICK.ridge * QUICK.radius)
    assert c["delta_eff"] == pytest.approx(c["delta"] + c["ridge_grad"] / (2 * c["G"]))
    assert c["max_grad_norm"] <= c["grad_bound"] and c["max_residual"] <= c["delta"]
    assert c["max_theta_norm"] <= QUICK.radius * (1 + 1e-5)


def _aggregate(rows: dict[int, tuple[np.ndarray, np.ndarray]], capacity: int):
    """A DAgger aggregate holding ``rows[iteration] = (obs, labels)`` in iteration order."""
    example = {"obs": jnp.zeros(4), "label": jnp.zeros(1), "first_label": jnp.zeros(1), "iteration": jnp.int32(0)}
    buf = buffer_init(capacity, example)
    for it, (obs, label) in sorted(rows.items()):
        n = obs.shape[0]
        batch = {"obs": obs, "label": label, "first_label": label, "iteration": np.full((n,), it, np.int32)}
        buf = buffer_add(buf, jax.tree.map(jnp.asarray, batch))
    return buf


def test_ogd_learner_steps_on_the_newest_iteration_only():
    learner = check_learner(make_ogd_learner(TASK, QUICK.feature_scale, alpha=1.0, ridge=1.0, radius=3.0))
    rng = np.random.default_rng(0)
    obs = [rng.normal(size=(6, 4)).astype(np.float32) for _ in range(3)]
    labels = [rng.uniform(-3, 3, size=(6, 1)).astype(np.float32) for _ in range(3)]
    wild = np.full((6, 1), 1e6, np.float32)
    state = learner.init(jax.random.PRNGKey(0))
    state = state.replace(params=jax.tree.map(lambda p: p + 0.1, state.params), num_fits=jnp.int32(4))
    fit = jax.jit(learner.fit)

    # older iterations with wild labels (and unused capacity past the end) change nothing
    newest_only, m1 = fit(state, _aggregate({3: (obs[2], labels[2])}, 30), None)
    old = {1: (obs[0], np.full_like(wild, np.nan)), 2: (obs[1], -wild)}
    with_old, m2 = fit(state, _aggregate({**old, 3: (obs[2], labels[2])}, 30), None)
    for u, v in zip(jax.tree.leaves(newest_only.params), jax.tree.leaves(with_old.params)):
        np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=1e-6, atol=1e-7)
    assert int(m1["rows"]) == int(m2["rows"]) == 6
    # ... and the step is projected OGD with η = 1/(α i), i = num_fits + 1 = 5, on φ(s)
    feats = jnp.tanh(obs[2] / np.asarray(QUICK.feature_scale, np.float32))
    expect = regret.ogd_step(state.params, feats, labels[2], jnp.ones(6), 5, 1.0, ridge=1.0, radius=3.0)
    for u, v in zip(jax.tree.leaves(with_old.params), jax.tree.leaves(expect)):
        np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=1e-6, atol=1e-7)
    assert int(with_old.num_fits) == 5 and float(m2["step_size"]) == pytest.approx(0.2)
    # the newest iteration's labels do move the step
    moved, _ = fit(state, _aggregate({1: (obs[0], labels[0]), 2: (obs[1], wild)}, 30), None)
    assert not np.allclose(np.asarray(moved.params["b"]), np.asarray(with_old.params["b"]))
    # act clips to the bounds, apply is the raw output
    big = {"W": jnp.zeros((1, 4)), "b": jnp.full((1,), 10.0)}
    assert float(learner.act(big, jnp.zeros(4), None)[0]) == 3.0
    assert float(learner.apply(big, jnp.zeros(4))[0]) == 10.0


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--quick"], "--out"),
        (["--out", "x", "--iterations", "1"], "iterations must be >= 2"),
        (["--out", "x", "--bias-scale", "-1"], "bias_scale"),
    ],
)
def test_bad_arguments(argv, match, capsys):
    with pytest.raises(SystemExit) as err:
        cartpole_study.main(argv)
    assert err.value.code == 2
    assert match in capsys.readouterr().err


def test_out_must_be_a_folder(tmp_path, capsys):
    path = tmp_path / "file"
    path.write_text("")
    with pytest.raises(SystemExit):
        cartpole_study.main(["--out", str(path), "--quick"])
    assert "not a folder" in capsys.readouterr().err


def test_config_errors():
    with pytest.raises(ValueError, match="start_fractions"):
        StudyConfig(start_fractions=(1.5,))
    with pytest.raises(ValueError, match="ridge"):
        dataclasses.replace(QUICK, ridge=0.0)
    assert StudyConfig(ridge=0.5).alpha == 0.5
    with pytest.raises(ValueError, match="feature_scale"):
        make_ogd_learner(TASK, (1.0, 1.0), alpha=1.0, ridge=1.0, radius=1.0)
    with pytest.raises(ValueError, match="rollout_horizon"):
        cartpole_study.make_study(envs.make("cartpole", horizon=QUICK.rollout_horizon + 1), QUICK)
    env = cartpole_study.study_env(QUICK)
    with pytest.raises(ValueError, match="report_actions"):
        cartpole_study.make_study(env, QUICK, ILQRSupervisor(env, QUICK.ilqr))
    cfg = cartpole_study.run_config(QUICK)
    assert (cfg.iterations, cfg.rollouts_per_iteration, cfg.eval_every, cfg.eval_supervisor_every) == (
        QUICK.iterations,
        QUICK.rollouts,
        0,
        0,
    )
    assert dict(cfg.env_overrides) == {"horizon": QUICK.rollout_horizon, "reset_std": QUICK.reset_std}
