"""MuJoCo Playground tasks as fitjax tasks (the optional extra ``fitjax[playground]``).

``fitjax.envs.playground("CartpoleSwingup")`` (or ``make("playground:CartpoleSwingup")``, the
CLI's ``--env playground:CartpoleSwingup``) loads a Playground task with MJX's JAX backend and
wraps it as a :class:`fitjax.protocols.Env`:

* one fitjax step applies the action for ``action_repeat`` Playground control steps (the
  rewards summed), so ``horizon = episode_length // action_repeat``. The default repeat is the
  one PlaNet (Hafner et al., 2019) used on the domain (cartpole 8, reacher 4, cheetah 4, cup 4,
  finger 2, walker 2), else the task's own ``action_repeat`` setting;
* actions are clipped to the actuators' control range;
* ``goal_distance`` and ``success_radius`` where the task has a target (Reacher: the
  finger-to-target vector of the observation and the target's and finger's radii; PointMass:
  the position, the target being the origin);
* ``cost(obs, action, next_obs)`` only when you pass one: a Playground task computes its
  reward from the simulator state, so a model-based planner needs it from you (or a learned
  reward). Without it FIT runs with supervisors that do not plan.

Episodes never end early (``done`` is ignored, as everywhere in fitjax).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

# PlaNet's action repeat per control-suite domain (Hafner et al., 2019, Table 1 footnote).
PLANET_ACTION_REPEAT = {"Cartpole": 8, "Reacher": 4, "Cheetah": 4, "BallInCup": 4, "Finger": 2, "Walker": 2}


def _import_playground():
    try:
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()):  # MJX prints "Failed to import warp"
            from mujoco_playground import registry
    except ImportError as err:
        raise ImportError(
            "MuJoCo Playground tasks need the optional extra: pip install -e '.[playground]' "
            f"(importing mujoco_playground failed: {err})"
        ) from None
    return registry


def playground_names() -> tuple[str, ...]:
    """The names Playground's registry loads (its DM Control Suite port among them)."""
    return tuple(_import_playground().ALL_ENVS)


def _domain(name: str) -> str:
    return next((d for d in PLANET_ACTION_REPEAT if name.startswith(d)), "")


class PlaygroundTask:
    """A Playground task as a fitjax task (module docstring). ``name`` is the registry's name
    (``"CartpoleSwingup"``); ``cost``: the planning cost of one transition, if you have one (a
    callable or ``"package.module:function"``);
    ``config_overrides``: Playground config fields (``impl`` is always ``"jax"``)."""

    episode_constant_dims: tuple[int, ...] = ()

    def __init__(
        self,
        name: str,
        *,
        action_repeat: int | None = None,
        episode_length: int | None = None,
        cost: Callable[[jax.Array, jax.Array, jax.Array], jax.Array] | str | None = None,
        config_overrides: dict[str, Any] | None = None,
    ):
        registry = _import_playground()
        if name not in registry.ALL_ENVS:
            close = [n for n in registry.ALL_ENVS if n.lower().startswith(name.lower()[:4])]
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise ValueError(f"unknown Playground task {name!r}{hint} (fitjax.envs.playground_names() lists them)")
        overrides = {**(config_overrides or {}), "impl": "jax"}
        config = registry.get_default_config(name)
        self._task = registry.load(name, config_overrides=overrides)
        self.playground_name = name
        self.name = f"playground:{name}"
        configured = {**config.to_dict(), **overrides}  # the task's settings as loaded
        repeat = action_repeat or PLANET_ACTION_REPEAT.get(_domain(name)) or int(configured.get("action_repeat", 1))
        length = int(episode_length or configured["episode_length"])
        if repeat < 1 or length < repeat:
            raise ValueError(f"{self.name}: need 1 <= action_repeat <= episode_length, got {repeat} and {length}")
        self.action_repeat = int(repeat)
        self.episode_length = length
        self.horizon = length // self.action_repeat
        obs_size = self._task.observation_size
        if not isinstance(obs_size, int):
            raise ValueError(f"{self.name}: observations must be one flat array, got shapes {obs_size}")
        self.observation_size = int(obs_size)
        self.action_size = int(self._task.action_size)
        mj = self._task.mj_model
        limited = np.asarray(mj.actuator_ctrllimited, bool)
        ranges = np.asarray(mj.actuator_ctrlrange, np.float32)
        self.action_low = np.where(limited, ranges[:, 0], -1.0).astype(np.float32)
        self.action_high = np.where(limited, ranges[:, 1], 1.0).astype(np.float32)
        self.dt = float(self._task.dt) * self.action_repeat
        self.mj_model = mj
        if isinstance(cost, str):  # "package.module:function", as a run's config.json records it
            from fitjax.envs import _import

            cost = _import(cost)
        if cost is not None:
            if not callable(cost):
                raise TypeError(f"{self.name}: cost must be callable(obs, action, next_obs), got {cost!r}")
            self.cost = cost
        goal = next((g for domain, g in _GOALS.items() if name.startswith(domain)), None)
        if goal is not None:  # an attribute only where there is a target (fitjax.protocols.has_goal_distance)
            self.goal_distance, self.success_radius = goal[0], _radius(mj, *goal[1])

    def __repr__(self) -> str:
        return f"PlaygroundTask({self.playground_name!r}, action_repeat={self.action_repeat}, horizon={self.horizon})"

    # The pure functions of fitjax.protocols.Env.
    def reset(self, key: jax.Array) -> Any:
        state = self._task.reset(key)
        return state.replace(obs=state.obs.astype(jnp.float32), reward=jnp.float32(0.0))

    def step(self, state: Any, action: jax.Array) -> Any:
        action = jnp.clip(action, self.action_low, self.action_high)

        def repeat(carry, _):
            s, total = carry
            s = self._task.step(s, action)
            return (s, total + s.reward), None

        (state, total), _ = jax.lax.scan(repeat, (state, jnp.float32(0.0)), None, length=self.action_repeat)
        return state.replace(obs=state.obs.astype(jnp.float32), reward=total.astype(jnp.float32))

    def model_input(self, obs: jax.Array) -> jax.Array:
        return obs


def _radius(mj_model, *geoms: str) -> float:
    """The summed radii of the named geoms (the target's, plus the finger's where one touches it)."""
    import mujoco

    ids = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in geoms]
    return float(sum(mj_model.geom_size[i, 0] for i in ids))


# Tasks with a target: goal_distance(obs) on the observation layout of Playground's port, and
# the geoms whose radii make the success radius (dm_control scores "inside the target").
_GOALS = {
    # obs = [qpos 2, finger-to-target 2, qvel 2]
    "Reacher": (lambda obs: jnp.linalg.norm(obs[..., 2:4], axis=-1), ("target", "finger")),
    # obs = [position 2, velocity 2]; the target sits at the origin
    "PointMass": (lambda obs: jnp.linalg.norm(obs[..., 0:2], axis=-1), ("target",)),
}
