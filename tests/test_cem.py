"""CEM: minimises known quadratics, respects the bounds, stops early, survives NaN costs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax.supervisor.cem import (
    NAN_COST,
    CEMConfig,
    cem_minimize,
    constrained_variance,
    sample_sequences,
)

H, A = 4, 2
LOW = -jnp.ones((A,), jnp.float32)
HIGH = jnp.ones((A,), jnp.float32)
MEAN0 = jnp.zeros((H, A), jnp.float32)
VAR0 = jnp.full((H, A), 0.25, jnp.float32)  # (ub - lb)^2 / 16, as the planner starts


def quadratic(target):
    def cost(samples, key):
        del key
        return jnp.sum(jnp.square(samples - target), axis=(1, 2))

    return cost


def solve(cost_fn, config, key=0, mean=MEAN0, var=VAR0):
    run = jax.jit(lambda k: cem_minimize(cost_fn, mean, var, LOW, HIGH, k, config))
    return run(jax.random.key(key))


def test_finds_quadratic_minimiser_inside_bounds():
    target = jnp.asarray(np.random.default_rng(0).uniform(-0.6, 0.6, (H, A)), jnp.float32)
    config = CEMConfig(population=400, elites=40, iterations=40, epsilon=1e-9)
    mean, info = solve(quadratic(target), config)
    np.testing.assert_allclose(mean, target, atol=1e-4)
    assert 1 <= int(info.iterations) <= 40  # may stop early once the variance is < 1e-9
    assert float(info.best_cost) < 1e-3
    assert info.variance.shape == (H, A)


def test_target_outside_bounds_converges_to_the_bound():
    # PETS's variance clip shrinks sigma as the mean nears a bound, so the bound is approached
    # geometrically and some coordinates freeze a little short of it: "near", not "at".
    target = jnp.full((H, A), 3.0).at[:, 1].set(-5.0)
    config = CEMConfig(population=400, elites=40, iterations=40, epsilon=1e-9)
    mean, _ = solve(quadratic(target), config)
    assert bool(jnp.all(mean <= HIGH) & jnp.all(mean >= LOW))
    gap = jnp.abs(mean - jnp.clip(target, LOW, HIGH))
    assert float(jnp.max(gap)) < 0.2 and float(jnp.mean(gap)) < 0.05, gap


def test_samples_never_leave_the_bounds():
    # Means on, near and far inside the bounds, with a variance far larger than the box.
    mean = jnp.asarray([[-1.0, 1.0], [-0.999, 0.9999], [0.5, -0.7], [0.0, 0.0]], jnp.float32)
    var = jnp.full((H, A), 100.0)
    samples = sample_sequences(jax.random.key(1), mean, var, LOW, HIGH, 10_000)
    assert bool(jnp.all(samples >= LOW) & jnp.all(samples <= HIGH))
    # 2 sigma reaches the nearer bound exactly.
    std = jnp.sqrt(constrained_variance(mean, var, LOW, HIGH))
    np.testing.assert_allclose(2 * std[2], [0.5, 0.3], rtol=1e-6)

    # And inside a full CEM solve pulled toward a far-away target.
    seen = []
    target = jnp.full((H, A), 10.0)

    def recording_cost(samples, key):
        jax.debug.callback(lambda s: seen.append(np.asarray(s)), samples)
        return quadratic(target)(samples, key)

    mean, info = cem_minimize(
        recording_cost,
        MEAN0,
        VAR0,
        LOW,
        HIGH,
        jax.random.key(2),
        CEMConfig(population=64, elites=8, iterations=10, epsilon=0.0),
    )
    jax.block_until_ready(mean)
    assert len(seen) == int(info.iterations) == 10
    allsamples = np.stack(seen)
    assert allsamples.min() >= -1.0 and allsamples.max() <= 1.0


def test_early_stop_when_variance_collapses():
    target = jnp.full((H, A), 0.2)
    # The variance of the elites shrinks geometrically; a loose epsilon stops long before 100.
    config = CEMConfig(population=100, elites=10, iterations=100, epsilon=1e-3)
    mean, info = solve(quadratic(target), config)
    assert 1 <= int(info.iterations) < 100
    assert float(jnp.max(info.variance)) < 1e-3
    np.testing.assert_allclose(mean, target, atol=0.05)
    # An epsilon above the initial variance runs no iteration and returns the initial mean.
    mean, info = solve(quadratic(target), CEMConfig(population=16, elites=4, epsilon=0.3))
    assert int(info.iterations) == 0
    np.testing.assert_array_equal(mean, MEAN0)


def test_nan_costs_are_treated_as_expensive():
    target = jnp.full((H, A), 0.5)

    def cost(samples, key):
        c = quadratic(target)(samples, key)
        return jnp.where(samples[:, 0, 0] > 0.0, jnp.nan, c)  # the minimiser is in the NaN region

    config = CEMConfig(population=200, elites=20, iterations=30, epsilon=1e-9)
    mean, info = solve(cost, config)
    assert np.isfinite(float(info.best_cost)) and bool(jnp.all(jnp.isfinite(mean)))
    assert float(mean[0, 0]) <= 0.0
    np.testing.assert_allclose(mean[1:], target[1:], atol=0.02)

    mean, info = solve(lambda s, k: jnp.full(s.shape[:1], jnp.nan), config)
    assert float(info.best_cost) == NAN_COST and bool(jnp.all(jnp.isfinite(mean)))


def test_config_validation():
    with pytest.raises(ValueError, match="elites"):
        CEMConfig(population=10, elites=11)
    with pytest.raises(ValueError, match="elites"):
        CEMConfig(elites=0)
    with pytest.raises(ValueError, match="population"):
        CEMConfig(population=0)
    with pytest.raises(ValueError, match="iterations"):
        CEMConfig(iterations=0)
    with pytest.raises(ValueError, match="alpha"):
        CEMConfig(alpha=1.0)
    with pytest.raises(ValueError, match="epsilon"):
        CEMConfig(epsilon=-1.0)
