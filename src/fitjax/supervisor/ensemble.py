"""The PETS probabilistic-ensemble (PE) dynamics model: network, training and the planner's
view, put together by :func:`make_ensemble`.

- :mod:`fitjax.supervisor.network`: settings (:class:`EnsembleConfig`), state
  (:class:`EnsembleState`) and the forward pass of ``E`` stacked swish networks predicting the
  mean and soft-bounded log-variance of the next-state delta;
- :mod:`fitjax.supervisor.ensemble_training`: PETS's training loop over a fixed-capacity buffer;
- :mod:`fitjax.supervisor.model`: :class:`DynamicsModel`, what the planner propagates particles
  through, and the ensemble's TS-inf model.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax

from fitjax.core.buffer import Buffer
from fitjax.core.one_at_a_time import one_at_a_time
from fitjax.supervisor.ensemble_training import make_train
from fitjax.supervisor.model import DynamicsModel, draw_noise, make_dynamics_model
from fitjax.supervisor.network import (
    EnsembleConfig,
    EnsembleNetwork,
    EnsembleState,
    masked_standardization,
    model_params,
    soft_bound_logvar,
    soft_bound_variance,
    swish,
)

__all__ = [
    "DynamicsModel",
    "Ensemble",
    "EnsembleConfig",
    "EnsembleNetwork",
    "EnsembleState",
    "draw_noise",
    "make_ensemble",
    "masked_standardization",
    "soft_bound_logvar",
    "soft_bound_variance",
    "swish",
]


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


def make_ensemble(
    config: EnsembleConfig,
    obs_size: int,
    action_size: int,
    preprocess: Callable[[jax.Array], jax.Array] | None = None,
) -> Ensemble:
    """Build the PE model's pure functions for observations ``[obs_size]`` and actions
    ``[action_size]``. ``preprocess(obs[O]) -> features[F]`` is the env's model-input hook
    (identity if None). Returns :class:`Ensemble`."""
    network = EnsembleNetwork.build(config, obs_size, action_size, preprocess)

    def moments(state: EnsembleState, obs: jax.Array, act: jax.Array):
        """Per-member next-obs mean and variance ``[E, N, O]`` for obs/act ``[N, .]``
        (shared by all members) or ``[E, N, .]`` (one row block per member)."""
        if obs.ndim not in (2, 3) or act.ndim != obs.ndim:
            raise ValueError(f"moments wants obs/act [N,.] or [E,N,.], got {obs.shape}, {act.shape}")
        if obs.ndim == 3 and obs.shape[0] != network.num_members:
            raise ValueError(f"leading axis {obs.shape[0]} != num_members {network.num_members}")
        return network.next_obs_moments(model_params(state), obs, act)

    return Ensemble(
        init=jax.jit(network.init),
        train=jax.jit(one_at_a_time(make_train(network))),  # vmapped seeds: exact (its module)
        moments=jax.jit(moments),
        dynamics_model=make_dynamics_model(network),
        config=config,
        obs_size=obs_size,
        action_size=action_size,
        input_size=network.input_size,
    )
