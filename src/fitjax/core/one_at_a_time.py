"""Functions that run one batch element at a time when vmapped (``lax.map`` under ``vmap``).

Vmapped seeds (``python train.py --seeds 0 1 2``) must give each seed exactly the numbers of a
lone run. XLA compiles a vmapped program from other shapes, and its algebraic simplifier
rewrites some expressions by shape: Adam's bias corrections, a division by a broadcast scalar
in a lone run, become a division by a broadcast per-seed vector under ``vmap``, which XLA turns
into a multiplication by its reciprocal. The results differ in the last bit and training
amplifies it (docs/decisions.md, "Vmapped seeds equal lone runs").

:func:`one_at_a_time` marks a function whose vmapped form should be the lone function applied
to each element in turn (``lax.map``): the same shapes, so the same compiled arithmetic.
Without ``vmap`` it computes ``fn`` (in a lone run XLA may fuse the wrapped call differently,
so the last bits can change against an unwrapped ``fn``). The model fit, the learner's fit and the
evaluations use it; on CPU the sequential model fit is also no slower than the batched one
(measured in the decision).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp


def one_at_a_time(fn: Callable) -> Callable:
    """``fn`` (positional pytree arguments, pytree result) that, under ``jax.vmap``, maps the
    unbatched ``fn`` over the batch with ``lax.map``; arguments without the batch axis are
    shared by every element."""

    @jax.custom_batching.custom_vmap
    def run(*args):
        return fn(*args)

    @run.def_vmap
    def rule(axis_size, in_batched, *args):
        def batched(tree, flags):
            return jax.tree.map(lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *jnp.shape(x))), tree, flags)

        stacked = tuple(batched(a, flags) for a, flags in zip(args, in_batched))
        out = jax.lax.map(lambda a: run(*a), stacked)
        return out, jax.tree.map(lambda _: True, out)

    return run
