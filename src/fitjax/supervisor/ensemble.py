"""PETS probabilistic-ensemble (PE) dynamics model, as compiled JAX.

``E`` fully connected swish networks, stacked on a leading member axis and applied with
batched ``einsum``, each predicting the mean and log-variance of the next-state *delta*
(``next_obs - obs``) from standardised ``concat(preprocess(obs), action)``.  Log-variances
are soft-bounded by learned per-dimension ``max``/``min`` exactly as PETS does.  Training
follows PETS's ``BNN.train``: standardisation refitted on the training rows before every
call, one bootstrap resample per member drawn per call and reshuffled each epoch,
minibatches of ``batch_size`` (final partial batch masked), Adam on the summed member losses
plus per-layer L2 decay and the bound penalty.  The data live in a fixed-capacity
:class:`fitjax.core.buffer.Buffer` and the minibatch loop has a traced trip count, so nothing
recompiles as the buffer fills.  Every random draw over the rows (holdout split, bootstrap,
epoch shuffles) is made per row (``fold_in(key, row)``), so training on the same rows gives
the same result in a buffer of any capacity (up to float rounding in the reductions): a run
extended to more iterations (:mod:`fitjax.runs.restore`) continues as if sized for them.

For the planner, :func:`make_ensemble` returns ``dynamics_model(state) -> DynamicsModel``
whose ``predict`` implements TS-inf: particle ``p`` is bound to member ``p % E``; there the
members are evaluated one after the other (2-D matmuls, each member's weights sliced out once),
which keeps a member's activations in cache between its layers on CPU.

Deviations from PETS, all small: the learned log-variance bounds are shared by the members
(as in PETS, shape ``[O]``) rather than stacked per member; the standardisation floor is
relative (``std < 1e-6 (1 + |mean|)`` -> 1) instead of PETS's absolute ``1e-12``, because a
constant float32 feature has a rounding-noise std of ~1e-7 that would otherwise be blown up.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from fitjax.core import threefry
from fitjax.core.buffer import Buffer, per_row_randint, per_row_uniform
from fitjax.core.stats import masked_mean_std

__all__ = [
    "DynamicsModel",
    "draw_noise",
    "Ensemble",
    "EnsembleConfig",
    "EnsembleState",
    "make_ensemble",
    "masked_standardization",
    "soft_bound_logvar",
    "soft_bound_variance",
    "swish",
]


@struct.dataclass
class DynamicsModel:
    """A model for the planner: ``predict(params, obs[P,O], act[P,A], noise) -> next_obs[P,O]``
    for ``P`` particles of one candidate sequence at one time step.

    ``noise`` is one step's randomness, ``draw(key, P)``. The planner draws the noise of a whole
    horizon before propagating it, so that the random-number generation runs once per step in
    one batch instead of inside every fused step of the rollout. Without ``draw`` the noise *is*
    the step's PRNG key: any ``predict(params, obs, act, key)`` plugs in. ``predict`` and ``draw``
    are static (hashed by identity), so build them once and reuse them to avoid recompiling."""

    predict: Callable = struct.field(pytree_node=False)
    params: Any
    draw: Callable | None = struct.field(pytree_node=False, default=None)

    def sample(self, obs: jax.Array, act: jax.Array, key: jax.Array) -> jax.Array:
        """One step of the model with fresh randomness from ``key``: next_obs[P,O]."""
        return self.predict(self.params, obs, act, draw_noise(self, key, obs.shape[0]))


def draw_noise(model, key: jax.Array, num_particles: int):
    """One step's noise for ``num_particles`` particles of ``model`` (the key if it has no ``draw``)."""
    draw = getattr(model, "draw", None)
    return key if draw is None else draw(key, num_particles)


_PRECISIONS = ("float32", "bfloat16")


@dataclasses.dataclass(frozen=True)
class EnsembleConfig:
    """Static settings of the PE model (defaults: PETS Reacher)."""

    num_members: int = 5
    hidden_sizes: tuple[int, ...] = (200, 200, 200, 200)
    # One per layer, input -> output: len(hidden_sizes) + 1 values.
    weight_decays: tuple[float, ...] = (2.5e-4, 5e-4, 5e-4, 5e-4, 7.5e-4)
    learning_rate: float = 7.5e-4
    epochs: int = 5
    batch_size: int = 32
    # At least this many minibatch steps per training call (more epochs while the dataset is
    # small). 0 = PETS's fixed epoch count; see the cpu preset for why it helps early on.
    min_steps: int = 0
    holdout_fraction: float = 0.0
    # "float32": exact float32 matmuls (Precision.HIGHEST, so GPUs do not silently use TF32);
    # "bfloat16": bf16 matmul inputs with float32 accumulation. Params stay float32 either way.
    precision: str = "float32"
    max_logvar_init: float = 0.5
    min_logvar_init: float = -10.0
    logvar_bound_penalty: float = 0.01

    def __post_init__(self):
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in self.hidden_sizes))
        object.__setattr__(self, "weight_decays", tuple(float(d) for d in self.weight_decays))
        if self.num_members < 1:
            raise ValueError(f"num_members must be >= 1, got {self.num_members}")
        if any(h < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive, got {self.hidden_sizes}")
        if len(self.weight_decays) != len(self.hidden_sizes) + 1:
            raise ValueError(
                f"weight_decays needs one value per layer (len(hidden_sizes) + 1 = "
                f"{len(self.hidden_sizes) + 1}), got {len(self.weight_decays)}: "
                f"{self.weight_decays}"
            )
        if any(d < 0 for d in self.weight_decays):
            raise ValueError(f"weight_decays must be >= 0, got {self.weight_decays}")
        if self.epochs < 0:
            raise ValueError(f"epochs must be >= 0, got {self.epochs}")
        if self.min_steps < 0:
            raise ValueError(f"min_steps must be >= 0, got {self.min_steps}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if not 0.0 <= self.holdout_fraction < 1.0:
            raise ValueError(f"holdout_fraction must be in [0, 1), got {self.holdout_fraction}")
        if self.precision not in _PRECISIONS:
            raise ValueError(f"precision must be one of {_PRECISIONS}, got {self.precision!r}")
        if not self.min_logvar_init < self.max_logvar_init:
            raise ValueError("min_logvar_init must be < max_logvar_init")
        if self.learning_rate <= 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate}")


@struct.dataclass
class EnsembleState:
    """Everything that changes: network params, Adam state, input standardisation.

    ``params = {"layers": ({"w": [E, in, out], "b": [E, out]}, ...),
    "max_logvar": [O], "min_logvar": [O]}`` (bounds shared by the members, as in PETS).
    """

    params: Any
    opt_state: Any
    input_mean: jax.Array  # [D], D = preprocessed-obs features + action size
    input_std: jax.Array  # [D]
    train_calls: jax.Array  # int32 scalar


class Ensemble(NamedTuple):
    """Functions returned by :func:`make_ensemble` (``init``/``train``/``moments`` jitted)."""

    init: Callable[[jax.Array], EnsembleState]
    train: Callable[[EnsembleState, Buffer, jax.Array], tuple[EnsembleState, dict]]
    moments: Callable[..., tuple[jax.Array, jax.Array]]
    dynamics_model: Callable[..., DynamicsModel]
    config: EnsembleConfig
    obs_size: int
    action_size: int
    input_size: int


# ----------------------------------------------------------------------------- helpers


def soft_bound_logvar(raw: jax.Array, max_logvar: jax.Array, min_logvar: jax.Array) -> jax.Array:
    """PETS soft bounds: ``max - softplus(max - raw)`` then ``min + softplus(. - min)``.
    The result lies in ``(min, max + softplus(min - max))``."""
    logvar = max_logvar - jax.nn.softplus(max_logvar - raw)
    return min_logvar + jax.nn.softplus(logvar - min_logvar)


def swish(x: jax.Array) -> jax.Array:
    """``x * sigmoid(x)``, written as ``x * (1 + tanh(x / 2)) / 2`` (within 2e-6 of it in
    float32): XLA:CPU evaluates this form faster than ``1 / (1 + exp(-x))``, which made the
    network's hidden layers ~7% faster on the 2-core AVX-512 CPU this project targets."""
    return x * (0.5 + 0.5 * jnp.tanh(0.5 * x))


def soft_bound_variance(raw: jax.Array, max_logvar: jax.Array, min_logvar: jax.Array) -> jax.Array:
    """``exp(soft_bound_logvar(raw, max, min))`` in closed form: ``e^min + e^max * sigmoid(raw - max)``.

    Follows from ``exp(softplus(y)) = 1 + e^y`` applied to both bounds; one transcendental per
    element instead of five, which matters where the planner evaluates it for every particle."""
    return jnp.exp(min_logvar) + jnp.exp(max_logvar) * jax.nn.sigmoid(raw - max_logvar)


def masked_standardization(x: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Two-pass float32 mean/std of the rows of ``x[N, D]`` where ``mask[N]`` is true
    (population std, like ``np.std``); constant columns centre to exactly 0 and get std 1,
    as does an empty mask (:func:`fitjax.core.stats.masked_mean_std`)."""
    return masked_mean_std(x, mask.astype(jnp.float32))


def _masked_permutation(key: jax.Array, valid: jax.Array) -> jax.Array:
    """Indices ``[..., N]``: a random order of the ``valid`` positions first, then the rest.

    Position ``n``'s sort key depends on ``(key, n)`` only (:func:`fitjax.core.buffer.per_row_uniform`)
    and the sort is stable, so the order of the valid positions does not depend on ``N``: a
    buffer grown to a larger capacity shuffles its rows exactly as before."""
    n = valid.shape[-1]
    u = jnp.moveaxis(per_row_uniform(key, n, valid.shape[:-1]), 0, -1)
    return jnp.argsort(jnp.where(valid, u, 2.0), axis=-1, stable=True)


# ----------------------------------------------------------------------------- factory


def make_ensemble(
    config: EnsembleConfig,
    obs_size: int,
    action_size: int,
    preprocess: Callable[[jax.Array], jax.Array] | None = None,
) -> Ensemble:
    """Build the PE model's pure functions for observations ``[obs_size]`` and actions
    ``[action_size]``. ``preprocess(obs[O]) -> features[F]`` is the env's model-input hook
    (identity if None). Returns :class:`Ensemble`."""
    if not isinstance(config, EnsembleConfig):
        raise TypeError(f"config must be an EnsembleConfig, got {type(config).__name__}")
    if obs_size < 1 or action_size < 0:
        raise ValueError(f"bad sizes: obs_size={obs_size}, action_size={action_size}")
    preprocess = preprocess if preprocess is not None else (lambda o: o)
    feat = jax.eval_shape(preprocess, jax.ShapeDtypeStruct((obs_size,), jnp.float32))
    if len(feat.shape) != 1:
        raise ValueError(f"preprocess must map obs[{obs_size}] to a 1-D array, got {feat.shape}")
    num_e = config.num_members
    obs_dim = obs_size
    in_dim = int(feat.shape[0]) + action_size
    sizes = (in_dim, *config.hidden_sizes, 2 * obs_dim)
    bs = config.batch_size
    bf16 = config.precision == "bfloat16"
    mm_precision = None if bf16 else jax.lax.Precision.HIGHEST
    optimizer = optax.adam(config.learning_rate)

    # ------------------------------------------------------------------ network

    def features(obs, act):
        """concat(preprocess(obs), act) for any leading batch shape."""
        lead = obs.shape[:-1]
        f = jax.vmap(preprocess)(obs.reshape(-1, obs_dim).astype(jnp.float32))
        f = f.reshape(*lead, -1)
        return jnp.concatenate([f, act.astype(jnp.float32)], axis=-1)

    def dense(x, w):
        """x [E, B, i] (or [B, i], shared by all members), w [E, i, o] -> [E, B, o] float32;
        one member's x [B, i], w [i, o] -> [B, o]."""
        spec = "bi,io->bo" if w.ndim == 2 else "ebi,eio->ebo" if x.ndim == 3 else "bi,eio->ebo"
        if bf16:
            x, w = x.astype(jnp.bfloat16), w.astype(jnp.bfloat16)
        return jnp.einsum(spec, x, w, precision=mm_precision, preferred_element_type=jnp.float32)

    def forward(net, x, bounded=True, layers=None):
        """Standardised inputs -> (delta mean [E,B,O], bounded logvar [E,B,O]); with
        ``bounded=False`` the raw, unbounded log-variance output instead. With ``layers``, one
        member's layers (w [i,o], b [o]) on its inputs x [B, i] -> [B, O]."""
        h = x
        member = layers is not None
        layers = layers if member else net["layers"]
        for i, layer in enumerate(layers):
            h = dense(h, layer["w"]) + (layer["b"] if member else layer["b"][:, None, :])
            if i < len(layers) - 1:
                h = swish(h)
        mean, raw = h[..., :obs_dim], h[..., obs_dim:]
        return mean, soft_bound_logvar(raw, net["max_logvar"], net["min_logvar"]) if bounded else raw

    def model_moments(mparams, obs, act, member_by_member=False):
        """obs [E,N,O] (member e sees row block e) or [N,O] (shared) -> next-obs mean, var.

        ``member_by_member`` (obs [E,N,O], params from :func:`planner_params`): the members'
        forward passes one after the other instead of as batched matmuls, so that a member's
        activations stay in cache from one layer to the next; the planner's TS-inf steps ran
        10-15% faster this way on CPU."""
        x = (features(obs, act) - mparams["input_mean"]) / mparams["input_std"]
        net = mparams["net"]
        if member_by_member:
            outs = [forward(net, x[e], bounded=False, layers=mparams["member_layers"][e])
                    for e in range(num_e)]
            mean, raw = jnp.stack([m for m, _ in outs]), jnp.stack([r for _, r in outs])
        else:
            mean, raw = forward(net, x, bounded=False)
        return obs.astype(jnp.float32) + mean, soft_bound_variance(raw, net["max_logvar"], net["min_logvar"])

    # ------------------------------------------------------------------ init

    def init(key: jax.Array) -> EnsembleState:
        """Fresh ensemble: PETS init (truncated normal, std 1/(2 sqrt(fan_in)), zero bias)."""
        layers = []
        for k, (i, o) in zip(jax.random.split(key, len(sizes) - 1), zip(sizes[:-1], sizes[1:])):
            w = jax.random.truncated_normal(k, -2.0, 2.0, (num_e, i, o), jnp.float32)
            layers.append({"w": w / (2.0 * math.sqrt(i)), "b": jnp.zeros((num_e, o), jnp.float32)})
        params = {
            "layers": tuple(layers),
            "max_logvar": jnp.full((obs_dim,), config.max_logvar_init, jnp.float32),
            "min_logvar": jnp.full((obs_dim,), config.min_logvar_init, jnp.float32),
        }
        return EnsembleState(
            params=params,
            opt_state=optimizer.init(params),
            input_mean=jnp.zeros((in_dim,), jnp.float32),
            input_std=jnp.ones((in_dim,), jnp.float32),
            train_calls=jnp.zeros((), jnp.int32),
        )

    # ------------------------------------------------------------------ training

    def loss_fn(net, x, y, m):
        """Summed PETS member losses on a minibatch x [E,B,D], y [E,B,O], row mask m [B]."""
        mean, logvar = forward(net, x)
        per_row = jnp.mean(jnp.square(mean - y) * jnp.exp(-logvar) + logvar, axis=-1)  # [E,B]
        per_row = jnp.where(m[None, :], per_row, 0.0)
        member = jnp.sum(per_row, axis=-1) / jnp.maximum(jnp.sum(m.astype(jnp.float32)), 1.0)
        decay = sum(
            d * 0.5 * jnp.sum(jnp.square(layer["w"]))
            for d, layer in zip(config.weight_decays, net["layers"])
        )
        penalty = config.logvar_bound_penalty * (
            jnp.sum(net["max_logvar"]) - jnp.sum(net["min_logvar"])
        )
        return jnp.sum(member) + decay + penalty

    def masked_mse(net, x, y, mask):
        """Mean over members of the masked MSE of the mean prediction on x [N,D]."""
        mean, _ = forward(net, x)
        se = jnp.where(mask[None, :, None], jnp.square(mean - y[None]), 0.0)
        count = jnp.maximum(jnp.sum(mask.astype(jnp.float32)), 1.0)
        return jnp.mean(jnp.sum(se, axis=(1,)) / count)  # mean over members and dims

    def train(state: EnsembleState, buffer: Buffer, key: jax.Array):
        """Refit standardisation and train on all valid buffer rows: ``epochs`` epochs, or more
        while the data is small so that at least ``min_steps`` minibatch steps are taken."""
        obs = buffer.data["obs"]
        cap = obs.shape[0]
        n = jnp.clip(buffer.size, 0, cap).astype(jnp.int32)
        valid = jnp.arange(cap) < n
        inputs = features(obs, buffer.data["action"])
        targets = (buffer.data["next_obs"] - obs).astype(jnp.float32)
        # Invalid rows may hold anything; zero them so they cannot leak NaN into gradients.
        inputs = jnp.where(valid[:, None], inputs, 0.0)
        targets = jnp.where(valid[:, None], targets, 0.0)
        k_split, k_boot, k_epochs = jax.random.split(key, 3)

        # Train / holdout split (PETS: a random permutation, the first num_holdout held out).
        if config.holdout_fraction > 0:
            order = _masked_permutation(k_split, valid)
            n_hold = jnp.floor(n.astype(jnp.float32) * config.holdout_fraction).astype(jnp.int32)
        else:
            order = jnp.arange(cap)
            n_hold = jnp.zeros((), jnp.int32)
        n_train = n - n_hold
        pos = jnp.arange(cap)
        train_mask = jnp.zeros((cap,), bool).at[order].set((pos >= n_hold) & (pos < n))
        hold_mask = jnp.zeros((cap,), bool).at[order].set(pos < n_hold)

        mu, sigma = masked_standardization(inputs, train_mask)
        x_all = jnp.where(valid[:, None], (inputs - mu) / sigma, 0.0)

        # One bootstrap resample per member (columns [0, n_train) used), shuffled each epoch.
        # Column c's draws depend on (k_boot, c) only: the same for every buffer capacity.
        boot = n_hold + per_row_randint(k_boot, cap, (num_e,), 0, jnp.maximum(n_train, 1)).T
        rows = order[boot]  # [E, cap] row indices into the buffer
        cap_pad = -(-cap // bs) * bs
        num_batches = (n_train + bs - 1) // bs
        col_valid = jnp.broadcast_to(jnp.arange(cap) < n_train, (num_e, cap))
        num_epochs = jnp.maximum(
            config.epochs, -(-config.min_steps // jnp.maximum(num_batches, 1))
        ).astype(jnp.int32)
        # The reported losses are those of the last ``epochs`` epochs.
        first_logged = num_epochs - config.epochs

        def epoch(e, carry):
            net, opt_state, losses = carry
            perm = _masked_permutation(jax.random.fold_in(k_epochs, e), col_valid)
            idx = jnp.take_along_axis(rows, perm, axis=1)
            idx = jnp.pad(idx, ((0, 0), (0, cap_pad - cap)))

            def step(b, inner):
                net, opt_state, total = inner
                start = b * bs
                bidx = jax.lax.dynamic_slice_in_dim(idx, start, bs, axis=1)  # [E, bs]
                bmask = start + jnp.arange(bs) < n_train
                loss, grads = jax.value_and_grad(loss_fn)(net, x_all[bidx], targets[bidx], bmask)
                updates, opt_state = optimizer.update(grads, opt_state, net)
                return optax.apply_updates(net, updates), opt_state, total + loss

            net, opt_state, total = jax.lax.fori_loop(
                0, num_batches, step, (net, opt_state, jnp.zeros((), jnp.float32))
            )
            mean_loss = total / jnp.maximum(num_batches, 1).astype(jnp.float32)
            slot = jnp.where(e >= first_logged, e - first_logged, config.epochs)
            return net, opt_state, losses.at[slot].set(mean_loss, mode="drop")

        net, opt_state, losses = jax.lax.fori_loop(
            0,
            num_epochs if config.min_steps else config.epochs,
            epoch,
            (state.params, state.opt_state, jnp.zeros((config.epochs,), jnp.float32)),
        )

        train_mse = masked_mse(net, x_all, targets, train_mask)
        finite = jnp.all(jnp.isfinite(losses)) & jnp.isfinite(train_mse)
        finite &= jnp.all(jnp.stack([jnp.all(jnp.isfinite(p)) for p in jax.tree.leaves(net)]))
        bad_rows = valid & ~(
            jnp.all(jnp.isfinite(inputs), axis=1) & jnp.all(jnp.isfinite(targets), axis=1)
        )
        metrics = {
            "loss": losses[-1] if config.epochs else jnp.zeros((), jnp.float32),
            "epoch_losses": losses,
            "train_mse": train_mse,
            "nan": ~finite,
            "nonfinite_rows": jnp.sum(bad_rows.astype(jnp.int32)),
            "num_rows": n,
            "num_train": n_train,
            "num_steps": num_batches * num_epochs,
            "max_logvar_mean": jnp.mean(net["max_logvar"]),
            "min_logvar_mean": jnp.mean(net["min_logvar"]),
        }
        if config.holdout_fraction > 0:
            metrics["val_mse"] = masked_mse(net, x_all, targets, hold_mask)
            metrics["num_holdout"] = n_hold
        new_state = EnsembleState(
            params=net,
            opt_state=opt_state,
            input_mean=mu,
            input_std=sigma,
            train_calls=state.train_calls + 1,
        )
        return new_state, metrics

    # ------------------------------------------------------------------ prediction

    def model_params(state: EnsembleState) -> dict:
        return {"net": state.params, "input_mean": state.input_mean, "input_std": state.input_std}

    def planner_params(state: EnsembleState) -> dict:
        """:func:`model_params` plus each member's layers sliced out once: sliced inside the
        planner's loops, XLA:CPU copied every weight matrix at every step (cpu-preset plans
        12% faster without the copies; pets plans, with 4x the rows per matmul, ~4% slower)."""
        layers = state.params["layers"]
        members = tuple(tuple({"w": layer["w"][e], "b": layer["b"][e]} for layer in layers)
                        for e in range(num_e))
        return {**model_params(state), "member_layers": members}

    def moments(state: EnsembleState, obs: jax.Array, act: jax.Array):
        """Per-member next-obs mean and variance ``[E, N, O]`` for obs/act ``[N, .]``
        (shared by all members) or ``[E, N, .]`` (one row block per member)."""
        if obs.ndim not in (2, 3) or act.ndim != obs.ndim:
            raise ValueError(f"moments wants obs/act [N,.] or [E,N,.], got {obs.shape}, {act.shape}")
        if obs.ndim == 3 and obs.shape[0] != num_e:
            raise ValueError(f"leading axis {obs.shape[0]} != num_members {num_e}")
        return model_moments(model_params(state), obs, act)

    def _group(x, num_particles):
        # particle p = g * E + e  ->  [e, g]: member e = p % E
        return x.reshape(num_particles // num_e, num_e, x.shape[-1]).swapaxes(0, 1)

    def _check_particles(obs, act):
        if obs.ndim != 2 or act.ndim != 2 or obs.shape[0] != act.shape[0]:
            raise ValueError(f"predict wants obs[P,O], act[P,A]; got {obs.shape}, {act.shape}")
        p = obs.shape[0]
        if p % num_e:
            raise ValueError(
                f"TS-inf needs the number of particles ({p}) to be a multiple of the "
                f"number of ensemble members ({num_e})"
            )
        return p

    def draw(key, num_particles):
        """TS-inf noise of one step: a standard normal per particle and output dimension."""
        return threefry.normal(key, (num_particles, obs_dim))  # = jax.random.normal, faster

    def predict(mparams, obs, act, eps):
        """TS-inf: particle p follows member p % E; next_obs = obs + mean + sqrt(var) * eps."""
        p = _check_particles(obs, act)
        if eps.shape != obs.shape:
            raise ValueError(f"predict wants noise eps{obs.shape} (draw(key, {p})), got {eps.shape}")
        mean, var = model_moments(mparams, _group(obs, p), _group(act, p), member_by_member=True)
        nxt = mean + jnp.sqrt(var) * _group(eps, p)
        return nxt.swapaxes(0, 1).reshape(p, obs_dim)

    def predict_mean(mparams, obs, act, eps):
        """Deterministic TS-inf: particle p -> member p % E, next_obs = obs + mean."""
        del eps
        p = _check_particles(obs, act)
        mean, _ = model_moments(mparams, _group(obs, p), _group(act, p), member_by_member=True)
        return mean.swapaxes(0, 1).reshape(p, obs_dim)

    def dynamics_model(state: EnsembleState, deterministic: bool = False) -> DynamicsModel:
        """The planner's view of ``state`` (TS-inf sampling, or the mean if deterministic)."""
        fn = predict_mean if deterministic else predict
        return DynamicsModel(predict=fn, params=planner_params(state), draw=draw)

    return Ensemble(
        init=jax.jit(init),
        train=jax.jit(train),
        moments=jax.jit(moments),
        dynamics_model=dynamics_model,
        config=config,
        obs_size=obs_size,
        action_size=action_size,
        input_size=in_dim,
    )
