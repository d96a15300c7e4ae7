"""FIT's model-free learners, fitted on the aggregated DAgger dataset (paper, Algorithm 1).

A learner is fitted on a fixed-capacity :class:`fitjax.core.buffer.Buffer` with fields
``"obs"`` ``[cap, O]`` and ``"label"`` ``[cap, A]``; only rows ``[0, size)`` count
(``buffer.mask()``), so nothing recompiles as the aggregate grows.

* ``linear``: ``a = W s + b`` by ridge regression in closed form, sklearn ``Ridge``
  semantics (the intercept is not penalised), as in the paper's linear learner (α = 1).
* ``mlp``: ReLU MLP (2 x 20 by default) trained with Adam on shuffled minibatches of the
  valid rows; inputs are standardised with statistics stored in the params.

``act`` clips to the action bounds and is a rollout policy ``(params, obs[O], key)``;
``apply`` is the raw, differentiable output (used by :mod:`fitjax.analysis.regret`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from fitjax.core.buffer import Buffer, per_row_uniform
from fitjax.core.one_at_a_time import one_at_a_time
from fitjax.core.stats import masked_mean, masked_mean_std

KINDS = ("linear", "mlp")


# --------------------------------------------------------------------------------------
# The weighted ridge solve (also used by fitjax.analysis.regret)
# --------------------------------------------------------------------------------------


def weighted_ridge(x: jax.Array, y: jax.Array, weights: jax.Array, alpha: float):
    """``argmin_{W,b} Σ_n w_n ||W x_n + b − y_n||² + α ||W||_F²`` in closed form.

    sklearn ``Ridge`` semantics: centre X, Y with the weighted means (so the intercept is
    not penalised), Cholesky-solve ``(Xcᵀ diag(w) Xc + α I) Wᵀ = Xcᵀ diag(w) Yc`` and set
    ``b = ȳ − W x̄``. A jitter at float32 rounding level keeps α = 0 finite; with zero total
    weight the result is the zero policy. Returns ``W [A, O]``, ``b [A]``.
    """
    weights = weights.astype(jnp.float32)
    keep = weights[:, None] > 0
    x_mean, y_mean = masked_mean(x, weights), masked_mean(y, weights)
    xc = jnp.where(keep, x - x_mean, 0.0).astype(jnp.float32)  # rows with w = 0 vanish
    yc = jnp.where(keep, y - y_mean, 0.0).astype(jnp.float32)
    wxc = xc * weights[:, None]  # diag(w) Xc
    gram = xc.T @ wxc
    d = gram.shape[0]
    jitter = jnp.finfo(jnp.float32).eps * jnp.maximum(jnp.trace(gram) / d, 1.0)
    chol = jax.scipy.linalg.cho_factor(gram + (alpha + jitter) * jnp.eye(d, dtype=jnp.float32))
    w_t = jax.scipy.linalg.cho_solve(chol, wxc.T @ yc)
    b = y_mean - x_mean @ w_t
    has_data = jnp.sum(weights) > 0
    return jnp.where(has_data, w_t.T, 0.0), jnp.where(has_data, b, 0.0)


def linear_apply(params: dict, obs: jax.Array) -> jax.Array:
    """Linear policy ``a = W s + b`` on ``obs [..., O]`` (``params = {"W": [A, O], "b": [A]}``).

    Contracts ``W``'s input axis in place (no transpose): XLA then computes a lone seed's
    actions and a vmapped seed's with the same arithmetic (fitjax.core.one_at_a_time)."""
    w = params["W"]
    dims = (((obs.ndim - 1,), (1,)), ((), ()))
    return jax.lax.dot_general(obs, w, dims, precision=jax.lax.Precision.HIGHEST) + params["b"]


# --------------------------------------------------------------------------------------
# Config, state, learner
# --------------------------------------------------------------------------------------


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"unknown learner kind {kind!r}; expected one of {KINDS}")


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """Static learner settings (hashable, so a learner can be closed over by jit)."""

    kind: str = "linear"  # "linear" | "mlp"
    ridge_alpha: float = 1.0  # linear: ridge strength α (paper: α = 1)
    hidden_sizes: tuple[int, ...] = (20, 20)  # mlp: hidden ReLU layers
    learning_rate: float = 1e-3  # mlp: Adam step size
    epochs: int = 50  # mlp: passes over the valid rows per fit
    batch_size: int = 64  # mlp: minibatch rows
    reinitialize: bool = False  # mlp: refit from scratch each fit (True) or warm start

    def __post_init__(self):
        _check_kind(self.kind)
        if self.ridge_alpha < 0:
            raise ValueError(f"ridge_alpha must be >= 0, got {self.ridge_alpha}")
        if self.epochs < 0 or self.batch_size < 1 or self.learning_rate <= 0:
            raise ValueError(
                "need epochs >= 0, batch_size >= 1 and learning_rate > 0, got "
                f"{self.epochs}, {self.batch_size}, {self.learning_rate}"
            )
        if not self.hidden_sizes or any(int(h) < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive ints, got {self.hidden_sizes}")


@struct.dataclass
class LearnerState:
    """``params`` feed ``act``/``apply``; ``opt_state`` is Adam's (``None`` for linear)."""

    params: Any
    opt_state: Any
    num_fits: jax.Array  # int32 scalar: how many times ``fit`` ran


class Learner(NamedTuple):
    init: Callable[[jax.Array], LearnerState]
    fit: Callable[[LearnerState, Buffer, jax.Array], tuple[LearnerState, dict]]
    act: Callable[[Any, jax.Array, jax.Array], jax.Array]  # clipped rollout policy
    apply: Callable[[Any, jax.Array], jax.Array]  # raw differentiable output


def _valid_data(buffer: Buffer):
    """``obs``, ``label`` with invalid rows zeroed (garbage never reaches a gradient), mask."""
    mask = buffer.mask()
    keep = mask[:, None] > 0
    obs = jnp.where(keep, buffer.data["obs"], 0.0).astype(jnp.float32)
    label = jnp.where(keep, buffer.data["label"], 0.0).astype(jnp.float32)
    return obs, label, mask


def _fit_metrics(apply, params, buffer: Buffer) -> dict:
    """Train loss ``E||π(s) − y||²`` (the paper's l) and per-element mse on the valid rows."""
    obs, label, mask = _valid_data(buffer)
    sq = jnp.sum(jnp.square(apply(params, obs) - label), -1)
    loss = masked_mean(sq, mask)
    return {
        "train_loss": loss,
        "train_mse": loss / buffer.data["label"].shape[-1],
        "num_samples": buffer.size,
    }


def _make_linear(config: LearnerConfig, obs_size: int, action_size: int):
    def init(key):
        del key
        params = {"W": jnp.zeros((action_size, obs_size), jnp.float32), "b": jnp.zeros((action_size,), jnp.float32)}
        return LearnerState(params=params, opt_state=None, num_fits=jnp.zeros((), jnp.int32))

    def fit(state, buffer, key):
        del key
        w, b = weighted_ridge(*_valid_data(buffer), config.ridge_alpha)
        params = {"W": w, "b": b}
        new = state.replace(params=params, num_fits=state.num_fits + 1)
        return new, _fit_metrics(linear_apply, params, buffer)

    return init, fit, linear_apply


def _make_mlp(config: LearnerConfig, obs_size: int, action_size: int, centre, half_range):
    sizes = (obs_size, *map(int, config.hidden_sizes), action_size)
    optimizer = optax.adam(config.learning_rate)
    init_w = jax.nn.initializers.lecun_normal()

    def init_net(key):
        # The output layer starts at zero, so the initial policy acts at the centre of the
        # action range (zero torque), like the linear learner's zero init; a random output
        # layer times the half range saturated Reacher's actions (return about -4200).
        keys = jax.random.split(key, len(sizes) - 1)
        layers = [
            {"w": init_w(k, (m, n), jnp.float32), "b": jnp.zeros((n,), jnp.float32)}
            for k, m, n in zip(keys, sizes[:-1], sizes[1:])
        ]
        layers[-1]["w"] = jnp.zeros_like(layers[-1]["w"])
        return layers

    def apply(params, obs):
        # Normaliser statistics are data, not trainable: no gradient flows into them.
        mean, std = jax.lax.stop_gradient((params["obs_mean"], params["obs_std"]))
        h = (obs - mean) / std
        *hidden, last = params["net"]
        for layer in hidden:
            h = jax.nn.relu(h @ layer["w"] + layer["b"])
        return centre + half_range * (h @ last["w"] + last["b"])

    def init(key):
        net = init_net(key)
        params = {
            "net": net,
            "obs_mean": jnp.zeros((obs_size,), jnp.float32),
            "obs_std": jnp.ones((obs_size,), jnp.float32),
        }
        return LearnerState(params=params, opt_state=optimizer.init(net), num_fits=jnp.zeros((), jnp.int32))

    def fit(state, buffer, key):
        obs, label, mask = _valid_data(buffer)
        cap = buffer.capacity
        # Neither the batch size nor the shuffles depend on the capacity (positions past the
        # end are clamped and masked), so a grown buffer trains exactly as before.
        bs = config.batch_size
        init_key, shuffle_key = jax.random.split(key)
        if config.reinitialize:
            net = init_net(init_key)
            opt_state = optimizer.init(net)
        else:
            net, opt_state = state.params["net"], state.opt_state
        obs_mean, obs_std = masked_mean_std(obs, mask)
        stats = {"obs_mean": obs_mean, "obs_std": obs_std}

        def batch_loss(net, idx, valid):
            pred = apply({"net": net, **stats}, obs[idx])
            return masked_mean(jnp.sum(jnp.square(pred - label[idx]), -1), valid)

        grad_fn = jax.grad(batch_loss)
        num_batches = (buffer.size + bs - 1) // bs  # traced trip count: no recompiles

        def epoch(e, carry):
            # Valid rows in random order first, invalid rows (keyed +inf) last; row r's sort
            # key depends on (shuffle_key, e, r) only and the sort is stable.
            u = per_row_uniform(jax.random.fold_in(shuffle_key, e), cap)
            perm = jnp.argsort(jnp.where(mask > 0, u, jnp.inf), stable=True)

            def step(j, carry):
                net, opt_state = carry
                pos = j * bs + jnp.arange(bs)
                idx = perm[jnp.minimum(pos, cap - 1)]
                valid = (pos < buffer.size).astype(jnp.float32)
                updates, opt_state = optimizer.update(grad_fn(net, idx, valid), opt_state, net)
                return optax.apply_updates(net, updates), opt_state

            return jax.lax.fori_loop(0, num_batches, step, carry)

        net, opt_state = jax.lax.fori_loop(0, config.epochs, epoch, (net, opt_state))
        params = {"net": net, **stats}
        new = LearnerState(params=params, opt_state=opt_state, num_fits=state.num_fits + 1)
        return new, _fit_metrics(apply, params, buffer)

    return init, fit, apply


def action_scaling(action_low, action_high) -> tuple[np.ndarray, np.ndarray]:
    """``(centre, half_range)`` (float32) that map the MLP's output onto the action bounds:
    the midpoint and half width where both bounds are finite (half width 1 where they are
    equal), 0 and 1 where either is infinite."""
    low = np.asarray(action_low, np.float32)
    high = np.asarray(action_high, np.float32)
    finite = np.isfinite(low) & np.isfinite(high)
    with np.errstate(invalid="ignore"):  # -inf + inf: a NaN that np.where drops
        centre = np.where(finite, (low + high) / 2, 0.0).astype(np.float32)
        half = np.where(finite & (high > low), (high - low) / 2, 1.0).astype(np.float32)
    return centre, half


def make_learner(config: LearnerConfig, obs_size: int, action_size: int, action_low, action_high) -> Learner:
    """Build the learner ``config.kind`` for ``obs [O] -> action [A]`` within the bounds."""
    _check_kind(config.kind)
    low = np.broadcast_to(np.asarray(action_low, np.float32), (action_size,))
    high = np.broadcast_to(np.asarray(action_high, np.float32), (action_size,))
    if np.any(high < low):
        raise ValueError(f"action_high must be >= action_low, got {low} and {high}")
    if config.kind == "linear":
        init, fit, apply = _make_linear(config, obs_size, action_size)
    else:
        centre, half = action_scaling(low, high)
        init, fit, apply = _make_mlp(config, obs_size, action_size, jnp.asarray(centre), jnp.asarray(half))
    fit = one_at_a_time(fit)  # vmapped seeds fit exactly as lone ones (fitjax.core.one_at_a_time)
    low_j, high_j = jnp.asarray(low), jnp.asarray(high)

    def act(params, obs, key):
        del key
        return jnp.clip(apply(params, obs), low_j, high_j)

    return Learner(init=init, fit=fit, act=act, apply=apply)
