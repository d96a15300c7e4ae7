import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax import checkpoint


def _state(seed=0):
    return {"key": jax.random.PRNGKey(seed), "w": jnp.arange(6.0).reshape(2, 3) + seed,
            "step": jnp.asarray(seed, jnp.int32)}


def test_round_trip_keeps_raw_uint32_keys(tmp_path):
    d = str(tmp_path / "ckpt")
    checkpoint.save(d, 3, _state(1))
    checkpoint.save(d, 7, _state(2))
    assert checkpoint.latest_step(d) == 7
    restored, step = checkpoint.restore(d, _state(0))
    assert step == 7
    assert restored["key"].dtype == np.uint32
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(_state(2))):
        np.testing.assert_array_equal(a, b)


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        checkpoint.restore(str(tmp_path / "nothing"), _state())


def test_corrupt_checkpoint_is_a_clear_error(tmp_path):
    d = str(tmp_path / "ckpt")
    checkpoint.save(d, 1, _state())
    for root, _, files in os.walk(d):
        for name in files:
            with open(os.path.join(root, name), "wb") as f:
                f.write(b"garbage")
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.restore(d, _state())


def test_mismatched_state_is_a_clear_error(tmp_path):
    d = str(tmp_path / "ckpt")
    checkpoint.save(d, 1, _state())
    other = {**_state(), "w": jnp.zeros((5, 5))}
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.restore(d, other)
