"""The PETS supervisor (:class:`fitjax.protocols.Supervisor`): a probabilistic ensemble plus a
TS-inf CEM planner, started the PETS way from uniform-random rollouts.

Its state holds the ensemble and its model data (the transitions it is refit on). ``label``
plans at every visited state with the label settings of :class:`PlannerConfig`; with a label
schedule (``label_schedule_iterations``) the labels run the larger CEM budget until the
label-learner gap first falls below ``label_schedule_gap``, and the state remembers whether it
has (``label_gap_was_small``) and which budget labelled the newest states (``labelled_far``).

With a ``label_mesh`` the labels are split over its devices (:func:`label_function`,
docs/multi-device.md); without one (the default) they are computed as on one device.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from jax.sharding import Mesh

from fitjax.core.buffer import Buffer, buffer_add, buffer_init
from fitjax.core.rollout import Trajectory, batched_episodes, uniform_random_policy
from fitjax.core.sharding import make_mesh, shard_rows
from fitjax.protocols import ProtocolError, check_env
from fitjax.supervisor import learned_reward
from fitjax.supervisor.ensemble import EnsembleConfig, EnsembleState, make_ensemble
from fitjax.supervisor.model import DynamicsModel, check_particles
from fitjax.supervisor.planner import Planner, PlannerConfig, learner_warm_starts, make_planner


@struct.dataclass
class PetsSupervisorState:
    """The ensemble (psi_i), its model data and the label schedule's two flags."""

    ensemble: EnsembleState
    transitions: Buffer | None  # None in a labeller (what labelling needs, without the data)
    label_gap_was_small: jax.Array  # bool: the label-learner gap has been below the threshold
    labelled_far: jax.Array  # bool: the newest labels used the schedule's larger budget


def label_function(planner: Planner, mesh: Mesh | None = None):
    """``(model, obs [R, T, O], actions [R, T, A], keys [R, T, 2]) -> labels [R, T, A]``:
    ``planner.label_trajectories``, split over the devices of ``mesh`` when given.

    With ``label_start="sequential"`` each trajectory is labelled in time order, so the
    trajectories are split (``R`` rows). With ``"scratch"`` or ``"learner"`` every state is
    planned on its own: the ``R * T`` states are split (the learner's warm starts are taken from
    the whole trajectories first), each device's share a multiple of the unsharded call's chunk
    (``min(relabel_chunk, R * T)``) so that every chunk is planned as on one device.
    """
    if mesh is None:
        return planner.label_trajectories
    config = planner.config
    if config.label_start == "sequential":
        return shard_rows(planner.label_trajectories, mesh)
    fill = planner.initial_mean[0]
    warm = config.label_start == "learner"

    def states(model, obs, actions, keys):
        r, t = obs.shape[:2]
        flat = lambda x: x.reshape((r * t,) + x.shape[2:])
        starts = ()
        if warm:
            starts = (flat(jax.vmap(lambda a: learner_warm_starts(a, config.horizon, fill))(actions)),)
        fn = shard_rows(planner.relabel_keyed, mesh, multiple=min(config.relabel_chunk, r * t))
        return fn(model, flat(obs), flat(keys), *starts).reshape(r, t, -1)

    return states


def add_transitions(buffer: Buffer, traj: Trajectory, learn_reward: bool = False) -> Buffer:
    """Append every (obs, action, next_obs) of a batch of episodes ``[R, H, ...]`` (with
    ``learn_reward``, with the reward column of :mod:`fitjax.supervisor.learned_reward`)."""
    if learn_reward:
        return buffer_add(buffer, learned_reward.model_transitions(traj))
    flat = lambda x: x.reshape((-1,) + x.shape[2:])
    return buffer_add(buffer, {"obs": flat(traj.obs), "action": flat(traj.actions), "next_obs": flat(traj.next_obs)})


class PetsSupervisor:
    """PETS as FIT's supervisor and as the PETS baseline's controller, for one task."""

    def __init__(
        self,
        env,
        ensemble_config: EnsembleConfig,
        planner_config: PlannerConfig,
        random_rollouts: int = 1,
        label_mesh: Mesh | None = None,
    ):
        self.learn_reward = bool(getattr(ensemble_config, "learn_reward", False))
        if self.learn_reward:
            check_env(env)
        else:
            try:
                check_env(env, planning=True)
            except ProtocolError as err:
                raise ProtocolError(f"{err}; or let the ensemble learn it: --ensemble.learn_reward true") from None
        check_particles(planner_config.num_particles, ensemble_config.num_members)
        if random_rollouts < 1:
            raise ValueError(f"random_rollouts must be >= 1, got {random_rollouts}")
        self.env = env
        # what the model and the planner see: the task, or the task with a learned reward's column
        plan_env = learned_reward.RewardColumn(env) if self.learn_reward else env
        self.plan_env = plan_env
        self.random_rollouts = random_rollouts
        self.ensemble = make_ensemble(
            ensemble_config, plan_env.observation_size, env.action_size, preprocess=plan_env.model_input
        )
        self.planner = make_planner(plan_env, planner_config)
        self.scheduled = planner_config.scheduled
        self.far_planner = (
            make_planner(plan_env, planner_config.labelling_while_far()) if self.scheduled else self.planner
        )
        self.config = planner_config
        # the labels, split over label_mesh's devices when given (label_function)
        self.label_mesh = label_mesh
        self._label_near = label_function(self.planner, label_mesh)
        self._label_far = label_function(self.far_planner, label_mesh) if self.scheduled else self._label_near

    # ------------------------------------------------------------------ the protocol
    def init(self, key: jax.Array, capacity: int) -> PetsSupervisorState:
        """``random_rollouts`` uniform-random episodes (PETS: 1), then the first model fit."""
        state, _ = self.start(key, capacity)
        return state

    def label(self, state: PetsSupervisorState, obs, actions, keys):
        model = self.model(state)
        obs = self._planned(obs)
        far = ~state.label_gap_was_small
        if self.scheduled:
            labels = jax.lax.cond(
                far,
                lambda: self._label_far(model, obs, actions, keys),
                lambda: self._label_near(model, obs, actions, keys),
            )
        else:
            labels = self._label_near(model, obs, actions, keys)
        flat = lambda x: x.reshape((-1, x.shape[-1]))
        gap = jnp.mean(jnp.sum((flat(labels) - flat(actions)) ** 2, -1))
        state = state.replace(
            label_gap_was_small=state.label_gap_was_small | (gap < self.config.label_schedule_gap),
            labelled_far=far & self.scheduled,
        )
        budget = jnp.where(far & self.scheduled, self.config.label_schedule_iterations, self.config.labels.iterations)
        return state, labels, {"label_cem_iterations": budget}

    def labeller(self, state: PetsSupervisorState) -> PetsSupervisorState:
        return state.replace(ensemble=state.ensemble.replace(opt_state=None), transitions=None)

    def observe(self, state: PetsSupervisorState, trajectories: Trajectory) -> PetsSupervisorState:
        return state.replace(transitions=add_transitions(state.transitions, trajectories, self.learn_reward))

    def update(self, state: PetsSupervisorState, key: jax.Array) -> tuple[PetsSupervisorState, dict]:
        ensemble, metrics = self.ensemble.train(state.ensemble, state.transitions, key)
        return state.replace(ensemble=ensemble), {f"model/{k}": v for k, v in metrics.items()} | {
            "model_size": state.transitions.size
        }

    def act(self, state: PetsSupervisorState, obs, key):
        return self.planner.plan(self.model(state), self._planned(obs), key, self.planner.initial_mean)[0][0]

    def episode(self, state: PetsSupervisorState, reset_key, key) -> Trajectory:
        traj = self.planner.mpc_episode(self.model(state), key, reset_key)
        return learned_reward.without_reward_column(traj) if self.learn_reward else traj

    # ------------------------------------------------------------------ PETS specifics
    def model(self, state: PetsSupervisorState) -> DynamicsModel:
        """The TS-inf dynamics model the planner propagates particles through."""
        return self.ensemble.dynamics_model(state.ensemble)

    def _planned(self, obs: jax.Array) -> jax.Array:
        """The task's observations as the planner sees them (with the reward column if learned)."""
        return learned_reward.with_reward_column(obs) if self.learn_reward else obs

    def empty_transitions(self, capacity: int) -> Buffer:
        obs = jnp.zeros((self.plan_env.observation_size,), jnp.float32)
        act = jnp.zeros((self.env.action_size,), jnp.float32)
        return buffer_init(capacity, {"obs": obs, "action": act, "next_obs": obs})

    def start(self, key: jax.Array, capacity: int) -> tuple[PetsSupervisorState, dict]:
        """The first supervisor and what its random episodes scored (``random_return``); the
        model data has room for ``capacity`` more transitions after them."""
        init_key, roll_key, train_key = jax.random.split(key, 3)
        ensemble_state = self.ensemble.init(init_key)
        env = self.env
        traj = batched_episodes(env, uniform_random_policy(env), None, roll_key, self.random_rollouts)
        transitions = self.empty_transitions(capacity + self.random_rollouts * env.horizon)
        transitions = add_transitions(transitions, traj, self.learn_reward)
        ensemble_state, metrics = self.ensemble.train(ensemble_state, transitions, train_key)
        state = PetsSupervisorState(
            ensemble=ensemble_state,
            transitions=transitions,
            label_gap_was_small=jnp.zeros((), bool),
            labelled_far=jnp.zeros((), bool),
        )
        return state, {"random_return": traj.returns.mean(), **metrics}


def make_supervisor(
    env,
    ensemble_config: EnsembleConfig,
    planner_config: PlannerConfig,
    random_rollouts: int = 1,
    label_mesh: Mesh | None = None,
) -> PetsSupervisor:
    """The PETS supervisor for ``env`` (the ensemble with the env's model-input hook and the
    planner over it; the labels split over ``label_mesh`` when given)."""
    return PetsSupervisor(env, ensemble_config, planner_config, random_rollouts, label_mesh)


def label_mesh(devices: int) -> Mesh | None:
    """The mesh ``RunConfig.label_devices`` asks for: the first ``devices`` of ``jax.devices()``
    (every process's, after ``jax.distributed.initialize()``), axis ``"rows"``; None for 1."""
    if devices == 1:
        return None
    available = jax.device_count()
    if not 1 <= devices <= available:
        raise ValueError(
            f"label_devices={devices}: JAX sees {available} {jax.default_backend()} device(s) "
            f"(choose 1 to {available}; docs/multi-device.md)"
        )
    return make_mesh("rows", jax.devices()[:devices])


def supervisor_from_config(config: Any, env) -> PetsSupervisor:
    """The PETS supervisor a :class:`fitjax.algorithms.config.RunConfig` describes."""
    mesh = label_mesh(getattr(config, "label_devices", 1))
    return PetsSupervisor(env, config.ensemble, config.planner, config.random_rollouts, mesh)
