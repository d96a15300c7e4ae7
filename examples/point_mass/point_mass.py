"""A task of your own: a planar point mass that must reach a random goal.

Written outside the package against fitjax's public task API (:class:`fitjax.envs.MjxEnv`):
the MJCF file sits beside this module, the goal is a mocap body placed at reset
(``initial_data``), and ``cost`` / ``goal_distance`` give the PETS planner and the evaluation
what they need. Train it with ``python train.py --env examples.point_mass.point_mass:PointMass``
(from the repository root) or from Python (``docs/your-own-task.md``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from fitjax.envs import EnvConfig, MjxEnv


@dataclasses.dataclass(frozen=True)
class PointMassConfig(EnvConfig):
    frame_skip: int = 2  # control step 0.04 s
    horizon: int = 50
    goal_range: float = 0.3  # goal uniform in [-range, range]^2; the mass starts at the origin


class PointMass(MjxEnv):
    """obs (6) = position (2), velocity (2), goal (2); cost = ||position - goal||^2 + 0.01 ||a||^2."""

    name = "point_mass"
    xml_file = "point_mass.xml"  # relative to this module's folder
    config_class = PointMassConfig
    episode_constant_dims = (4, 5)  # the goal
    success_radius = 0.05

    def initial_data(self, key):
        goal = jax.random.uniform(key, (2,), jnp.float32, -self.config.goal_range, self.config.goal_range)
        data = self.pipeline_init(jnp.zeros(2), jnp.zeros(2))
        return data.replace(mocap_pos=data.mocap_pos.at[0, :2].set(goal))

    def observe(self, data):
        return jnp.concatenate([data.qpos, data.qvel, data.mocap_pos[0, :2]])

    def cost(self, obs, action, next_obs):
        return jnp.sum((next_obs[..., 0:2] - next_obs[..., 4:6]) ** 2) + 0.01 * jnp.sum(action**2)

    def goal_distance(self, obs):
        return jnp.linalg.norm(obs[..., 0:2] - obs[..., 4:6], axis=-1)
