"""Fixed-capacity datasets: arrays of static shape plus a size counter, so nothing recompiles
as data accumulates. Used for the supervisor's transitions and for the DAgger aggregate."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Buffer:
    """``data`` maps names to arrays of shape ``[capacity, ...]``; rows ``[0, size)`` are valid."""

    data: dict[str, jax.Array]
    size: jax.Array  # int32 scalar
    overflowed: jax.Array  # bool scalar: an add did not fit (rows were dropped)

    @property
    def capacity(self) -> int:
        return int(next(iter(self.data.values())).shape[0])

    def mask(self) -> jax.Array:
        """``[capacity]`` float32, 1 for valid rows."""
        return (jnp.arange(self.capacity) < self.size).astype(jnp.float32)


def buffer_init(capacity: int, example: dict[str, jax.Array]) -> Buffer:
    """An empty buffer whose rows look like ``example`` (a dict of single-row arrays)."""
    if capacity < 1:
        raise ValueError(f"buffer capacity must be >= 1, got {capacity}")
    data = {
        k: jnp.zeros((capacity, *jnp.shape(v)), jnp.asarray(v).dtype) for k, v in example.items()
    }
    return Buffer(data=data, size=jnp.zeros((), jnp.int32), overflowed=jnp.zeros((), bool))


def buffer_add(buffer: Buffer, batch: dict[str, jax.Array]) -> Buffer:
    """Append ``batch`` (arrays ``[n, ...]``, n static). Rows past capacity are dropped and
    ``overflowed`` is set, so callers can report it instead of silently losing data."""
    n = next(iter(batch.values())).shape[0]
    cap = buffer.capacity
    if n > cap:
        raise ValueError(f"batch of {n} rows does not fit a buffer of capacity {cap}")
    start = jnp.minimum(buffer.size, cap - n)
    fits = buffer.size + n <= cap
    data = {}
    for k, arr in buffer.data.items():
        rows = batch[k].astype(arr.dtype)
        updated = jax.lax.dynamic_update_slice_in_dim(arr, rows, start, axis=0)
        data[k] = jnp.where(fits, updated, arr)
    size = jnp.where(fits, buffer.size + n, buffer.size)
    return Buffer(data=data, size=size, overflowed=buffer.overflowed | ~fits)


def buffer_set(buffer: Buffer, name: str, values: jax.Array) -> Buffer:
    """Replace one field for all rows (e.g. refreshed labels); invalid rows stay as they are."""
    mask = buffer.mask().reshape((-1,) + (1,) * (values.ndim - 1)) > 0
    new = jnp.where(mask, values.astype(buffer.data[name].dtype), buffer.data[name])
    return buffer.replace(data={**buffer.data, name: new})
