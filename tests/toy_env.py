"""A 2-D point mass with the env interface the planner and FIT need (planner, sharding and FIT
tests: it compiles in a fraction of an MJX task's time)."""

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class ToyState:
    obs: jax.Array
    reward: jax.Array


class PointMass:
    """x' = x + 0.1 a in 2-D, a in [-1, 1]^2; cost = ||x'||^2 + 0.01 ||a||^2."""

    action_low = np.full((2,), -1.0, np.float32)
    action_high = np.full((2,), 1.0, np.float32)
    action_size = 2
    observation_size = 2

    def __init__(self, horizon: int = 12):
        self.horizon = horizon

    def cost(self, obs, action, next_obs):
        del obs
        return jnp.sum(next_obs**2) + 0.01 * jnp.sum(action**2)

    def reset(self, key):
        obs = jax.random.uniform(key, (2,), jnp.float32, 0.5, 1.0)
        return ToyState(obs=obs, reward=jnp.zeros((), jnp.float32))

    def step(self, state, action):
        nxt = state.obs + 0.1 * action
        return ToyState(obs=nxt, reward=-self.cost(state.obs, action, nxt))

    # what FIT's supervisor and evaluation need beyond the planner's interface
    success_radius = 0.05

    def model_input(self, obs):
        return obs

    def goal_distance(self, obs):
        return jnp.linalg.norm(obs, axis=-1)
