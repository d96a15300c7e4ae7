"""FIT (Follow the Improving Teacher), Algorithm 1 of the paper, as a pure ``init``/``step`` pair.

Each iteration i: roll out the learner pi_theta_i in the MJX environment; relabel every visited
state with the current supervisor psi_i in one batched call; append (s, psi_i(s)) to the
fixed-capacity DAgger aggregate; refit the learner on the aggregate; add the learner's
(off-policy) transitions to the supervisor's data and retrain its ensemble (psi_{i+1}); then
evaluate theta_{i+1} and psi_{i+1} on the run's fixed evaluation episodes
(:mod:`fitjax.algorithms.evaluation`). ``collection_return`` is the return of the rollout that
collected S_i (theta_i, before its refit). With ``supervisor_rollouts_every = K`` (not the
paper's method) psi_i also runs one MPC episode after iterations K, 2K, ..., added to its model
data only (``supervisor_rollout_return``; ``docs/table1.md`` measures it on Pusher). With
``planner.label_schedule_iterations`` the labels' CEM budget follows the measured label-learner
gap (``label_cem_iterations`` says which budget labelled S_i).

Every visited state is labelled with its own key, ``fold_in(label_key, row)`` for its row of
the aggregate, so another supervisor (the final one, for the regret) can label the same state
with the same random numbers.

``step`` is pure and jittable, and vmaps over seeds: ``jax.jit(jax.vmap(step))(states)``.

Cost note: the evaluations (learner every ``eval_every`` iterations, supervisor every
``eval_supervisor_every``) and DAgger beta mixing use ``lax.cond``. Under ``vmap`` (over seeds,
and over the parallel rollouts for beta mixing) a batched predicate turns ``cond`` into
``select``, so both branches run: vmapped seeds pay for the supervisor's MPC evaluation every
iteration, beta > 0 plans at every collection step, and a label schedule runs both budgets.
The results are the same; for cheap vmapped runs set ``eval_supervisor_every=0`` and evaluate with
:func:`fitjax.algorithms.evaluation.mpc_episodes` separately.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from fitjax.algorithms import evaluation
from fitjax.algorithms.config import RunConfig
from fitjax.core.buffer import Buffer, buffer_add, buffer_init, buffer_set
from fitjax.core.rollout import batched_episodes
from fitjax.core.stats import nonfinite
from fitjax.learners import LearnerState, make_learner
from fitjax.supervisor import (
    Supervisor,
    add_transitions,
    make_supervisor,
    row_keys,
    supervisor_label_key,
)
from fitjax.supervisor.network import EnsembleState
from fitjax.supervisor.planner import make_planner


@struct.dataclass
class FitState:
    """Everything that changes during FIT. PRNG keys are raw uint32 arrays."""

    key: jax.Array
    iteration: jax.Array  # int32: iterations completed
    learner: LearnerState
    ensemble: EnsembleState  # psi_{i+1} after step i
    labeller: EnsembleState  # the ensemble that labelled the newest S_i (no optimiser state)
    transitions: Buffer  # supervisor's model data: random start + every learner transition
    dagger: Buffer  # aggregate (obs, label, first_label) in iteration order: rows of S_i
    learner_history: Any  # theta_i stacked over iterations (the params that collected S_i)
    label_key: jax.Array  # constant: row r of the aggregate is labelled with fold_in(label_key, r)
    eval_key: jax.Array  # constant: the run's evaluation episodes (fitjax.algorithms.evaluation)
    # whether the label-learner gap has ever been below planner.label_schedule_gap (from then on
    # the label schedule's small budget); whether the newest S_i was labelled with its larger one
    label_gap_was_small: jax.Array
    labelled_far: jax.Array


# fold_in constant of the supervisor's own training episodes (supervisor_rollouts_every), apart
# from the learner's rollout keys
_SUPERVISOR_ROLLOUT_STREAM = 0x73757072  # "supr"


def _flat(x):
    return x.reshape((-1,) + x.shape[2:])


def labeller_state(ensemble: EnsembleState) -> EnsembleState:
    """What a supervisor needs to label: the ensemble without its optimiser state."""
    return ensemble.replace(opt_state=None)


def make_fit(config: RunConfig, env) -> tuple[Callable, Callable]:
    """``(init, step)`` for FIT on ``env``: ``init(key) -> FitState``,
    ``step(state) -> (state, metrics)``; both pure, no I/O."""
    config.validate()
    sup: Supervisor = make_supervisor(env, config.ensemble, config.planner)
    scheduled = config.planner.scheduled
    far_planner = make_planner(env, config.planner.labelling_while_far()) if scheduled else sup.planner
    learner = make_learner(config.learner, env.observation_size, env.action_size, env.action_low, env.action_high)
    horizon, rollouts = env.horizon, config.rollouts_per_iteration
    per_iteration = horizon * rollouts
    dagger_capacity = config.iterations * per_iteration
    supervisor_every = config.supervisor_rollouts_every
    supervisor_episodes = config.iterations // supervisor_every if supervisor_every else 0
    model_capacity = horizon * (config.random_rollouts + supervisor_episodes) + dagger_capacity
    mixing = config.beta > 0.0

    def collection_policy(params, obs, key):
        learner_params, model, beta = params
        action = learner.act(learner_params, obs, key)
        if not mixing:
            return action
        coin_key, plan_key = jax.random.split(key)
        init_mean = jnp.broadcast_to(
            (jnp.asarray(env.action_low) + jnp.asarray(env.action_high)) / 2, (config.planner.horizon, env.action_size)
        )
        use_supervisor = jax.random.uniform(coin_key) < beta
        return jax.lax.cond(
            use_supervisor,
            lambda: sup.planner.plan(model, obs, plan_key, init_mean)[0][0],
            lambda: action,
        )

    def label(model, learner_params, obs, keys, far):
        """Labels ``[R, T, A]`` of trajectories ``obs[R, T, O]`` (the learner's clipped actions
        there are the warm starts of ``label_start="learner"``); ``far``: with the label
        schedule's budget for a large label-learner gap."""
        actions = jax.vmap(jax.vmap(lambda o: learner.act(learner_params, o, None)))(obs)
        if not scheduled:
            return sup.planner.label_trajectories(model, obs, actions, keys)
        return jax.lax.cond(
            far,
            lambda: far_planner.label_trajectories(model, obs, actions, keys),
            lambda: sup.planner.label_trajectories(model, obs, actions, keys),
        )

    num_resets = max(
        config.eval_episodes if config.eval_every else 0,
        config.eval_supervisor_episodes if config.eval_supervisor_every else 0,
    )

    def init(key: jax.Array) -> FitState:
        eval_key = evaluation.evaluation_key(key)
        label_key = supervisor_label_key(key)
        key, sup_key, learner_key = jax.random.split(key, 3)
        ensemble_state, transitions, _ = sup.start(sup_key, model_capacity, config.random_rollouts)
        learner_state = learner.init(learner_key)
        obs = jnp.zeros((env.observation_size,), jnp.float32)
        act = jnp.zeros((env.action_size,), jnp.float32)
        dagger = buffer_init(dagger_capacity, {"obs": obs, "label": act, "first_label": act})
        history = jax.tree.map(
            lambda p: jnp.zeros((config.iterations, *jnp.shape(p)), jnp.asarray(p).dtype),
            learner_state.params,
        )
        return FitState(
            key=key,
            iteration=jnp.zeros((), jnp.int32),
            learner=learner_state,
            ensemble=ensemble_state,
            labeller=labeller_state(ensemble_state),
            transitions=transitions,
            dagger=dagger,
            learner_history=history,
            label_key=label_key,
            eval_key=eval_key,
            label_gap_was_small=jnp.zeros((), bool),
            labelled_far=jnp.zeros((), bool),
        )

    def step(state: FitState) -> tuple[FitState, dict]:
        # two slots once held the label keys (now per row, from label_key): kept so that the
        # other keys of a seed stay where they were
        key, roll_key, _, _, fit_key, train_key, eval_key = jax.random.split(state.key, 7)
        model = sup.ensemble.dynamics_model(state.ensemble)  # psi_i
        i = state.iteration
        beta = config.beta * config.beta_decay ** i.astype(jnp.float32)

        # 1. roll out the learner (optionally mixing in supervisor actions, DAgger beta)
        traj = batched_episodes(env, collection_policy, (state.learner.params, model, beta), roll_key, rollouts)
        history = jax.tree.map(
            lambda h, p: jax.lax.dynamic_update_index_in_dim(h, p, jnp.minimum(i, config.iterations - 1), 0),
            state.learner_history,
            state.learner.params,
        )
        # 2. the supervisor labels every visited state in one batched call (each plan started
        # as config.planner.label_start says: from scratch, from theta_i's own actions, or
        # from MPC's shifted plan along the trajectory)
        states = _flat(traj.obs)
        rows = i * per_iteration + jnp.arange(per_iteration)
        far = ~state.label_gap_was_small
        labels = _flat(
            label(
                model,
                state.learner.params,
                traj.obs,
                row_keys(state.label_key, rows).reshape(rollouts, horizon, -1),
                far,
            )
        )
        gap = jnp.mean(jnp.sum((labels - _flat(traj.actions)) ** 2, -1))
        dagger = buffer_add(state.dagger, {"obs": states, "label": labels, "first_label": labels})
        if config.refresh_labels:
            episodes = dagger_capacity // horizon
            keys = row_keys(state.label_key, jnp.arange(dagger_capacity)).reshape(episodes, horizon, -1)
            refreshed = label(model, state.learner.params, dagger.data["obs"].reshape(episodes, horizon, -1), keys, far)
            dagger = buffer_set(dagger, "label", _flat(refreshed))
        # 3. refit the learner on the aggregate
        learner_state, learner_metrics = learner.fit(state.learner, dagger, fit_key)
        # 4. retrain the supervisor on all learner transitions so far (psi_{i+1})
        transitions = add_transitions(state.transitions, traj)
        transitions, supervisor_rollout = supervisor_rollout_data(transitions, model, roll_key, i + 1)
        ensemble_state, model_metrics = sup.ensemble.train(state.ensemble, transitions, train_key)

        # 5. evaluate theta_{i+1} and psi_{i+1} on the run's fixed evaluation episodes
        evals = evaluate(
            learner_state.params, sup.ensemble.dynamics_model(ensemble_state), state.eval_key, eval_key, i + 1
        )

        new_state = FitState(
            key=key,
            iteration=i + 1,
            learner=learner_state,
            ensemble=ensemble_state,
            labeller=labeller_state(state.ensemble),
            transitions=transitions,
            dagger=dagger,
            learner_history=history,
            label_key=state.label_key,
            eval_key=state.eval_key,
            label_gap_was_small=state.label_gap_was_small | (gap < config.planner.label_schedule_gap),
            labelled_far=far & scheduled,
        )
        metrics = {
            "iteration": i + 1,
            "collection_return": traj.returns.mean(),
            **evals,
            **supervisor_rollout,
            "label_learner_gap": gap,
            "label_cem_iterations": jnp.where(
                far & scheduled, config.planner.label_schedule_iterations, config.planner.labels.iterations
            ),
            "dataset_size": dagger.size,
            "model_size": transitions.size,
            "overflowed": dagger.overflowed | transitions.overflowed,
            "nonfinite": nonfinite((learner_state.params, ensemble_state.params, labels)),
            **{f"learner/{k}": v for k, v in learner_metrics.items()},
            **{f"model/{k}": v for k, v in model_metrics.items()},
        }
        return new_state, metrics

    def supervisor_rollout_data(transitions, model, roll_key, iteration):
        """``supervisor_rollouts_every``: psi_i's MPC episode added to its model data when due."""
        if not supervisor_every:
            return transitions, {}
        key = jax.random.fold_in(roll_key, _SUPERVISOR_ROLLOUT_STREAM)

        def rollout(buffer):
            episode = jax.tree.map(lambda x: x[None], sup.planner.mpc_episode(model, key))
            return add_transitions(buffer, episode), episode.returns.mean()

        due = (iteration % supervisor_every) == 0
        transitions, ret = jax.lax.cond(due, rollout, lambda b: (b, jnp.float32(jnp.nan)), transitions)
        return transitions, {"supervisor_rollout_return": ret}

    def evaluate(learner_params, model, run_eval_key, key, iteration) -> dict:
        out = {}
        learner_key, mpc_key = jax.random.split(key)
        resets = evaluation.reset_keys(run_eval_key, num_resets) if num_resets else None
        if config.eval_every:
            out.update(
                evaluation.when(
                    evaluation.is_due(iteration, config.eval_every, config.iterations),
                    lambda: evaluation.summary(
                        env,
                        evaluation.policy_episodes(
                            env, learner.act, learner_params, resets[: config.eval_episodes], learner_key
                        ),
                        "learner",
                    ),
                )
            )
        if config.eval_supervisor_every:
            out.update(
                evaluation.when(
                    evaluation.is_due(iteration, config.eval_supervisor_every, config.iterations),
                    lambda: evaluation.summary(
                        env,
                        evaluation.mpc_episodes(sup.planner, model, resets[: config.eval_supervisor_episodes], mpc_key),
                        "supervisor",
                    ),
                )
            )
        return out

    return init, step
