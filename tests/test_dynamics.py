"""Tests of the PETS probabilistic ensemble (fitjax.supervisor.ensemble), on tiny networks."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax.core.buffer import buffer_add, buffer_init
from fitjax.supervisor.ensemble import (
    DynamicsModel,
    EnsembleConfig,
    make_ensemble,
    masked_standardization,
    soft_bound_logvar,
    soft_bound_variance,
    swish,
)

CAPACITY = 2000
SMALL = EnsembleConfig(
    num_members=3,
    hidden_sizes=(32, 32),
    weight_decays=(1e-4, 1e-4, 1e-4),
    learning_rate=3e-3,
    epochs=20,
    batch_size=32,
)


def true_delta(x, a):
    return np.sin(2.0 * x) + 0.5 * a


def noise_std(x):
    """Heteroscedastic: quiet for x < 0, noisy for x >= 0."""
    return np.where(x < 0, 0.05, 0.3).astype(np.float32)


def make_data(n, seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2, 2, (n, 1)).astype(np.float32)
    a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    nx = x + true_delta(x, a) + noise_std(x) * rng.normal(size=(n, 1)).astype(np.float32)
    return {"obs": x, "action": a, "next_obs": nx.astype(np.float32)}


def make_buffer(data, capacity=CAPACITY):
    buf = buffer_init(capacity, {k: v[0] for k, v in data.items()})
    return buffer_add(buf, {k: jnp.asarray(v) for k, v in data.items()})


@pytest.fixture(scope="module")
def fitted():
    ens = make_ensemble(SMALL, obs_size=1, action_size=1)
    buf = make_buffer(make_data(1000, seed=0))
    state = ens.init(jax.random.key(0))
    for i in range(4):
        state, metrics = ens.train(state, buf, jax.random.key(100 + i))
    return ens, buf, state, metrics


def test_fits_heteroscedastic_function(fitted):
    ens, _, state, metrics = fitted
    assert not bool(metrics["nan"])
    # train MSE of the mean ~ average noise variance (0.05^2 + 0.3^2) / 2 = 0.046
    assert 0.03 < float(metrics["train_mse"]) < 0.07
    test = make_data(2000, seed=1)
    mean, var = ens.moments(state, jnp.asarray(test["obs"]), jnp.asarray(test["action"]))
    mean, var = np.asarray(mean), np.asarray(var)
    assert mean.shape == var.shape == (3, 2000, 1)
    x = test["obs"]
    true_mean = x + true_delta(x, test["action"])
    away = np.abs(x[:, 0]) > 0.2  # the noise level jumps at 0
    err = np.abs(mean - true_mean[None])
    quiet_x, noisy_x = x[:, 0] < -0.2, x[:, 0] > 0.2
    # mean error well below the noise level (0.05 / 0.3) and the signal scale (~0.7)
    assert err[:, quiet_x].mean() < 0.06, err[:, quiet_x].mean()  # measured 0.036
    assert err[:, noisy_x].mean() < 0.12, err[:, noisy_x].mean()  # measured 0.062
    # calibration: normalised squared error of the noisy targets ~ 1 (measured 1.25)
    z2 = (test["next_obs"][None] - mean) ** 2 / var
    assert 0.6 < z2[:, away].mean() < 1.6, z2[:, away].mean()
    # the predicted noise level tracks the true one in both regions
    std = np.sqrt(var).mean(axis=0)[:, 0]
    quiet, noisy = std[x[:, 0] < -0.3].mean(), std[x[:, 0] > 0.3].mean()
    assert 0.03 < quiet < 0.09, quiet  # true 0.05, measured 0.057
    assert 0.2 < noisy < 0.4, noisy  # true 0.3, measured 0.300
    assert noisy / quiet > 3


def test_logvar_within_learned_bounds(fitted):
    ens, _, state, _ = fitted
    obs = jnp.linspace(-50.0, 50.0, 101)[:, None]
    act = jnp.linspace(-20.0, 20.0, 101)[:, None]
    _, var = ens.moments(state, obs, act)
    logvar = np.log(np.asarray(var, np.float64))
    hi = np.asarray(state.params["max_logvar"])
    lo = np.asarray(state.params["min_logvar"])
    assert np.all(lo < hi)
    assert np.all(logvar >= lo - 1e-4)
    assert np.all(logvar <= hi + np.log1p(np.exp(lo - hi)) + 1e-4)
    # the bounds were learned (moved from their initial values)
    assert not np.allclose(hi, SMALL.max_logvar_init)


def test_soft_bound_formula():
    raw = jnp.linspace(-30.0, 30.0, 61)
    hi, lo = jnp.float32(0.5), jnp.float32(-10.0)
    got = np.asarray(soft_bound_logvar(raw, hi, lo))
    r = np.asarray(raw, np.float64)
    lv = 0.5 - np.log1p(np.exp(0.5 - r))
    want = -10.0 + np.log1p(np.exp(lv + 10.0))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_soft_bound_variance_is_exp_of_soft_bound_logvar():
    # Known answer in float64: e^min + e^max sigmoid(raw - max) == exp(PETS's two softplus bounds).
    raw = np.linspace(-40.0, 40.0, 8001)
    for hi, lo in [(0.5, -10.0), (-2.0, -8.0), (3.0, 1.0)]:
        lv = hi - np.logaddexp(0.0, hi - raw)
        want = np.exp(lo + np.logaddexp(0.0, lv - lo))
        got = np.asarray(soft_bound_variance(jnp.asarray(raw, jnp.float32), jnp.float32(hi), jnp.float32(lo)))
        np.testing.assert_allclose(got, want, rtol=2e-6)
        via_logvar = np.exp(np.asarray(soft_bound_logvar(jnp.asarray(raw, jnp.float32), hi, lo)))
        np.testing.assert_allclose(got, via_logvar, rtol=5e-6)


def test_swish_matches_x_sigmoid_x():
    x = np.linspace(-60.0, 60.0, 24001)
    want = x / (1.0 + np.exp(-x))
    got = np.asarray(swish(jnp.asarray(x, jnp.float32)))
    # Absolute float32 resolution: far left, sigmoid is 1/2 + tanh/2 rounded near 0, and XLA's
    # tanh may be a few ulp from -1 there (at optimisation level 0, swish(-40) is 3.6e-6 off).
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=5e-6)
    np.testing.assert_allclose(got, np.asarray(jax.nn.swish(jnp.asarray(x, jnp.float32))), rtol=1e-5, atol=5e-6)
    g = jax.vmap(jax.grad(swish))(jnp.asarray(x, jnp.float32))
    s = 1.0 / (1.0 + np.exp(-x))
    np.testing.assert_allclose(np.asarray(g), s * (1 + x * (1 - s)), rtol=1e-4, atol=1e-5)


def test_training_deterministic_given_key(fitted):
    ens, buf, state, _ = fitted
    s1, m1 = ens.train(state, buf, jax.random.key(7))
    s2, m2 = ens.train(state, buf, jax.random.key(7))
    s3, _ = ens.train(state, buf, jax.random.key(8))
    for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s2.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert float(m1["loss"]) == float(m2["loss"])
    diff = [
        np.abs(np.asarray(a) - np.asarray(b)).max()
        for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s3.params))
    ]
    assert max(diff) > 0
    assert int(s1.train_calls) == int(state.train_calls) + 1


def test_no_retrace_as_buffer_grows():
    traces = []

    def preprocess(o):  # Cartpole-style: angle -> sin, cos
        traces.append(1)
        return jnp.concatenate([jnp.sin(o[:1]), jnp.cos(o[:1]), o[1:]])

    cfg = dataclasses.replace(SMALL, epochs=2, hidden_sizes=(8,), weight_decays=(1e-4, 1e-4))
    ens = make_ensemble(cfg, obs_size=2, action_size=1, preprocess=preprocess)
    assert ens.input_size == 4
    rng = np.random.default_rng(0)
    example = {"obs": np.zeros(2, np.float32), "action": np.zeros(1, np.float32), "next_obs": np.zeros(2, np.float32)}
    buf = buffer_init(300, example)
    state = ens.init(jax.random.key(0))
    counts = []
    for i in range(4):
        batch = {k: jnp.asarray(rng.normal(size=(50, v.shape[0])).astype(np.float32)) for k, v in example.items()}
        buf = buffer_add(buf, batch)
        state, metrics = ens.train(state, buf, jax.random.key(i))
        counts.append(len(traces))
        assert int(metrics["num_rows"]) == 50 * (i + 1)
        assert int(metrics["num_steps"]) == 2 * -(-50 * (i + 1) // 32)
        assert not bool(metrics["nan"])
    assert counts[0] > 0 and counts == [counts[0]] * 4, counts
    # Standardisation refitted on valid rows only, in preprocessed feature space.
    obs, act = np.asarray(buf.data["obs"][:200]), np.asarray(buf.data["action"][:200])
    feats = np.concatenate([np.sin(obs[:, :1]), np.cos(obs[:, :1]), obs[:, 1:], act], axis=1)
    np.testing.assert_allclose(state.input_mean, feats.mean(0), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(state.input_std, feats.std(0), rtol=1e-4, atol=1e-5)
    # The planner's model does not retrace for a new state either.
    step = jax.jit(lambda m, o, a, k: m.sample(o, a, k))
    o, a = jnp.zeros((6, 2)), jnp.zeros((6, 1))
    step(ens.dynamics_model(state), o, a, jax.random.key(0))
    n_before = len(traces)
    state2, _ = ens.train(state, buf, jax.random.key(9))
    n_after_train = len(traces)
    step(ens.dynamics_model(state2), o, a, jax.random.key(1))
    assert n_after_train == n_before and len(traces) == n_before


def test_masked_standardization():
    x = np.random.default_rng(0).normal(size=(10, 3)).astype(np.float32)
    x[:, 1] = 3.7  # constant feature -> std 1
    x[7:] = np.nan  # invalid rows hold garbage
    mask = np.arange(10) < 7
    mean, std = masked_standardization(jnp.asarray(x), jnp.asarray(mask))
    np.testing.assert_allclose(mean, x[:7].mean(0), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(std)[[0, 2]], x[:7][:, [0, 2]].std(0), rtol=1e-5)
    assert float(std[1]) == 1.0
    mean0, std0 = masked_standardization(jnp.asarray(x), jnp.zeros(10, bool))
    assert np.all(np.asarray(mean0) == 0) and np.all(np.asarray(std0) == 1)


def test_bootstrap_makes_members_differ(fitted):
    ens, buf, _, _ = fitted
    state = ens.init(jax.random.key(3))
    same = jax.tree.map(lambda p: jnp.broadcast_to(p[:1], p.shape), state.params["layers"])
    state = state.replace(params={**state.params, "layers": same})
    x = jnp.linspace(-2, 2, 50)[:, None]
    mean0, _ = ens.moments(state, x, jnp.zeros_like(x))
    np.testing.assert_array_equal(mean0[0], mean0[1])  # identical members before training
    state, _ = ens.train(state, buf, jax.random.key(4))
    mean1, _ = ens.moments(state, x, jnp.zeros_like(x))
    spread = np.abs(np.asarray(mean1[0] - mean1[1])).max()
    assert spread > 1e-3, spread


def test_ts_inf_predict(fitted):
    ens, _, state, _ = fitted
    e = SMALL.num_members
    obs = jnp.linspace(-1.5, 1.5, 12)[:, None]
    act = jnp.linspace(-1.0, 1.0, 12)[:, None]
    mean, var = ens.moments(state, obs, act)
    members = np.arange(12) % e
    det = ens.dynamics_model(state, deterministic=True)
    assert isinstance(det, DynamicsModel)
    got = det.sample(obs, act, jax.random.key(0))
    np.testing.assert_allclose(got, np.asarray(mean)[members, np.arange(12)], rtol=1e-5, atol=1e-6)
    # [E, N, O] input: member e sees row block e
    mean_e, _ = ens.moments(state, jnp.broadcast_to(obs, (e, 12, 1)), jnp.broadcast_to(act, (e, 12, 1)))
    np.testing.assert_allclose(mean_e, mean, rtol=1e-6, atol=1e-6)

    # Sampling: many particles of one state; per-member sample moments match.
    model = ens.dynamics_model(state)
    p = 3 * 4000
    o1, a1 = jnp.full((p, 1), 0.8), jnp.full((p, 1), 0.2)
    nxt = np.asarray(jax.jit(model.sample)(o1, a1, jax.random.key(1)))
    m1, v1 = ens.moments(state, o1[:1], a1[:1])
    for k in range(e):
        s = nxt[k::e, 0]
        sd = float(np.sqrt(v1[k, 0, 0]))
        assert abs(s.mean() - float(m1[k, 0, 0])) < 4 * sd / np.sqrt(s.size)
        assert abs(s.std() / sd - 1) < 0.06

    # vmapped over candidates (as the planner does) == one candidate at a time.
    cand_o = jnp.stack([obs, -obs])
    cand_a = jnp.stack([act, 0.5 * act])
    keys = jax.random.split(jax.random.key(2), 2)
    batched = jax.jit(jax.vmap(model.sample))(cand_o, cand_a, keys)
    for c in range(2):
        single = model.sample(cand_o[c], cand_a[c], keys[c])
        np.testing.assert_allclose(batched[c], single, rtol=1e-5, atol=1e-5)
    # The noise is a standard normal per particle and dimension, drawn from the key.
    eps = model.draw(jax.random.key(2), 12)
    np.testing.assert_array_equal(eps, jax.random.normal(jax.random.key(2), (12, 1)))
    np.testing.assert_allclose(
        model.predict(model.params, obs, act, jnp.zeros_like(obs)), got, rtol=1e-6, atol=1e-6
    )  # zero noise -> the mean

    with pytest.raises(ValueError, match="multiple of the number of ensemble members"):
        model.sample(obs[:10], act[:10], jax.random.key(0))
    with pytest.raises(ValueError, match="wants noise"):
        model.predict(model.params, obs, act, jax.random.key(0))


def test_bfloat16_close_not_identical(fitted):
    ens, buf, state, _ = fitted
    ens16 = make_ensemble(dataclasses.replace(SMALL, precision="bfloat16"), 1, 1)
    x = jnp.linspace(-2, 2, 200)[:, None]
    a = jnp.zeros_like(x)
    m32, v32 = ens.moments(state, x, a)
    m16, v16 = ens16.moments(state, x, a)
    diff = np.abs(np.asarray(m32 - m16)).max()
    assert 0 < diff < 0.05, diff
    np.testing.assert_allclose(np.log(v16), np.log(v32), atol=0.25)
    state16, metrics = ens16.train(state, buf, jax.random.key(5))
    assert not bool(metrics["nan"])
    assert float(metrics["train_mse"]) < 0.07


def test_holdout_validation_mse():
    cfg = dataclasses.replace(SMALL, holdout_fraction=0.2, epochs=10)
    ens = make_ensemble(cfg, 1, 1)
    buf = make_buffer(make_data(500, seed=2), capacity=700)
    state = ens.init(jax.random.key(0))
    for i in range(3):
        state, metrics = ens.train(state, buf, jax.random.key(i))
        assert int(metrics["num_holdout"]) == 100 and int(metrics["num_train"]) == 400
        assert int(metrics["num_steps"]) == 10 * 13
        assert np.isfinite(float(metrics["val_mse"]))
    # noise variance is ~0.046; held-out error close to the training error
    assert 0.03 < float(metrics["val_mse"]) < 0.1
    assert abs(float(metrics["val_mse"]) / float(metrics["train_mse"]) - 1) < 0.5
    assert "val_mse" not in make_ensemble(SMALL, 1, 1).train(state, buf, jax.random.key(1))[1]


def test_min_steps_trains_more_on_small_data():
    cfg = dataclasses.replace(SMALL, epochs=2, min_steps=300)
    ens = make_ensemble(cfg, 1, 1)
    plain = make_ensemble(dataclasses.replace(cfg, min_steps=0), 1, 1)
    small = make_buffer(make_data(100, seed=3), capacity=8000)  # 4 minibatches per epoch
    state0 = ens.init(jax.random.key(0))
    state, m = ens.train(state0, small, jax.random.key(1))
    _, m_plain = plain.train(state0, small, jax.random.key(1))
    assert int(m["num_steps"]) == 4 * 75 and int(m_plain["num_steps"]) == 4 * 2
    assert m["epoch_losses"].shape == (2,) and np.all(np.isfinite(m["epoch_losses"]))
    assert float(m["train_mse"]) < 0.5 * float(m_plain["train_mse"])
    # Once the data is large, the epoch count rules (same compiled function: no retrace).
    big = make_buffer(make_data(6400, seed=4), capacity=8000)  # 200 minibatches per epoch
    _, m_big = ens.train(state, big, jax.random.key(2))
    assert int(m_big["num_steps"]) == 2 * 200
    assert ens.train._cache_size() == 1
    with pytest.raises(ValueError, match="min_steps"):
        EnsembleConfig(min_steps=-1)


def test_nan_in_data_is_reported(fitted):
    ens, buf, state, metrics = fitted
    assert not bool(metrics["nan"]) and int(metrics["nonfinite_rows"]) == 0
    data = make_data(1000, seed=0)
    data["next_obs"][17, 0] = np.nan
    _, bad = ens.train(state, make_buffer(data), jax.random.key(0))
    assert bool(bad["nan"])
    assert int(bad["nonfinite_rows"]) == 1
    # NaN in rows past buffer.size is ignored
    buf2 = buf.replace(data={**buf.data, "obs": buf.data["obs"].at[1500].set(jnp.nan)})
    _, ok = ens.train(state, buf2, jax.random.key(0))
    assert not bool(ok["nan"]) and int(ok["nonfinite_rows"]) == 0


def test_bad_config_raises():
    with pytest.raises(ValueError, match="weight_decays needs one value per layer"):
        EnsembleConfig(hidden_sizes=(200, 200, 200), weight_decays=(1e-4, 2.5e-4))
    with pytest.raises(ValueError, match="precision"):
        EnsembleConfig(precision="float16")
    with pytest.raises(ValueError, match="holdout_fraction"):
        EnsembleConfig(holdout_fraction=1.0)
    with pytest.raises(ValueError, match="num_members"):
        EnsembleConfig(num_members=0)
    with pytest.raises(ValueError, match="1-D"):
        make_ensemble(SMALL, 2, 1, preprocess=lambda o: jnp.outer(o, o))
    # PETS Pusher / Cartpole layouts validate
    EnsembleConfig(hidden_sizes=(200,) * 3, weight_decays=(2.5e-4, 5e-4, 5e-4, 7.5e-4))
    EnsembleConfig(hidden_sizes=(500,) * 3, weight_decays=(1e-4, 2.5e-4, 2.5e-4, 5e-4))


def test_training_does_not_depend_on_the_buffer_capacity():
    """The holdout split, bootstrap and epoch shuffles are drawn per row, so the same rows
    train the same ensemble in a buffer of any capacity (a run extended to more iterations
    continues as if it had been sized for them)."""
    from fitjax.supervisor.ensemble_training import _masked_permutation

    key = jax.random.key(4)
    valid = jnp.broadcast_to(jnp.arange(300) < 120, (3, 300))
    perm_short = _masked_permutation(key, valid[:, :150])
    perm_long = _masked_permutation(key, valid)
    np.testing.assert_array_equal(perm_short[:, :120], perm_long[:, :120])
    assert sorted(np.asarray(perm_long[0, :120]).tolist()) == list(range(120))

    cfg = dataclasses.replace(SMALL, epochs=3, min_steps=40, holdout_fraction=0.2)
    ens = make_ensemble(cfg, 1, 1)
    data = make_data(300, seed=5)
    state0 = ens.init(jax.random.key(0))
    results = [ens.train(state0, make_buffer(data, capacity=cap), jax.random.key(9)) for cap in (300, 330, 1000)]
    (s_ref, m_ref), others = results[0], results[1:]
    for s, m in others:
        for a, b in zip(jax.tree.leaves(s_ref.params), jax.tree.leaves(s.params)):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
        for k in ("loss", "epoch_losses", "train_mse", "val_mse"):
            np.testing.assert_allclose(m_ref[k], m[k], rtol=1e-5, atol=1e-6, err_msg=k)
        for k in ("num_train", "num_holdout", "num_steps"):
            assert int(m_ref[k]) == int(m[k]), k
