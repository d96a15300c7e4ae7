"""iLQR on the true MJX Cartpole: lowers the cost a lot from zero actions, swings the pole up."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax.supervisor.ilqr import (
    ILQRConfig,
    make_ilqr,
    mpc_episode,
    shift,
    zero_actions,
)

SWING = ILQRConfig(horizon=30, iterations=20)


@pytest.fixture(scope="module")
def cartpole(envs_by_name):
    return envs_by_name["cartpole"]


@pytest.fixture(scope="module")
def swing_ilqr(cartpole):
    return make_ilqr(cartpole, SWING)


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
def test_mpc_swings_up(cartpole, swing_ilqr):
    episode = jax.jit(lambda k: mpc_episode(cartpole, swing_ilqr, k, zero_actions(cartpole, SWING), steps=80))
    traj = episode(jax.random.PRNGKey(1))
    rewards = np.asarray(traj.rewards)
    assert rewards[-20:].mean() > 0.9  # pole tip near upright (reward at most 1 a step)
    tip = np.asarray(cartpole.tip_position(traj.next_obs[-1]))
    assert tip[1] > 0.5
