"""fitjax.core.one_at_a_time: under vmap the lone function runs once per element."""

import jax
import jax.numpy as jnp
import numpy as np

from fitjax.core.one_at_a_time import one_at_a_time


def test_vmapped_it_maps_the_lone_function_and_shares_unbatched_arguments():
    def fn(x, shared):
        return {"y": x * shared["s"] + 1.0}

    wrapped = one_at_a_time(fn)
    x = jnp.arange(6.0).reshape(3, 2)
    shared = {"s": jnp.float32(2.0)}
    out = jax.jit(jax.vmap(wrapped, in_axes=(0, None)))(x, shared)
    np.testing.assert_array_equal(out["y"], np.arange(6.0).reshape(3, 2) * 2 + 1)
    # the batch runs as a loop of lone calls (lax.map), not as one batched computation
    lowered = jax.jit(jax.vmap(wrapped, in_axes=(0, None))).lower(x, shared).as_text()
    assert "while" in lowered
    np.testing.assert_array_equal(wrapped(x[1], shared)["y"], out["y"][1])  # unvmapped: fn itself
