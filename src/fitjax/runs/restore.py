"""Restoring a run folder's state, grown to more iterations if the run was extended.

A run's buffers are sized by ``RunConfig.iterations`` (FIT: the supervisor's model data, the
DAgger aggregate and ``learner_history``; PETS: the model data). :func:`grow_state` pads every
array whose leading axis is iteration-sized with zero rows to the shapes of a config with more
iterations, which is exactly what a run created with that many iterations holds after the same
number of steps: the unused rows of a buffer are zeros, and every random draw over buffer rows
is made per row (:func:`fitjax.core.buffer.per_row_uniform`), so nothing the algorithms compute
depends on the capacity. A grown run therefore continues as the longer run would have (up to
float rounding in reductions over the padded rows); see ``docs/training.md``.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp

from fitjax.algorithms.build import make_algorithm, make_env
from fitjax.algorithms.config import RunConfig, config_from_dict
from fitjax.runs import checkpoint, folder


def frozen_from_run(run_dir: str, env=None):
    """The final supervisor of the run in ``run_dir`` (its newest checkpoint), frozen
    (:class:`fitjax.supervisor.frozen.FrozenSupervisor`). ``env``: the distilling run's task,
    which must be the run's (checked by class and sizes)."""
    from fitjax.supervisor import supervisor_from_config
    from fitjax.supervisor.frozen import FrozenSupervisor

    if not os.path.isdir(run_dir):
        raise ValueError(f"supervisor_from: {run_dir!r} is not a run folder")
    cfg, run_env, state, iteration = restore_run(run_dir)
    if env is not None:
        same = (env.observation_size, env.action_size) == (run_env.observation_size, run_env.action_size)
        if type(env).__name__ != type(run_env).__name__ or not same:
            raise ValueError(
                f"supervisor_from: {run_dir!r} trained a supervisor for {cfg.env!r} "
                f"(observation {run_env.observation_size}, action {run_env.action_size}), not for this task"
            )
    inner = supervisor_from_config(cfg, run_env)
    return FrozenSupervisor(inner, state.supervisor, f"{run_dir} at iteration {iteration}")


def build_algorithm(config: RunConfig, env=None, learner=None, supervisor=None):
    """:func:`fitjax.algorithms.build.make_algorithm`, with ``config.supervisor_from``'s frozen
    supervisor unless a supervisor is given."""
    env = make_env(config) if env is None else env
    if config.supervisor_from and supervisor is None:
        supervisor = frozen_from_run(config.supervisor_from, env)
    return make_algorithm(config, env, learner, supervisor)


def state_shapes(config: RunConfig, env, learner=None, supervisor=None) -> Any:
    """``jax.eval_shape`` of the algorithm's ``init`` for ``config``: the state's shapes."""
    init = build_algorithm(config, env, learner, supervisor)[1].init
    return jax.eval_shape(init, jax.random.PRNGKey(0))


def _grow_leaf(x, like):
    x = jnp.asarray(x)
    if x.shape == like.shape:
        return x
    if x.ndim != len(like.shape) or x.ndim == 0 or x.shape[1:] != like.shape[1:] or x.shape[0] > like.shape[0]:
        raise ValueError(f"cannot grow an array of shape {x.shape} to {like.shape}")
    return jnp.concatenate([x, jnp.zeros((like.shape[0] - x.shape[0], *x.shape[1:]), x.dtype)])


def grow_state(state: Any, like: Any) -> Any:
    """``state`` (of the same run, created with at most as many iterations as ``like``'s run)
    with every array whose leading axis is shorter than ``like``'s grown with zero rows; sizes,
    counters and everything else are kept. Pure.

    Raises ``ValueError`` when the two states differ in anything else (another task, preset,
    learner or supervisor)."""
    if jax.tree.structure(state) != jax.tree.structure(like):
        raise ValueError("the state does not match the configuration (different algorithm, learner or supervisor?)")
    try:
        return jax.tree.map(_grow_leaf, state, like)
    except ValueError as err:
        raise ValueError(
            f"the state does not match the configuration in more than its iteration count ({err}; "
            "different env, preset or learner?)"
        ) from None


def restore_latest(
    ckpt_dir: str,
    config: RunConfig,
    env,
    previous_iterations: Sequence[int] = (),
    like: Any = None,
    shapes: Callable[..., Any] | None = None,
    **parts,
) -> tuple[Any, int, list[tuple[int, str]]]:
    """``(state, step, skipped)`` like :func:`fitjax.runs.checkpoint.restore_latest_valid` for a run
    now configured as ``config``: each checkpoint (newest first) is tried with ``config``'s shapes
    and then with those of the run's earlier iteration counts ``previous_iterations``
    (config.json's ``extended_from``), and the state restored is grown to ``config``. ``parts``:
    the run's own ``learner`` / ``supervisor``, if it was trained with them. ``shapes``: computes
    a configuration's state shapes (default :func:`state_shapes`)."""
    shapes = state_shapes if shapes is None else shapes
    like = shapes(config, env, **parts) if like is None else like
    earlier = [
        shapes(dataclasses.replace(config, iterations=n), env, **parts)
        for n in sorted(set(previous_iterations), reverse=True)
        if n < config.iterations
    ]
    state, step, skipped = checkpoint.restore_latest_valid(ckpt_dir, like, tuple(earlier))
    return grow_state(state, like), step, skipped


def restore_run(run_dir: str, env=None, learner=None, supervisor=None):
    """``(config, env, state, iteration)`` from a run folder's config and newest checkpoint that
    restores (a warning on stderr names any newer one that does not). A run trained with its own
    task object, learner or supervisor needs them passed again.

    Raises ``fitjax.runs.RunFolderError`` (not a run folder, unreadable config) or
    ``CheckpointError`` (no checkpoint, or none restores) with a message naming the folder.
    """
    saved = folder.read_run_config(run_dir)
    cfg = config_from_dict(saved["config"])
    env, algorithm = build_algorithm(cfg, env, learner, supervisor)
    like = jax.eval_shape(algorithm.init, jax.random.PRNGKey(0))
    ckpt_dir = os.path.join(os.path.abspath(run_dir), folder.CHECKPOINT_DIR)
    parts = {"learner": learner, "supervisor": supervisor}
    state, step, skipped = restore_latest(ckpt_dir, cfg, env, saved.get("extended_from", ()), like=like, **parts)
    if skipped:
        print(checkpoint.describe_skipped(ckpt_dir, skipped, step), file=sys.stderr)
    return cfg, env, state, step
