"""Tasks for FIT and PETS: the paper's MJX environments and a registry for your own.

``make("reacher" | "pusher" | "cartpole")`` builds a built-in task, ``make("playground:Name")`` or
``playground(name)`` a MuJoCo Playground task (extra ``[playground]``); ``register(name, factory)``
adds a task under a name; ``make("package.module:factory")`` imports a task that is not
registered (the CLI's ``--env`` takes the same strings, so a run folder's ``config.json``
rebuilds it). A factory is a callable returning a :class:`fitjax.protocols.Env`; keyword
overrides are passed to it (for an :class:`MjxEnv` subclass they replace fields of its config
dataclass).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
from collections.abc import Callable
from typing import Any

from fitjax.cpu import warn_if_unconfigured
from fitjax.protocols import check_env

from .base import EnvConfig, EnvState, MjxEnv

_BUILT_IN: dict[str, str] = {
    "reacher": "fitjax.envs.reacher:Reacher",
    "pusher": "fitjax.envs.pusher:Pusher",
    "cartpole": "fitjax.envs.cartpole:Cartpole",
}
_REGISTRY: dict[str, Callable[..., Any] | str] = dict(_BUILT_IN)


def register(name: str, factory: Callable[..., Any] | str, *, overwrite: bool = False) -> None:
    """Make ``factory`` (a callable, or a ``"package.module:attribute"`` string) buildable as
    ``make(name)``. Registering a taken name raises unless ``overwrite``."""
    if not name or ":" in name:
        raise ValueError(f"a task name must be non-empty and contain no ':', got {name!r}")
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"a task named {name!r} is already registered (pass overwrite=True to replace it)")
    if not (callable(factory) or isinstance(factory, str)):
        raise TypeError(f"register({name!r}, ...): the factory must be callable or 'module:attribute', got {factory!r}")
    _REGISTRY[name] = factory


def names() -> list[str]:
    """Names accepted by :func:`make` (besides ``package.module:factory`` strings)."""
    return sorted(_REGISTRY)


def _import(spec: str) -> Callable[..., Any]:
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise ValueError(f"task {spec!r}: expected 'package.module:factory'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"task {spec!r}: cannot import {module_name!r} ({err})") from None
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise ValueError(f"task {spec!r}: module {module_name!r} has no {attribute!r}") from None


def playground(name: str, **options) -> Any:
    """A MuJoCo Playground task (``"CartpoleSwingup"``, ...) as a fitjax task: see
    :class:`fitjax.envs.from_playground.PlaygroundTask` for ``options`` (``action_repeat``,
    ``episode_length``, ``cost``, ``config_overrides``). Needs the extra ``fitjax[playground]``."""
    from .from_playground import PlaygroundTask

    return PlaygroundTask(name, **options)


PLAYGROUND_PREFIX = "playground:"


def factory(name: str) -> Callable[..., Any]:
    """The factory behind a task name, ``playground:Name`` or ``package.module:factory`` string."""
    if name.startswith(PLAYGROUND_PREFIX):
        return functools.partial(playground, name[len(PLAYGROUND_PREFIX) :])
    if name in _REGISTRY:
        found = _REGISTRY[name]
        return _import(found) if isinstance(found, str) else found
    if ":" in name:
        return _import(name)
    raise ValueError(
        f"unknown environment {name!r}; known environments: {', '.join(names())} "
        "(or 'package.module:factory' for your own task, 'playground:Name' for a MuJoCo Playground task, "
        "or fitjax.envs.register)"
    )


def env_class(name: str) -> type[MjxEnv]:
    """The :class:`MjxEnv` subclass behind a name (``ValueError`` when the factory is not one)."""
    found = factory(name)
    if not (isinstance(found, type) and issubclass(found, MjxEnv)):
        raise ValueError(f"task {name!r} is built by {found!r}, not an MjxEnv subclass")
    return found


def make(name: str, **overrides) -> Any:
    """Build a task by name or ``package.module:factory``; ``overrides`` replace fields of an
    :class:`MjxEnv` task's config dataclass (or are passed to a plain factory). Checks the result
    against :class:`fitjax.protocols.Env` and warns (:class:`fitjax.cpu.CpuConfigWarning`) if JAX
    runs on CPU without fitjax's XLA flags."""
    build = factory(name)
    if isinstance(build, type) and issubclass(build, MjxEnv):
        config = build.config_class()
        fields = {f.name for f in dataclasses.fields(config)}
        unknown = sorted(set(overrides) - fields)
        if unknown:
            raise ValueError(f"unknown option(s) {unknown} for environment {name!r}; valid options: {sorted(fields)}")
        config = dataclasses.replace(config, **overrides)
        if config.horizon < 1 or config.frame_skip < 1:
            raise ValueError(f"horizon and frame_skip must be >= 1, got {config}")
        env = build(config)
    else:
        try:
            env = build(**overrides)
        except TypeError as err:
            raise ValueError(f"task {name!r}: its factory rejected the options {sorted(overrides)} ({err})") from None
    warn_if_unconfigured()
    return check_env(env)


def task_name(env: Any) -> str:
    """The name a config records for ``env``: its ``name`` attribute, else its class."""
    return getattr(env, "name", None) or type(env).__name__


__all__ = [
    "EnvConfig",
    "EnvState",
    "MjxEnv",
    "env_class",
    "factory",
    "make",
    "names",
    "playground",
    "register",
    "task_name",
]
