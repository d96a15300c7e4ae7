"""fitjax.core.threefry reproduces jax.random bit for bit (it only changes how XLA:CPU compiles it)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax.core import threefry

SHAPES = [(), (1,), (3,), (400, 25, 7), (7, 5, 17)]

DRAWS = {
    "bits": (lambda k, s: threefry.bits(k, s), lambda k, s: jax.random.bits(k, s, jnp.uint32)),
    "normal": (lambda k, s: threefry.normal(k, s), lambda k, s: jax.random.normal(k, s, jnp.float32)),
    "truncated_normal": (
        lambda k, s: threefry.truncated_normal(k, -2.0, 2.0, s),
        lambda k, s: jax.random.truncated_normal(k, -2.0, 2.0, s, jnp.float32),
    ),
}


@pytest.mark.parametrize("name", sorted(DRAWS))
@pytest.mark.parametrize("shape", SHAPES, ids=str)
def test_matches_jax_random_bit_for_bit(name, shape):
    ours, ref = DRAWS[name]
    key = jax.random.PRNGKey(11)
    a = jax.jit(ours, static_argnums=1)(key, shape)
    b = jax.jit(ref, static_argnums=1)(key, shape)
    assert a.dtype == b.dtype and a.shape == b.shape == shape
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # vmapped over keys, as the planner draws per step and per candidate
    keys = jax.random.split(key, 6)
    va = jax.jit(jax.vmap(lambda k: ours(k, shape)))(keys)
    vb = jax.jit(jax.vmap(lambda k: ref(k, shape)))(keys)
    np.testing.assert_array_equal(np.asarray(va), np.asarray(vb))


def test_truncated_normal_bounds_and_moments():
    x = np.asarray(threefry.truncated_normal(jax.random.PRNGKey(0), -2.0, 2.0, (200_000,)))
    assert x.min() > -2.0 and x.max() < 2.0
    assert abs(x.mean()) < 0.01
    assert abs(x.std() - 0.8796) < 0.01  # std of N(0,1) truncated to [-2, 2]


def test_typed_keys_and_other_prng_implementations():
    typed = jax.random.key(3)
    np.testing.assert_array_equal(threefry.normal(typed, (5, 4)), jax.random.normal(typed, (5, 4)))
    rbg = jax.random.key(3, impl="rbg")  # not Threefry: falls back to jax.random itself
    np.testing.assert_array_equal(threefry.normal(rbg, (5, 4)), jax.random.normal(rbg, (5, 4)))
    np.testing.assert_array_equal(
        threefry.truncated_normal(rbg, -1.0, 1.0, (3,)), jax.random.truncated_normal(rbg, -1.0, 1.0, (3,))
    )


def test_default_keys_take_the_straight_line_path():
    # Guards the fast path against silently falling back to JAX's rolled-loop Threefry.
    jaxpr = str(jax.make_jaxpr(lambda k: threefry.normal(k, (4, 3)))(jax.random.PRNGKey(0)))
    assert "threefry2x32" not in jaxpr and "random_bits" not in jaxpr
    ref = str(jax.make_jaxpr(lambda k: jax.random.normal(k, (4, 3)))(jax.random.PRNGKey(0)))
    assert "threefry2x32" in ref or "random_bits" in ref
