"""One builder for a run: its environment and the algorithm's pure ``init``/``step`` pair.

The CLI, run restoring, the benchmarks and the study all build through :func:`make_algorithm`,
so a run folder's ``config.json`` rebuilds exactly the functions that wrote it."""

from __future__ import annotations

from collections.abc import Callable

from fitjax import envs
from fitjax.algorithms.config import RunConfig
from fitjax.algorithms.fit import make_fit
from fitjax.algorithms.pets import make_pets

ALGORITHMS: dict[str, Callable] = {"fit": make_fit, "pets": make_pets}


def make_init_step(config: RunConfig, env) -> tuple[Callable, Callable]:
    """``(init, step)`` of ``config.algo`` (FIT or PETS) on an already built ``env``."""
    try:
        factory = ALGORITHMS[config.algo]
    except KeyError:
        raise ValueError(f"unknown algorithm {config.algo!r}; known: {', '.join(ALGORITHMS)}") from None
    return factory(config, env)


def make_algorithm(config: RunConfig):
    """``(env, init, step)`` for a run config: the environment with its overrides, then FIT or
    PETS on it."""
    env = envs.make(config.env, **dict(config.env_overrides))
    init, step = make_init_step(config, env)
    return env, init, step
