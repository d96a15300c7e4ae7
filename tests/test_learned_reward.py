"""PETS on a task without a cost: the ensemble learns the reward and the planner scores it."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax.algorithms.config import make_config
from fitjax.algorithms.fit import make_fit
from fitjax.core.rollout import Trajectory
from fitjax.protocols import ProtocolError
from fitjax.supervisor.cem import CEMConfig
from fitjax.supervisor.ensemble import EnsembleConfig
from fitjax.supervisor.learned_reward import RewardColumn, model_transitions, with_reward_column
from fitjax.supervisor.pets import PetsSupervisor
from fitjax.supervisor.planner import PlannerConfig
from toy_env import PointMass

ENSEMBLE = EnsembleConfig(num_members=2, hidden_sizes=(64, 64), weight_decays=(0.0, 0.0, 0.0), min_steps=3000)
PLANNER = PlannerConfig(horizon=6, num_particles=4, cem=CEMConfig(population=200, elites=20, iterations=4))


class CostlessPointMass(PointMass):
    """The toy point mass with its reward (−||x'||² − 0.01||a||²) and no cost to plan with."""

    cost = property()  # reading it raises AttributeError: the task has no cost

    def step(self, state, action):
        nxt = state.obs + 0.1 * action
        reward = -(jnp.sum(nxt**2) + 0.01 * jnp.sum(action**2))
        return state.replace(obs=nxt, reward=reward)

    def reset(self, key):  # start anywhere in [-1, 1]^2 so the data covers both signs
        state = super().reset(key)
        return state.replace(obs=jax.random.uniform(key, (2,), jnp.float32, -1.0, 1.0))


@pytest.fixture(scope="module")
def learned():
    env = CostlessPointMass(horizon=12)
    supervisor = PetsSupervisor(env, dataclasses.replace(ENSEMBLE, learn_reward=True), PLANNER, random_rollouts=40)
    return env, supervisor, jax.jit(supervisor.init, static_argnums=1)(jax.random.PRNGKey(0), 0)


def test_the_reward_column_holds_each_transitions_reward():
    env = CostlessPointMass(horizon=3)
    obs = jnp.arange(6.0).reshape(1, 3, 2)  # one episode of 3 steps
    rewards = jnp.array([[1.0, 2.0, 3.0]])
    traj = Trajectory(obs=obs, actions=jnp.ones((1, 3, 2)), rewards=rewards, next_obs=obs + 1, returns=rewards.sum(1))
    rows = model_transitions(traj)
    np.testing.assert_array_equal(rows["next_obs"][:, -1] - rows["obs"][:, -1], [1.0, 2.0, 3.0])
    view = RewardColumn(env)
    assert view.observation_size == 3 and view.success_radius == env.success_radius
    np.testing.assert_array_equal(view.model_input(with_reward_column(obs[0, 0], 7.0)), obs[0, 0])
    assert float(view.cost(with_reward_column(obs[0, 0], 1.0), None, with_reward_column(obs[0, 1], 3.5))) == -2.5


def test_a_known_reward_is_recovered(learned):
    env, supervisor, state = learned
    key_o, key_a = jax.random.split(jax.random.PRNGKey(7))
    obs = jax.random.uniform(key_o, (500, 2), jnp.float32, -0.9, 0.9)
    act = jax.random.uniform(key_a, (500, 2), jnp.float32, -1.0, 1.0)
    true = -(jnp.sum((obs + 0.1 * act) ** 2, -1) + 0.01 * jnp.sum(act**2, -1))
    mean, _ = supervisor.ensemble.moments(state.ensemble, with_reward_column(obs), act)
    predicted = jnp.mean(mean[..., -1], axis=0)  # the column is 0 before: its next value is the reward
    r2 = 1.0 - float(jnp.sum((predicted - true) ** 2) / jnp.sum((true - true.mean()) ** 2))
    assert r2 > 0.95, r2


def test_the_planner_heads_for_the_reward(learned):
    """Planned on the learned reward, the first action points to the origin (where the true
    cost is lowest), as the plan on the true cost with the same dynamics does."""
    env, supervisor, state = learned
    true_cost = PetsSupervisor(PointMass(horizon=12), ENSEMBLE, PLANNER, random_rollouts=40)
    true_state = jax.jit(true_cost.init, static_argnums=1)(jax.random.PRNGKey(0), 0)
    starts = jnp.array([[0.8, 0.6], [-0.7, 0.5], [0.3, -0.9], [-0.6, -0.6]], jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(3), len(starts))
    act = jax.jit(jax.vmap(supervisor.act, in_axes=(None, 0, 0)))
    learned_actions = act(state, starts, keys)
    true_actions = jax.jit(jax.vmap(true_cost.act, in_axes=(None, 0, 0)))(true_state, starts, keys)
    cosine = lambda a, b: jnp.sum(a * b, -1) / (jnp.linalg.norm(a, axis=-1) * jnp.linalg.norm(b, axis=-1))
    assert bool(jnp.all(cosine(learned_actions, -starts) > 0.9)), learned_actions
    assert bool(jnp.all(cosine(learned_actions, true_actions) > 0.9)), (learned_actions, true_actions)


def test_an_mpc_episode_and_fit_run_on_the_learned_reward(learned):
    env, supervisor, state = learned
    traj = jax.jit(supervisor.episode)(state, jax.random.PRNGKey(1), jax.random.PRNGKey(2))
    assert traj.obs.shape == (12, 2)  # the task's own observations
    assert float(jnp.linalg.norm(traj.next_obs[-1])) < 0.6 * float(jnp.linalg.norm(traj.obs[0]))
    config = make_config(env="cartpole", preset="smoke", learner="linear", iterations=2, eval_supervisor_every=0)
    config = dataclasses.replace(config, ensemble=dataclasses.replace(config.ensemble, learn_reward=True))
    init, step = make_fit(config, env)
    after, metrics = jax.jit(step)(jax.jit(init)(jax.random.PRNGKey(0)))
    assert np.isfinite(float(metrics["learner/train_loss"])) and not bool(metrics["nonfinite"])
    assert after.supervisor.transitions.data["obs"].shape[-1] == 3


def test_without_a_cost_the_error_names_both_ways_out():
    with pytest.raises(ProtocolError, match=r"has no cost.*--ensemble.learn_reward true"):
        PetsSupervisor(CostlessPointMass(), ENSEMBLE, PLANNER)
