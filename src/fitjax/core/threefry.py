"""``jax.random``'s normal and truncated-normal draws, bit for bit, as straight-line JAX code.

JAX's rolled Threefry loop is updated in place, which XLA:CPU emits as scalar code; written out,
the 20 rounds fuse into one vectorised loop, and the draws are computed flat because XLA:CPU
vectorises a short innermost dimension poorly (docs/decisions.md, "Threefry as straight-line code").

The functions reproduce ``jax.random.bits`` / ``normal`` / ``truncated_normal`` exactly
(same key, same shape -> same bits) for JAX's default Threefry keys with
``jax_threefry_partitionable`` (JAX's default); for any other PRNG configuration they
call ``jax.random`` itself, so results never depend on which path ran.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

__all__ = ["bits", "normal", "truncated_normal"]

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_KEY_PARITY = 0x1BD11BDA  # Threefry's key-schedule constant


def _rotate_left(x: jax.Array, r: int) -> jax.Array:
    return (x << np.uint32(r)) | (x >> np.uint32(32 - r))


def threefry2x32(k1, k2, x1, x2):
    """The Threefry-2x32 block cipher (20 rounds) of counters ``(x1, x2)`` under key ``(k1, k2)``."""
    ks = (k1, k2, k1 ^ k2 ^ np.uint32(_KEY_PARITY))
    x1, x2 = x1 + ks[0], x2 + ks[1]
    for block in range(5):
        for r in _ROTATIONS[block % 2]:
            x1 = x1 + x2
            x2 = _rotate_left(x2, r) ^ x1
        x1 = x1 + ks[(block + 1) % 3]
        x2 = x2 + ks[(block + 2) % 3] + np.uint32(block + 1)
    return x1, x2


def _key_words(key):
    """``(k1, k2)`` of a default Threefry key (raw ``uint32[2]`` or typed), else None."""
    impl = getattr(jax.config, "jax_default_prng_impl", "threefry2x32")
    if impl != "threefry2x32" or not getattr(jax.config, "jax_threefry_partitionable", True):
        return None
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if "threefry" not in str(jax.random.key_impl(key)):
            return None
        key = jax.random.key_data(key)
    if key.dtype != jnp.uint32 or key.shape != (2,):
        return None
    return key[0], key[1]


def _flat_bits(words, size: int) -> jax.Array:
    # JAX's counters are a 64-bit iota over the flat index, split into (high, low) 32-bit words.
    b1, b2 = threefry2x32(*words, jnp.zeros(size, jnp.uint32), lax.iota(jnp.uint32, size))
    return b1 ^ b2


def _fast_path(key, shape):
    """``(key words, flat size)`` where the straight-line path applies, else None."""
    shape = tuple(int(d) for d in shape)
    words, size = _key_words(key), math.prod(shape)
    return None if words is None or size >= 2**32 else (words, size)


def bits(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """``jax.random.bits(key, shape, uint32)``."""
    fast = _fast_path(key, shape)
    if fast is None:
        return jax.random.bits(key, shape, jnp.uint32)
    return _flat_bits(*fast).reshape(shape)


def _flat_uniform(words, size, minval, maxval) -> jax.Array:
    """``jax.random.uniform(key, (size,), float32, minval, maxval)`` for float32 scalars."""
    mantissa = (_flat_bits(words, size) >> np.uint32(32 - 23)) | np.uint32(0x3F800000)
    floats = lax.bitcast_convert_type(mantissa, jnp.float32) - np.float32(1.0)
    return lax.max(minval, floats * (maxval - minval) + minval)


def normal(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """``jax.random.normal(key, shape, float32)``."""
    fast = _fast_path(key, shape)
    if fast is None:
        return jax.random.normal(key, shape, jnp.float32)
    low = np.nextafter(np.float32(-1.0), np.float32(0.0), dtype=np.float32)
    u = _flat_uniform(*fast, jnp.float32(low), jnp.float32(1.0))
    return (np.float32(np.sqrt(2)) * lax.erf_inv(u)).reshape(shape)


def truncated_normal(key: jax.Array, lower: float, upper: float, shape: tuple[int, ...]) -> jax.Array:
    """``jax.random.truncated_normal(key, lower, upper, shape, float32)`` for scalar bounds."""
    fast = _fast_path(key, shape)
    if fast is None:
        return jax.random.truncated_normal(key, lower, upper, shape, jnp.float32)
    sqrt2 = np.float32(np.sqrt(2))
    lower, upper = jnp.float32(lower), jnp.float32(upper)
    u = _flat_uniform(*fast, lax.erf(lower / sqrt2), lax.erf(upper / sqrt2))
    out = jnp.clip(
        sqrt2 * lax.erf_inv(u), lax.nextafter(lower, jnp.float32(np.inf)), lax.nextafter(upper, jnp.float32(-np.inf))
    )
    return out.reshape(shape)
