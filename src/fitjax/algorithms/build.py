"""One builder for a run: its task and the algorithm's pure functions.

Everything builds through :func:`make_algorithm` (the driver, run restoring and
``fitjax-evaluate`` through :func:`fitjax.runs.restore.build_algorithm`, which adds a frozen
supervisor for ``supervisor_from``), so a run folder's ``config.json`` rebuilds exactly the
functions that wrote it."""

from __future__ import annotations

from collections.abc import Callable

from fitjax import envs
from fitjax.algorithms.config import RunConfig
from fitjax.algorithms.evaluation import Algorithm
from fitjax.algorithms.fit import make_fit
from fitjax.algorithms.pets import make_pets

ALGORITHMS: dict[str, Callable[..., Algorithm]] = {"fit": make_fit, "pets": make_pets}


def make_init_step(config: RunConfig, env, learner=None, supervisor=None) -> Algorithm:
    """``config.algo`` (FIT or PETS) on an already built ``env``, with optional user parts."""
    try:
        factory = ALGORITHMS[config.algo]
    except KeyError:
        raise ValueError(f"unknown algorithm {config.algo!r}; known: {', '.join(ALGORITHMS)}") from None
    if config.algo == "pets":
        if learner is not None:
            raise ValueError("PETS trains no learner: drop the learner, or use algo 'fit'")
        return factory(config, env, supervisor=supervisor)
    return factory(config, env, learner=learner, supervisor=supervisor)


def make_env(config: RunConfig):
    """The task of a run config, with its overrides."""
    return envs.make(config.env, **dict(config.env_overrides))


def make_algorithm(config: RunConfig, env=None, learner=None, supervisor=None):
    """``(env, algorithm)`` for a run config: the task (built from ``config.env`` unless given),
    then FIT or PETS on it."""
    env = make_env(config) if env is None else env
    return env, make_init_step(config, env, learner, supervisor)
