"""Supervisors: the PETS supervisor FIT and PETS share (:mod:`fitjax.supervisor.pets`), its
ensemble and planner, an iLQR supervisor on known dynamics (:mod:`fitjax.supervisor.ilqr`), and
the per-state label keys that let two supervisors label a state with common random numbers."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from fitjax.supervisor.pets import (
    PetsSupervisor,
    PetsSupervisorState,
    add_transitions,
    make_supervisor,
    supervisor_from_config,
)


def supervisor_label_key(run_key: jax.Array) -> jax.Array:
    """The constant key of a run whose ``fold_in`` by row labels each visited state."""
    return jax.random.fold_in(run_key, 0x6C61626C)  # "labl": apart from the training keys


def row_keys(label_key: jax.Array, rows: jax.Array) -> jax.Array:
    """``[N, 2]`` keys ``fold_in(label_key, row)``: a state's labelling randomness depends on
    its row only, so two supervisors labelling it see common random numbers."""
    return jax.vmap(lambda r: jax.random.fold_in(label_key, r))(jnp.asarray(rows, jnp.uint32))


__all__ = [
    "PetsSupervisor",
    "PetsSupervisorState",
    "add_transitions",
    "make_supervisor",
    "row_keys",
    "supervisor_from_config",
    "supervisor_label_key",
]
