"""PETS's MPC planner: CEM over action sequences scored by TS-inf particle propagation.

A candidate sequence is scored by propagating ``num_particles`` particles, all starting at the
current observation, through ``model.predict`` for ``horizon`` steps (the model binds
particles to ensemble members, TS-inf) and averaging the particles' summed ``env.cost``.
``plan`` solves one state, ``relabel`` labels a batch of states with the first action of
their plans (chunked ``vmap`` inside ``lax.map``, so memory stays bounded; ``relabel_keyed``
takes one key per state, for common random numbers across supervisors), and ``mpc_episode``
runs the controller in the real environment, re-planning every step from the previous
solution shifted by one step.

The env's ``episode_constant_dims`` (Reacher's goal) are taken from the root observation in
every predicted state the cost sees, so the cost compares the arm with the goal the planner
was given, as PETS does, whatever the model predicts for those dims.

Models are duck-typed: anything with ``predict(params, obs[P, O], act[P, A], noise) ->
next_obs[P, O]``, ``params`` and optionally ``draw(key, P) -> noise``
(``fitjax.supervisor.model.DynamicsModel``; without ``draw`` the noise is the step's PRNG key). The
noise of all ``horizon`` steps is drawn before each rollout. ``predict`` must be a static,
hashable field; reuse the same model object structure to avoid recompiling.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from fitjax.core.chunks import first_axis_chunks
from fitjax.core.rollout import Trajectory, physics
from fitjax.supervisor.cem import CEMConfig, CEMInfo, cem_minimize
from fitjax.supervisor.model import DynamicsModel, draw_noise

LABEL_STARTS = ("scratch", "learner", "sequential")


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static planner settings (PETS defaults)."""

    horizon: int = 25
    num_particles: int = 20
    cem: CEMConfig = CEMConfig()
    # States planned per vmapped chunk in ``relabel`` (``lax.map`` over chunks); the presets size
    # it per network, as bigger vmaps overflow the caches (docs/decisions.md, "Relabel chunk").
    relabel_chunk: int = 4
    # Common random numbers: every candidate of a CEM iteration sees the same TS-inf noise (PETS:
    # fresh per candidate), so candidates are ranked on their actions (docs/decisions.md, "Shared planning noise").
    shared_noise: bool = False
    # CEM's initial variance around a warm start, as a fraction of PETS's (ub - lb)^2 / 16 (PETS: 1);
    # a plan from the midpoint keeps PETS's (docs/decisions.md, "Warm-start variance").
    warm_start_variance: float = 1.0
    # Where each visited state's label plan starts (one of LABEL_STARTS):
    #   "scratch":    the midpoint with PETS's variance, every state on its own (PETS's plan);
    #   "learner":    the learner's own next ``horizon`` actions along its trajectory (padded
    #                 with the midpoint past the episode's end), all states in parallel;
    #   "sequential": along each trajectory, the previous state's solution shifted by one
    #                 step, exactly what MPC would have planned there (sequential in time).
    label_start: str = "scratch"
    # CEM settings of the labels (None: ``cem``, the controller's).
    label_cem: CEMConfig | None = None
    # A label budget driven by the label-learner gap (FIT only; 0 = off): the labels run
    # ``label_schedule_iterations`` CEM iterations instead of ``labels.iterations`` until the
    # gap (the mean over visited states of |label - learner's action|^2, in squared action
    # units) first falls below ``label_schedule_gap``, then ``labels.iterations`` for the rest of
    # the run. (docs/decisions.md, "Label-budget schedule".)
    label_schedule_iterations: int = 0
    label_schedule_gap: float = 4.5

    def __post_init__(self):
        for name in ("horizon", "num_particles", "relabel_chunk"):
            if getattr(self, name) < 1:
                raise ValueError(f"PlannerConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not isinstance(self.cem, CEMConfig):
            raise ValueError(f"PlannerConfig.cem must be a CEMConfig, got {type(self.cem)}")
        if self.label_cem is not None and not isinstance(self.label_cem, CEMConfig):
            raise ValueError(f"PlannerConfig.label_cem must be a CEMConfig or None, got {type(self.label_cem)}")
        if self.label_start not in LABEL_STARTS:
            raise ValueError(f"unknown label start {self.label_start!r}; choose from {', '.join(LABEL_STARTS)}")
        if not 0.0 < self.warm_start_variance <= 1.0:
            raise ValueError(f"PlannerConfig.warm_start_variance must be in (0, 1], got {self.warm_start_variance}")
        if self.label_schedule_iterations < 0:
            raise ValueError(
                "PlannerConfig.label_schedule_iterations must be >= 0 (0: no schedule), "
                f"got {self.label_schedule_iterations}"
            )
        if not self.label_schedule_gap > 0.0:
            raise ValueError(f"PlannerConfig.label_schedule_gap must be > 0, got {self.label_schedule_gap}")

    @property
    def labels(self) -> CEMConfig:
        """The CEM settings the labels use."""
        return self.cem if self.label_cem is None else self.label_cem

    @property
    def scheduled(self) -> bool:
        """Whether the labels' CEM iterations follow the label-learner gap."""
        return self.label_schedule_iterations > 0

    def labelling_while_far(self) -> PlannerConfig:
        """These settings with the labels' CEM at ``label_schedule_iterations`` (the budget
        while the label-learner gap is large); ``self`` when there is no schedule."""
        if not self.scheduled:
            return self
        return dataclasses.replace(
            self, label_cem=dataclasses.replace(self.labels, iterations=self.label_schedule_iterations)
        )


class Planner(NamedTuple):
    """Jitted planner functions returned by :func:`make_planner`."""

    # (model, obs[O], key, init_mean[H, A], warm=False) -> (action_sequence[H, A], CEMInfo);
    # warm: start with the warm-start variance instead of PETS's
    plan: Callable[..., tuple[jax.Array, CEMInfo]]
    # (model, states[N, O], key) -> first planned actions[N, A] (from scratch)
    relabel: Callable[..., jax.Array]
    # (model, states[N, O], keys[N, 2], init_means=None, chunk=None) -> first planned
    # actions[N, A] with the label CEM, state i planned with keys[i] (from init_means[i] with
    # the warm-start variance when given, else from scratch)
    relabel_keyed: Callable[..., jax.Array]
    # (model, obs[R, T, O], actions[R, T, A], keys[R, T, 2]) -> labels[R, T, A] of R
    # trajectories' states, started as ``config.label_start`` says (``actions``: the
    # learner's own actions at those states, used by "learner")
    label_trajectories: Callable[..., jax.Array]
    # (model, key, reset_key=None) -> Trajectory of one env.horizon-step MPC episode in the
    # real env (started at env.reset(reset_key) when given, else from a split of key)
    mpc_episode: Callable[..., Trajectory]
    # (model, obs[O], samples[N, H, A], key) -> TS-inf costs[N] (what CEM minimises)
    score: Callable[..., jax.Array]
    config: PlannerConfig
    # [H, A] PETS's initial solution: the action bounds' midpoint tiled over the horizon
    initial_mean: jax.Array


def learner_warm_starts(actions: jax.Array, horizon: int, fill: jax.Array) -> jax.Array:
    """``[T, H, A]``: for each step t of a trajectory's ``actions[T, A]``, its next ``horizon``
    actions ``actions[t:t + H]``, padded with ``fill[A]`` past the end."""
    padded = jnp.concatenate([actions, jnp.broadcast_to(fill, (horizon, actions.shape[-1]))])
    index = jnp.arange(actions.shape[0])[:, None] + jnp.arange(horizon)[None, :]
    return padded[index]


def make_planner(env, config: PlannerConfig = PlannerConfig()) -> Planner:
    """Build the TS-inf CEM planner for ``env`` (needs ``cost``, ``action_low/high``, ``reset``, ``step``)."""
    horizon, num_particles = config.horizon, config.num_particles
    low = jnp.asarray(env.action_low, jnp.float32)
    high = jnp.asarray(env.action_high, jnp.float32)
    midpoint = (low + high) / 2
    initial_mean = jnp.tile(midpoint, (horizon, 1))
    initial_var = jnp.tile(jnp.square(high - low) / 16, (horizon, 1))
    warm_var = initial_var * config.warm_start_variance
    step_cost = jax.vmap(env.cost)
    constant_dims = tuple(getattr(env, "episode_constant_dims", ()))

    def pin_constant_dims(root, states):
        """``states[..., O]`` with the episode-constant dims replaced by the root's values."""
        if not constant_dims:
            return states
        pinned = jnp.zeros(root.shape[-1], bool).at[jnp.asarray(constant_dims)].set(True)
        return jnp.where(pinned, root, states)

    def horizon_noise(model, key):
        """The TS-inf noise of every step, drawn before the rollout (``[H, ...]``)."""
        keys = jax.random.split(key, horizon)
        return jax.vmap(lambda k: draw_noise(model, k, num_particles))(keys)

    def sequence_cost(model, obs, actions, noise):
        """Mean over particles of the summed step costs of one ``[H, A]`` sequence."""
        particles = jnp.broadcast_to(obs, (num_particles, *obs.shape))

        def step(x, inputs):
            action, step_noise = inputs
            act = jnp.broadcast_to(action, (num_particles, *action.shape))
            nxt = model.predict(model.params, x, act, step_noise)
            return nxt, x

        # The scan stacks each step's incoming state, as XLA:CPU computes a stacked new state twice
        # (docs/decisions.md, "Horizon scan"); the costs follow in one batch after it.
        last, before = jax.lax.scan(step, particles, (actions, noise))  # [H, P, O]
        states = jnp.concatenate([before[1:], last[None]], axis=0)
        acts = jnp.broadcast_to(actions[:, None, :], (horizon, num_particles, actions.shape[-1]))
        before, states = pin_constant_dims(obs, before), pin_constant_dims(obs, states)
        costs = jax.vmap(step_cost)(before, acts, states)  # [H, P]
        # A matrix-vector product, not a reduce, which XLA:CPU would fuse into a scalar loop
        # (docs/decisions.md, "Costs as a matrix–vector product").
        return jnp.einsum(
            "hp,h,p->",
            costs,
            jnp.ones(horizon, jnp.float32),
            jnp.full(num_particles, 1.0 / num_particles, jnp.float32),
            precision=jax.lax.Precision.HIGHEST,
        )

    def score(model, obs, samples, key):
        """TS-inf costs ``[N]`` of candidate sequences ``samples[N, H, A]`` from ``obs``."""
        obs = jnp.asarray(obs, jnp.float32)
        if config.shared_noise:
            noise = horizon_noise(model, key)
            return jax.vmap(lambda seq: sequence_cost(model, obs, seq, noise))(samples)
        keys = jax.random.split(key, samples.shape[0])
        return jax.vmap(lambda seq, k: sequence_cost(model, obs, seq, horizon_noise(model, k)))(samples, keys)

    def plan(model, obs, key, init_mean, warm=False, cem=config.cem):
        costs = lambda samples, cost_key: score(model, obs, samples, cost_key)
        init_var = jnp.where(jnp.asarray(warm), warm_var, initial_var)
        return cem_minimize(costs, init_mean, init_var, low, high, key, cem)

    def shift(solution):
        """The next step's warm start: drop the executed action, append the midpoint."""
        return jnp.concatenate([solution[1:], midpoint[None]], axis=0)

    def relabel_keyed(model, states, keys, init_means=None, chunk=None):
        states = jnp.asarray(states, jnp.float32)
        n = states.shape[0]
        if keys.shape[0] != n:
            raise ValueError(f"relabel_keyed: {n} states but {keys.shape[0]} keys")
        warm = init_means is not None
        if warm and init_means.shape != (n, horizon, low.shape[0]):
            raise ValueError(
                f"relabel_keyed: init_means has shape {init_means.shape}, expected {(n, horizon, low.shape[0])}"
            )
        starts = (
            jnp.asarray(init_means, jnp.float32) if warm else jnp.broadcast_to(initial_mean, (n, *initial_mean.shape))
        )
        chunk = max(1, min(config.relabel_chunk if chunk is None else chunk, n))
        num_chunks = -(-n // chunk)

        def first_action(obs, k, start):
            return plan(model, obs, k, start, warm, config.labels)[0][0]

        chunked = tuple(first_axis_chunks(x, num_chunks, chunk) for x in (states, keys, starts))
        actions = jax.lax.map(lambda xs: jax.vmap(first_action)(*xs), chunked)
        return actions.reshape(num_chunks * chunk, -1)[:n]

    def relabel_sequential(model, obs, keys):
        """Labels ``[R, T, A]`` of trajectories ``obs[R, T, O]``: MPC's plans at their states."""

        def one_trajectory(traj_obs, traj_keys):
            def body(carry, inputs):
                solution, warm = carry
                o, k = inputs
                solution = plan(model, o, k, solution, warm, config.labels)[0]
                return (shift(solution), jnp.bool_(True)), solution[0]

            _, labels = jax.lax.scan(body, (initial_mean, jnp.bool_(False)), (traj_obs, traj_keys))
            return labels

        return jax.vmap(one_trajectory)(jnp.asarray(obs, jnp.float32), keys)

    def label_trajectories(model, obs, actions, keys):
        r, t = obs.shape[:2]

        def flat(x):
            return x.reshape((r * t,) + x.shape[2:])

        if config.label_start == "sequential":
            return relabel_sequential(model, obs, keys)
        starts = None
        if config.label_start == "learner":
            starts = jax.vmap(lambda a: learner_warm_starts(a, horizon, midpoint))(actions)
            starts = flat(starts)
        return relabel_keyed(model, flat(obs), flat(keys), starts).reshape(r, t, -1)

    def relabel(model, states, key):
        return relabel_keyed(model, states, jax.random.split(key, jnp.shape(states)[0]))

    def mpc_episode(model, key, reset_key=None):
        if reset_key is None:
            reset_key, plan_key = jax.random.split(key)
        else:
            plan_key = key
        reset, step = physics(env)
        state = reset(reset_key)

        def body(carry, step_key):
            state, solution, warm = carry
            # the first step plans from scratch (PETS's variance), later ones from the shifted
            # previous solution (the warm-start variance)
            solution = plan(model, state.obs, step_key, solution, warm)[0]
            action = solution[0]
            next_state = step(state, action)
            return (
                (next_state, shift(solution), jnp.bool_(True)),
                (state.obs, action, next_state.reward, next_state.obs),
            )

        _, (obs, actions, rewards, next_obs) = jax.lax.scan(
            body, (state, initial_mean, jnp.bool_(False)), jax.random.split(plan_key, env.horizon)
        )
        return Trajectory(obs=obs, actions=actions, rewards=rewards, next_obs=next_obs, returns=jnp.sum(rewards))

    return Planner(
        plan=jax.jit(plan, static_argnames="cem"),
        relabel=jax.jit(relabel),
        relabel_keyed=jax.jit(relabel_keyed, static_argnames="chunk"),
        label_trajectories=jax.jit(label_trajectories),
        mpc_episode=jax.jit(mpc_episode),
        score=jax.jit(score),
        initial_mean=initial_mean,
        config=config,
    )


def perfect_model(env) -> Any:
    """A ``DynamicsModel`` that steps the true MJX physics from observations (ignores the key).

    Needs ``env.qpos_qvel_from_obs(obs) -> (qpos, qvel)``; each particle is rebuilt with
    ``env.pipeline_init`` and advanced with ``env.pipeline_step``. Build it once per env: each
    call makes a new ``predict`` and so a new compilation of the planner.
    """

    if not hasattr(env, "qpos_qvel_from_obs"):
        raise ValueError(f"{env!r} has no qpos_qvel_from_obs; a perfect model needs it")

    def one(obs, action):
        qpos, qvel = env.qpos_qvel_from_obs(obs)
        data = env.pipeline_step(env.pipeline_init(qpos, qvel), action)
        return env.observe(data)

    def predict(params, obs, action, key):
        del params, key
        return jax.vmap(one)(obs, action)

    return DynamicsModel(predict=predict, params=())
