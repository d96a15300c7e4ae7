"""Masked (weighted) statistics over the rows of fixed-capacity buffers."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def masked_mean(x: jax.Array, weights: jax.Array) -> jax.Array:
    """Weighted mean over the leading axis: ``Σ w x / Σ w`` (0 when all weights are 0).

    ``x`` is ``[n, ...]``, ``weights`` ``[n]`` (a 0/1 mask or any non-negative weights).
    """
    w = weights.reshape(weights.shape + (1,) * (x.ndim - 1)).astype(x.dtype)
    total = jnp.sum(w * jnp.where(w > 0, x, 0.0), axis=0)  # garbage (even NaN) rows drop out
    return total / jnp.maximum(jnp.sum(weights), jnp.finfo(x.dtype).tiny)


def masked_mean_std(x: jax.Array, weights: jax.Array, min_std: float = 1e-6):
    """Two-pass weighted per-feature mean and (population) std over the rows of ``x [n, d]``.

    A constant column gets exactly its value as the mean, so ``x - mean`` is exactly 0 on
    it: a float32 mean leaves ~1e-8 of rounding behind, and Adam, being scale-free, trains on
    that noise (an MLP fitted on 150 copies of Reacher's start state then saturated its
    torques on the next rollout, return -3426). A std below ``min_std * (1 + |mean|)``
    (constant column, or no data) is replaced by 1.
    """
    x = x.astype(jnp.float32)
    used = weights > 0
    first = x[jnp.argmax(used)]
    constant = jnp.any(used) & ~jnp.any(used[:, None] & (x != first), axis=0)
    mean = jnp.where(constant, first, masked_mean(x, weights))
    std = jnp.sqrt(masked_mean(jnp.square(x - mean), weights))
    return mean, jnp.where(std < min_std * (1.0 + jnp.abs(mean)), 1.0, std)


def nonfinite(tree) -> jax.Array:
    """True if any floating leaf of ``tree`` holds a NaN or inf."""
    flags = [
        ~jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)
    ]
    return jnp.any(jnp.stack(flags)) if flags else jnp.zeros((), bool)
