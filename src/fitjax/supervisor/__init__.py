"""The improving supervisor shared by FIT and PETS: a probabilistic ensemble plus a TS-inf CEM
planner, started the PETS way from one rollout of uniform random actions."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from fitjax.core.buffer import Buffer, buffer_add, buffer_init
from fitjax.core.rollout import Trajectory, batched_episodes, uniform_random_policy
from fitjax.supervisor.ensemble import (
    Ensemble,
    EnsembleConfig,
    EnsembleState,
    make_ensemble,
)
from fitjax.supervisor.model import check_particles
from fitjax.supervisor.planner import Planner, PlannerConfig, make_planner


class Supervisor(NamedTuple):
    """The pieces of a PETS supervisor for one environment."""

    env: object
    ensemble: Ensemble
    planner: Planner

    def empty_transitions(self, capacity: int) -> Buffer:
        obs = jnp.zeros((self.env.observation_size,), jnp.float32)
        act = jnp.zeros((self.env.action_size,), jnp.float32)
        return buffer_init(capacity, {"obs": obs, "action": act, "next_obs": obs})

    def start(self, key: jax.Array, capacity: int, random_rollouts: int = 1) -> tuple[EnsembleState, Buffer, dict]:
        """PETS start: ``random_rollouts`` uniform-random rollouts (PETS: 1), then the first
        model fit (psi_1)."""
        if random_rollouts < 1:
            raise ValueError(f"random_rollouts must be >= 1, got {random_rollouts}")
        init_key, roll_key, train_key = jax.random.split(key, 3)
        ensemble_state = self.ensemble.init(init_key)
        traj = batched_episodes(self.env, uniform_random_policy(self.env), None, roll_key, random_rollouts)
        transitions = add_transitions(self.empty_transitions(capacity), traj)
        ensemble_state, metrics = self.ensemble.train(ensemble_state, transitions, train_key)
        return ensemble_state, transitions, {"random_return": traj.returns.mean(), **metrics}


def make_supervisor(env, ensemble_config: EnsembleConfig, planner_config: PlannerConfig) -> Supervisor:
    """Build the ensemble (with the env's model-input hook) and the planner over it."""
    check_particles(planner_config.num_particles, ensemble_config.num_members)
    ensemble = make_ensemble(ensemble_config, env.observation_size, env.action_size, preprocess=env.model_input)
    return Supervisor(env=env, ensemble=ensemble, planner=make_planner(env, planner_config))


def add_transitions(buffer: Buffer, traj: Trajectory) -> Buffer:
    """Append every (obs, action, next_obs) of a batch of episodes."""
    flat = lambda x: x.reshape((-1,) + x.shape[2:])
    return buffer_add(buffer, {"obs": flat(traj.obs), "action": flat(traj.actions), "next_obs": flat(traj.next_obs)})


def supervisor_label_key(run_key: jax.Array) -> jax.Array:
    """The constant key of a run whose ``fold_in`` by row labels each visited state."""
    return jax.random.fold_in(run_key, 0x6C61626C)  # "labl": apart from the training keys


def row_keys(label_key: jax.Array, rows: jax.Array) -> jax.Array:
    """``[N, 2]`` keys ``fold_in(label_key, row)``: a state's labelling randomness depends on
    its row only, so two supervisors labelling it see common random numbers."""
    return jax.vmap(lambda r: jax.random.fold_in(label_key, r))(jnp.asarray(rows, jnp.uint32))
