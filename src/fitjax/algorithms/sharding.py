"""Relabelling and multi-seed FIT sharded over a device mesh (``jax.sharding`` + ``shard_map``).

The same code runs on one device and on N (CPU host devices, GPUs, or every device of a
multi-host job after ``jax.distributed.initialize()``):

* :func:`sharded_relabel` labels a batch of states with the planner, the states axis split
  over the mesh. Each state ``i`` is planned with ``jax.random.split(key, n)[i]``, the key
  :meth:`fitjax.supervisor.planner.Planner.relabel` gives it, so the actions equal the unsharded
  relabel's (bit for bit when the per-chunk batch matches; see ``chunk``).
* :func:`sharded_seeds` initialises one FIT (or PETS) state per key and runs iterations,
  ``vmap`` over seeds with the seed axis split over the mesh.

Both pad the sharded axis to a multiple of the device count with copies of the last row and
drop the padding from the result. Every device runs its shard independently (``shard_map``:
no collectives), the model parameters are replicated.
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

__all__ = ["make_mesh", "make_sharded_relabel", "sharded_relabel", "sharded_seeds"]


def make_mesh(axis_name: str = "states", devices: Sequence[Any] | None = None) -> Mesh:
    """A 1-D mesh over ``devices`` (default: all devices of all processes) named ``axis_name``."""
    devices = list(jax.devices() if devices is None else devices)
    return Mesh(np.asarray(devices, dtype=object), (axis_name,))


def _axis(mesh: Mesh) -> tuple[str, int]:
    if len(mesh.axis_names) != 1:
        raise ValueError(f"want a 1-D mesh, got axes {mesh.axis_names} of shape {dict(mesh.shape)}")
    name = mesh.axis_names[0]
    return name, int(mesh.shape[name])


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


def sharded_relabel(planner, model, states, key, mesh: Mesh | None = None, chunk: int | None = None):
    """One call of :func:`make_sharded_relabel` (compiles on every call: for repeated
    relabelling build the function once)."""
    return make_sharded_relabel(planner, mesh, chunk)(model, states, key)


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
