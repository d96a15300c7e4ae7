import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax.core.buffer import (
    buffer_add,
    buffer_grow,
    buffer_init,
    buffer_set,
    per_row_randint,
    per_row_uniform,
)


def _example():
    return {"obs": jnp.zeros((3,)), "label": jnp.zeros((2,))}


def test_add_fills_rows_in_order_and_masks():
    buf = buffer_init(10, _example())
    batch = {"obs": jnp.ones((4, 3)), "label": 2 * jnp.ones((4, 2))}
    buf = buffer_add(buf, batch)
    buf = buffer_add(buf, jax.tree.map(lambda x: 3 * x, batch))
    assert int(buf.size) == 8 and not bool(buf.overflowed)
    np.testing.assert_array_equal(buf.mask(), [1] * 8 + [0] * 2)
    np.testing.assert_array_equal(buf.data["obs"][:4], 1)
    np.testing.assert_array_equal(buf.data["obs"][4:8], 3)
    np.testing.assert_array_equal(buf.data["obs"][8:], 0)


def test_overflow_is_flagged_not_silent():
    buf = buffer_init(5, _example())
    batch = {"obs": jnp.ones((3, 3)), "label": jnp.ones((3, 2))}
    buf = buffer_add(buffer_add(buf, batch), batch)
    assert bool(buf.overflowed) and int(buf.size) == 3
    with pytest.raises(ValueError, match="does not fit"):
        buffer_add(buf, {"obs": jnp.ones((6, 3)), "label": jnp.ones((6, 2))})


def test_add_does_not_retrace_as_data_grows():
    traces = []

    @jax.jit
    def add(buf, batch):
        traces.append(1)
        return buffer_add(buf, batch)

    buf = buffer_init(20, _example())
    batch = {"obs": jnp.ones((4, 3)), "label": jnp.ones((4, 2))}
    for _ in range(4):
        buf = add(buf, batch)
    assert len(traces) == 1 and int(buf.size) == 16


def test_set_only_touches_valid_rows():
    buf = buffer_add(buffer_init(4, _example()), {"obs": jnp.ones((2, 3)), "label": jnp.ones((2, 2))})
    buf = buffer_set(buf, "label", 7 * jnp.ones((4, 2)))
    np.testing.assert_array_equal(buf.data["label"], [[7, 7], [7, 7], [0, 0], [0, 0]])


def test_bad_capacity():
    with pytest.raises(ValueError, match="capacity"):
        buffer_init(0, _example())


def test_grow_pads_zero_rows_and_continues_like_a_larger_buffer():
    batch = {"obs": jnp.arange(12.0).reshape(4, 3), "label": jnp.ones((4, 2))}
    small = buffer_add(buffer_init(6, _example()), batch)
    grown = buffer_grow(small, 10)
    big = buffer_add(buffer_init(10, _example()), batch)
    assert grown.capacity == 10 and int(grown.size) == 4 and not bool(grown.overflowed)
    for a, b in zip(jax.tree.leaves(grown), jax.tree.leaves(big)):
        np.testing.assert_array_equal(a, b)
        assert a.dtype == b.dtype
    # an add that would not have fitted the small buffer fits the grown one, as in the big one
    grown, big = buffer_add(grown, batch), buffer_add(big, batch)
    assert int(grown.size) == 8 and not bool(grown.overflowed)
    np.testing.assert_array_equal(grown.data["obs"], big.data["obs"])
    # the overflow flag survives growing; growing to the same capacity is a no-op
    full = buffer_add(buffer_add(buffer_init(5, _example()), batch), batch)
    assert bool(buffer_grow(full, 7).overflowed) and int(buffer_grow(full, 5).size) == 4
    with pytest.raises(ValueError, match="cannot shrink"):
        buffer_grow(small, 5)


def test_per_row_draws_do_not_depend_on_the_number_of_rows():
    key = jax.random.PRNGKey(7)
    u_short, u_long = per_row_uniform(key, 50, (3,)), jax.jit(lambda k: per_row_uniform(k, 130, (3,)))(key)
    assert u_short.shape == (50, 3) and u_long.shape == (130, 3)
    np.testing.assert_array_equal(u_short, u_long[:50])
    assert 0.0 <= float(u_long.min()) and float(u_long.max()) < 1.0
    assert len(np.unique(np.asarray(u_long))) == u_long.size  # rows differ from each other
    np.testing.assert_array_equal(per_row_uniform(key, 20), per_row_uniform(key, 40)[:20])
    draw = jax.jit(lambda n_max: (per_row_randint(key, 40, (2,), 3, n_max), per_row_randint(key, 90, (2,), 3, n_max)))
    short, long = draw(jnp.int32(17))
    np.testing.assert_array_equal(short, long[:40])
    assert int(long.min()) >= 3 and int(long.max()) < 17
