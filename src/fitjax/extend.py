"""Extending a run to more iterations: grow a FIT/PETS state's fixed-capacity buffers.

A run's buffers are sized by ``RunConfig.iterations`` (FIT: the supervisor's transitions,
the DAgger aggregate and ``learner_history``; PETS: the transitions). :func:`grow_state` pads
them with zero rows to the shapes of a config with more iterations, which is exactly what a
run created with that many iterations holds after the same number of steps: the unused rows
of a buffer are zeros, and every random draw over buffer rows is made per row
(:func:`fitjax.buffer.per_row_uniform`), so nothing the algorithms compute depends on the
capacity. A grown run therefore continues as the longer run would have (up to float rounding
in reductions over the padded rows); see ``docs/extending-runs.md``.

:func:`restore_latest` restores a run folder's newest valid checkpoint whether it was written
before or after an extension, and grows it to the current config.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import jax
import jax.numpy as jnp

from fitjax.buffer import buffer_grow
from fitjax.config import RunConfig
from fitjax.fit import FitState, make_fit
from fitjax.pets import PetsState, make_pets


def state_shapes(config: RunConfig, env) -> Any:
    """``jax.eval_shape`` of the algorithm's ``init`` for ``config``: the state's shapes."""
    init, _ = (make_fit if config.algo == "fit" else make_pets)(config, env)
    return jax.eval_shape(init, jax.random.PRNGKey(0))


def _grow_leading(x, rows: int):
    x = jnp.asarray(x)
    if rows < x.shape[0]:
        raise ValueError(f"cannot shrink an array from {x.shape[0]} to {rows} rows")
    return jnp.concatenate([x, jnp.zeros((rows - x.shape[0], *x.shape[1:]), x.dtype)])


def _signature(tree):
    return (jax.tree.structure(tree),
            [(tuple(jnp.shape(x)), jnp.dtype(x.dtype)) for x in jax.tree.leaves(tree)])


def grow_state(state: FitState | PetsState, config: RunConfig, env, like: Any = None
               ) -> FitState | PetsState:
    """``state`` (of the same run, created with at most ``config.iterations`` iterations) with
    its buffers (and FIT's ``learner_history``) grown with zero rows to ``config``'s shapes;
    sizes, overflow flags and everything else are kept. Pure; ``like`` (optional) is
    :func:`state_shapes` of ``config`` if already at hand.

    Raises ``ValueError`` when the state would have to shrink or differs from ``config``'s
    state in anything but the iteration-sized axes (another env, preset or learner)."""
    like = state_shapes(config, env) if like is None else like
    if isinstance(state, FitState) != isinstance(like, FitState):
        raise ValueError(f"cannot grow a {type(state).__name__} to a {config.algo} run")
    if _signature(state) == _signature(like):
        return state
    grown = state.replace(transitions=buffer_grow(state.transitions, like.transitions.capacity))
    if isinstance(state, FitState):
        rows = jax.tree.leaves(like.learner_history)[0].shape[0]
        grown = grown.replace(
            dagger=buffer_grow(state.dagger, like.dagger.capacity),
            learner_history=jax.tree.map(lambda h: _grow_leading(h, rows), state.learner_history))
    if _signature(grown) != _signature(like):
        raise ValueError("the state does not match the configuration in more than its "
                         "iteration count (different env, preset or learner?)")
    return grown


def restore_latest(ckpt_dir: str, config: RunConfig, env,
                   previous_iterations: Sequence[int] = (), like: Any = None
                   ) -> tuple[Any, int, list[tuple[int, str]]]:
    """``(state, step, skipped)`` like :func:`fitjax.checkpoint.restore_latest_valid` for a run
    now configured as ``config``: each checkpoint (newest first) is tried with ``config``'s
    shapes and then with those of the run's earlier iteration counts ``previous_iterations``
    (config.json's ``extended_from``), and the state restored is grown to ``config``."""
    from fitjax import checkpoint

    like = state_shapes(config, env) if like is None else like
    earlier = [state_shapes(dataclasses.replace(config, iterations=n), env)
               for n in sorted(set(previous_iterations), reverse=True)
               if n < config.iterations]
    state, step, skipped = checkpoint.restore_latest_valid(ckpt_dir, like, tuple(earlier))
    state = grow_state(state, config, env, like)
    return state, step, skipped
