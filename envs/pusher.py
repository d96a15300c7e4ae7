"""PETS PR2 Pusher: the Reacher arm pushes an object to a fixed goal on a table (``pusher.xml``).

The object is a light capsule instead of the original weightless cylinder; see the header of
``pusher.xml`` for why (MuJoCo >= 3 contact regularisation and MJX's capsule-cylinder test).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from mujoco import mjx

from .base import EnvConfig, MjxEnv
from .reacher import arm_point

# Goal body origin; the goal slides stay at zero, so it never moves (and is not observed).
GOAL_POSITION = (0.45, -0.05, -0.323)
TIP_OFFSET = (0.1, 0.0, 0.0)  # tips_arm centre of mass in the wrist_roll frame


@dataclasses.dataclass(frozen=True)
class PusherConfig(EnvConfig):
    frame_skip: int = 4  # control step 0.04 s
    horizon: int = 150
    arm_vel_noise: float = 0.005  # arm qvel ~ U(-arm_vel_noise, arm_vel_noise)
    object_std: float = 0.025  # object slides (y, x) = (-0.25, 0.15) + N(0, object_std^2)


class Pusher(MjxEnv):
    """Push the object onto the goal.

    obs (20) = qpos[0:7], qvel[0:7], tip position (3), object position (3).
    reward (state *before* the action, as the original) =
        -(1.25 ||obj - goal||_1 + 0.5 ||obj - tip||_1 + 0.1 ||a||^2).
    """

    name = "pusher"
    xml_file = "pusher.xml"
    config_class = PusherConfig
    shoulder_pos = (0.0, -0.6, 0.0)

    def __init__(self, config: PusherConfig | None = None):
        super().__init__(config)
        self._tips_id = self.body_id("tips_arm")
        self._object_id = self.body_id("object")
        self._goal_id = self.body_id("goal")
        self.goal_position = jnp.asarray(GOAL_POSITION, jnp.float32)

    # ------------------------------------------------------------------ public helpers
    def tip_position(self, obs: jax.Array) -> jax.Array:
        return obs[..., 14:17]

    def object_position(self, obs: jax.Array) -> jax.Array:
        return obs[..., 17:20]

    def tip_from_angles(self, angles: jax.Array) -> jax.Array:
        """Closed-form tip position for arm angles ``[..., 7]`` (matches the observed tip)."""
        return arm_point(angles, self.shoulder_pos, TIP_OFFSET)

    def goal_distance(self, obs: jax.Array) -> jax.Array:
        """||object - goal|| in the table plane (x, y)."""
        return jnp.linalg.norm((self.object_position(obs) - self.goal_position)[..., :2], axis=-1)

    def cost(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
        """The reward's weights on the *predicted next* state (the original planner's cost)."""
        self._check_transition(obs, action, next_obs)
        obj = self.object_position(next_obs)
        return (
            1.25 * jnp.sum(jnp.abs(obj - self.goal_position))
            + 0.5 * jnp.sum(jnp.abs(obj - self.tip_position(next_obs)))
            + 0.1 * jnp.sum(jnp.square(action))
        )

    def qpos_qvel_from_obs(self, obs: jax.Array):
        raise NotImplementedError(
            "Pusher observations are not a full state (object velocities are missing), so the "
            "MuJoCo state cannot be rebuilt from them; step from an EnvState instead."
        )

    # ------------------------------------------------------------------ task hooks
    def initial_qpos_qvel(self, key):
        k_obj, k_vel = jax.random.split(key)
        obj = jnp.asarray([-0.25, 0.15], jnp.float32) + self.config.object_std * jax.random.normal(
            k_obj, (2,), jnp.float32
        )
        qpos = jnp.zeros((self.mj_model.nq,), jnp.float32).at[7:9].set(obj)
        arm_vel = jax.random.uniform(k_vel, (7,), jnp.float32, -self.config.arm_vel_noise, self.config.arm_vel_noise)
        qvel = jnp.zeros((self.mj_model.nv,), jnp.float32).at[0:7].set(arm_vel)
        return qpos, qvel

    def observe(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate(
            [
                data.qpos[0:7],
                data.qvel[0:7],
                data.subtree_com[self._tips_id],
                data.xpos[self._object_id],
            ]
        )

    def goal(self, data: mjx.Data) -> jax.Array:
        return data.xpos[self._goal_id]

    def reward(self, data_before, data_after, obs_before, action, obs_after):
        # Read from the simulated bodies (goal included), not the observation, on purpose.
        obj = data_before.xpos[self._object_id]
        tip = data_before.subtree_com[self._tips_id]
        goal = data_before.xpos[self._goal_id]
        return -(
            1.25 * jnp.sum(jnp.abs(obj - goal)) + 0.5 * jnp.sum(jnp.abs(obj - tip)) + 0.1 * jnp.sum(jnp.square(action))
        )
