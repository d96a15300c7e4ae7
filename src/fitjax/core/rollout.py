"""Compiled, vectorised episodes of a policy in an MJX environment."""

from __future__ import annotations

import functools
import weakref
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

# A policy maps (params, obs, key) -> action for one unbatched observation.
Policy = Callable[[Any, jax.Array, jax.Array], jax.Array]


@struct.dataclass
class Trajectory:
    """Transitions of ``num_envs`` episodes: arrays are ``[num_envs, horizon, ...]``."""

    obs: jax.Array  # observation before each action
    actions: jax.Array
    rewards: jax.Array
    next_obs: jax.Array
    returns: jax.Array  # [num_envs], sum of rewards


_PHYSICS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def physics(env) -> tuple[Callable, Callable]:
    """``(reset, step)`` of ``env`` as jitted functions made once per env object. Every program
    that steps the env (collection, evaluation, MPC episodes) then reuses one trace of the
    physics instead of tracing it again (docs/decisions.md, "The physics is traced once")."""
    try:
        return _PHYSICS[env]
    except KeyError:
        pass
    except TypeError:  # an env that is unhashable or cannot be weakly referenced: no sharing
        return env.reset, env.step
    ref = weakref.ref(env)  # the cache must not keep the env alive

    def reset(key):
        return ref().reset(key)

    def step(state, action):
        return ref().step(state, action)

    fns = _PHYSICS[env] = (jax.jit(reset, inline=True), jax.jit(step, inline=True))
    return fns


def episode(env, policy: Policy, params: Any, key: jax.Array) -> Trajectory:
    """One episode of ``env.horizon`` steps (``lax.scan``); pure, so it can sit inside jit/vmap."""
    reset_key, act_key = jax.random.split(key)
    return episode_from(env, policy, params, reset_key, act_key)


def episode_from(env, policy: Policy, params: Any, reset_key: jax.Array, key: jax.Array) -> Trajectory:
    """One episode started at ``env.reset(reset_key)``, the policy's randomness from ``key``
    (a fixed ``reset_key`` gives the same goal / initial state whatever the policy)."""
    reset, step = physics(env)
    state = reset(reset_key)

    def body(state, step_key):
        action = policy(params, state.obs, step_key)
        next_state = step(state, action)
        out = (state.obs, action, next_state.reward, next_state.obs)
        return next_state, out

    _, (obs, actions, rewards, next_obs) = jax.lax.scan(body, state, jax.random.split(key, env.horizon))
    return Trajectory(obs=obs, actions=actions, rewards=rewards, next_obs=next_obs, returns=jnp.sum(rewards))


def batched_episodes(env, policy: Policy, params: Any, key: jax.Array, num_envs: int) -> Trajectory:
    """``num_envs`` independent episodes in parallel (``vmap``); pure."""
    keys = jax.random.split(key, num_envs)
    return jax.vmap(lambda k: episode(env, policy, params, k))(keys)


@functools.partial(jax.jit, static_argnames=("env", "policy", "num_envs"))
def rollout(env, policy: Policy, params: Any, key: jax.Array, num_envs: int = 1) -> Trajectory:
    """Compiled rollout: ``lax.scan`` over the horizon, ``vmap`` over ``num_envs`` environments.

    ``env`` and ``policy`` are static (hashed by identity), so reuse the same objects to avoid
    recompiling.
    """
    return batched_episodes(env, policy, params, key, num_envs)


def uniform_random_policy(env) -> Policy:
    """The policy PETS uses for its first rollout: uniform in the action bounds."""
    low = jnp.asarray(env.action_low)
    high = jnp.asarray(env.action_high)

    def policy(params, obs, key):
        del params, obs
        return jax.random.uniform(key, low.shape, jnp.float32, low, high)

    return policy
