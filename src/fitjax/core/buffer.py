"""Fixed-capacity datasets: arrays of static shape plus a size counter, so nothing recompiles
as data accumulates. Used for the supervisor's transitions and for the DAgger aggregate.

Random draws over a buffer's rows (bootstrap resamples, epoch shuffles) use
:func:`per_row_uniform` / :func:`per_row_randint`: row ``r``'s numbers depend on the key and
``r`` only, never on the capacity, so a run continued in a grown buffer (:func:`buffer_grow`)
draws what a run sized for the larger capacity from the start would have drawn."""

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
    data = {k: jnp.zeros((capacity, *jnp.shape(v)), jnp.asarray(v).dtype) for k, v in example.items()}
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


def buffer_grow(buffer: Buffer, capacity: int) -> Buffer:
    """``buffer`` with room for ``capacity`` rows: the new rows are zeros (as :func:`buffer_init`
    leaves them), ``size`` and ``overflowed`` are kept. Raises ``ValueError`` when ``capacity``
    is smaller than the current one (shrinking could drop rows)."""
    cap = buffer.capacity
    if capacity < cap:
        raise ValueError(f"cannot shrink a buffer from capacity {cap} to {capacity}")
    data = {
        k: jnp.concatenate([jnp.asarray(v), jnp.zeros((capacity - cap, *jnp.shape(v)[1:]), jnp.asarray(v).dtype)])
        for k, v in buffer.data.items()
    }
    return Buffer(data=data, size=jnp.asarray(buffer.size, jnp.int32), overflowed=jnp.asarray(buffer.overflowed, bool))


def per_row_keys(key: jax.Array, num_rows: int) -> jax.Array:
    """``[num_rows, 2]`` keys ``fold_in(key, r)``: row ``r``'s key does not depend on
    ``num_rows``."""
    return jax.vmap(lambda r: jax.random.fold_in(key, r))(jnp.arange(num_rows, dtype=jnp.uint32))


def per_row_uniform(key: jax.Array, num_rows: int, shape: tuple[int, ...] = ()) -> jax.Array:
    """``[num_rows, *shape]`` uniforms in [0, 1); row ``r`` is ``uniform(fold_in(key, r), shape)``,
    the same for every ``num_rows`` (and every ``jax_threefry_partitionable`` setting)."""
    return jax.vmap(lambda k: jax.random.uniform(k, shape))(per_row_keys(key, num_rows))


def per_row_randint(key: jax.Array, num_rows: int, shape: tuple[int, ...], minval, maxval) -> jax.Array:
    """``[num_rows, *shape]`` integers in ``[minval, maxval)`` (traced bounds allowed); row ``r``
    is ``randint(fold_in(key, r), shape, minval, maxval)``, independent of ``num_rows``."""
    return jax.vmap(lambda k: jax.random.randint(k, shape, minval, maxval))(per_row_keys(key, num_rows))
