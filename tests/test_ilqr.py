"""iLQR on the true MJX Cartpole: lowers the cost a lot from zero actions, swings the pole up;
the improving iLQR supervisor labels with clip(iLQR + c/sqrt(i)) and satisfies the protocol."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax import envs
from fitjax.core.rollout import Trajectory
from fitjax.protocols import Supervisor, check_supervisor
from fitjax.supervisor.ilqr import (
    ILQRConfig,
    ILQRSupervisor,
    decaying_bias,
    mpc_episode,
    shift,
    zero_actions,
)

SWING = ILQRConfig(horizon=30, iterations=20)
C = 2.0  # the supervisor's bias scale: psi_i = clip(iLQR + C/sqrt(i)), actions in [-3, 3]


@pytest.fixture(scope="module")
def cartpole(envs_by_name):
    return envs_by_name["cartpole"]


@pytest.fixture(scope="module")
def swing_sup(cartpole):
    return ILQRSupervisor(cartpole, SWING, bias_scale=C)


@pytest.fixture(scope="module")
def swing_ilqr(swing_sup):
    return swing_sup.ilqr  # the supervisor's own solver: its solve is traced once for all tests


def _states(cartpole, count):
    return jnp.stack([cartpole.reset(jax.random.PRNGKey(k)).obs for k in range(count)])


@pytest.mark.slow  # ~2 min compiling a 25-step solve; the supervisor tests below check iLQR's labels fast
def test_lowers_cost_by_a_large_margin(cartpole, swing_ilqr):
    obs = cartpole.reset(jax.random.PRNGKey(0)).obs
    actions, info = swing_ilqr.solve(obs, zero_actions(cartpole, SWING))
    assert actions.shape == (SWING.horizon, cartpole.action_size)
    assert np.all(np.abs(np.asarray(actions)) <= 3.0 + 1e-6)
    # Hanging still costs about -0.018 a step; the solve pumps the pole far up.
    assert float(info.cost) < 5 * float(info.initial_cost)
    assert float(info.cost) < -3.0
    assert int(info.accepted) >= 5
    costs = np.asarray(info.costs)
    assert np.all(np.diff(costs) <= 1e-6)  # the nominal cost never goes up
    assert float(info.cost) == pytest.approx(float(costs[-1]))


@pytest.mark.slow  # ~2.5 min compiling; the Cartpole study test runs this supervisor through make_fit
def test_supervisor_satisfies_the_protocol_and_labels_clip_ilqr_plus_bias(cartpole, swing_sup, swing_ilqr):
    sup = check_supervisor(swing_sup)
    assert isinstance(sup, Supervisor)
    states = _states(cartpole, 3)
    obs = states[None]  # [R=1, T=3, O]
    actions = jnp.zeros((1, 3, 1))
    keys = jax.random.split(jax.random.PRNGKey(1), 3).reshape(1, 3, -1)
    raw = np.stack([np.asarray(swing_ilqr.solve(s, zero_actions(cartpole, SWING))[0][0]) for s in states])
    label = jax.jit(sup.label)
    state = sup.init(jax.random.PRNGKey(0), 100)
    for i in (1, 2, 3, 4):
        assert int(state.iteration) == i
        if i in (1, 4):
            same, labels, metrics = label(state, obs, actions, keys)
            assert int(same.iteration) == i and np.isfinite(float(metrics["label_ilqr_cost"]))
            np.testing.assert_allclose(np.asarray(labels[0]), np.clip(raw + C / np.sqrt(i), -3.0, 3.0), atol=1e-4)
            for s, y in zip(states[:2], np.asarray(labels[0])):  # as a controller: its label
                np.testing.assert_allclose(np.asarray(sup.act(state, s, None)), y, atol=1e-4)
        assert sup.labeller(state) is state
        empty = Trajectory(*(jnp.zeros((1, 2, d)) for d in (4, 1, 1, 4)), returns=jnp.zeros(1))
        assert sup.observe(state, empty) is state  # known dynamics: no data
        state, update_metrics = sup.update(state, jax.random.PRNGKey(i))
        assert int(update_metrics["supervisor_iteration"]) == i + 1


def test_bias_schedule_and_options(cartpole):
    np.testing.assert_allclose(np.asarray(decaying_bias(2.0, 4)(4)), np.full(4, 0.5))
    with pytest.raises(ValueError, match="bias_scale"):
        ILQRSupervisor(cartpole, SWING, bias_scale=-1.0)
    sup = ILQRSupervisor(cartpole, SWING, bias=lambda i: jnp.full((1,), 10.0) * i, clip=False)
    state = sup.init(None, 0)
    np.testing.assert_allclose(np.asarray(sup.finish(state, jnp.ones((2, 1)))), np.full((2, 1), 11.0))
    clipped = ILQRSupervisor(cartpole, SWING, bias=lambda i: jnp.full((1,), 10.0) * i)
    np.testing.assert_allclose(np.asarray(clipped.finish(state, jnp.ones((2, 1)))), np.full((2, 1), 3.0))


def test_config_errors():
    with pytest.raises(ValueError, match="horizon"):
        ILQRConfig(horizon=0)
    with pytest.raises(ValueError, match="alphas"):
        ILQRConfig(alphas=())
    with pytest.raises(ValueError, match="mu_min"):
        ILQRConfig(mu_init=0.0)


def test_shift():
    a = jnp.arange(4.0)[:, None]
    np.testing.assert_array_equal(np.asarray(shift(a))[:, 0], [1, 2, 3, 3])


@pytest.mark.slow
def test_supervisor_episode_acts_with_the_bias():
    short = envs.make("cartpole", horizon=6)
    config = ILQRConfig(horizon=5, iterations=2, alphas=(1.0, 0.3))
    sup = ILQRSupervisor(short, config, bias_scale=C)
    traj = jax.jit(sup.episode)(sup.init(None, 0), jax.random.PRNGKey(2), jax.random.PRNGKey(3))
    assert traj.actions.shape == (6, 1) and np.isfinite(float(traj.returns))
    start = np.asarray(short.reset(jax.random.PRNGKey(2)).obs)
    np.testing.assert_allclose(np.asarray(traj.obs[0]), start, atol=1e-6)
    assert np.all(np.asarray(traj.actions) >= -3.0 + C - 1e-5)  # psi_1 acts clip(u + C)


@pytest.mark.slow
def test_mpc_swings_up(cartpole, swing_ilqr):
    episode = jax.jit(lambda k: mpc_episode(cartpole, swing_ilqr, k, zero_actions(cartpole, SWING), steps=80))
    traj = episode(jax.random.PRNGKey(1))
    rewards = np.asarray(traj.rewards)
    assert rewards[-20:].mean() > 0.9  # pole tip near upright (reward at most 1 a step)
    tip = np.asarray(cartpole.tip_position(traj.next_obs[-1]))
    assert tip[1] > 0.5
