"""What a task, a learner and a supervisor must provide to take part in FIT and PETS.

Each is a :class:`typing.Protocol`: any object with these attributes works, no base class
needed (the built-in tasks subclass :class:`fitjax.envs.MjxEnv`, which provides most of them).
Shapes: ``O`` = ``observation_size``, ``A`` = ``action_size``, ``H`` = ``horizon``; every
function is pure and jittable, takes one unbatched example, and is vmapped by its callers.

* :class:`Env` — the task. ``reset``/``step`` over a state pytree with ``.obs`` and ``.reward``
  (:class:`fitjax.envs.EnvState`); ``cost`` is what a model-based planner minimises, from
  observations alone (the planner calls it on predicted states); ``goal_distance`` (optional)
  gives evaluation its final-distance and success metrics.
* :class:`Learner` — the cheap policy FIT trains: ``fit`` on the DAgger aggregate (a
  fixed-capacity :class:`fitjax.core.buffer.Buffer`), ``act`` to roll out.
* :class:`Supervisor` — the improving expert: ``label`` every visited state after a rollout,
  ``observe`` transitions, ``update`` itself (psi_i -> psi_{i+1}), and act as a controller
  (``act``, ``episode``) for evaluation, DAgger mixing and the PETS baseline.

:func:`check_env`, :func:`check_learner` and :func:`check_supervisor` say in one line what an
object lacks, before anything compiles. ``docs/your-own-task.md`` walks through an example.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import jax
import jax.numpy as jnp

PRNGKey = jax.Array  # raw uint32[2]


class ProtocolError(TypeError):
    """An object lacks what its protocol asks for (raised before anything compiles)."""


@runtime_checkable
class Env(Protocol):
    """A task: an MJX environment (or anything with the same pure functions)."""

    name: str
    observation_size: int  # O
    action_size: int  # A
    horizon: int  # H: steps per episode (no early termination)
    action_low: Any  # [A] numpy float32
    action_high: Any  # [A] numpy float32
    # Observation dims fixed for an episode (a goal): the planner takes them from the state it
    # plans from, so a learned model's drift in them cannot change the cost.
    episode_constant_dims: tuple[int, ...]
    success_radius: float  # an episode whose final goal_distance is below this solved the task

    def reset(self, key: PRNGKey) -> Any:
        """Initial state (a pytree with ``obs [O]`` and ``reward []``)."""

    def step(self, state: Any, action: jax.Array) -> Any:
        """The state after ``action [A]`` (``reward`` of that transition)."""

    def cost(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
        """Scalar planning cost of one transition, from observations only."""

    def model_input(self, obs: jax.Array) -> jax.Array:
        """What a dynamics model sees of ``obs`` (identity unless angles need sin/cos)."""


@runtime_checkable
class Learner(Protocol):
    """The model-free policy FIT trains by DAgger. Its state is a pytree with a ``params`` field."""

    def init(self, key: PRNGKey) -> Any:
        """The initial learner state (``state.params`` feeds ``act``)."""

    def fit(self, state: Any, data: Any, key: PRNGKey) -> tuple[Any, dict]:
        """Refit on the aggregate ``data`` (a Buffer with ``obs [cap, O]``, ``label [cap, A]``,
        ``iteration [cap]``; rows ``[0, data.size)`` are valid): ``(state, metrics)``."""

    def act(self, params: Any, obs: jax.Array, key: PRNGKey) -> jax.Array:
        """The action ``[A]`` at ``obs [O]``, within the action bounds."""

    def apply(self, params: Any, obs: jax.Array) -> jax.Array:
        """The raw, differentiable output (the regret's loss is taken on it)."""


@runtime_checkable
class Supervisor(Protocol):
    """The improving expert that labels the learner's states (PETS, iLQR, ...)."""

    def init(self, key: PRNGKey, capacity: int) -> Any:
        """The first supervisor psi_1; ``capacity``: how many transitions ``observe`` will add
        over the run (fixed-capacity buffers are sized by it)."""

    def label(self, state: Any, obs: jax.Array, actions: jax.Array, keys: jax.Array) -> tuple[Any, jax.Array, dict]:
        """Labels ``[R, T, A]`` of ``R`` trajectories' states ``obs [R, T, O]``; ``actions`` are
        the learner's actions there, ``keys [R, T, 2]`` one key per state (common random
        numbers across supervisors). Returns ``(state, labels, metrics)``."""

    def labeller(self, state: Any) -> Any:
        """The part of ``state`` that ``label`` needs (kept after an update for the regret)."""

    def observe(self, state: Any, trajectories: Any) -> Any:
        """``state`` with a batch of trajectories (``[R, H, ...]``) added to its data."""

    def update(self, state: Any, key: PRNGKey) -> tuple[Any, dict]:
        """The next supervisor, refit on its data: ``(state, metrics)``."""

    def act(self, state: Any, obs: jax.Array, key: PRNGKey) -> jax.Array:
        """The supervisor's action ``[A]`` at one state, as a controller."""

    def episode(self, state: Any, reset_key: PRNGKey, key: PRNGKey) -> Any:
        """One episode of the supervisor controlling the task from ``env.reset(reset_key)``
        (a :class:`fitjax.core.rollout.Trajectory` of ``[H, ...]`` arrays)."""


ENV_ATTRIBUTES = ("observation_size", "action_size", "horizon", "action_low", "action_high", "reset", "step")
LEARNER_ATTRIBUTES = ("init", "fit", "act", "apply")
SUPERVISOR_ATTRIBUTES = ("init", "label", "labeller", "observe", "update", "act", "episode")


def _missing(obj: Any, names: tuple[str, ...]) -> list[str]:
    return [n for n in names if not hasattr(obj, n)]


def overrides(obj: Any, name: str) -> bool:
    """Whether ``obj``'s ``name`` is its own, not the base class's ``NotImplementedError`` stub."""
    method = getattr(type(obj), name, None)
    if method is None:
        return hasattr(obj, name)  # an attribute set on the instance (a plain object)
    return not getattr(method, "__isabstractstub__", False)


def check_env(env: Any, *, planning: bool = False) -> Any:
    """``env`` if it can run a rollout (and, with ``planning``, be planned on by a model-based
    supervisor: it needs ``cost``); a one-line :class:`ProtocolError` naming what is missing."""
    label = getattr(env, "name", None) or type(env).__name__
    missing = _missing(env, ENV_ATTRIBUTES)
    if missing:
        raise ProtocolError(
            f"task {label!r} is not a fitjax Env: it has no {', '.join(missing)} (see fitjax.protocols.Env)"
        )
    for name in ("observation_size", "action_size", "horizon"):
        value = getattr(env, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ProtocolError(f"task {label!r}: {name} must be a positive int, got {value!r}")
    for name in ("action_low", "action_high"):
        shape = jnp.shape(getattr(env, name))
        if shape not in ((env.action_size,), ()):
            raise ProtocolError(f"task {label!r}: {name} must have shape ({env.action_size},), got {shape}")
    if planning and not (hasattr(env, "cost") and overrides(env, "cost")):
        raise ProtocolError(
            f"task {label!r} has no cost(obs, action, next_obs): a model-based supervisor plans with it "
            "(define it, or bring a supervisor that does not plan)"
        )
    return env


def has_goal_distance(env: Any) -> bool:
    """Whether ``env`` defines ``goal_distance`` (evaluation then reports distance and success)."""
    return hasattr(env, "goal_distance") and overrides(env, "goal_distance")


def _check_parts(obj: Any, names: tuple[str, ...], protocol: str) -> Any:
    missing = _missing(obj, names)
    if missing:
        raise ProtocolError(
            f"{type(obj).__name__} is not a fitjax {protocol}: it has no {', '.join(missing)} "
            f"(see fitjax.protocols.{protocol})"
        )
    return obj


def check_learner(learner: Any) -> Any:
    """``learner`` if it has every :class:`Learner` function, else a one-line :class:`ProtocolError`."""
    return _check_parts(learner, LEARNER_ATTRIBUTES, "Learner")


def check_supervisor(supervisor: Any) -> Any:
    """``supervisor`` if it has every :class:`Supervisor` function, else a one-line :class:`ProtocolError`."""
    return _check_parts(supervisor, SUPERVISOR_ATTRIBUTES, "Supervisor")


def not_implemented(method):
    """Mark a base-class method as a stub that subclasses must override (see :func:`overrides`)."""
    method.__isabstractstub__ = True
    return method
