"""The PETS baseline (Chua et al. 2018) as a pure ``init``/``step`` pair: the MPC controller
collects every rollout itself (on-policy model data). The "PETS" column of the paper's Table 1.

``collection_return`` is the return of the MPC rollout that collected the iteration's data;
``pets_return`` (and the rest of :mod:`fitjax.algorithms.evaluation`'s metrics) scores the controller of
the retrained model on the run's fixed evaluation episodes, the same protocol and, for the same
seed, the same episodes as FIT's supervisor."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from fitjax.algorithms import evaluation
from fitjax.algorithms.config import RunConfig
from fitjax.core.buffer import Buffer
from fitjax.core.stats import nonfinite
from fitjax.supervisor import add_transitions, make_supervisor
from fitjax.supervisor.network import EnsembleState


@struct.dataclass
class PetsState:
    key: jax.Array
    iteration: jax.Array
    ensemble: EnsembleState
    transitions: Buffer
    eval_key: jax.Array  # constant: the run's evaluation episodes


def make_pets(config: RunConfig, env) -> tuple[Callable, Callable]:
    """``(init, step)``: ``random_rollouts`` uniform-random rollouts (PETS: 1), then per
    iteration an MPC rollout, its transitions added, and the ensemble retrained."""
    config.validate()
    sup = make_supervisor(env, config.ensemble, config.planner)
    capacity = (config.random_rollouts + config.iterations) * env.horizon

    def init(key: jax.Array) -> PetsState:
        eval_key = evaluation.evaluation_key(key)
        key, sup_key = jax.random.split(key)
        ensemble_state, transitions, _ = sup.start(sup_key, capacity, config.random_rollouts)
        return PetsState(
            key=key,
            iteration=jnp.zeros((), jnp.int32),
            ensemble=ensemble_state,
            transitions=transitions,
            eval_key=eval_key,
        )

    def evaluate(model, run_eval_key, key, iteration) -> dict:
        if not config.eval_supervisor_every:
            return {}
        resets = evaluation.reset_keys(run_eval_key, config.eval_supervisor_episodes)
        return evaluation.when(
            evaluation.is_due(iteration, config.eval_supervisor_every, config.iterations),
            lambda: evaluation.summary(env, evaluation.mpc_episodes(sup.planner, model, resets, key), "pets"),
        )

    def step(state: PetsState) -> tuple[PetsState, dict]:
        key, roll_key, train_key = jax.random.split(state.key, 3)
        eval_key = jax.random.fold_in(roll_key, 1)
        traj = sup.planner.mpc_episode(sup.ensemble.dynamics_model(state.ensemble), roll_key)
        traj = jax.tree.map(lambda x: x[None], traj)  # one episode -> batch of one
        transitions = add_transitions(state.transitions, traj)
        ensemble_state, model_metrics = sup.ensemble.train(state.ensemble, transitions, train_key)
        new_state = PetsState(
            key=key,
            iteration=state.iteration + 1,
            ensemble=ensemble_state,
            transitions=transitions,
            eval_key=state.eval_key,
        )
        metrics = {
            "iteration": state.iteration + 1,
            "collection_return": traj.returns.mean(),
            **evaluate(sup.ensemble.dynamics_model(ensemble_state), state.eval_key, eval_key, state.iteration + 1),
            "model_size": transitions.size,
            "overflowed": transitions.overflowed,
            "nonfinite": nonfinite(ensemble_state.params),
            **{f"model/{k}": v for k, v in model_metrics.items()},
        }
        return new_state, metrics

    return init, step
