"""FIT and PETS iterations: compile once, vmap over seeds, scan, and learn."""

import dataclasses

import jax
import numpy as np
import pytest

from fitjax import envs
from fitjax.algorithms.config import make_config
from fitjax.algorithms.fit import make_fit, step_keys
from fitjax.algorithms.pets import make_pets
from toy_env import PointMass

HORIZON = 16

# The FIT machinery is env-agnostic: its mechanics are tested on a 2-D point mass
# (tests/toy_env.py), which compiles in a fraction of an MJX task's time, with the smoke
# supervisor; FIT on MJX is tested end to end by the CLI tests (Cartpole) and the learning test
# below (Reacher).


@pytest.fixture(scope="module")
def short_env():
    return PointMass(horizon=HORIZON)


def _config(**kw):
    kw.setdefault("eval_supervisor_every", 0)
    kw.setdefault("iterations", 3)
    return make_config(env="cartpole", preset="smoke", learner="linear", **kw)


@pytest.fixture(scope="module")
def fit_run(short_env):
    """Three jitted FIT steps on a short Cartpole, counting traces."""
    traces = []
    cfg = _config()
    algorithm = make_fit(cfg, short_env)
    init, step = algorithm

    def counted(state):
        traces.append(1)
        return step(state)

    step_jit = jax.jit(counted)
    s0 = jax.jit(init)(jax.random.PRNGKey(0))
    state, history = s0, []
    for _ in range(3):
        state, metrics = step_jit(state)
        history.append(jax.device_get(metrics))
    return {
        "cfg": cfg,
        "algorithm": algorithm,
        "init": init,
        "step": step,
        "s0": s0,
        "state": state,
        "metrics": history,
        "traces": traces,
    }


@pytest.mark.parametrize("partitionable", [True, False])
def test_step_keys_keep_their_slots(partitionable):
    # committed results depend on these streams: slots 0, 1, 4 and 5 of split(state.key, 7)
    with jax.threefry_partitionable(partitionable):
        key = jax.random.PRNGKey(11)
        keys = step_keys(key)
        expected = np.asarray(jax.random.split(key, 7)[np.array([0, 1, 4, 5])])
        got = np.stack([np.asarray(keys[name]) for name in ("carry", "rollout", "learner", "model")])
    assert list(keys) == ["carry", "rollout", "learner", "model"]
    np.testing.assert_array_equal(got, expected)


def test_step_compiles_once_and_fills_the_aggregate(short_env, fit_run):
    state, history = fit_run["state"], fit_run["metrics"]
    assert int(fit_run["s0"].supervisor.transitions.size) == HORIZON  # the random start
    assert len(fit_run["traces"]) == 1
    assert [int(m["dataset_size"]) for m in history] == [HORIZON, 2 * HORIZON, 3 * HORIZON]
    assert [int(m["label_cem_iterations"]) for m in history] == [fit_run["cfg"].planner.labels.iterations] * 3
    assert int(state.supervisor.transitions.size) == 4 * HORIZON
    # the aggregate records the iteration of each row
    np.testing.assert_array_equal(state.dagger.data["iteration"][: 3 * HORIZON], np.repeat([1, 2, 3], HORIZON))
    assert not bool(history[-1]["overflowed"]) and not bool(history[-1]["nonfinite"])
    # the history holds the learner that collected each iteration's states
    w_hist = jax.tree.leaves(state.learner_history)[0]
    assert w_hist.shape[0] == 3
    np.testing.assert_allclose(
        jax.tree.leaves(state.learner_history)[0][0], jax.tree.leaves(fit_run["s0"].learner.params)[0]
    )
    # labels are the supervisor's actions, inside the bounds
    labels = state.dagger.data["label"][: int(state.dagger.size)]
    assert np.all(labels <= short_env.action_high + 1e-5)
    assert np.all(labels >= short_env.action_low - 1e-5)


def test_scan_equals_repeated_steps(fit_run):
    step = fit_run["step"]
    _, hist = jax.jit(lambda s: jax.lax.scan(lambda c, _: step(c), s, None, length=3))(fit_run["s0"])
    np.testing.assert_allclose(
        hist["collection_return"], [m["collection_return"] for m in fit_run["metrics"]], rtol=1e-4, atol=1e-3
    )
    np.testing.assert_allclose(
        hist["learner/train_loss"], [m["learner/train_loss"] for m in fit_run["metrics"]], rtol=1e-4, atol=1e-6
    )


def _assert_final_supervisor_agrees(regret):
    """f_N, psi_N relabelling S_N with S_N's keys, is 0 up to the rounding of another compiled
    program: far below the label-noise floor (the same states relabelled with other keys)."""
    assert regret["supervisor_convergence"][-1] <= 1e-5 * regret["label_noise_floor"][-1]


def test_regret_of_a_fit_run(short_env, fit_run):
    from fitjax.analysis.run_regret import compute_regret

    state = fit_run["state"]
    r = compute_regret(fit_run["cfg"], short_env, state, jax.random.PRNGKey(0))
    assert r["iterations"] == 3 and r["n"] == [1, 2, 3] and len(r["regret"]) == 3
    # Regret_n = sum_{i<=n} l_i(theta_i) - min_theta sum_{i<=n} l_i(theta)
    np.testing.assert_allclose(r["regret"], np.cumsum(r["loss_theta_i"]) - r["hindsight_loss"], rtol=1e-5, atol=1e-5)
    # psi_N is the supervisor that labelled S_N, with the same keys, while psi_N labelling the
    # same states with other keys (the label-noise floor) is not (CEM and TS-inf are random)
    _assert_final_supervisor_agrees(r)
    assert np.all(np.asarray(r["label_noise_floor"]) > 0)
    assert np.all(np.isfinite(r["supervisor_convergence"]))
    assert "applicable" in r["theorem1"] and r["theorem1"]["reason"]
    # the labeller is the ensemble before the last retrain, not the retrained one
    labeller, current = state.labeller.ensemble.params, state.supervisor.ensemble.params
    assert not np.allclose(jax.tree.leaves(labeller)[0], jax.tree.leaves(current)[0])
    assert state.labeller.transitions is None and state.labeller.ensemble.opt_state is None
    with pytest.raises(ValueError, match="at least 2"):
        compute_regret(fit_run["cfg"], short_env, fit_run["s0"], jax.random.PRNGKey(0))


@pytest.mark.parametrize(
    "start, take",
    [
        pytest.param("learner", 5, id="learner"),
        pytest.param("sequential", None, id="sequential", marks=pytest.mark.slow),
    ],
)
def test_warm_started_labels_and_their_regret(short_env, fit_run, start, take):
    # Labels planned from the learner's actions (or MPC's shifted plan along the trajectory):
    # the final supervisor relabels each state with the same start and keys, so f_N is 0.
    from fitjax.analysis.run_regret import compute_regret

    planner = dataclasses.replace(
        fit_run["cfg"].planner,
        label_start=start,
        warm_start_variance=0.25,
        label_cem=dataclasses.replace(fit_run["cfg"].planner.cem, iterations=1),
    )
    cfg = dataclasses.replace(fit_run["cfg"], planner=planner, iterations=2)
    init, step = make_fit(cfg, short_env)
    state = jax.jit(init)(jax.random.PRNGKey(0))
    step = jax.jit(step)
    for _ in range(2):
        state, metrics = step(state)
    assert not bool(metrics["nonfinite"])
    r = compute_regret(cfg, short_env, state, jax.random.PRNGKey(0), states_per_iteration=take)
    _assert_final_supervisor_agrees(r)
    assert r["supervisor_convergence"][0] > 0.0
    # the start matters: from scratch the same supervisor gives other labels
    scratch = fit_run["state"].dagger.data["label"][:HORIZON]
    assert not np.allclose(state.dagger.data["label"][:HORIZON], scratch)


def test_evaluation_protocol(short_env):
    """theta_{i+1} every eval_every iterations and psi_{i+1} every eval_supervisor_every (and
    both after the last), on episodes fixed per run: the same for FIT and PETS of one seed. The
    evaluations are pure functions of the state, outside the step."""
    from fitjax.algorithms import evaluation

    cfg = _config(iterations=3, eval_every=2, eval_episodes=4, eval_supervisor_every=2, eval_supervisor_episodes=2)
    algorithm = make_fit(cfg, short_env)
    assert [(e.who, e.every, e.episodes) for e in algorithm.evaluations] == [("learner", 2, 4), ("supervisor", 2, 2)]
    learner_eval, supervisor_eval = algorithm.evaluations
    assert [learner_eval.is_due(i, 3) for i in (1, 2, 3)] == [False, True, True]  # iteration 2, then the last
    step_jit = jax.jit(algorithm.step)
    s0 = jax.jit(algorithm.init)(jax.random.PRNGKey(4))
    s, _ = step_jit(s0)
    s, m = step_jit(s)
    assert "learner_return" not in m  # the step does not evaluate
    evaluated = jax.device_get(jax.jit(algorithm.evaluate)(s))
    assert evaluated["learner_episode_returns"].shape == (4,) and evaluated["supervisor_episode_returns"].shape == (2,)
    np.testing.assert_allclose(evaluated["learner_return"], np.mean(evaluated["learner_episode_returns"]), rtol=1e-6)
    assert 0.0 <= float(evaluated["learner_success_rate"]) <= 1.0 and float(evaluated["learner_final_distance"]) >= 0
    np.testing.assert_array_equal(s.eval_key, s0.eval_key)  # one set of episodes per run
    # the learner's episodes are the ones its evaluation reports
    learner = make_learner_for(cfg, short_env)
    traj = evaluation.policy_episodes(
        short_env, learner.act, s.learner.params, evaluation.reset_keys(s.eval_key, 4), jax.random.PRNGKey(0)
    )
    np.testing.assert_allclose(traj.returns, evaluated["learner_episode_returns"], rtol=1e-5)
    # the supervisor's evaluation episodes are a prefix of the learner's goals
    sup_traj = evaluation.controller_episodes(
        lambda r, k: algorithm.supervisor.episode(s.supervisor, r, k),
        evaluation.reset_keys(s.eval_key, 2),
        jax.random.split(jax.random.fold_in(s.eval_key, s.iteration))[1],
    )
    np.testing.assert_allclose(sup_traj.returns, evaluated["supervisor_episode_returns"], rtol=1e-5)
    np.testing.assert_allclose(sup_traj.obs[:, 0], traj.obs[:2, 0])
    pets = make_pets(dataclasses.replace(cfg, algo="pets"), short_env)
    assert [e.who for e in pets.evaluations] == ["pets"]
    np.testing.assert_array_equal(jax.jit(pets.init)(jax.random.PRNGKey(4)).eval_key, s0.eval_key)
    assert make_fit(_config(eval_every=0, eval_supervisor_every=0), short_env).evaluations == ()
    # the final measure: after the last iteration only, on more episodes; the schedule's
    # evaluations step aside there, and its episodes extend the schedule's
    final = make_fit(dataclasses.replace(cfg, final_eval_episodes=6), short_env).evaluations
    assert [(e.name, e.episodes) for e in final] == [
        ("learner evaluation", 4),
        ("learner final evaluation", 6),
        ("supervisor evaluation", 2),
        ("supervisor final evaluation", 6),
    ]
    assert [[e.is_due(i, 3) for i in (1, 2, 3)] for e in final[:2]] == [[False, True, False], [False, False, True]]
    last = jax.device_get(jax.jit(final[1].evaluate)(s))
    np.testing.assert_allclose(last["learner_episode_returns"][:4], evaluated["learner_episode_returns"], rtol=1e-5)
    assert last["learner_episode_returns"].shape == (6,)


def make_learner_for(cfg, env):
    from fitjax.learners import make_learner

    return make_learner(cfg.learner, env.observation_size, env.action_size, env.action_low, env.action_high)


def test_vmap_over_seeds(short_env):
    algorithm = make_fit(_config(), short_env)
    states = jax.jit(jax.vmap(algorithm.init))(jax.random.split(jax.random.PRNGKey(1), 2))
    states, metrics = jax.jit(jax.vmap(algorithm.step))(states)
    assert metrics["collection_return"].shape == (2,)
    evaluated = jax.jit(jax.vmap(algorithm.evaluate))(states)
    assert evaluated["learner_return"].shape == (2,) and np.all(np.isfinite(evaluated["learner_return"]))
    # different seeds, different data
    assert not np.allclose(states.dagger.data["obs"][0], states.dagger.data["obs"][1])
    assert np.all(np.asarray(states.iteration) == 1)


def test_beta_mixing_executes_supervisor_actions(short_env):
    """beta = 1: every collected action is the supervisor's own plan, not the learner's."""
    cfg = _config(beta=1.0)
    init, step = make_fit(cfg, short_env)
    s0 = jax.jit(init)(jax.random.PRNGKey(4))
    s, m = jax.jit(step)(s0)
    learner_actions = np.zeros((HORIZON, 2))  # the initial linear learner acts 0
    executed = np.asarray(s.supervisor.transitions.data["action"][HORIZON : 2 * HORIZON])
    assert not np.allclose(executed, learner_actions)
    assert np.isfinite(float(m["collection_return"]))


def test_pets_iteration(short_env):
    cfg = make_config(env="cartpole", preset="smoke", algo="pets", iterations=2)
    pets = make_pets(cfg, short_env)
    s = jax.jit(pets.init)(jax.random.PRNGKey(5))
    step_jit = jax.jit(pets.step)
    s, m = step_jit(s)
    assert int(m["model_size"]) == 2 * HORIZON
    assert np.isfinite(float(m["collection_return"]))
    (evaluation,) = pets.evaluations
    assert evaluation.who == "pets" and not evaluation.is_due(1, 2) and evaluation.is_due(2, 2)
    s, m = step_jit(s)
    evaluated = jax.jit(evaluation.evaluate)(s)
    assert np.isfinite(float(evaluated["pets_return"])) and evaluated["pets_episode_returns"].shape == (3,)


def test_several_random_start_rollouts(short_env):
    """``random_rollouts`` episodes of uniform-random actions train psi_1 (PETS: 1); the model
    buffer holds them ahead of the learner's (FIT) or the controller's (PETS) transitions."""
    for algo, make in (("fit", make_fit), ("pets", make_pets)):
        cfg = _config(algo=algo, random_rollouts=3)
        init, step = make(cfg, short_env)
        s = jax.jit(init)(jax.random.PRNGKey(6))
        data = s.supervisor.transitions
        assert int(data.size) == 3 * HORIZON
        assert data.capacity == (3 + cfg.iterations) * HORIZON
        actions = np.asarray(data.data["action"][: 3 * HORIZON])
        assert len(np.unique(actions.round(5))) > 2 * HORIZON  # random, not repeated
        s, m = jax.jit(step)(s)
        assert int(m["model_size"]) == 4 * HORIZON


def test_supervisor_rollouts_join_the_model_data_only(short_env):
    """``supervisor_rollouts_every=2``: after iterations 2, 4, ... the supervisor's own MPC
    episode (psi_i, before the refit) is appended to the model data behind the learner's
    rollout; the DAgger aggregate, the learner and the learner's rollout are the paper's FIT's."""
    cfg = _config(supervisor_rollouts_every=2, iterations=4)
    init, step = make_fit(cfg, short_env)
    s0 = jax.jit(init)(jax.random.PRNGKey(0))
    assert s0.supervisor.transitions.capacity == (1 + 4 + 2) * HORIZON
    traces = []
    step_jit = jax.jit(lambda state: (traces.append(1), step(state))[1])
    s1, m1 = step_jit(s0)
    assert int(m1["model_size"]) == 2 * HORIZON and np.isnan(float(m1["supervisor_rollout_return"]))
    s2, m2 = step_jit(s1)
    assert int(m2["model_size"]) == 4 * HORIZON and int(m2["dataset_size"]) == 2 * HORIZON
    assert len(traces) == 1  # the episode is a lax.cond branch: one compiled step for all iterations
    # the paper's FIT from the same key: the same learner data, one episode less of model data
    ref_init, ref_step = make_fit(_config(iterations=4), short_env)
    ref_step = jax.jit(ref_step)
    ref = ref_step(ref_step(jax.jit(ref_init)(jax.random.PRNGKey(0)))[0])[0]
    np.testing.assert_allclose(s2.dagger.data["obs"], ref.dagger.data["obs"], atol=1e-5)
    np.testing.assert_allclose(s2.dagger.data["label"], ref.dagger.data["label"], atol=1e-4)
    data, ref_data = s2.supervisor.transitions.data, ref.supervisor.transitions.data
    np.testing.assert_allclose(data["obs"][: 3 * HORIZON], ref_data["obs"][: 3 * HORIZON], atol=1e-5)
    rows = slice(3 * HORIZON, 4 * HORIZON)  # the supervisor's episode, after the learner's
    supervisor_actions = np.asarray(data["action"][rows])
    assert not np.allclose(supervisor_actions, np.asarray(s2.dagger.data["label"][HORIZON : 2 * HORIZON]))
    assert np.all(np.abs(supervisor_actions) <= short_env.action_high + 1e-5)
    obs = np.asarray(data["obs"][rows])
    nxt = np.asarray(data["next_obs"][rows])
    np.testing.assert_allclose(obs[1:], nxt[:-1], rtol=0, atol=0)  # one contiguous episode
    assert np.isfinite(float(m2["supervisor_rollout_return"]))
    with pytest.raises(ValueError, match="supervisor_rollouts_every applies to FIT only"):
        _config(algo="pets", supervisor_rollouts_every=2)
    with pytest.raises(ValueError, match="supervisor_rollouts_every must be >= 0"):
        _config(supervisor_rollouts_every=-1)


def _labels_config(**planner):
    """The smoke preset with one-iteration labels (the schedule's small budget) and ``planner``."""
    cfg = _config(iterations=3)
    base = dataclasses.replace(cfg.planner.cem, iterations=1)
    return dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, **{"label_cem": base, **planner}))


def _run(cfg, env, iterations=3):
    init, step = make_fit(cfg, env)
    traces = []
    step_jit = jax.jit(lambda state: (traces.append(1), step(state))[1])
    state, rows = jax.jit(init)(jax.random.PRNGKey(0)), []
    for _ in range(iterations):
        state, metrics = step_jit(state)
        rows.append(jax.device_get(metrics))
    return state, rows, len(traces)


def test_label_schedule_follows_the_label_learner_gap(short_env):
    """``label_schedule_iterations``: the labels run the larger CEM budget until the
    label-learner gap first falls below ``label_schedule_gap``, then the labels' own for good, in
    one compiled step; always far equals labelling with that budget, and the regret's final
    supervisor relabels S_N with the budget that labelled it (f_N is 0)."""
    from fitjax.analysis.run_regret import compute_regret

    def scheduled(gap):
        return _labels_config(label_schedule_iterations=2, label_schedule_gap=gap)

    budgets = lambda rows: [int(r["label_cem_iterations"]) for r in rows]
    two = dataclasses.replace(_config().planner.cem, iterations=2)
    reference, ref_rows, _ = _run(_labels_config(label_cem=two), short_env)
    always_far, far_rows, traces = _run(scheduled(1e-9), short_env)
    assert traces == 1 and budgets(far_rows) == [2, 2, 2] == budgets(ref_rows)
    np.testing.assert_allclose(always_far.dagger.data["label"], reference.dagger.data["label"], atol=1e-5)
    gaps = [float(r["label_learner_gap"]) for r in far_rows]
    np.testing.assert_allclose(gaps, [r["label_learner_gap"] for r in ref_rows], rtol=1e-4)
    assert bool(always_far.supervisor.labelled_far) and not bool(always_far.supervisor.label_gap_was_small)

    # a threshold just above gap_1 (or gap_0, if that is not larger): the iteration after the
    # first gap below it is the first near one, and the schedule stays near from then on
    if gaps[0] > 1.02 * gaps[1]:
        threshold, expected = 1.01 * gaps[1], [2, 2, 1]
    else:
        threshold, expected = 1.01 * gaps[0], [2, 1, 1]
    switch, switch_rows, _ = _run(scheduled(threshold), short_env)
    assert budgets(switch_rows) == expected and bool(switch.supervisor.label_gap_was_small)
    rows = slice(0, expected.count(2) * HORIZON)
    np.testing.assert_allclose(switch.dagger.data["label"][rows], reference.dagger.data["label"][rows], atol=1e-5)
    # psi_N relabels S_N with the budget that labelled it, far (always_far) or near (switch)
    _assert_final_supervisor_agrees(compute_regret(scheduled(1e-9), short_env, always_far, jax.random.PRNGKey(0)))
    assert not bool(switch.labeller.labelled_far)  # ... and compute_regret reads that from the labeller

    with pytest.raises(ValueError, match="label_schedule_iterations applies to FIT only"):
        _config(algo="pets", planner=dataclasses.replace(_config().planner, label_schedule_iterations=2))
    with pytest.raises(ValueError, match="label_schedule_iterations must be >= 0"):
        dataclasses.replace(_config().planner, label_schedule_iterations=-1)
    with pytest.raises(ValueError, match="label_schedule_gap must be > 0"):
        dataclasses.replace(_config().planner, label_schedule_gap=0.0)


def test_bad_configs_are_clear():
    with pytest.raises(ValueError, match="unknown environment"):
        make_config(env="hopper")
    with pytest.raises(ValueError, match="unknown preset"):
        make_config(env="reacher", preset="huge")
    with pytest.raises(ValueError, match="multiple of the number of ensemble members"):
        cfg = make_config(env="reacher", preset="smoke")
        dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, num_particles=3)).validate()
    with pytest.raises(ValueError, match="beta"):
        make_config(env="reacher", preset="smoke", beta=2.0)
    with pytest.raises(ValueError, match="random_rollouts must be >= 1"):
        make_config(env="reacher", preset="smoke", random_rollouts=0)
    with pytest.raises(ValueError, match="eval_supervisor_episodes must be >= 1"):
        make_config(env="reacher", preset="smoke", eval_supervisor_episodes=0)
    with pytest.raises(ValueError, match="eval_every must be >= 0"):
        make_config(env="reacher", preset="smoke", eval_every=-1)
    make_config(env="reacher", preset="smoke", eval_every=0, eval_episodes=0)  # never evaluated


@pytest.mark.slow  # ~3 min on one core (compiling Reacher's MJX step inside the scan); CI's budget
def test_learner_improves_from_random_start():
    """Smoke preset on Reacher: after a few FIT iterations the learner is far better than the
    uniform-random start that trained the first supervisor, and tracks the supervisor's labels."""
    from fitjax.core.rollout import rollout, uniform_random_policy

    env = envs.make("reacher", horizon=50)
    cfg = make_config(env="reacher", preset="smoke", learner="linear", iterations=6, eval_supervisor_every=0)
    algorithm = make_fit(cfg, env)
    s = jax.jit(algorithm.init)(jax.random.PRNGKey(0))

    def iteration(state, _):
        state, _ = algorithm.step(state)
        return state, algorithm.evaluate(state)["learner_return"]

    _, learner = jax.jit(lambda s: jax.lax.scan(iteration, s, None, length=6))(s)
    learner = np.asarray(learner)
    random_start = float(
        rollout(env, uniform_random_policy(env), None, jax.random.PRNGKey(1), num_envs=4).returns.mean()
    )
    assert np.all(np.isfinite(learner))
    # measured: random start about -500, learner about -50 after 5-6 iterations
    assert learner[-2:].mean() > 0.5 * random_start, (learner, random_start)
    assert learner[-1] > 0.25 * random_start, (learner, random_start)


def _assert_trees_close(a, b, what):
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree.leaves(b)):
        x, y = np.asarray(x), np.asarray(y)
        name = f"{what}{jax.tree_util.keystr(path)}"
        assert x.shape == y.shape and x.dtype == y.dtype, name
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5, err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.mark.parametrize("algo", ["fit", "pets"])
def test_grown_state_continues_like_a_longer_run(short_env, algo):
    """A 2-iteration run grown to 4 iterations (fitjax.runs.restore) equals a 4-iteration run: the
    same seed gives the same iterations whatever the run was sized for."""
    from fitjax.runs.restore import grow_state, state_shapes

    make = make_fit if algo == "fit" else make_pets
    short_cfg, long_cfg = _config(algo=algo, iterations=2), _config(algo=algo, iterations=4)
    (init_s, step_s), (init_l, step_l) = make(short_cfg, short_env), make(long_cfg, short_env)
    key = jax.random.PRNGKey(5)
    short, long = jax.jit(init_s)(key), jax.jit(init_l)(key)
    step_s, step_l = jax.jit(step_s), jax.jit(step_l)
    for _ in range(2):
        short, m_short = step_s(short)
        long, m_long = step_l(long)
        _assert_trees_close(m_short, m_long, "metrics")  # capacity-independent iterations
    like = state_shapes(long_cfg, short_env)
    grown = grow_state(short, like)
    _assert_trees_close(grown, long, "state")
    assert jax.tree.structure(grown) == jax.tree.structure(like)
    for _ in range(2):
        grown, m_grown = step_l(grown)
        long, m_long = step_l(long)
        _assert_trees_close(m_grown, m_long, "metrics")
    _assert_trees_close(grown, long, "state")
    assert step_l._cache_size() == 1  # the grown state has exactly the longer run's shapes
    with pytest.raises(ValueError, match="cannot grow"):
        grow_state(long, state_shapes(short_cfg, short_env))
    other = (
        dataclasses.replace(long_cfg, learner=dataclasses.replace(long_cfg.learner, kind="mlp"))
        if algo == "fit"
        else dataclasses.replace(long_cfg, ensemble=dataclasses.replace(long_cfg.ensemble, hidden_sizes=(8, 8)))
    )
    with pytest.raises(ValueError, match="does not match the configuration"):
        grow_state(short, state_shapes(other, short_env))
