"""Orbax checkpoints of whole training states, behind three functions.

States hold PRNG keys as raw ``uint32`` arrays, so they round-trip as ordinary arrays.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable or does not match the expected state."""


def _manager(directory: str, max_to_keep: int | None = 3, read_only: bool = False):
    options = ocp.CheckpointManagerOptions(
        max_to_keep=max_to_keep, create=not read_only, read_only=read_only,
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
    with _manager(directory, read_only=True) as mngr:
        return mngr.latest_step()


def restore(directory: str, like: Any, step: int | None = None) -> tuple[Any, int]:
    """Restore a checkpoint shaped like ``like`` (a state or its ``jax.eval_shape``).

    Raises :class:`CheckpointError` with a readable message when the checkpoint is missing,
    corrupt, or was written for a different configuration (shapes/dtypes differ).
    """
    step = latest_step(directory) if step is None else step
    if step is None:
        raise CheckpointError(f"no checkpoint found in {directory!r}")
    abstract = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype)
        if not isinstance(x, jax.ShapeDtypeStruct) else x,
        like,
    )
    try:
        with _manager(directory, read_only=True) as mngr:
            restored = mngr.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as err:  # orbax raises many types; report one clear error
        raise CheckpointError(
            f"checkpoint {step} in {directory!r} cannot be restored (corrupt, or written for a "
            f"different configuration): {type(err).__name__}: {str(err)[:300]}"
        ) from err
    got = jax.tree.map(lambda x: (np.shape(x), np.asarray(x).dtype), restored)
    want = jax.tree.map(lambda x: (tuple(x.shape), x.dtype), abstract)
    if jax.tree.structure(got) != jax.tree.structure(want) or jax.tree.leaves(got) != jax.tree.leaves(want):
        raise CheckpointError(
            f"checkpoint {step} in {directory!r} does not match this configuration's state "
            "(different env, preset, learner or iteration count?)"
        )
    return restored, step
