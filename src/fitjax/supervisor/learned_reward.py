"""A learned reward for planning on tasks that give no cost (``EnsembleConfig.learn_reward``).

PETS plans with ``cost(obs, action, next_obs)``; a task whose reward comes from the simulator
state (a MuJoCo Playground task, say) offers none. Then the ensemble learns the reward as one
more output, as mbrl-lib's learned-reward PETS does, without a change to the network or the
planner: the supervisor sees the task through :class:`RewardColumn`, whose observations carry
one extra column.

* In the model data a transition's column is 0 before and the transition's reward after, so the
  ensemble's target for it, ``next_obs - obs``, is the reward; ``model_input`` leaves the column
  out, so the prediction does not depend on it.
* Along a planned trajectory the column therefore accumulates the predicted rewards, and the
  cost of a step is minus its increment: ``-(next_obs[O] - obs[O])``, the (TS-inf sampled)
  predicted reward.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from fitjax.core.rollout import Trajectory


def with_reward_column(obs: jax.Array, column: jax.Array | float = 0.0) -> jax.Array:
    """``obs [..., O]`` with one more column, ``[..., O + 1]`` (0 unless ``column`` is given)."""
    column = jnp.broadcast_to(jnp.asarray(column, obs.dtype), obs.shape[:-1])
    return jnp.concatenate([obs, column[..., None]], axis=-1)


def model_transitions(traj: Trajectory) -> dict[str, jax.Array]:
    """The model data of a batch of episodes ``[R, H, ...]`` with the reward column: ``obs``
    with 0 there and ``next_obs`` with the transition's reward (flattened to rows)."""
    flat = lambda x: x.reshape((-1,) + x.shape[2:])
    return {
        "obs": flat(with_reward_column(traj.obs)),
        "action": flat(traj.actions),
        "next_obs": flat(with_reward_column(traj.next_obs, traj.rewards)),
    }


def without_reward_column(traj: Trajectory) -> Trajectory:
    """An episode of the wrapped task with the task's own observations again."""
    return traj.replace(obs=traj.obs[..., :-1], next_obs=traj.next_obs[..., :-1])


class RewardColumn:
    """The planner's view of ``env`` with a learned reward (module docstring): observations
    ``[O + 1]``, a model input without the extra column and the cost ``-(next_obs[O] - obs[O])``.
    Everything else is ``env``'s."""

    def __init__(self, env: Any):
        self.env = env
        self.name = getattr(env, "name", type(env).__name__)
        self.observation_size = int(env.observation_size) + 1
        self.action_size = env.action_size
        self.horizon = env.horizon
        self.action_low, self.action_high = env.action_low, env.action_high
        self.episode_constant_dims = tuple(getattr(env, "episode_constant_dims", ()))

    def __getattr__(self, name: str) -> Any:  # success_radius, goal_distance, ... of the task
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self, key: jax.Array) -> Any:
        state = self.env.reset(key)
        return state.replace(obs=with_reward_column(state.obs))

    def step(self, state: Any, action: jax.Array) -> Any:
        state = self.env.step(state.replace(obs=state.obs[..., :-1]), action)
        return state.replace(obs=with_reward_column(state.obs))

    def model_input(self, obs: jax.Array) -> jax.Array:
        return self.env.model_input(obs[..., :-1])

    def cost(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
        del action
        return -(next_obs[..., -1] - obs[..., -1])
