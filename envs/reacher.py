"""PETS PR2 Reacher: a 7-DoF arm reaches a random 3-D goal (``reacher.xml``)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from mujoco import mjx

from ._trig import sin_cos
from .base import EnvConfig, MjxEnv

# Offsets along the PR2 arm chain (body frames of reacher.xml / pusher.xml).
SHOULDER_LIFT_OFFSET = 0.1  # shoulder_pan -> shoulder_lift, along x
UPPER_ARM_LENGTH = 0.4  # upper_arm_roll -> elbow_flex
FOREARM_LENGTH = 0.321  # forearm_roll -> wrist_flex
# Midpoint of the two finger-tip bodies in the wrist frame: 0.07691 + 0.09137 along x.
FINGER_TIP_MIDPOINT = (0.16828, 0.0, 0.0)


def _rotate_columns(cols, axis: int, c: jax.Array, s: jax.Array):
    """Columns of ``R @ R_axis(angle)`` from the columns of ``R`` (``cols[j][k] = R[..., k, j]``).

    A rotation about a coordinate axis mixes only the two other columns, so the product is a
    few multiply-adds per entry rather than a batched 3x3 matmul.
    """
    u, v = {0: (1, 2), 1: (2, 0), 2: (0, 1)}[axis]
    cu, cv = cols[u], cols[v]
    out = list(cols)
    out[u] = tuple(c * a + s * b for a, b in zip(cu, cv))
    out[v] = tuple(c * b - s * a for a, b in zip(cu, cv))
    return out


def arm_point(angles: jax.Array, shoulder_pos, tool_offset) -> jax.Array:
    """World position ``[..., 3]`` of ``tool_offset`` (wrist_roll frame) for PR2 arm joint
    ``angles[..., 7]`` (:func:`arm_point_xyz`, stacked)."""
    return jnp.stack(arm_point_xyz(angles, shoulder_pos, tool_offset), axis=-1)


def arm_point_xyz(angles: jax.Array, shoulder_pos, tool_offset) -> tuple[jax.Array, jax.Array, jax.Array]:
    """World ``(x, y, z)`` of ``tool_offset`` (wrist_roll frame) for PR2 arm joint ``angles[..., 7]``.

    Closed-form forward kinematics of the chain pan(z) -> lift(y) -> upper-arm roll(x) ->
    elbow(y) -> forearm roll(x) -> wrist flex(y) -> wrist roll(x), shared by Reacher and Pusher.
    Written as elementwise arithmetic on the rotation's columns and returned unstacked: the
    planner evaluates it for every particle of every candidate at every step, where batched
    3x3 matmuls, and a stack that XLA:CPU fuses into one branchy loop, are slow.
    """
    angles = jnp.asarray(angles)
    if angles.shape[-1] != 7:
        raise ValueError(f"expected 7 arm joint angles in the last axis, got shape {angles.shape}")
    axes = (2, 1, 0, 1, 0, 1, 0)
    # Translation applied in the frame reached after each joint (then the next joint follows).
    offsets = (
        (SHOULDER_LIFT_OFFSET, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        (UPPER_ARM_LENGTH, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        (FOREARM_LENGTH, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        tuple(tool_offset),
    )
    zero = jnp.zeros_like(angles[..., 0])
    one = jnp.ones_like(zero)
    cols = [(one, zero, zero), (zero, one, zero), (zero, zero, one)]  # identity
    pos = [zero + float(p) for p in shoulder_pos]
    for i, (axis, offset) in enumerate(zip(axes, offsets)):
        q = angles[..., i]
        sin_q, cos_q = sin_cos(q)
        cols = _rotate_columns(cols, axis, cos_q, sin_q)
        for j, d in enumerate(offset):
            if d:
                pos = [p + float(d) * cols[j][k] for k, p in enumerate(pos)]
    return tuple(pos)


@dataclasses.dataclass(frozen=True)
class ReacherConfig(EnvConfig):
    frame_skip: int = 2  # control step 0.02 s
    horizon: int = 150
    goal_std: float = 0.1  # goal = (0, 0.25, 0) + N(0, goal_std^2) per axis


class Reacher(MjxEnv):
    """Reach a random goal with the finger tips.

    obs (17) = arm angles qpos[0:7], goal qpos[7:10], arm velocities qvel[0:7].
    reward (state after the action) = -||ee - goal||^2 - 0.01 ||a||^2.
    """

    name = "reacher"
    xml_file = "reacher.xml"
    config_class = ReacherConfig
    shoulder_pos = (0.0, -0.188, 0.0)
    episode_constant_dims = (7, 8, 9)  # the goal, fixed at reset

    def __init__(self, config: ReacherConfig | None = None):
        super().__init__(config)
        self._tip_ids = jnp.asarray([self.body_id("l_finger_tip"), self.body_id("r_finger_tip")])
        self._target_id = self.body_id("target")
        self._qpos0 = jnp.asarray(self.mj_model.qpos0, jnp.float32)

    # ------------------------------------------------------------------ public helpers
    def ee_position(self, obs: jax.Array) -> jax.Array:
        """End effector (finger-tip midpoint) from the arm angles in ``obs[..., 0:7]``."""
        return arm_point(obs[..., 0:7], self.shoulder_pos, FINGER_TIP_MIDPOINT)

    def goal_position(self, obs: jax.Array) -> jax.Array:
        return obs[..., 7:10]

    def goal_distance(self, obs: jax.Array) -> jax.Array:
        """||end effector - goal||."""
        return jnp.linalg.norm(self.ee_position(obs) - self.goal_position(obs), axis=-1)

    def cost(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
        """||ee(next_obs) - goal||^2 + 0.01 ||a||^2 (exactly minus the reward)."""
        self._check_transition(obs, action, next_obs)
        ee = arm_point_xyz(next_obs[..., 0:7], self.shoulder_pos, FINGER_TIP_MIDPOINT)
        goal = self.goal_position(next_obs)
        dist2 = sum(jnp.square(ee[k] - goal[..., k]) for k in range(3))
        return dist2 + 0.01 * jnp.sum(jnp.square(action), axis=-1)

    def qpos_qvel_from_obs(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The full state behind ``obs`` (the goal does not move: its velocity is 0)."""
        qpos = obs[..., 0:10]
        qvel = jnp.concatenate([obs[..., 10:17], jnp.zeros_like(obs[..., 7:10])], axis=-1)
        return qpos, qvel

    # ------------------------------------------------------------------ task hooks
    def initial_qpos_qvel(self, key):
        noise = self.config.goal_std * jax.random.normal(key, (3,), jnp.float32)
        qpos = self._qpos0.at[7:10].add(noise)
        return qpos, jnp.zeros((self.mj_model.nv,), jnp.float32)

    def observe(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([data.qpos[0:10], data.qvel[0:7]])

    def goal(self, data: mjx.Data) -> jax.Array:
        return data.qpos[7:10]

    def reward(self, data_before, data_after, obs_before, action, obs_after):
        # From the simulated bodies, independent of the closed-form FK used by ``cost``.
        ee = jnp.mean(data_after.xpos[self._tip_ids], axis=0)
        dist = ee - data_after.xpos[self._target_id]
        return -jnp.sum(dist**2) - 0.01 * jnp.sum(jnp.square(action))
