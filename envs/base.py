"""A small MJX environment base: pure ``reset``/``step`` over an explicit ``EnvState`` pytree.

Field names follow MuJoCo Playground (``State(data, obs, reward, done, metrics, info)``) so the
environments feel familiar, without depending on it.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
import warnings

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct


def _import_mjx_quietly():
    # mujoco.mjx prints "Failed to import warp" to stdout when its optional GPU backend (warp)
    # is absent, as it always is on CPU; keep that noise out of users' output.
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx


mjx = _import_mjx_quietly()

from fitjax.protocols import not_implemented  # noqa: E402

from .rk4 import rk4_step_rolled, rolled_rk4_support  # noqa: E402


class RolledRk4Warning(UserWarning):
    """An RK4 task steps with ``mjx.step``: the installed MJX or the model rules out the rolled loop."""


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
    # MJX's solver budget: C MuJoCo needs <= 3 Newton iterations on these models, and 4/4 keeps
    # the 20-iteration trajectories (docs/decisions.md, "MJX solver budget").
    solver_iterations: int = 4
    ls_iterations: int = 4
    # RK4 models only: the four RK4 stages as one rolled loop, the same physics compiled once
    # instead of four times (docs/decisions.md, "Rolled RK4"; ``fitjax.envs.rk4``), where the
    # installed MJX and the model allow it (``mjx.step`` elsewhere, with a warning).
    rolled_rk4: bool = True


def _xml_path(cls: type) -> str:
    """``cls.xml_file``, relative to the folder of the module that set it (or absolute)."""
    for klass in cls.__mro__:
        if "xml_file" in vars(klass):
            if os.path.isabs(klass.xml_file):
                return klass.xml_file
            return os.path.join(os.path.dirname(os.path.abspath(inspect.getfile(klass))), klass.xml_file)
    raise ValueError(f"{cls.__name__} sets no xml_file (the path of its MJCF model)")


class MjxEnv:
    """Base class of an MJX task (:class:`fitjax.protocols.Env`): compiles the task's MJCF once
    and exposes the C model and the MJX model.

    A subclass sets ``name`` and ``xml_file`` (relative to its own module's folder, or absolute)
    and implements ``initial_qpos_qvel`` (or ``initial_data`` for more than joint state: mocap
    bodies, say) and ``observe``; ``cost`` for a model-based supervisor, ``goal_distance`` for
    evaluation's distance and success metrics, and optionally ``reward`` (default: minus
    ``cost``), ``goal``, ``model_input`` and ``qpos_qvel_from_obs`` (where the observation is a
    full state; a perfect-model planner needs it).
    """

    name: str = "base"
    xml_file: str = ""
    config_class: type[EnvConfig] = EnvConfig
    # Observation dims constant within an episode (Reacher's goal): the planner's cost reads them
    # from the state it plans from, as PETS's does (docs/decisions.md, "Goal from the root state").
    episode_constant_dims: tuple[int, ...] = ()
    # An episode whose final ``goal_distance`` is below this many metres solved the task.
    success_radius: float = 0.05

    def __init__(self, config: EnvConfig | None = None):
        self.config = config if config is not None else self.config_class()
        path = _xml_path(type(self))
        if not os.path.isfile(path):
            raise FileNotFoundError(f"{type(self).__name__}: no MJCF model at {path!r} (xml_file)")
        self.mj_model = mujoco.MjModel.from_xml_path(path)
        mjx_source = mujoco.MjModel.from_xml_path(path)
        mjx_source.opt.iterations = self.config.solver_iterations
        mjx_source.opt.ls_iterations = self.config.ls_iterations
        self.mjx_model = mjx.put_model(mjx_source, impl="jax")
        self._data_template = mjx.make_data(self.mjx_model, impl="jax")
        self.action_low = np.asarray(self.mj_model.actuator_ctrlrange[:, 0], np.float32)
        self.action_high = np.asarray(self.mj_model.actuator_ctrlrange[:, 1], np.float32)
        self._physics_step = self._choose_physics_step()

    def _choose_physics_step(self):
        """``rk4_step_rolled`` for an RK4 model where it computes ``mjx.step``, else ``mjx.step``."""
        if self.mj_model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4 or not self.config.rolled_rk4:
            return mjx.step
        supported, why = rolled_rk4_support(self.mj_model)
        if supported:
            return rk4_step_rolled
        warnings.warn(
            f"{self.name}: stepping with mjx.step instead of the rolled RK4 loop ({why}); the physics is "
            f"the same, compiling it takes longer",
            RolledRk4Warning,
            stacklevel=3,
        )
        return mjx.step

    # ------------------------------------------------------------------ properties
    @property
    def observation_size(self) -> int:
        return int(jax.eval_shape(self.observe, self._data_template).shape[-1])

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

    def body_id(self, name: str) -> int:
        """Index of the MJCF body ``name`` (clear error if the model has none)."""
        i = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, name)
        if i < 0:
            raise ValueError(f"{self.name}: the model has no body named {name!r}")
        return i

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
            return self._physics_step(self.mjx_model, d), None

        data, _ = jax.lax.scan(substep, data, None, length=self.config.frame_skip)
        # mjx.step (like mj_step) leaves xpos/subtree_com at the state *before* the last
        # integration; refresh the position-dependent quantities so observations and rewards
        # read the state that qpos now holds (cheap: no collision or constraint solve).
        data = mjx.com_pos(self.mjx_model, mjx.kinematics(self.mjx_model, data))
        return data

    def reset(self, key: jax.Array) -> EnvState:
        """Sample an initial state."""
        return self.state_from_data(self.initial_data(key))

    def initial_data(self, key: jax.Array) -> mjx.Data:
        """The simulator state an episode starts from (default: ``initial_qpos_qvel``'s joint
        state). Override it to set more than joint state (mocap goals, say)."""
        return self.pipeline_init(*self._checked_joint_state(*self.initial_qpos_qvel(key)))

    def init_state(self, qpos: jax.Array, qvel: jax.Array) -> EnvState:
        """The ``EnvState`` at joint state ``(qpos, qvel)`` (step counter 0)."""
        return self.state_from_data(self.pipeline_init(*self._checked_joint_state(qpos, qvel)))

    def _checked_joint_state(self, qpos, qvel):
        qpos, qvel = jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32)
        nq, nv = self.mj_model.nq, self.mj_model.nv
        if qpos.shape != (nq,) or qvel.shape != (nv,):
            raise ValueError(
                f"{self.name}: expected qpos ({nq},) and qvel ({nv},), got {qpos.shape} and "
                f"{qvel.shape} (vmap for batches)"
            )
        return qpos, qvel

    def state_from_data(self, data: mjx.Data) -> EnvState:
        """The ``EnvState`` of an episode starting at ``data`` (step counter 0)."""
        obs = self.observe(data)
        zero = jnp.zeros((), jnp.float32)
        return EnvState(
            data=data,
            obs=obs,
            reward=zero,
            done=zero,
            metrics={},
            info={"step": jnp.zeros((), jnp.int32), "goal": self.goal(data)},
        )

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Advance one control step. ``done`` turns 1 at the horizon (no early termination)."""
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (self.action_size,):
            raise ValueError(
                f"{self.name}: expected an action of shape ({self.action_size},), got {action.shape} (vmap for batches)"
            )
        data = self.pipeline_step(state.data, action)
        obs = self.observe(data)
        reward = self.reward(state.data, data, state.obs, action, obs)
        step = state.info["step"] + 1
        done = (step >= self.horizon).astype(jnp.float32)
        info = {**state.info, "step": step}
        return state.replace(data=data, obs=obs, reward=reward, done=done, info=info)

    def model_input(self, obs: jax.Array) -> jax.Array:
        """Preprocessing applied to observations before they enter the dynamics model."""
        return obs

    # ------------------------------------------------------------------ task hooks
    @not_implemented
    def initial_qpos_qvel(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Sample the joint state ``(qpos [nq], qvel [nv])`` an episode starts from."""
        raise NotImplementedError(f"{type(self).__name__} must define initial_qpos_qvel(key) or initial_data(key)")

    @not_implemented
    def observe(self, data: mjx.Data) -> jax.Array:
        """The observation ``[O]`` of a simulator state."""
        raise NotImplementedError(f"{type(self).__name__} must define observe(data)")

    def goal(self, data: mjx.Data) -> jax.Array:
        """The episode's goal, kept in ``state.info["goal"]`` (default: none, an empty array)."""
        del data
        return jnp.zeros((0,), jnp.float32)

    def reward(self, data_before, data_after, obs_before, action, obs_after) -> jax.Array:
        """The reward of a transition (default: minus ``cost``)."""
        del data_before, data_after
        return -self.cost(obs_before, action, obs_after)

    @not_implemented
    def cost(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
        """The planner's per-step cost from observations only (no ``mjx.Data``); the planner
        passes predicted states whose ``episode_constant_dims`` hold the root's values."""
        raise NotImplementedError(f"{type(self).__name__} defines no cost(obs, action, next_obs)")

    @not_implemented
    def goal_distance(self, obs: jax.Array) -> jax.Array:
        """How far ``obs[..., O]`` is from solving the task, in metres (0 = solved)."""
        raise NotImplementedError(f"{type(self).__name__} defines no goal_distance(obs)")

    def _check_transition(self, obs, action, next_obs) -> None:
        """Shape guard for ``cost``: one unbatched transition (a batch would be summed over)."""
        o, a = self.observation_size, self.action_size
        shapes = (jnp.shape(obs), jnp.shape(action), jnp.shape(next_obs))
        if shapes != ((o,), (a,), (o,)):
            raise ValueError(
                f"{self.name}.cost takes one transition obs ({o},), action ({a},), next_obs "
                f"({o},); got {shapes} (vmap for batches)"
            )

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config})"
