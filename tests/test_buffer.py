import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax.buffer import buffer_add, buffer_init, buffer_set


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
