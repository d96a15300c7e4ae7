"""FIT (Follow the Improving Teacher), Algorithm 1 of the paper, as a pure ``init``/``step`` pair.

One ``step`` is one iteration i:

1. **collect** — roll out the learner pi_theta_i in the task;
2. **label** — the supervisor psi_i labels every visited state in one batched call;
3. **aggregate** — append (s, psi_i(s)) to the fixed-capacity DAgger aggregate;
4. **refit the learner** on the aggregate (theta_{i+1});
5. **refit the supervisor** on the learner's (off-policy) transitions (psi_{i+1}).

Any :class:`fitjax.protocols.Learner` and :class:`fitjax.protocols.Supervisor` plug in
(``make_fit(config, env, learner=..., supervisor=...)``); by default the learner of
``config.learner`` and the PETS supervisor of ``config.ensemble`` / ``config.planner``.
Evaluation is not part of the step: :func:`make_fit` also returns the evaluations
(:mod:`fitjax.algorithms.evaluation`), pure functions of the state that the driver calls on
their schedule, so vmapped seeds never pay for an evaluation they did not ask for.

Options that are not the paper's method, each off by default: DAgger beta mixing (``beta``:
the supervisor acts with probability beta_i while collecting), ``refresh_labels`` (relabel the
whole aggregate with the newest supervisor) and ``supervisor_rollouts_every = K`` (the
supervisor also runs one episode of its own after iterations K, 2K, ..., added to its model
data only).

Every visited state is labelled with its own key, ``fold_in(label_key, row)`` for its row of
the aggregate, so another supervisor (the final one, for the regret) can label the same state
with the same random numbers. ``step`` is pure and jittable, and vmaps over seeds.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from fitjax.algorithms import evaluation
from fitjax.algorithms.config import RunConfig
from fitjax.core.buffer import Buffer, buffer_add, buffer_init, buffer_set
from fitjax.core.rollout import batched_episodes
from fitjax.core.stats import nonfinite
from fitjax.learners import make_learner
from fitjax.protocols import check_env, check_learner, check_supervisor
from fitjax.supervisor import row_keys, supervisor_from_config, supervisor_label_key


@struct.dataclass
class FitState:
    """Everything that changes during FIT. PRNG keys are raw uint32 arrays."""

    key: jax.Array
    iteration: jax.Array  # int32: iterations completed
    learner: Any  # the learner's state (``.params``: theta_{i+1} after step i)
    supervisor: Any  # the supervisor's state (psi_{i+1} after step i)
    labeller: Any  # what labelled the newest S_i: ``supervisor.labeller(psi_i)``
    dagger: Buffer  # aggregate (obs, label, first_label, iteration) in iteration order
    learner_history: Any  # theta_i stacked over iterations (the params that collected S_i)
    label_key: jax.Array  # constant: row r of the aggregate is labelled with fold_in(label_key, r)
    eval_key: jax.Array  # constant: the run's evaluation episodes (fitjax.algorithms.evaluation)


# fold_in constant of the supervisor's own training episodes (supervisor_rollouts_every), apart
# from the learner's rollout keys
_SUPERVISOR_ROLLOUT_STREAM = 0x73757072  # "supr"

# Fixed slots of one 7-way split: a stream keeps its values when another is added or removed.
_STEP_SLOTS = 7
_STEP_STREAMS = {"carry": 0, "rollout": 1, "learner": 4, "model": 5}


def step_keys(key: jax.Array) -> dict[str, jax.Array]:
    """One FIT step's keys by stream name: ``split(key, 7)[slot]``, exact whatever
    ``jax_threefry_partitionable`` says (slots 2, 3 and 6 are free)."""
    keys = jax.random.split(key, _STEP_SLOTS)
    return {name: keys[slot] for name, slot in _STEP_STREAMS.items()}


def _flat(x):
    return x.reshape((-1,) + x.shape[2:])


def default_learner(config: RunConfig, env):
    """The learner ``config.learner`` describes, for ``env``'s observations and action bounds."""
    return make_learner(config.learner, env.observation_size, env.action_size, env.action_low, env.action_high)


def make_fit(config: RunConfig, env, learner=None, supervisor=None) -> evaluation.Algorithm:
    """FIT on ``env`` with ``learner`` and ``supervisor`` (defaults: ``config``'s learner and the
    PETS supervisor). Returns an :class:`~fitjax.algorithms.evaluation.Algorithm`, which unpacks
    as ``init, step``: ``init(key) -> FitState``, ``step(state) -> (state, metrics)``; both pure."""
    config.validate()
    check_env(env)
    learner = check_learner(default_learner(config, env) if learner is None else learner)
    sup = check_supervisor(supervisor_from_config(config, env) if supervisor is None else supervisor)
    horizon, rollouts = env.horizon, config.rollouts_per_iteration
    per_iteration = horizon * rollouts
    dagger_capacity = config.iterations * per_iteration
    supervisor_every = config.supervisor_rollouts_every
    supervisor_episodes = config.iterations // supervisor_every if supervisor_every else 0
    mixing = config.beta > 0.0

    def collection_policy(params, obs, key):
        learner_params, sup_state, beta = params
        action = learner.act(learner_params, obs, key)
        if not mixing:
            return action
        coin_key, plan_key = jax.random.split(key)
        use_supervisor = jax.random.uniform(coin_key) < beta
        return jax.lax.cond(use_supervisor, lambda: sup.act(sup_state, obs, plan_key), lambda: action)

    def label(sup_state, learner_params, obs, keys):
        """``(sup_state, labels [R, T, A], metrics)`` of trajectories ``obs [R, T, O]``; the
        learner's clipped actions there go with them (warm starts, the label-learner gap)."""
        actions = jax.vmap(jax.vmap(lambda o: learner.act(learner_params, o, None)))(obs)
        return sup.label(sup_state, obs, actions, keys)

    def init(key: jax.Array) -> FitState:
        eval_key = evaluation.evaluation_key(key)
        label_key = supervisor_label_key(key)
        key, sup_key, learner_key = jax.random.split(key, 3)
        sup_state = sup.init(sup_key, dagger_capacity + horizon * supervisor_episodes)
        learner_state = learner.init(learner_key)
        obs = jnp.zeros((env.observation_size,), jnp.float32)
        act = jnp.zeros((env.action_size,), jnp.float32)
        example = {"obs": obs, "label": act, "first_label": act, "iteration": jnp.zeros((), jnp.int32)}
        history = jax.tree.map(
            lambda p: jnp.zeros((config.iterations, *jnp.shape(p)), jnp.asarray(p).dtype),
            learner_state.params,
        )
        return FitState(
            key=key,
            iteration=jnp.zeros((), jnp.int32),
            learner=learner_state,
            supervisor=sup_state,
            labeller=sup.labeller(sup_state),
            dagger=buffer_init(dagger_capacity, example),
            learner_history=history,
            label_key=label_key,
            eval_key=eval_key,
        )

    def step(state: FitState) -> tuple[FitState, dict]:
        keys = step_keys(state.key)
        key, roll_key, fit_key, train_key = keys["carry"], keys["rollout"], keys["learner"], keys["model"]
        i = state.iteration
        beta = config.beta * config.beta_decay ** i.astype(jnp.float32)
        sup_before = state.supervisor  # psi_i

        # 1. collect: roll out the learner (optionally mixing in supervisor actions, beta)
        traj = batched_episodes(env, collection_policy, (state.learner.params, sup_before, beta), roll_key, rollouts)
        history = jax.tree.map(
            lambda h, p: jax.lax.dynamic_update_index_in_dim(h, p, jnp.minimum(i, config.iterations - 1), 0),
            state.learner_history,
            state.learner.params,
        )
        # 2. label every visited state in one batched call, each with its row's key
        rows = i * per_iteration + jnp.arange(per_iteration)
        keys = row_keys(state.label_key, rows).reshape(rollouts, horizon, -1)
        sup_state, labels, label_metrics = label(sup_before, state.learner.params, traj.obs, keys)
        labels = _flat(labels)
        gap = jnp.mean(jnp.sum((labels - _flat(traj.actions)) ** 2, -1))
        # 3. aggregate
        batch = {
            "obs": _flat(traj.obs),
            "label": labels,
            "first_label": labels,
            "iteration": jnp.full((per_iteration,), i + 1, jnp.int32),
        }
        dagger = buffer_add(state.dagger, batch)
        if config.refresh_labels:
            episodes = dagger_capacity // horizon
            all_keys = row_keys(state.label_key, jnp.arange(dagger_capacity)).reshape(episodes, horizon, -1)
            all_obs = dagger.data["obs"].reshape(episodes, horizon, -1)
            _, refreshed, _ = label(sup_before, state.learner.params, all_obs, all_keys)
            dagger = buffer_set(dagger, "label", _flat(refreshed))
        # 4. refit the learner on the aggregate
        learner_state, learner_metrics = learner.fit(state.learner, dagger, fit_key)
        # 5. refit the supervisor on every learner transition so far (psi_{i+1})
        sup_state = sup.observe(sup_state, traj)
        sup_state, supervisor_rollout = supervisor_rollout_data(sup_state, roll_key, i + 1)
        sup_state, model_metrics = sup.update(sup_state, train_key)

        new_state = FitState(
            key=key,
            iteration=i + 1,
            learner=learner_state,
            supervisor=sup_state,
            labeller=sup.labeller(sup_before),
            dagger=dagger,
            learner_history=history,
            label_key=state.label_key,
            eval_key=state.eval_key,
        )
        overflowed = dagger.overflowed
        model_data = getattr(sup_state, "transitions", None)
        if isinstance(model_data, Buffer):
            overflowed = overflowed | model_data.overflowed
        metrics = {
            "iteration": i + 1,
            "collection_return": traj.returns.mean(),
            **supervisor_rollout,
            "label_learner_gap": gap,
            **label_metrics,
            "dataset_size": dagger.size,
            "overflowed": overflowed,
            "nonfinite": nonfinite((learner_state.params, sup.labeller(sup_state), labels)),
            **{f"learner/{k}": v for k, v in learner_metrics.items()},
            **model_metrics,
        }
        return new_state, metrics

    def supervisor_rollout_data(sup_state, roll_key, iteration):
        """``supervisor_rollouts_every``: psi_i's own episode added to its data when due."""
        if not supervisor_every:
            return sup_state, {}
        reset_key, plan_key = jax.random.split(jax.random.fold_in(roll_key, _SUPERVISOR_ROLLOUT_STREAM))

        def rollout(s):
            episode = sup.episode(s, reset_key, plan_key)
            return sup.observe(s, jax.tree.map(lambda x: x[None], episode)), episode.returns

        due = (iteration % supervisor_every) == 0
        sup_state, ret = jax.lax.cond(due, rollout, lambda s: (s, jnp.float32(jnp.nan)), sup_state)
        return sup_state, {"supervisor_rollout_return": ret}

    evaluations = (
        *evaluation.learner_evaluations(config, env, learner, "learner"),
        *evaluation.supervisor_evaluations(config, env, sup, "supervisor"),
    )
    return evaluation.Algorithm(
        init=init,
        step=step,
        evaluations=evaluations,
        learner=learner,
        supervisor=sup,
    )
