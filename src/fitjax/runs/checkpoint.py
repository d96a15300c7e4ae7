"""Orbax checkpoints of whole training states, behind a few small functions.

States hold PRNG keys as raw ``uint32`` arrays, so they round-trip as ordinary arrays.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import sys
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable or does not match the expected state."""


@contextlib.contextmanager
def _quiet_orbax():
    """Hide orbax's log lines (read-only notes, a corrupt file's contents) while reading:
    failures come back as one :class:`CheckpointError` or skipped-checkpoint reason instead."""
    log = logging.getLogger("absl")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        log.setLevel(level)


def _manager(directory: str, max_to_keep: int | None = 3, read_only: bool = False):
    options = ocp.CheckpointManagerOptions(
        max_to_keep=max_to_keep,
        create=not read_only,
        read_only=read_only,
        enable_async_checkpointing=False,
    )
    return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def save(directory: str, step: int, state: Any, max_to_keep: int | None = 3) -> None:
    """Write ``state`` (a pytree of arrays) as checkpoint ``step`` under ``directory``."""
    state = jax.device_get(state)
    with _manager(directory, max_to_keep) as mngr:
        mngr.save(step, args=ocp.args.StandardSave(state), force=True)
        mngr.wait_until_finished()


def latest_step(directory: str) -> int | None:
    """The newest checkpoint step in ``directory``, or None if there is none."""
    if not os.path.isdir(directory):
        return None
    with _quiet_orbax(), _manager(directory, read_only=True) as mngr:
        return mngr.latest_step()


def all_steps(directory: str) -> list[int]:
    """Every checkpoint step in ``directory``, oldest first (empty if there is none)."""
    if not os.path.isdir(directory):
        return []
    with _quiet_orbax(), _manager(directory, read_only=True) as mngr:
        return sorted(mngr.all_steps())


def _abstract(like: Any) -> Any:
    return jax.tree.map(
        lambda x: (
            jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype) if not isinstance(x, jax.ShapeDtypeStruct) else x
        ),
        like,
    )


def _drop_closed_loop_reports() -> None:
    """Silence one known background report after a failed orbax restore.

    When one read of a corrupt checkpoint fails, orbax closes its event loop while other
    tensorstore reads are still finishing; those then report ``RuntimeError: Event loop is
    closed`` as an unraisable exception (a bare traceback on stderr, possibly much later).
    Only that exact report is dropped; everything else reaches the previous hook.
    """
    previous = sys.unraisablehook
    if getattr(previous, "_fitjax_drops_closed_loop", False):
        return

    def hook(unraisable):
        exc = unraisable.exc_value
        if isinstance(exc, RuntimeError) and str(exc) == "Event loop is closed":
            return
        previous(unraisable)

    hook._fitjax_drops_closed_loop = True
    sys.unraisablehook = hook


def _restore_step(directory: str, abstract: Any, step: int) -> tuple[Any, str | None]:
    """``(state, None)`` if checkpoint ``step`` restores and matches ``abstract``, else
    ``(None, reason)`` with a one-line reason."""
    try:
        with _quiet_orbax(), _manager(directory, read_only=True) as mngr:
            restored = mngr.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as err:  # orbax raises many types; report one clear reason
        _drop_closed_loop_reports()
        detail = " ".join(str(err).split())[:300]
        return None, (
            "cannot be restored (corrupt, incomplete, or written for a different "
            f"configuration): {type(err).__name__}: {detail}"
        )
    got = jax.tree.map(lambda x: (np.shape(x), np.asarray(x).dtype), restored)
    want = jax.tree.map(lambda x: (tuple(x.shape), x.dtype), abstract)
    if jax.tree.structure(got) != jax.tree.structure(want) or jax.tree.leaves(got) != jax.tree.leaves(want):
        return None, ("does not match this configuration's state (different env, preset, learner or iteration count?)")
    return restored, None


def restore(directory: str, like: Any, step: int | None = None) -> tuple[Any, int]:
    """Restore a checkpoint shaped like ``like`` (a state or its ``jax.eval_shape``).

    Raises :class:`CheckpointError` with a readable message when the checkpoint is missing,
    corrupt, or was written for a different configuration (shapes/dtypes differ).
    """
    step = latest_step(directory) if step is None else step
    if step is None:
        raise CheckpointError(f"no checkpoint found in {directory!r}")
    restored, reason = _restore_step(directory, _abstract(like), step)
    if reason is not None:
        raise CheckpointError(f"checkpoint {step} in {directory!r} {reason}")
    return restored, step


def restore_latest_valid(directory: str, like: Any, alternatives: tuple = ()) -> tuple[Any, int, list[tuple[int, str]]]:
    """Restore the newest checkpoint in ``directory`` that restores and matches ``like``, or,
    failing that, one of ``alternatives`` (other shapes the run's state had, e.g. before the run
    was extended to more iterations: see :mod:`fitjax.runs.restore`), tried in order per checkpoint.

    Returns ``(state, step, skipped)`` where ``skipped`` lists ``(step, reason)`` for each
    newer checkpoint that did not restore, newest first (the reason is ``like``'s). Raises
    :class:`CheckpointError` naming every checkpoint and why when none restores, or when there
    is none.
    """
    steps = all_steps(directory)
    if not steps:
        raise CheckpointError(f"no checkpoint found in {directory!r}")
    abstracts = [_abstract(x) for x in (like, *alternatives)]
    skipped = []
    for step in reversed(steps):
        reason = None
        for n, abstract in enumerate(abstracts):
            restored, why = _restore_step(directory, abstract, step)
            if why is None:
                return restored, step, skipped
            reason = reason if n else why
        skipped.append((step, reason))
    if len(skipped) == 1:
        step, reason = skipped[0]
        raise CheckpointError(f"checkpoint {step} in {directory!r} {reason}")
    raise CheckpointError(
        f"none of the {len(skipped)} checkpoints in {directory!r} restores: "
        + "; ".join(f"checkpoint {s} {r}" for s, r in skipped)
    )


def describe_skipped(directory: str, skipped: list[tuple[int, str]], used: int) -> str:
    """A warning naming the checkpoints that were skipped, and why, in favour of ``used``."""
    steps = ", ".join(str(s) for s, _ in skipped)
    reasons = "; ".join(f"checkpoint {s} {r}" for s, r in skipped)
    plural = "s" if len(skipped) > 1 else ""
    return (
        f"warning: skipped the newest checkpoint{plural} ({steps}) in {directory!r} and "
        f"used checkpoint {used} instead: {reasons}"
    )


def set_aside(directory: str, steps: list[int]) -> str | None:
    """Move checkpoint ``steps`` out of ``directory`` into ``DIRECTORY-unreadable/`` so that
    training can write those steps again; nothing is deleted. Returns that folder (None if
    ``steps`` is empty)."""
    if not steps:
        return None
    directory = os.path.abspath(directory)
    aside = directory.rstrip(os.sep) + "-unreadable"
    os.makedirs(aside, exist_ok=True)
    for step in steps:
        target, n = os.path.join(aside, str(step)), 1
        while os.path.exists(target):
            n += 1
            target = os.path.join(aside, f"{step}-{n}")
        source = os.path.join(directory, str(step))
        if not os.path.isdir(source):
            raise CheckpointError(f"cannot set checkpoint {step} aside: no folder {source!r}")
        shutil.move(source, target)
    return aside
