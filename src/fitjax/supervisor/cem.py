"""The cross-entropy method (CEM) of the original PETS code, over action sequences.

``cem_minimize`` is generic over a cost of a batch of sequences. Each iteration samples
``population`` sequences from a normal truncated at +-2 sigma around the mean, with the
variance clipped so that every sample stays inside the action bounds, keeps the ``elites``
cheapest ones (NaN cost -> 1e6), and moves mean and variance toward the elites' statistics
with momentum ``alpha``. It stops after ``iterations`` or as soon as the largest variance
drops below ``epsilon`` (checked before every iteration, as PETS does), and returns the mean.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from fitjax.core import threefry

# cost_fn(samples[N, H, A], key) -> costs[N]
CostFn = Callable[[jax.Array, jax.Array], jax.Array]

NAN_COST = 1e6


@dataclasses.dataclass(frozen=True)
class CEMConfig:
    """Static CEM settings (PETS defaults for Reacher)."""

    population: int = 400
    elites: int = 40
    iterations: int = 5
    alpha: float = 0.1  # momentum: new = alpha * old + (1 - alpha) * elite statistic
    epsilon: float = 1e-3  # stop early when the largest variance is below this

    def __post_init__(self):
        if self.population < 1:
            raise ValueError(f"CEM population must be >= 1, got {self.population}")
        if not 1 <= self.elites <= self.population:
            raise ValueError(f"CEM elites must be in [1, population={self.population}], got {self.elites}")
        if self.iterations < 1:
            raise ValueError(f"CEM iterations must be >= 1, got {self.iterations}")
        if not 0.0 <= self.alpha < 1.0:
            raise ValueError(f"CEM alpha must be in [0, 1), got {self.alpha}")
        if self.epsilon < 0.0:
            raise ValueError(f"CEM epsilon must be >= 0, got {self.epsilon}")


@struct.dataclass
class CEMInfo:
    """Diagnostics of one CEM solve."""

    iterations: jax.Array  # int32, iterations actually run (< config.iterations on early stop)
    best_cost: jax.Array  # lowest (NaN-replaced) sample cost seen over all iterations
    variance: jax.Array  # [H, A] final variance


def constrained_variance(mean, var, low, high):
    """PETS's variance clip: 2 sigma around ``mean`` never crosses the bounds."""
    half_to_low = jnp.square((mean - low) / 2)
    half_to_high = jnp.square((high - mean) / 2)
    return jnp.minimum(jnp.minimum(half_to_low, half_to_high), var)


def sample_sequences(key, mean, var, low, high, population: int):
    """``population`` samples ``mean + sqrt(var') * truncnorm(-2, 2)`` inside the bounds."""
    std = jnp.sqrt(constrained_variance(mean, var, low, high))
    noise = threefry.truncated_normal(key, -2.0, 2.0, (population, *mean.shape))  # = jax.random's
    # Mathematically inside the bounds already; the clip only absorbs float rounding.
    return jnp.clip(mean + std * noise, low, high)


def cem_minimize(
    cost_fn: CostFn,
    init_mean: jax.Array,
    init_var: jax.Array,
    low: jax.Array,
    high: jax.Array,
    key: jax.Array,
    config: CEMConfig,
) -> tuple[jax.Array, CEMInfo]:
    """Minimise ``cost_fn`` over ``[H, A]`` sequences in ``[low, high]``; returns (mean, info)."""
    init_mean = jnp.asarray(init_mean, jnp.float32)
    init_var = jnp.broadcast_to(jnp.asarray(init_var, jnp.float32), init_mean.shape)
    low = jnp.asarray(low, jnp.float32)
    high = jnp.asarray(high, jnp.float32)

    def cond(carry):
        _, var, t, _, _ = carry
        return (t < config.iterations) & (jnp.max(var) > config.epsilon)

    def body(carry):
        mean, var, t, best, key = carry
        key, sample_key, cost_key = jax.random.split(key, 3)
        samples = sample_sequences(sample_key, mean, var, low, high, config.population)
        costs = jnp.asarray(cost_fn(samples, cost_key), jnp.float32).reshape(config.population)
        costs = jnp.where(jnp.isnan(costs), NAN_COST, costs)
        neg_elite_costs, idx = jax.lax.top_k(-costs, config.elites)
        elites = samples[idx]
        new_mean = config.alpha * mean + (1 - config.alpha) * jnp.mean(elites, axis=0)
        new_var = config.alpha * var + (1 - config.alpha) * jnp.var(elites, axis=0)
        best = jnp.minimum(best, -neg_elite_costs[0])
        return new_mean, new_var, t + 1, best, key

    init = (init_mean, init_var, jnp.zeros((), jnp.int32), jnp.full((), jnp.inf, jnp.float32), key)
    mean, var, t, best, _ = jax.lax.while_loop(cond, body, init)
    return mean, CEMInfo(iterations=t, best_cost=best, variance=var)
