"""The planner's view of a dynamics model, and the PE ensemble's TS-inf model.

A :class:`DynamicsModel` is what the planner propagates particles through. The PE ensemble's
(:func:`make_dynamics_model`) implements TS-inf: particle ``p`` is bound to member ``p % E``;
there the members are evaluated one after the other (2-D matmuls, each member's weights sliced
out once), which keeps a member's activations in cache between its layers on CPU.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from fitjax.core import threefry
from fitjax.supervisor.network import EnsembleNetwork, EnsembleState, model_params

__all__ = ["DynamicsModel", "check_particles", "draw_noise", "make_dynamics_model", "planner_params"]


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


def check_particles(num_particles: int, num_members: int) -> None:
    """TS-inf binds particle ``p`` to member ``p % E``: the particle count must be a multiple
    of the member count (ValueError otherwise)."""
    if num_particles % num_members:
        raise ValueError(
            f"TS-inf binds particles to ensemble members: the number of particles "
            f"({num_particles}) must be a multiple of the number of ensemble members "
            f"({num_members})"
        )


def planner_params(state: EnsembleState) -> dict:
    """:func:`~fitjax.supervisor.network.model_params` plus each member's layers sliced out
    once (sliced inside the planner's loops, XLA:CPU copies every weight matrix at every step;
    docs/decisions.md)."""
    layers = state.params["layers"]
    members = tuple(
        tuple({"w": layer["w"][e], "b": layer["b"][e]} for layer in layers) for e in range(layers[0]["w"].shape[0])
    )
    return {**model_params(state), "member_layers": members}


def make_dynamics_model(network: EnsembleNetwork) -> Callable[..., DynamicsModel]:
    """``dynamics_model(state, deterministic=False) -> DynamicsModel`` for ``network``: TS-inf
    sampling, or the members' means if ``deterministic``. Its ``predict``/``draw`` are built
    once here, so every model of one network shares them (no recompiles)."""
    num_e = network.num_members
    obs_dim = network.obs_size

    def _group(x, num_particles):
        # particle p = g * E + e  ->  [e, g]: member e = p % E
        return x.reshape(num_particles // num_e, num_e, x.shape[-1]).swapaxes(0, 1)

    def _check_particles(obs, act):
        if obs.ndim != 2 or act.ndim != 2 or obs.shape[0] != act.shape[0]:
            raise ValueError(f"predict wants obs[P,O], act[P,A]; got {obs.shape}, {act.shape}")
        check_particles(obs.shape[0], num_e)
        return obs.shape[0]

    def draw(key, num_particles):
        """TS-inf noise of one step: a standard normal per particle and output dimension."""
        return threefry.normal(key, (num_particles, obs_dim))  # = jax.random.normal, faster

    def predict(mparams, obs, act, eps):
        """TS-inf: particle p follows member p % E; next_obs = obs + mean + sqrt(var) * eps."""
        p = _check_particles(obs, act)
        if eps.shape != obs.shape:
            raise ValueError(f"predict wants noise eps{obs.shape} (draw(key, {p})), got {eps.shape}")
        mean, var = network.next_obs_moments(mparams, _group(obs, p), _group(act, p), member_by_member=True)
        nxt = mean + jnp.sqrt(var) * _group(eps, p)
        return nxt.swapaxes(0, 1).reshape(p, obs_dim)

    def predict_mean(mparams, obs, act, eps):
        """Deterministic TS-inf: particle p -> member p % E, next_obs = obs + mean."""
        del eps
        p = _check_particles(obs, act)
        mean, _ = network.next_obs_moments(mparams, _group(obs, p), _group(act, p), member_by_member=True)
        return mean.swapaxes(0, 1).reshape(p, obs_dim)

    def dynamics_model(state: EnsembleState, deterministic: bool = False) -> DynamicsModel:
        """The planner's view of ``state`` (TS-inf sampling, or the mean if deterministic)."""
        fn = predict_mean if deterministic else predict
        return DynamicsModel(predict=fn, params=planner_params(state), draw=draw)

    return dynamics_model
