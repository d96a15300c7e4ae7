"""The paper's tasks as MuJoCo XLA environments: ``make("reacher" | "pusher" | "cartpole")``."""

from __future__ import annotations

import dataclasses

from fitjax.cpu import warn_if_unconfigured

from .base import EnvConfig, EnvState, MjxEnv

_REGISTRY: dict[str, str] = {
    "reacher": "reacher:Reacher",
    "pusher": "pusher:Pusher",
    "cartpole": "cartpole:Cartpole",
}


def names() -> list[str]:
    """Names accepted by :func:`make`."""
    return sorted(_REGISTRY)


def env_class(name: str) -> type[MjxEnv]:
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; known environments: {', '.join(names())}")
    import importlib

    module_name, class_name = _REGISTRY[name].split(":")
    module = importlib.import_module(f"{__name__}.{module_name}")
    return getattr(module, class_name)


def make(name: str, **overrides) -> MjxEnv:
    """Build a task by name; ``overrides`` replace fields of the task's config dataclass.
    Warns (:class:`fitjax.cpu.CpuConfigWarning`) if JAX runs on CPU without fitjax's XLA flags."""
    cls = env_class(name)
    config = cls.config_class()
    fields = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for environment {name!r}; valid options: {sorted(fields)}")
    config = dataclasses.replace(config, **overrides)
    if config.horizon < 1 or config.frame_skip < 1:
        raise ValueError(f"horizon and frame_skip must be >= 1, got {config}")
    warn_if_unconfigured()
    return cls(config)


__all__ = ["EnvConfig", "EnvState", "MjxEnv", "env_class", "make", "names"]
