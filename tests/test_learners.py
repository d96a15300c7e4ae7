"""Learners fitted on a partially filled, fixed-capacity DAgger aggregate."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax.core.buffer import buffer_add, buffer_init
from fitjax.learners import LearnerConfig, make_learner, masked_mean_std, weighted_ridge

O, A = 4, 2


def _buffer(capacity, obs, label, garbage=True):
    """Buffer holding ``obs``/``label`` rows; the rest of the capacity is garbage."""
    example = {"obs": jnp.zeros(obs.shape[1]), "label": jnp.zeros(label.shape[1])}
    buf = buffer_init(capacity, example)
    buf = buffer_add(buf, {"obs": jnp.asarray(obs), "label": jnp.asarray(label)})
    if garbage:
        n = obs.shape[0]
        data = {
            "obs": buf.data["obs"].at[n:].set(1e6).at[-1].set(jnp.nan),
            "label": buf.data["label"].at[n:].set(-1e6).at[-1].set(jnp.inf),
        }
        buf = buf.replace(data=data)
    return buf


def _numpy_ridge(x, y, alpha):
    """Ridge with an unpenalised intercept via lstsq on the augmented problem."""
    n, d = x.shape
    xa = np.block([[x, np.ones((n, 1))], [np.sqrt(alpha) * np.eye(d), np.zeros((d, 1))]])
    ya = np.vstack([y, np.zeros((d, y.shape[1]))])
    theta = np.linalg.lstsq(xa, ya, rcond=None)[0]
    return theta[:d].T, theta[d]


@pytest.mark.parametrize("alpha", [1.0, 0.3])
def test_ridge_matches_lstsq_and_ignores_invalid_rows(alpha):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(37, O)).astype(np.float32) * [1.0, 2.0, 0.5, 3.0] + 1.5
    y = (x @ rng.normal(size=(O, A)) + rng.normal(size=(37, A)) + [0.7, -2.0]).astype(np.float32)
    learner = make_learner(LearnerConfig(kind="linear", ridge_alpha=alpha), O, A, -10.0, 10.0)
    state, metrics = jax.jit(learner.fit)(learner.init(jax.random.PRNGKey(0)), _buffer(64, x, y), jax.random.PRNGKey(1))
    w_np, b_np = _numpy_ridge(x.astype(np.float64), y.astype(np.float64), alpha)
    np.testing.assert_allclose(state.params["W"], w_np, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(state.params["b"], b_np, rtol=1e-4, atol=1e-4)
    pred = x @ w_np.T + b_np
    np.testing.assert_allclose(metrics["train_loss"], np.mean(np.sum((pred - y) ** 2, -1)), rtol=1e-4)
    assert int(metrics["num_samples"]) == 37 and int(state.num_fits) == 1


def test_linear_empty_buffer_gives_zero_policy():
    learner = make_learner(LearnerConfig(kind="linear"), O, A, -1.0, 1.0)
    buf = buffer_init(16, {"obs": jnp.zeros(O), "label": jnp.zeros(A)})
    buf = buf.replace(data={k: v + jnp.nan for k, v in buf.data.items()})
    state, metrics = jax.jit(learner.fit)(learner.init(jax.random.PRNGKey(0)), buf, jax.random.PRNGKey(0))
    assert np.all(np.asarray(state.params["W"]) == 0) and np.all(np.asarray(state.params["b"]) == 0)
    assert np.isfinite(float(metrics["train_loss"]))
    # the same holds for alpha = 0 (no penalty to make the system definite)
    w, b = weighted_ridge(jnp.ones((5, O)), jnp.ones((5, A)), jnp.zeros(5), 0.0)
    assert np.all(np.asarray(w) == 0) and np.all(np.asarray(b) == 0)


def test_linear_fit_does_not_retrace_as_buffer_grows():
    learner = make_learner(LearnerConfig(kind="linear"), O, A, -1.0, 1.0)
    traces = []

    def fit(state, buf, key):
        traces.append(1)  # Python side effect: runs once per trace
        return learner.fit(state, buf, key)

    jfit = jax.jit(fit)
    rng = np.random.default_rng(1)
    buf = buffer_init(40, {"obs": jnp.zeros(O), "label": jnp.zeros(A)})
    state = learner.init(jax.random.PRNGKey(0))
    sizes, losses = [], []
    for _ in range(4):
        buf = buffer_add(
            buf,
            {"obs": rng.normal(size=(8, O)).astype(np.float32), "label": rng.normal(size=(8, A)).astype(np.float32)},
        )
        state, metrics = jfit(state, buf, jax.random.PRNGKey(0))
        sizes.append(int(metrics["num_samples"]))
        losses.append(float(metrics["train_loss"]))
    assert sizes == [8, 16, 24, 32]
    assert len(traces) == 1
    assert len(set(losses)) == 4  # the fits did see different data


def _tanh_task(n, rng, low, high):
    mat = np.array([[1.0, -0.5, 0.3], [0.4, 0.8, -1.0]], np.float32)
    obs = rng.normal(size=(n, 3)).astype(np.float32) * 2.0 + 1.0
    label = (low + high) / 2 + (high - low) / 2 * 0.9 * np.tanh((obs - 1.0) @ mat.T)
    return obs, label.astype(np.float32)


def test_mlp_fits_nonlinear_map_and_act_stays_in_bounds():
    low, high = np.array([-2.0, -1.0], np.float32), np.array([2.0, 3.0], np.float32)
    rng = np.random.default_rng(2)
    obs, label = _tanh_task(512, rng, low, high)
    config = LearnerConfig(kind="mlp", hidden_sizes=(32, 32), learning_rate=1e-2, epochs=30, batch_size=64)
    learner = make_learner(config, 3, 2, low, high)
    state, metrics = jax.jit(learner.fit)(
        learner.init(jax.random.PRNGKey(0)), _buffer(600, obs, label), jax.random.PRNGKey(1)
    )
    var = np.mean(np.sum((label - label.mean(0)) ** 2, -1))
    assert float(metrics["train_loss"]) < 0.05 * var, (float(metrics["train_loss"]), var)

    test_obs, test_label = _tanh_task(256, rng, low, high)
    pred = jax.vmap(learner.act, (None, 0, None))(state.params, jnp.asarray(test_obs), jax.random.PRNGKey(0))
    assert np.mean(np.sum((np.asarray(pred) - test_label) ** 2, -1)) < 0.1 * var
    # far-away inputs: raw output leaves the box, act clips it back
    far = jnp.asarray(rng.normal(size=(256, 3)).astype(np.float32) * 100.0)
    raw = learner.apply(state.params, far)
    acts = jax.vmap(learner.act, (None, 0, None))(state.params, far, jax.random.PRNGKey(0))
    assert np.all(np.asarray(acts) >= low) and np.all(np.asarray(acts) <= high)
    assert np.any(np.asarray(raw) < low) or np.any(np.asarray(raw) > high)
    np.testing.assert_allclose(state.params["obs_mean"], obs.mean(0), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("reinitialize", [False, True])
def test_mlp_refit_without_retrace_and_empty_buffer(reinitialize):
    low, high = np.array([-2.0, -1.0], np.float32), np.array([2.0, 3.0], np.float32)
    config = LearnerConfig(kind="mlp", epochs=3, batch_size=16, reinitialize=reinitialize)
    learner = make_learner(config, 3, 2, low, high)
    traces = []

    def fit(state, buf, key):
        traces.append(1)
        return learner.fit(state, buf, key)

    jfit = jax.jit(fit)
    buf = buffer_init(48, {"obs": jnp.zeros(3), "label": jnp.zeros(2)})
    state = learner.init(jax.random.PRNGKey(0))
    # The untrained policy acts at the centre of the action range.
    obs = jax.random.normal(jax.random.PRNGKey(9), (5, 3)) * 10
    np.testing.assert_allclose(learner.act(state.params, obs, None), np.tile((low + high) / 2, (5, 1)))
    state, metrics = jfit(state, buf, jax.random.PRNGKey(1))  # no data: nothing moves
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(state.params))
    rng = np.random.default_rng(3)
    for i in range(3):
        obs, label = _tanh_task(16, rng, low, high)
        buf = buffer_add(buf, {"obs": obs, "label": label})
        state, metrics = jfit(state, buf, jax.random.PRNGKey(i + 2))
        assert np.isfinite(float(metrics["train_loss"]))
    assert len(traces) == 1 and int(state.num_fits) == 4


def test_bad_kind_raises_clear_error():
    with pytest.raises(ValueError, match="unknown learner kind 'cnn'"):
        LearnerConfig(kind="cnn")
    with pytest.raises(ValueError, match="unknown learner kind"):
        dataclasses.replace(LearnerConfig(), kind="ridge")
    with pytest.raises(ValueError, match="hidden_sizes"):
        LearnerConfig(kind="mlp", hidden_sizes=())


def test_masked_mean_std_ignores_invalid_rows():
    x = jnp.array([[1.0, 5.0], [3.0, 5.0], [jnp.nan, 1e9]])
    mean, std = masked_mean_std(x, jnp.array([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(mean, [2.0, 5.0])
    np.testing.assert_allclose(std, [1.0, 1.0])  # constant feature -> std 1


def test_constant_columns_centre_to_exactly_zero():
    """150 copies of one state (Reacher's first, zero-torque rollout): ``x - mean`` must be
    exactly 0, or Adam trains the MLP's first layer on float32 rounding noise."""
    state = jnp.array([0.1, 0.2437, -0.0575, 1.3, 0.0], jnp.float32)
    x = jnp.zeros((750, 5)).at[:150].set(state)
    mask = (jnp.arange(750) < 150).astype(jnp.float32)
    plain_residual = np.asarray(state - jnp.sum(mask[:, None] * x, 0) / 150.0)
    assert np.any(plain_residual != 0)  # the naive mean does leave rounding behind
    mean, std = jax.jit(masked_mean_std)(x, mask)
    np.testing.assert_array_equal(np.asarray(state - mean), 0.0)
    np.testing.assert_array_equal(np.asarray(std), 1.0)


def test_mlp_fitted_on_one_repeated_state_stays_constant():
    """Nothing in the data distinguishes directions in state space, so the fitted policy
    must not either: the action at a perturbed state equals the action at the data."""
    state = jnp.array([0.1, 0.2437, -0.0575, 1.3, 0.0, -0.7], jnp.float32)
    label = jnp.array([3.0, -2.0], jnp.float32)
    low, high = -jnp.full((2,), 20.0), jnp.full((2,), 20.0)
    learner = make_learner(LearnerConfig(kind="mlp", epochs=50), 6, 2, low, high)
    buf = buffer_add(
        buffer_init(750, {"obs": jnp.zeros(6), "label": jnp.zeros(2)}),
        {"obs": jnp.tile(state, (150, 1)), "label": jnp.tile(label, (150, 1))},
    )
    s, _ = jax.jit(learner.fit)(learner.init(jax.random.PRNGKey(0)), buf, jax.random.PRNGKey(1))
    at_data = learner.apply(s.params, state)
    moved = learner.apply(s.params, state + jnp.array([0.1, -0.1, 0.1, 2.0, 3.0, -1.0]))
    np.testing.assert_allclose(np.asarray(moved), np.asarray(at_data), atol=1e-6)


def test_mlp_fit_does_not_depend_on_the_buffer_capacity():
    """Shuffles are drawn per row and the batch size is the config's, even for a buffer
    smaller than one batch: a grown aggregate fits exactly as a larger one would."""
    low, high = np.array([-2.0, -1.0], np.float32), np.array([2.0, 3.0], np.float32)
    config = LearnerConfig(kind="mlp", epochs=4, batch_size=64)
    learner = make_learner(config, 3, 2, low, high)
    obs, label = _tanh_task(40, np.random.default_rng(5), low, high)
    state0 = learner.init(jax.random.PRNGKey(0))
    fits = [
        jax.jit(learner.fit)(state0, _buffer(cap, obs, label), jax.random.PRNGKey(3)) for cap in (48, 200)
    ]  # one batch (48 < 64) / several
    (ref, m_ref), (other, m_other) = fits
    for a, b in zip(jax.tree.leaves(ref.params), jax.tree.leaves(other.params)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(m_ref["train_loss"], m_other["train_loss"], rtol=1e-5)
    # with more rows than a batch, the order of the batches is the same for both capacities
    obs2, label2 = _tanh_task(100, np.random.default_rng(6), low, high)
    a, _ = jax.jit(learner.fit)(state0, _buffer(130, obs2, label2), jax.random.PRNGKey(3))
    b, _ = jax.jit(learner.fit)(state0, _buffer(512, obs2, label2), jax.random.PRNGKey(3))
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
