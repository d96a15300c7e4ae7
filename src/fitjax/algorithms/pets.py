"""The PETS baseline (Chua et al. 2018) as a pure ``init``/``step`` pair: the supervisor's
controller collects every rollout itself (on-policy model data). The "PETS" column of the
paper's Table 1.

``collection_return`` is the return of the controller's episode that collected the iteration's
data; the ``pets`` evaluation (:mod:`fitjax.algorithms.evaluation`) scores the controller of the
refit supervisor on the run's fixed evaluation episodes: the same protocol and, for the same
seed, the same episodes as FIT's supervisor. Any :class:`fitjax.protocols.Supervisor` plugs in
(``make_pets(config, env, supervisor=...)``); by default the PETS supervisor of ``config``."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from fitjax.algorithms import evaluation
from fitjax.algorithms.config import RunConfig
from fitjax.core.buffer import Buffer
from fitjax.core.stats import nonfinite
from fitjax.protocols import check_env, check_supervisor
from fitjax.supervisor import supervisor_from_config


@struct.dataclass
class PetsState:
    key: jax.Array
    iteration: jax.Array
    supervisor: Any
    eval_key: jax.Array  # constant: the run's evaluation episodes


def make_pets(config: RunConfig, env, supervisor=None) -> evaluation.Algorithm:
    """``init, step``: the supervisor starts (PETS: one uniform-random rollout), then per
    iteration one episode of its controller, its transitions observed, and an update."""
    config.validate()
    check_env(env)
    sup = check_supervisor(supervisor_from_config(config, env) if supervisor is None else supervisor)

    def init(key: jax.Array) -> PetsState:
        eval_key = evaluation.evaluation_key(key)
        key, sup_key = jax.random.split(key)
        return PetsState(
            key=key,
            iteration=jnp.zeros((), jnp.int32),
            supervisor=sup.init(sup_key, config.iterations * env.horizon),
            eval_key=eval_key,
        )

    def step(state: PetsState) -> tuple[PetsState, dict]:
        key, roll_key, train_key = jax.random.split(state.key, 3)
        reset_key, plan_key = jax.random.split(roll_key)
        traj = sup.episode(state.supervisor, reset_key, plan_key)
        traj = jax.tree.map(lambda x: x[None], traj)  # one episode -> batch of one
        sup_state, model_metrics = sup.update(sup.observe(state.supervisor, traj), train_key)
        new_state = PetsState(key=key, iteration=state.iteration + 1, supervisor=sup_state, eval_key=state.eval_key)
        model_data = getattr(sup_state, "transitions", None)
        overflowed = model_data.overflowed if isinstance(model_data, Buffer) else jnp.zeros((), bool)
        metrics = {
            "iteration": state.iteration + 1,
            "collection_return": traj.returns.mean(),
            "overflowed": overflowed,
            "nonfinite": nonfinite(sup.labeller(sup_state)),
            **model_metrics,
        }
        return new_state, metrics

    evaluations = evaluation.supervisor_evaluations(config, env, sup, "pets")
    return evaluation.Algorithm(init=init, step=step, evaluations=evaluations, supervisor=sup)
