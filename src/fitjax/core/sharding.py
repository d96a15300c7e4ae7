"""Work split over a device mesh (``jax.sharding`` + ``shard_map``): FIT's labels, a batch of
relabelled states, independent seeds.

The same code runs on one device and on N (CPU host devices, GPUs, or every device of a
multi-host job after ``jax.distributed.initialize()``; docs/multi-device.md):

* :func:`shard_rows` wraps a function whose arguments and result have a leading row axis so
  that each device computes its share of the rows, inside or outside ``jit``. The PETS
  supervisor labels through it when given a mesh (``PetsSupervisor(..., label_mesh=...)``,
  ``RunConfig.label_devices``): trajectories (``label_start="sequential"``) or single states
  (``"scratch"``, ``"learner"``) are the rows.
* :func:`make_sharded_relabel` labels a batch of states from scratch with the planner, the
  states split over the mesh. Each state ``i`` is planned with ``jax.random.split(key, n)[i]``,
  the key :meth:`fitjax.supervisor.planner.Planner.relabel` gives it, so the actions equal the
  unsharded relabel's (``benchmarks/rollout_vs_relabel.py --devices`` times it).
* :func:`sharded_seeds` initialises one FIT (or PETS) state per key and runs iterations,
  ``vmap`` over seeds with the seed axis split over the mesh.

All pad the sharded axis to a multiple of the device count with copies of the last row and
drop the padding from the result. Every device runs its shard independently (``shard_map``:
no collectives); whatever is not split (the model parameters) is replicated.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from fitjax.core.chunks import pad_to_multiple

__all__ = ["make_mesh", "make_sharded_relabel", "shard_rows", "sharded_seeds"]


def make_mesh(axis_name: str = "states", devices: Sequence[Any] | None = None) -> Mesh:
    """A 1-D mesh over ``devices`` (default: all devices of all processes) named ``axis_name``."""
    devices = list(jax.devices() if devices is None else devices)
    return Mesh(np.asarray(devices, dtype=object), (axis_name,))


def _axis(mesh: Mesh) -> tuple[str, int]:
    if len(mesh.axis_names) != 1:
        raise ValueError(f"want a 1-D mesh, got axes {mesh.axis_names} of shape {dict(mesh.shape)}")
    name = mesh.axis_names[0]
    return name, int(mesh.shape[name])


def shard_rows(fn: Callable, mesh: Mesh, replicated: int = 1, multiple: int = 1) -> Callable:
    """``fn`` with its rows split over the devices of the 1-D ``mesh``.

    ``fn(*fixed, *rows) -> out``: the first ``replicated`` positional arguments (pytrees: a
    model, its parameters) go to every device whole; every leaf of the other arguments has the
    same leading row count ``N``, and so does every leaf of ``out``; row ``i`` of ``out`` must
    depend on row ``i`` of the inputs only (each device sees its own rows). The rows are padded
    with copies of the last row to a multiple of ``multiple`` x the device count, each device
    calls ``fn`` on its block of rows, and the padding is dropped.

    The wrapped function is traceable: call it inside ``jit`` (FIT's step) or ``vmap``. Inputs
    and result are constrained to be replicated over the mesh, so only ``fn`` itself is split
    and the computation around it is left as it is. Each device compiles ``fn`` for its block's
    shape: when that shape equals the unsharded call's (``multiple`` can arrange it for a
    chunked ``fn``), the rows come out bit for bit the same.
    """
    name, num_devices = _axis(mesh)
    if replicated < 0 or multiple < 1:
        raise ValueError(f"shard_rows: replicated must be >= 0 and multiple >= 1, got {replicated}, {multiple}")
    whole = NamedSharding(mesh, P())

    def sharded(*args):
        if len(args) <= replicated:
            raise ValueError(f"shard_rows: {len(args)} argument(s), but the first {replicated} are replicated")
        fixed, rows = args[:replicated], args[replicated:]
        counts = {jnp.shape(x)[0] if jnp.ndim(x) else None for x in jax.tree.leaves(rows)}
        if len(counts) != 1 or None in counts:
            raise ValueError(f"shard_rows: the row arguments' leading sizes differ or are missing: {counts}")
        (n,) = counts
        padded = jax.tree.map(
            lambda x: pad_to_multiple(jax.lax.with_sharding_constraint(x, whole), multiple * num_devices), rows
        )
        mapped = jax.shard_map(
            fn,
            mesh=mesh,
            in_specs=(P(),) * replicated + (P(name),) * len(rows),
            out_specs=P(name),
            check_vma=False,
        )
        out = mapped(*fixed, *padded)
        return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x[:n], whole), out)

    return sharded


def make_sharded_relabel(planner, mesh: Mesh | None = None, chunk: int | None = None) -> Callable[..., jax.Array]:
    """``relabel(model, states[N, O], key) -> actions[N, A]``: the first planned actions, the
    states split over ``mesh``. Build it once and call it repeatedly (its compiled functions
    live in the returned closure, one per per-device chunk size).

    ``planner`` comes from :func:`fitjax.supervisor.planner.make_planner`, ``model`` is a
    ``DynamicsModel`` (replicated on every device). ``mesh`` is a 1-D mesh (default: all
    devices, axis ``"states"``). ``chunk``: states per vmapped chunk on each device (default:
    the planner's ``PlannerConfig.relabel_chunk``, which reproduces the unsharded relabel
    exactly). Returns a host-addressable array when the mesh is local; on a multi-host mesh
    the result is a global array sharded like the states.
    """
    mesh = make_mesh("states") if mesh is None else mesh
    chunk = planner.config.relabel_chunk if chunk is None else chunk
    name, num_devices = _axis(mesh)
    spec = NamedSharding(mesh, P(name))
    compiled: dict[int, Callable] = {}

    def sharded_fn(local_chunk: int) -> Callable:
        if local_chunk not in compiled:

            def local(model, states, keys):
                return planner.relabel_keyed(model, states, keys, chunk=local_chunk)

            mapped = jax.shard_map(
                local, mesh=mesh, in_specs=(P(), P(name), P(name)), out_specs=P(name), check_vma=False
            )
            compiled[local_chunk] = jax.jit(mapped, out_shardings=spec)
        return compiled[local_chunk]

    def relabel(model, states, key) -> jax.Array:
        states = jnp.asarray(states, jnp.float32)
        n = states.shape[0]
        keys = jax.random.split(key, n)  # the keys planner.relabel gives each state
        padded = pad_to_multiple(states, num_devices)
        padded_keys = pad_to_multiple(keys, num_devices)
        fn = sharded_fn(min(chunk, padded.shape[0] // num_devices))
        return fn(model, jax.device_put(padded, spec), jax.device_put(padded_keys, spec))[:n]

    return relabel


def sharded_seeds(init: Callable, step: Callable, keys, mesh: Mesh | None = None, num_steps: int = 1):
    """Run several seeds of a pure ``init(key) -> state`` / ``step(state) -> (state, metrics)``
    pair (``fitjax.algorithms.fit.make_fit`` or ``fitjax.algorithms.pets.make_pets``), the seed axis split over
    ``mesh`` (default: all devices, axis ``"seeds"``).

    Returns ``(states, metrics)``: the states after ``num_steps`` iterations with a leading
    seed axis ``[S, ...]`` and the metrics stacked ``[num_steps, S, ...]``. Equal to
    ``jax.vmap`` over the seeds on one device (each device vmaps its own seeds).
    """
    mesh = make_mesh("seeds") if mesh is None else mesh
    name, num_devices = _axis(mesh)
    if num_steps < 0:
        raise ValueError(f"num_steps must be >= 0, got {num_steps}")
    keys = jnp.asarray(keys)
    s = keys.shape[0]
    padded = jax.device_put(pad_to_multiple(keys, num_devices), NamedSharding(mesh, P(name)))

    def local(local_keys):
        states = jax.vmap(init)(local_keys)

        def body(st, _):
            return jax.vmap(step)(st)

        states, metrics = jax.lax.scan(body, states, None, length=num_steps)
        return states, metrics

    out_specs = (P(name), P(None, name))
    mapped = jax.shard_map(local, mesh=mesh, in_specs=(P(name),), out_specs=out_specs, check_vma=False)
    states, metrics = jax.jit(mapped)(padded)
    return (jax.tree.map(lambda x: x[:s], states), jax.tree.map(lambda x: x[:, :s], metrics))
