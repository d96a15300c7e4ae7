"""Splitting the leading axis of an array into equal chunks (padded with copies of the last
row), for vmapped work in fixed-size pieces and for sharding over devices."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["first_axis_chunks", "pad_to_multiple"]


def pad_to_multiple(x: jax.Array, multiple: int) -> jax.Array:
    """Pad ``x[N, ...]`` with copies of its last row to a multiple of ``multiple`` rows."""
    n = x.shape[0]
    if n < 1:
        raise ValueError("cannot pad an empty array")
    pad = -n % multiple
    if not pad:
        return x
    return jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)], axis=0)


def first_axis_chunks(x: jax.Array, num_chunks: int, chunk: int) -> jax.Array:
    """Pad ``x[N, ...]`` with copies of its last row to ``num_chunks * chunk`` rows, then split
    into ``[num_chunks, chunk, ...]``."""
    return pad_to_multiple(x, chunk).reshape(num_chunks, chunk, *x.shape[1:])
