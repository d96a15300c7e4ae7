"""One evaluation protocol for the learner, the supervisor and PETS (pure, jittable).

A run draws its evaluation episodes once, from a key of its own (``evaluation_key`` of the
run's seed key), so the learner after every iteration, the supervisor's MPC controller and a
PETS run with the same seed are all scored on the same goals / initial states. The learner is
rolled out on the first ``eval_episodes`` of them, an MPC controller on the first
``eval_supervisor_episodes``: both are prefixes of one sequence of reset keys.

Metrics of one evaluation, for ``who`` in ``learner`` / ``supervisor`` / ``pets``:
``{who}_return`` (mean over episodes), ``{who}_return_std``, ``{who}_final_distance`` (mean
``env.goal_distance`` of the last observation), ``{who}_success_rate`` (share ending within
``env.success_radius``) and ``{who}_episode_returns`` (one per episode). Iterations that are
not evaluated report NaN (``None`` in ``metrics.jsonl``).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from fitjax.core.rollout import Policy, Trajectory, episode_from

# fold_in constant that separates the evaluation stream from the run's training keys
_EVAL_STREAM = 0x6576616C  # "eval"
DEFAULT_SUCCESS_RADIUS = 0.05  # metres


def evaluation_key(run_key: jax.Array) -> jax.Array:
    """The key of a run's evaluation episodes, derived from its seed key (raw uint32)."""
    return jax.random.fold_in(run_key, _EVAL_STREAM)


def reset_keys(eval_key: jax.Array, num_episodes: int) -> jax.Array:
    """``[num_episodes, 2]`` reset keys; every count gets a prefix of the same sequence."""
    if num_episodes < 1:
        raise ValueError(f"need at least one evaluation episode, got {num_episodes}")
    return jax.random.split(eval_key, num_episodes)


def policy_episodes(env, policy: Policy, params, resets: jax.Array, key: jax.Array) -> Trajectory:
    """One episode of ``policy`` per reset key (``vmap``), ``[E, H, ...]``."""
    keys = jax.random.split(key, resets.shape[0])
    return jax.vmap(lambda r, k: episode_from(env, policy, params, r, k))(resets, keys)


def mpc_episodes(planner, model, resets: jax.Array, key: jax.Array) -> Trajectory:
    """One MPC episode per reset key, one after the other (``lax.map``: memory of one)."""
    keys = jax.random.split(key, resets.shape[0])
    return jax.lax.map(lambda rk: planner.mpc_episode(model, rk[1], rk[0]), (resets, keys))


def summary(env, traj: Trajectory, who: str, success_radius: float | None = None) -> dict:
    """The protocol's metrics (module docstring) of a batch of episodes ``traj [E, H, ...]``."""
    radius = getattr(env, "success_radius", DEFAULT_SUCCESS_RADIUS) if success_radius is None else success_radius
    returns = traj.returns.astype(jnp.float32)
    distance = env.goal_distance(traj.next_obs[:, -1]).astype(jnp.float32)
    return {
        f"{who}_return": jnp.mean(returns),
        f"{who}_return_std": jnp.std(returns),
        f"{who}_final_distance": jnp.mean(distance),
        f"{who}_success_rate": jnp.mean((distance < radius).astype(jnp.float32)),
        f"{who}_episode_returns": returns,
    }


def when(pred: jax.Array, evaluate: Callable[[], dict]) -> dict:
    """``evaluate()`` if ``pred`` else the same metrics filled with NaN (``lax.cond``)."""
    shapes = jax.eval_shape(evaluate)
    skipped = lambda: jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)
    return jax.lax.cond(pred, evaluate, skipped)


def is_due(iteration: jax.Array, every: int, last: int) -> jax.Array:
    """Evaluate after iterations ``every, 2*every, ...`` and always after the ``last``."""
    return ((iteration % every) == 0) | (iteration == last)
