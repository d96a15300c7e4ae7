"""PETS Cartpole (the paper's appendix experiment): swing the pole up (``cartpole.xml``)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from mujoco import mjx

from .base import EnvConfig, MjxEnv

POLE_LENGTH = 0.6
UPRIGHT_TIP = (0.0, POLE_LENGTH)  # goal for the tip (x, z)


@dataclasses.dataclass(frozen=True)
class CartpoleConfig(EnvConfig):
    frame_skip: int = 2  # control step 0.04 s
    horizon: int = 200
    reset_std: float = 0.1  # qpos and qvel ~ N(0, reset_std^2)


class Cartpole(MjxEnv):
    """Cart on a rail with a hinged pole; theta = 0 hangs down.

    obs (4) = [x, theta, xdot, thetadot]; model input (5) = [sin theta, cos theta, x, xdot, thetadot].
    reward (state after the action) = exp(-||tip - (0, 0.6)||^2 / 0.6^2) - 0.01 ||a||^2.
    """

    name = "cartpole"
    xml_file = "cartpole.xml"
    config_class = CartpoleConfig

    def __init__(self, config: CartpoleConfig | None = None):
        super().__init__(config)
        self._pole_id = self.body_id("pole")

    # ------------------------------------------------------------------ public helpers
    @staticmethod
    def tip_position(obs: jax.Array) -> jax.Array:
        """Pole tip (x, z) = (x - 0.6 sin theta, -0.6 cos theta)."""
        x, theta = obs[..., 0], obs[..., 1]
        return jnp.stack([x - POLE_LENGTH * jnp.sin(theta), -POLE_LENGTH * jnp.cos(theta)], -1)

    def goal_distance(self, obs: jax.Array) -> jax.Array:
        """||pole tip - upright tip||."""
        return jnp.linalg.norm(self.tip_position(obs) - jnp.asarray(UPRIGHT_TIP, obs.dtype), axis=-1)

    def cost(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
        """Minus the reward of the transition, from ``next_obs``."""
        self._check_transition(obs, action, next_obs)
        dist = self.tip_position(next_obs) - jnp.asarray(UPRIGHT_TIP, next_obs.dtype)
        return -jnp.exp(-jnp.sum(dist**2) / POLE_LENGTH**2) + 0.01 * jnp.sum(jnp.square(action))

    def model_input(self, obs: jax.Array) -> jax.Array:
        """[sin theta, cos theta, x, xdot, thetadot]: the angle enters as a point on the circle."""
        theta = obs[..., 1:2]
        return jnp.concatenate([jnp.sin(theta), jnp.cos(theta), obs[..., 0:1], obs[..., 2:4]], -1)

    def qpos_qvel_from_obs(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The full state behind ``obs``."""
        return obs[..., 0:2], obs[..., 2:4]

    # ------------------------------------------------------------------ task hooks
    def initial_qpos_qvel(self, key):
        noise = self.config.reset_std * jax.random.normal(key, (4,), jnp.float32)
        return noise[0:2], noise[2:4]

    def observe(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([data.qpos, data.qvel])

    def goal(self, data: mjx.Data) -> jax.Array:
        return jnp.asarray(UPRIGHT_TIP, jnp.float32)

    def reward(self, data_before, data_after, obs_before, action, obs_after):
        # Tip from the simulated pole frame (its axis, 0.6 m down), independent of the formula
        # in ``tip_position`` that ``cost`` uses; the two agree exactly.
        tip = data_after.xpos[self._pole_id] + data_after.xmat[self._pole_id] @ jnp.asarray(
            [0.0, 0.0, -POLE_LENGTH], jnp.float32
        )
        dist = tip[jnp.asarray([0, 2])] - jnp.asarray(UPRIGHT_TIP, jnp.float32)
        return jnp.exp(-jnp.sum(dist**2) / POLE_LENGTH**2) - 0.01 * jnp.sum(jnp.square(action))
