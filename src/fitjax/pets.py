"""The PETS baseline (Chua et al. 2018) as a pure ``init``/``step`` pair: the MPC controller
collects every rollout itself (on-policy model data). The "PETS" column of the paper's Table 1."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

from fitjax.buffer import Buffer
from fitjax.config import RunConfig
from fitjax.dynamics import EnsembleState
from fitjax.fit import nonfinite
from fitjax.supervisor import add_transitions, make_supervisor


@struct.dataclass
class PetsState:
    key: jax.Array
    iteration: jax.Array
    ensemble: EnsembleState
    transitions: Buffer


def make_pets(config: RunConfig, env) -> tuple[Callable, Callable]:
    """``(init, step)``: ``random_rollouts`` uniform-random rollouts (PETS: 1), then per
    iteration an MPC rollout, its transitions added, and the ensemble retrained."""
    config.validate()
    sup = make_supervisor(env, config.ensemble, config.planner)
    capacity = (config.random_rollouts + config.iterations) * env.horizon

    def init(key: jax.Array) -> PetsState:
        key, sup_key = jax.random.split(key)
        ensemble_state, transitions, _ = sup.start(sup_key, capacity, config.random_rollouts)
        return PetsState(key=key, iteration=jnp.zeros((), jnp.int32), ensemble=ensemble_state,
                         transitions=transitions)

    def step(state: PetsState) -> tuple[PetsState, dict]:
        key, roll_key, train_key = jax.random.split(state.key, 3)
        traj = sup.planner.mpc_episode(sup.ensemble.dynamics_model(state.ensemble), roll_key)
        traj = jax.tree.map(lambda x: x[None], traj)  # one episode -> batch of one
        transitions = add_transitions(state.transitions, traj)
        ensemble_state, model_metrics = sup.ensemble.train(state.ensemble, transitions, train_key)
        new_state = PetsState(key=key, iteration=state.iteration + 1, ensemble=ensemble_state,
                              transitions=transitions)
        metrics = {
            "iteration": state.iteration + 1,
            "pets_return": traj.returns.mean(),
            "model_size": transitions.size,
            "overflowed": transitions.overflowed,
            "nonfinite": nonfinite(ensemble_state.params),
            **{f"model/{k}": v for k, v in model_metrics.items()},
        }
        return new_state, metrics

    return init, step
