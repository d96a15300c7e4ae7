import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax.runs import checkpoint


def _state(seed=0):
    return {
        "key": jax.random.PRNGKey(seed),
        "w": jnp.arange(6.0).reshape(2, 3) + seed,
        "step": jnp.asarray(seed, jnp.int32),
    }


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


def _files(step_dir):
    for root, _, files in os.walk(step_dir):
        for name in files:
            yield os.path.join(root, name)


def _garbage(step_dir):
    for path in _files(step_dir):
        with open(path, "wb") as f:
            f.write(b"garbage")


def _truncate_half(step_dir):
    for path in _files(step_dir):
        with open(path, "r+b") as f:
            f.truncate(os.path.getsize(path) // 2)


def _cut_off_metadata(step_dir):
    """A write cut off before the item's metadata landed."""
    os.remove(os.path.join(step_dir, "default", "_METADATA"))


def _empty(step_dir):
    import shutil

    shutil.rmtree(step_dir)
    os.makedirs(step_dir)


@pytest.mark.parametrize("damage", [_garbage, _truncate_half, _cut_off_metadata, _empty])
def test_falls_back_to_newest_checkpoint_that_restores(tmp_path, damage):
    d = str(tmp_path / "ckpt")
    for step in (2, 4, 6):
        checkpoint.save(d, step, _state(step))
    damage(os.path.join(d, "6"))
    with pytest.raises(checkpoint.CheckpointError, match="checkpoint 6"):
        checkpoint.restore(d, _state())
    restored, step, skipped = checkpoint.restore_latest_valid(d, _state())
    assert step == 4
    assert [s for s, _ in skipped] == [6]
    assert "cannot be restored" in skipped[0][1]
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(_state(4))):
        np.testing.assert_array_equal(a, b)
    message = checkpoint.describe_skipped(d, skipped, step)
    assert "(6)" in message and "checkpoint 4" in message and "cannot be restored" in message


def test_two_damaged_checkpoints_are_both_skipped_and_named(tmp_path):
    d = str(tmp_path / "ckpt")
    for step in (1, 2, 3):
        checkpoint.save(d, step, _state(step), max_to_keep=None)
    _garbage(os.path.join(d, "3"))
    _cut_off_metadata(os.path.join(d, "2"))
    restored, step, skipped = checkpoint.restore_latest_valid(d, _state())
    assert step == 1 and [s for s, _ in skipped] == [3, 2]
    np.testing.assert_array_equal(restored["w"], _state(1)["w"])


def test_intact_checkpoint_skips_nothing(tmp_path):
    d = str(tmp_path / "ckpt")
    checkpoint.save(d, 1, _state(1))
    checkpoint.save(d, 2, _state(2))
    restored, step, skipped = checkpoint.restore_latest_valid(d, _state())
    assert (step, skipped) == (2, [])
    np.testing.assert_array_equal(restored["w"], _state(2)["w"])


def test_no_checkpoint_restores_is_a_clear_error(tmp_path):
    d = str(tmp_path / "ckpt")
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint found"):
        checkpoint.restore_latest_valid(d, _state())
    checkpoint.save(d, 1, _state())
    checkpoint.save(d, 2, _state())
    _garbage(os.path.join(d, "1"))
    _truncate_half(os.path.join(d, "2"))
    with pytest.raises(
        checkpoint.CheckpointError,
        match=r"none of the 2 checkpoints .* checkpoint 2 cannot be "
        r"restored.*checkpoint 1",
    ):
        checkpoint.restore_latest_valid(d, _state())
    # a wrong configuration is named as such, not as corruption
    checkpoint.save(str(tmp_path / "other"), 1, _state())
    with pytest.raises(checkpoint.CheckpointError, match="does not match this configuration"):
        checkpoint.restore_latest_valid(str(tmp_path / "other"), {**_state(), "w": jnp.zeros((5, 5))})


def test_set_aside_lets_training_rewrite_the_steps(tmp_path):
    d = str(tmp_path / "ckpt")
    for step in (1, 2):
        checkpoint.save(d, step, _state(step))
    _garbage(os.path.join(d, "2"))
    _, step, skipped = checkpoint.restore_latest_valid(d, _state())
    aside = checkpoint.set_aside(d, [s for s, _ in skipped])
    assert os.path.isdir(os.path.join(aside, "2"))  # kept, not deleted
    assert checkpoint.all_steps(d) == [1]
    checkpoint.save(d, 2, _state(5))  # the step can be written again
    restored, step, skipped = checkpoint.restore_latest_valid(d, _state())
    assert (step, skipped) == (2, [])
    np.testing.assert_array_equal(restored["w"], _state(5)["w"])
    # setting the same step aside twice keeps both copies
    _garbage(os.path.join(d, "2"))
    checkpoint.set_aside(d, [2])
    assert sorted(os.listdir(aside)) == ["2", "2-2"]
    assert checkpoint.set_aside(d, []) is None
