"""The PETS probabilistic-ensemble (PE) network: its settings, its state and its forward pass.

``E`` fully connected swish networks, stacked on a leading member axis and applied with
batched ``einsum``, each predicting the mean and log-variance of the next-state *delta*
(``next_obs - obs``) from standardised ``concat(preprocess(obs), action)``.  Log-variances
are soft-bounded by learned per-dimension ``max``/``min`` exactly as PETS does (the bounds are
shared by the members, shape ``[O]``, as in PETS).  Training is
:mod:`fitjax.supervisor.ensemble_training`; the planner's view of the model is
:mod:`fitjax.supervisor.model`; :func:`fitjax.supervisor.ensemble.make_ensemble` puts them
together.

One deviation from PETS: the standardisation floor is relative (``std < 1e-6 (1 + |mean|)``
-> 1) instead of PETS's absolute ``1e-12``, because a constant float32 feature has a
rounding-noise std of ~1e-7 that would otherwise be blown up.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from fitjax.core.stats import masked_mean_std

__all__ = [
    "EnsembleConfig",
    "EnsembleNetwork",
    "EnsembleState",
    "masked_standardization",
    "soft_bound_logvar",
    "soft_bound_variance",
    "swish",
]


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
    # The reward as one more output, for a task without a cost to plan with (the planner then
    # scores predicted rewards: fitjax.supervisor.learned_reward).
    learn_reward: bool = False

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


def soft_bound_logvar(raw: jax.Array, max_logvar: jax.Array, min_logvar: jax.Array) -> jax.Array:
    """PETS soft bounds: ``max - softplus(max - raw)`` then ``min + softplus(. - min)``.
    The result lies in ``(min, max + softplus(min - max))``."""
    logvar = max_logvar - jax.nn.softplus(max_logvar - raw)
    return min_logvar + jax.nn.softplus(logvar - min_logvar)


def swish(x: jax.Array) -> jax.Array:
    """``x * sigmoid(x)``, written as ``x * (1 + tanh(x / 2)) / 2`` (within 2e-6 of it in
    float32): XLA:CPU evaluates this form faster than ``1 / (1 + exp(-x))`` (docs/decisions.md)."""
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


@dataclasses.dataclass(frozen=True)
class EnsembleNetwork:
    """The static shape of a PE network and its pure functions (hashable: safe as a static
    argument; ``preprocess`` compares by identity)."""

    config: EnsembleConfig
    obs_size: int
    action_size: int
    preprocess: Callable[[jax.Array], jax.Array]
    input_size: int

    @classmethod
    def build(
        cls,
        config: EnsembleConfig,
        obs_size: int,
        action_size: int,
        preprocess: Callable[[jax.Array], jax.Array] | None = None,
    ) -> EnsembleNetwork:
        """Check the settings and sizes; ``preprocess(obs[O]) -> features[F]`` is the env's
        model-input hook (identity if None)."""
        if not isinstance(config, EnsembleConfig):
            raise TypeError(f"config must be an EnsembleConfig, got {type(config).__name__}")
        if obs_size < 1 or action_size < 0:
            raise ValueError(f"bad sizes: obs_size={obs_size}, action_size={action_size}")
        preprocess = preprocess if preprocess is not None else _identity
        feat = jax.eval_shape(preprocess, jax.ShapeDtypeStruct((obs_size,), jnp.float32))
        if len(feat.shape) != 1:
            raise ValueError(f"preprocess must map obs[{obs_size}] to a 1-D array, got {feat.shape}")
        return cls(config, obs_size, action_size, preprocess, int(feat.shape[0]) + action_size)

    @property
    def num_members(self) -> int:
        return self.config.num_members

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        return (self.input_size, *self.config.hidden_sizes, 2 * self.obs_size)

    def optimizer(self) -> optax.GradientTransformation:
        return optax.adam(self.config.learning_rate)

    def features(self, obs: jax.Array, act: jax.Array) -> jax.Array:
        """concat(preprocess(obs), act) for any leading batch shape."""
        lead = obs.shape[:-1]
        f = jax.vmap(self.preprocess)(obs.reshape(-1, self.obs_size).astype(jnp.float32))
        f = f.reshape(*lead, -1)
        return jnp.concatenate([f, act.astype(jnp.float32)], axis=-1)

    def dense(self, x: jax.Array, w: jax.Array) -> jax.Array:
        """x [E, B, i] (or [B, i], shared by all members), w [E, i, o] -> [E, B, o] float32;
        one member's x [B, i], w [i, o] -> [B, o]."""
        spec = "bi,io->bo" if w.ndim == 2 else "ebi,eio->ebo" if x.ndim == 3 else "bi,eio->ebo"
        if self.config.precision == "bfloat16":
            x, w = x.astype(jnp.bfloat16), w.astype(jnp.bfloat16)
            precision = None
        else:
            precision = jax.lax.Precision.HIGHEST
        return jnp.einsum(spec, x, w, precision=precision, preferred_element_type=jnp.float32)

    def forward(self, net: Any, x: jax.Array, bounded: bool = True, layers: Any = None):
        """Standardised inputs -> (delta mean [E,B,O], bounded logvar [E,B,O]); with
        ``bounded=False`` the raw, unbounded log-variance output instead. With ``layers``, one
        member's layers (w [i,o], b [o]) on its inputs x [B, i] -> [B, O]."""
        h = x
        member = layers is not None
        layers = layers if member else net["layers"]
        for i, layer in enumerate(layers):
            h = self.dense(h, layer["w"]) + (layer["b"] if member else layer["b"][:, None, :])
            if i < len(layers) - 1:
                h = swish(h)
        mean, raw = h[..., : self.obs_size], h[..., self.obs_size :]
        return mean, soft_bound_logvar(raw, net["max_logvar"], net["min_logvar"]) if bounded else raw

    def next_obs_moments(
        self, mparams: dict, obs: jax.Array, act: jax.Array, member_by_member: bool = False
    ) -> tuple[jax.Array, jax.Array]:
        """obs [E,N,O] (member e sees row block e) or [N,O] (shared) -> next-obs mean, var.

        ``mparams``: :func:`model_params` (``member_by_member``: with each member's layers,
        :func:`fitjax.supervisor.model.planner_params`), whose members' forward passes then run
        one after the other instead of as batched matmuls, so that a member's activations stay
        in cache from one layer to the next."""
        x = (self.features(obs, act) - mparams["input_mean"]) / mparams["input_std"]
        net = mparams["net"]
        if member_by_member:
            outs = [
                self.forward(net, x[e], bounded=False, layers=mparams["member_layers"][e])
                for e in range(self.num_members)
            ]
            mean, raw = jnp.stack([m for m, _ in outs]), jnp.stack([r for _, r in outs])
        else:
            mean, raw = self.forward(net, x, bounded=False)
        return obs.astype(jnp.float32) + mean, soft_bound_variance(raw, net["max_logvar"], net["min_logvar"])

    def init(self, key: jax.Array) -> EnsembleState:
        """Fresh ensemble: PETS init (truncated normal, std 1/(2 sqrt(fan_in)), zero bias)."""
        sizes, num_e = self.layer_sizes, self.num_members
        layers = []
        for k, (i, o) in zip(jax.random.split(key, len(sizes) - 1), zip(sizes[:-1], sizes[1:])):
            w = jax.random.truncated_normal(k, -2.0, 2.0, (num_e, i, o), jnp.float32)
            layers.append({"w": w / (2.0 * math.sqrt(i)), "b": jnp.zeros((num_e, o), jnp.float32)})
        params = {
            "layers": tuple(layers),
            "max_logvar": jnp.full((self.obs_size,), self.config.max_logvar_init, jnp.float32),
            "min_logvar": jnp.full((self.obs_size,), self.config.min_logvar_init, jnp.float32),
        }
        return EnsembleState(
            params=params,
            opt_state=self.optimizer().init(params),
            input_mean=jnp.zeros((self.input_size,), jnp.float32),
            input_std=jnp.ones((self.input_size,), jnp.float32),
            train_calls=jnp.zeros((), jnp.int32),
        )


def model_params(state: EnsembleState) -> dict:
    """What the forward pass needs of a state: the network and the input standardisation."""
    return {"net": state.params, "input_mean": state.input_mean, "input_std": state.input_std}


def _identity(obs):
    return obs
