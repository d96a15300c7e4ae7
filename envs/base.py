"""A small MJX environment base: pure ``reset``/``step`` over an explicit ``EnvState`` pytree.

Field names follow MuJoCo Playground (``State(data, obs, reward, done, metrics, info)``) so the
environments feel familiar, without depending on it.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

ASSET_DIR = os.path.dirname(os.path.abspath(__file__))


@struct.dataclass
class EnvState:
    """State of one environment (or a batch of them, with leading axes)."""

    data: mjx.Data
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, jax.Array] = struct.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static settings shared by every task. Tasks subclass it with their own defaults."""

    frame_skip: int = 2
    horizon: int = 150
    # MJX solver budget. C MuJoCo needs <= 3 Newton iterations on these models; 4/4 reproduced
    # the 20-iteration trajectories to printed precision and is 1.3-3.5x faster batched.
    solver_iterations: int = 4
    ls_iterations: int = 4


class MjxEnv:
    """Base class: compiles the task's MJCF once, exposes the C model and the MJX model.

    Subclasses set ``xml_file`` and implement ``_reset_qpos_qvel``, ``_observe``, ``_reward``,
    ``cost`` and optionally ``model_input``.
    """

    name: str = "base"
    xml_file: str = ""
    config_class: type[EnvConfig] = EnvConfig

    def __init__(self, config: EnvConfig | None = None):
        self.config = config if config is not None else self.config_class()
        self.mj_model = mujoco.MjModel.from_xml_path(os.path.join(ASSET_DIR, self.xml_file))
        mjx_source = mujoco.MjModel.from_xml_path(os.path.join(ASSET_DIR, self.xml_file))
        mjx_source.opt.iterations = self.config.solver_iterations
        mjx_source.opt.ls_iterations = self.config.ls_iterations
        self.mjx_model = mjx.put_model(mjx_source, impl="jax")
        self._data_template = mjx.make_data(self.mjx_model, impl="jax")
        self.action_low = np.asarray(self.mj_model.actuator_ctrlrange[:, 0], np.float32)
        self.action_high = np.asarray(self.mj_model.actuator_ctrlrange[:, 1], np.float32)

    # ------------------------------------------------------------------ properties
    @property
    def observation_size(self) -> int:
        return int(jax.eval_shape(self._observe, self._data_template).shape[-1])

    @property
    def action_size(self) -> int:
        return int(self.mj_model.nu)

    @property
    def horizon(self) -> int:
        return int(self.config.horizon)

    @property
    def dt(self) -> float:
        """Control step in seconds (timestep x frame skip)."""
        return float(self.mj_model.opt.timestep) * self.config.frame_skip

    @property
    def model_input_size(self) -> int:
        obs = jnp.zeros((self.observation_size,), jnp.float32)
        return int(jax.eval_shape(self.model_input, obs).shape[-1])

    # ------------------------------------------------------------------ dynamics
    def pipeline_init(self, qpos: jax.Array, qvel: jax.Array) -> mjx.Data:
        data = self._data_template.replace(qpos=qpos, qvel=qvel)
        return mjx.forward(self.mjx_model, data)

    def pipeline_step(self, data: mjx.Data, action: jax.Array) -> mjx.Data:
        """Apply ``action`` for ``frame_skip`` physics steps (MuJoCo clamps it to ctrlrange)."""
        data = data.replace(ctrl=action)

        def substep(d, _):
            return mjx.step(self.mjx_model, d), None

        data, _ = jax.lax.scan(substep, data, None, length=self.config.frame_skip)
        return data

    def reset(self, key: jax.Array) -> EnvState:
        """Sample an initial state."""
        qpos, qvel = self._reset_qpos_qvel(key)
        data = self.pipeline_init(qpos.astype(jnp.float32), qvel.astype(jnp.float32))
        obs = self._observe(data)
        zero = jnp.zeros((), jnp.float32)
        return EnvState(
            data=data,
            obs=obs,
            reward=zero,
            done=zero,
            metrics={},
            info={"step": jnp.zeros((), jnp.int32), "goal": self._goal(data)},
        )

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Advance one control step. ``done`` turns 1 at the horizon (no early termination)."""
        action = jnp.asarray(action, jnp.float32)
        data = self.pipeline_step(state.data, action)
        obs = self._observe(data)
        reward = self._reward(state.data, data, state.obs, action, obs)
        step = state.info["step"] + 1
        done = (step >= self.horizon).astype(jnp.float32)
        info = {**state.info, "step": step}
        return state.replace(data=data, obs=obs, reward=reward, done=done, info=info)

    def model_input(self, obs: jax.Array) -> jax.Array:
        """Preprocessing applied to observations before they enter the dynamics model."""
        return obs

    # ------------------------------------------------------------------ task hooks
    def _reset_qpos_qvel(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        raise NotImplementedError

    def _observe(self, data: mjx.Data) -> jax.Array:
        raise NotImplementedError

    def _goal(self, data: mjx.Data) -> jax.Array:
        raise NotImplementedError

    def _reward(self, data_before, data_after, obs_before, action, obs_after) -> jax.Array:
        raise NotImplementedError

    def cost(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
        """The planner's per-step cost from observations only (no ``mjx.Data``)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config})"
