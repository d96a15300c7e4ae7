"""Restoring a run folder's state, grown to more iterations if the run was extended.

A run's buffers are sized by ``RunConfig.iterations`` (FIT: the supervisor's transitions,
the DAgger aggregate and ``learner_history``; PETS: the transitions). :func:`grow_state` pads
them with zero rows to the shapes of a config with more iterations, which is exactly what a
run created with that many iterations holds after the same number of steps: the unused rows
of a buffer are zeros, and every random draw over buffer rows is made per row
(:func:`fitjax.core.buffer.per_row_uniform`), so nothing the algorithms compute depends on the
capacity. A grown run therefore continues as the longer run would have (up to float rounding
in reductions over the padded rows); see ``docs/extending-runs.md``.

:func:`restore_latest` restores a run folder's newest valid checkpoint whether it was written
before or after an extension, and grows it to the current config; :func:`restore_run` does
that for a run folder from its ``config.json``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp

from fitjax.algorithms.build import make_algorithm, make_init_step
from fitjax.algorithms.config import RunConfig, config_from_dict
from fitjax.algorithms.fit import FitState
from fitjax.algorithms.pets import PetsState
from fitjax.core.buffer import buffer_grow
from fitjax.runs import checkpoint, folder


def state_shapes(config: RunConfig, env) -> Any:
    """``jax.eval_shape`` of the algorithm's ``init`` for ``config``: the state's shapes."""
    init, _ = make_init_step(config, env)
    return jax.eval_shape(init, jax.random.PRNGKey(0))


def _grow_leading(x, rows: int):
    x = jnp.asarray(x)
    if rows < x.shape[0]:
        raise ValueError(f"cannot shrink an array from {x.shape[0]} to {rows} rows")
    return jnp.concatenate([x, jnp.zeros((rows - x.shape[0], *x.shape[1:]), x.dtype)])


def _signature(tree):
    return (jax.tree.structure(tree), [(tuple(jnp.shape(x)), jnp.dtype(x.dtype)) for x in jax.tree.leaves(tree)])


def grow_state(state: FitState | PetsState, config: RunConfig, env, like: Any = None) -> FitState | PetsState:
    """``state`` (of the same run, created with at most ``config.iterations`` iterations) with
    its buffers (and FIT's ``learner_history``) grown with zero rows to ``config``'s shapes;
    sizes, overflow flags and everything else are kept. Pure; ``like`` (optional) is
    :func:`state_shapes` of ``config`` if already at hand.

    Raises ``ValueError`` when the state would have to shrink or differs from ``config``'s
    state in anything but the iteration-sized axes (another env, preset or learner)."""
    like = state_shapes(config, env) if like is None else like
    if isinstance(state, FitState) != isinstance(like, FitState):
        raise ValueError(f"cannot grow a {type(state).__name__} to a {config.algo} run")
    if _signature(state) == _signature(like):
        return state
    grown = state.replace(transitions=buffer_grow(state.transitions, like.transitions.capacity))
    if isinstance(state, FitState):
        rows = jax.tree.leaves(like.learner_history)[0].shape[0]
        grown = grown.replace(
            dagger=buffer_grow(state.dagger, like.dagger.capacity),
            learner_history=jax.tree.map(lambda h: _grow_leading(h, rows), state.learner_history),
        )
    if _signature(grown) != _signature(like):
        raise ValueError(
            "the state does not match the configuration in more than its "
            "iteration count (different env, preset or learner?)"
        )
    return grown


# State fields added after runs had already been checkpointed, each with the value every state
# had before it existed (all are zeros: what ``init`` sets, and what a run written before them
# holds in effect). A checkpoint without them restores with them filled in.
LATER_FIELDS: dict[type, tuple[str, ...]] = {
    # the label schedule (session 16): False/False is exact for a run without one, and a run
    # from before it cannot have one (its config.json has no schedule)
    FitState: ("label_gap_was_small", "labelled_far"),
}


def _without_later_fields(like: Any) -> dict | None:
    """``like``'s fields as a dict without its :data:`LATER_FIELDS` (None if it has none)."""
    later = LATER_FIELDS.get(type(like), ())
    if not later:
        return None
    return {f.name: getattr(like, f.name) for f in dataclasses.fields(like) if f.name not in later}


def _with_later_fields(restored: Any, like: Any) -> Any:
    """A state restored without its :data:`LATER_FIELDS` (a dict) as ``like``'s type, with them
    filled in as zeros; anything else unchanged."""
    if not isinstance(restored, dict):
        return restored
    fields = {name: getattr(like, name) for name in LATER_FIELDS[type(like)]}
    filled = {name: jnp.zeros(x.shape, x.dtype) for name, x in fields.items()}
    return type(like)(**restored, **filled)


def restore_latest(
    ckpt_dir: str, config: RunConfig, env, previous_iterations: Sequence[int] = (), like: Any = None
) -> tuple[Any, int, list[tuple[int, str]]]:
    """``(state, step, skipped)`` like :func:`fitjax.runs.checkpoint.restore_latest_valid` for a run
    now configured as ``config``: each checkpoint (newest first) is tried with ``config``'s
    shapes and then with those of the run's earlier iteration counts ``previous_iterations``
    (config.json's ``extended_from``), each also without the fields added since
    (:data:`LATER_FIELDS`, then filled in), and the state restored is grown to ``config``."""
    like = state_shapes(config, env) if like is None else like
    earlier = [
        state_shapes(dataclasses.replace(config, iterations=n), env)
        for n in sorted(set(previous_iterations), reverse=True)
        if n < config.iterations
    ]
    legacy = [x for x in map(_without_later_fields, (like, *earlier)) if x is not None]
    state, step, skipped = checkpoint.restore_latest_valid(ckpt_dir, like, (*earlier, *legacy))
    state = grow_state(_with_later_fields(state, like), config, env, like)
    return state, step, skipped


def restore_run(run_dir: str):
    """``(config, env, state, iteration)`` from a run folder's config and newest checkpoint
    that restores (a warning on stderr names any newer one that does not). For a run that was
    extended to more iterations, a checkpoint from before the extension restores too, grown
    to the current config (:func:`restore_latest`).

    Raises ``FileNotFoundError`` (not a run folder) or ``CheckpointError`` (no checkpoint,
    or none restores) with a message naming the folder.
    """
    path = os.path.join(run_dir, folder.CONFIG_FILE)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{run_dir!r} is not a run folder (missing {folder.CONFIG_FILE})")
    with open(path) as f:
        saved = json.load(f)
    cfg = config_from_dict(saved["config"])
    env, init, _ = make_algorithm(cfg)
    like = jax.eval_shape(init, jax.random.PRNGKey(0))
    ckpt_dir = os.path.join(os.path.abspath(run_dir), folder.CHECKPOINT_DIR)
    state, step, skipped = restore_latest(ckpt_dir, cfg, env, saved.get("extended_from", ()), like=like)
    if skipped:
        print(checkpoint.describe_skipped(ckpt_dir, skipped, step), file=sys.stderr)
    return cfg, env, state, step
