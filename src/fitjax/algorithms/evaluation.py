"""One evaluation protocol for the learner, the supervisor and PETS (pure, jittable), kept
apart from the training step.

A run draws its evaluation episodes once, from a key of its own (``evaluation_key`` of the
run's seed key), so the learner after every iteration, the supervisor's controller and a PETS
run with the same seed are all scored on the same goals / initial states. The learner is rolled
out on the first ``eval_episodes`` of them, a controller on the first
``eval_supervisor_episodes``; with ``final_eval_episodes`` set, the evaluation after the last
iteration scores learner and controller alike on the first ``final_eval_episodes`` (the final
measure: more goals than the learning curves need). All are prefixes of one sequence of reset
keys.

An :class:`Evaluation` is a pure function of an algorithm's state plus its schedule; the driver
(:func:`fitjax.runs.train`) calls it after the iterations where it is due. Its randomness
(a controller's CEM samples) comes from ``fold_in(eval_key, iteration)``, so it depends on the
state alone.

Metrics of one evaluation, for ``who`` in ``learner`` / ``supervisor`` / ``pets``:
``{who}_return`` (mean over episodes), ``{who}_return_std``, ``{who}_episode_returns`` (one per
episode) and, where the task defines ``goal_distance``, ``{who}_final_distance`` (mean distance
of the last observation) and ``{who}_success_rate`` (share ending within
``env.success_radius``). Iterations that are not evaluated report nothing (the keys are
absent from that ``metrics.jsonl`` row).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from fitjax.core.one_at_a_time import one_at_a_time
from fitjax.core.rollout import Policy, Trajectory, episode_from
from fitjax.protocols import has_goal_distance

# fold_in constant that separates the evaluation stream from the run's training keys
_EVAL_STREAM = 0x6576616C  # "eval"
DEFAULT_SUCCESS_RADIUS = 0.05  # metres


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """``evaluate(state) -> metrics`` of one policy, due after iterations ``every, 2*every, ...``
    and the last (``is_due``); ``final`` True: after the last iteration only, False: on the
    schedule but not after the last (a final evaluation of its own replaces it there)."""

    who: str  # "learner" | "supervisor" | "pets": the metrics' prefix
    every: int
    episodes: int
    evaluate: Callable[[Any], dict]
    final: bool | None = None

    @property
    def name(self) -> str:
        return f"{self.who} final evaluation" if self.final else f"{self.who} evaluation"

    def is_due(self, iteration: int, last: int) -> bool:
        if not self.every:
            return False
        if iteration == last:
            return self.final is not False
        return not self.final and iteration % self.every == 0


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """An algorithm's pure functions: ``init(key) -> state``, ``step(state) -> (state,
    metrics)`` and its :class:`Evaluation` s. Unpacks as ``init, step``."""

    init: Callable[[jax.Array], Any]
    step: Callable[[Any], tuple[Any, dict]]
    evaluations: tuple[Evaluation, ...] = ()
    learner: Any = None
    supervisor: Any = None

    def __iter__(self):
        return iter((self.init, self.step))

    def evaluate(self, state: Any, iteration: int | None = None, last: int | None = None) -> dict:
        """Every evaluation (or, given ``iteration`` and ``last``, those due then) of ``state``."""
        out = {}
        for e in self.evaluations:
            if iteration is None or e.is_due(iteration, last):
                out.update(e.evaluate(state))
        return out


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


def controller_episodes(episode: Callable, resets: jax.Array, key: jax.Array) -> Trajectory:
    """``episode(reset_key, key)`` per reset key, one after the other (``lax.map``: the memory
    of one MPC episode)."""
    keys = jax.random.split(key, resets.shape[0])
    return jax.lax.map(lambda rk: episode(rk[0], rk[1]), (resets, keys))


def summary(env, traj: Trajectory, who: str, success_radius: float | None = None) -> dict:
    """The protocol's metrics (module docstring) of a batch of episodes ``traj [E, H, ...]``."""
    returns = traj.returns.astype(jnp.float32)
    out = {
        f"{who}_return": jnp.mean(returns),
        f"{who}_return_std": jnp.std(returns),
    }
    if has_goal_distance(env):
        radius = getattr(env, "success_radius", DEFAULT_SUCCESS_RADIUS) if success_radius is None else success_radius
        distance = env.goal_distance(traj.next_obs[:, -1]).astype(jnp.float32)
        out[f"{who}_final_distance"] = jnp.mean(distance)
        out[f"{who}_success_rate"] = jnp.mean((distance < radius).astype(jnp.float32))
    out[f"{who}_episode_returns"] = returns
    return out


def _keys(state) -> tuple[jax.Array, jax.Array]:
    """``(run evaluation key, this evaluation's randomness)`` of an algorithm state."""
    return state.eval_key, jax.random.fold_in(state.eval_key, state.iteration)


def _one_seed_at_a_time(evaluate_on):
    """Evaluations that, vmapped over seeds, evaluate one seed at a time: each seed's numbers
    are a lone run's (:mod:`fitjax.core.one_at_a_time`)."""
    return lambda episodes: one_at_a_time(evaluate_on(episodes))


def _scheduled(config, who: str, every: int, episodes: int, evaluate_on) -> tuple[Evaluation, ...]:
    """``who``'s evaluations: on the schedule with ``episodes``, and after the last iteration
    with ``config.final_eval_episodes`` where set (``evaluate_on(n)``: the function for ``n``)."""
    if not every:
        return ()
    evaluate_on = _one_seed_at_a_time(evaluate_on)
    final = getattr(config, "final_eval_episodes", 0)
    if not final or final == episodes:
        return (Evaluation(who, every, episodes, evaluate_on(episodes)),)
    return (
        Evaluation(who, every, episodes, evaluate_on(episodes), final=False),
        Evaluation(who, every, final, evaluate_on(final), final=True),
    )


def learner_evaluations(config, env, learner, who: str = "learner") -> tuple[Evaluation, ...]:
    """The learner (``state.learner.params``) on the run's first ``eval_episodes`` episodes
    (``final_eval_episodes`` after the last iteration)."""

    def evaluate_on(episodes: int):
        def evaluate(state) -> dict:
            run_key, key = _keys(state)
            resets = reset_keys(run_key, episodes)
            traj = policy_episodes(env, learner.act, state.learner.params, resets, jax.random.split(key)[0])
            return summary(env, traj, who)

        return evaluate

    return _scheduled(config, who, config.eval_every, config.eval_episodes, evaluate_on)


def supervisor_evaluations(config, env, supervisor, who: str = "supervisor") -> tuple[Evaluation, ...]:
    """The supervisor (``state.supervisor``) as a controller on the first
    ``eval_supervisor_episodes`` episodes (``final_eval_episodes`` after the last iteration)."""

    def evaluate_on(episodes: int):
        def evaluate(state) -> dict:
            run_key, key = _keys(state)
            resets = reset_keys(run_key, episodes)
            episode = lambda r, k: supervisor.episode(state.supervisor, r, k)
            return summary(env, controller_episodes(episode, resets, jax.random.split(key)[1]), who)

        return evaluate

    return _scheduled(config, who, config.eval_supervisor_every, config.eval_supervisor_episodes, evaluate_on)
