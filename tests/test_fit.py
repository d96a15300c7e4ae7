"""FIT and PETS iterations: compile once, vmap over seeds, scan, and learn."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax import envs
from fitjax.config import make_config
from fitjax.fit import make_fit
from fitjax.pets import make_pets

HORIZON = 16

# The FIT machinery is env-agnostic; Cartpole (4-D obs, 1-D action) compiles several times
# faster than Reacher, so the mechanics are tested on it and learning is tested on Reacher.


@pytest.fixture(scope="module")
def short_env():
    return envs.make("cartpole", horizon=HORIZON)


def _config(**kw):
    kw.setdefault("eval_supervisor_every", 0)
    return make_config(env="cartpole", preset="smoke", learner="linear", iterations=3, **kw)


def test_step_compiles_once_and_fills_the_aggregate(short_env):
    traces = []
    init, step = make_fit(_config(), short_env)

    def counted(state):
        traces.append(1)
        return step(state)

    step_jit = jax.jit(counted)
    state = jax.jit(init)(jax.random.PRNGKey(0))
    assert int(state.transitions.size) == HORIZON  # the random start
    sizes = []
    for _ in range(3):
        state, metrics = step_jit(state)
        sizes.append(int(metrics["dataset_size"]))
    assert len(traces) == 1
    assert sizes == [HORIZON, 2 * HORIZON, 3 * HORIZON]
    assert int(state.transitions.size) == 4 * HORIZON
    assert not bool(metrics["overflowed"]) and not bool(metrics["nonfinite"])
    # the history holds the learner that collected each iteration's states
    w_hist = jax.tree.leaves(state.learner_history)[0]
    assert w_hist.shape[0] == 3
    # labels are the supervisor's actions, inside the bounds
    labels = state.dagger.data["label"][: int(state.dagger.size)]
    assert np.all(labels <= short_env.action_high + 1e-5)
    assert np.all(labels >= short_env.action_low - 1e-5)


def test_vmap_over_seeds_and_scan(short_env):
    init, step = make_fit(_config(), short_env)
    states = jax.jit(jax.vmap(init))(jax.random.split(jax.random.PRNGKey(1), 2))
    states, metrics = jax.jit(jax.vmap(step))(states)
    assert metrics["learner_return"].shape == (2,)
    assert np.all(np.isfinite(metrics["learner_return"]))
    # different seeds, different data
    assert not np.allclose(states.dagger.data["obs"][0], states.dagger.data["obs"][1])

    run = jax.jit(lambda s: jax.lax.scan(lambda c, _: step(c), s, None, length=2))
    final, history = run(init(jax.random.PRNGKey(2)))
    assert history["learner_return"].shape == (2,)
    assert int(final.iteration) == 2


def test_scan_equals_repeated_steps(short_env):
    init, step = make_fit(_config(), short_env)
    s0 = jax.jit(init)(jax.random.PRNGKey(3))
    step_jit = jax.jit(step)
    s, r = s0, []
    for _ in range(2):
        s, m = step_jit(s)
        r.append(float(m["learner_return"]))
    _, hist = jax.jit(lambda s: jax.lax.scan(lambda c, _: step(c), s, None, length=2))(s0)
    np.testing.assert_allclose(hist["learner_return"], r, rtol=1e-4, atol=1e-3)


def test_supervisor_evaluation_and_beta_mixing(short_env):
    cfg = _config(eval_supervisor_every=2, beta=0.5)
    init, step = make_fit(cfg, short_env)
    step_jit = jax.jit(step)
    s = jax.jit(init)(jax.random.PRNGKey(4))
    s, m1 = step_jit(s)
    s, m2 = step_jit(s)
    assert np.isfinite(float(m1["supervisor_return"]))  # iteration 0 is evaluated
    assert np.isnan(float(m2["supervisor_return"]))  # iteration 1 is not


def test_pets_iteration(short_env):
    cfg = make_config(env="cartpole", preset="smoke", algo="pets", iterations=2)
    init, step = make_pets(cfg, short_env)
    s = jax.jit(init)(jax.random.PRNGKey(5))
    s, m = jax.jit(step)(s)
    assert int(m["model_size"]) == 2 * HORIZON
    assert np.isfinite(float(m["pets_return"]))


def test_bad_configs_are_clear():
    with pytest.raises(ValueError, match="unknown environment"):
        make_config(env="hopper")
    with pytest.raises(ValueError, match="unknown preset"):
        make_config(env="reacher", preset="huge")
    with pytest.raises(ValueError, match="multiple of num_members"):
        cfg = make_config(env="reacher", preset="smoke")
        dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, num_particles=3)).validate()
    with pytest.raises(ValueError, match="beta"):
        make_config(env="reacher", preset="smoke", beta=2.0)


@pytest.mark.slow
def test_learner_improves_from_random_start():
    """Smoke preset on Reacher: a few FIT iterations turn the untrained learner into one that
    reaches toward the goal."""
    env = envs.make("reacher", horizon=50)
    cfg = make_config(env="reacher", preset="smoke", learner="linear", iterations=6,
                      eval_supervisor_every=0)
    init, step = make_fit(cfg, env)
    s = jax.jit(init)(jax.random.PRNGKey(0))
    _, hist = jax.jit(lambda s: jax.lax.scan(lambda c, _: step(c), s, None, length=6))(s)
    r = np.asarray(hist["learner_return"])
    assert r[-2:].mean() > r[0] + 0.3 * abs(r[0]), r
