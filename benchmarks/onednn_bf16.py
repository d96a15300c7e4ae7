"""Can the planner's network reach this CPU's bf16 matrix units (AMX) from JAX?

XLA:CPU runs the ensemble's matmuls through its own kernels; bf16 inputs there are slower than
float32 (``docs/performance.md``), and no XLA option measured here changes that. oneDNN, the
library behind PyTorch's CPU matmuls, runs bf16 on AMX. This benchmark times one planning
step's forward pass of the PE ensemble (the dense layers and swish activations of all members,
``population x particles`` rows split over the members, the shapes of a real plan) four ways,
interleaved in one process on one core:

1. ``xla f32``: the project's own layers (:class:`fitjax.supervisor.network.EnsembleNetwork`,
   float32, ``Precision.HIGHEST``), jitted;
2. ``xla bf16``: the same with ``precision="bfloat16"`` (bf16 inputs, float32 accumulation);
3. ``callback f32`` / ``callback bf16``: a jitted function that hands the inputs *and the
   weights* (they change every iteration, so a real planner would pass them on every call)
   to PyTorch through ``jax.pure_callback``, one batched matmul per layer over the members.

It reports ms per forward pass, GFLOP/s, the speed-up over ``xla f32`` and the largest error
relative to it. PyTorch is not a fitjax dependency: install it beside fitjax to run this
(``pip install torch``; the CPU wheel is enough).

    python benchmarks/onednn_bf16.py [--presets paper,cpu] [--env pusher] [--rounds 15]
        [--out benchmarks/results/onednn_bf16]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

import _common as C
import fitjax
from fitjax import envs
from fitjax.algorithms.config import make_config
from fitjax.supervisor.network import EnsembleNetwork, swish


def layer_stack(network: EnsembleNetwork, layers, x):
    """The dense layers and swish activations of all members: x [E, B, D] -> raw [E, B, 2 O]."""
    h = x
    for i, layer in enumerate(layers):
        h = network.dense(h, layer["w"]) + layer["b"][:, None, :]
        if i < len(layers) - 1:
            h = swish(h)
    return h


def torch_layer_stack(torch, dtype):
    """The same computation in PyTorch (``dtype`` inputs and weights, float32 result)."""

    def run(x, *weights):
        with torch.no_grad():
            h = torch.from_numpy(np.array(x)).to(dtype)
            pairs = list(zip(weights[0::2], weights[1::2]))
            for i, (w, b) in enumerate(pairs):
                h = torch.baddbmm(
                    torch.from_numpy(np.array(b))[:, None, :].to(dtype), h, torch.from_numpy(np.array(w)).to(dtype)
                )
                if i < len(pairs) - 1:
                    h = torch.nn.functional.silu(h)
            return h.float().numpy()

    return run


def measure(preset: str, env_name: str, rounds: int, torch) -> dict:
    env = envs.make(env_name)
    config = make_config(env=env_name, preset=preset)
    planner = config.planner
    build = lambda ensemble: EnsembleNetwork.build(ensemble, env.observation_size, env.action_size, env.model_input)
    network = build(config.ensemble)
    state = network.init(jax.random.PRNGKey(0))
    members = network.num_members
    rows = planner.cem.population * planner.num_particles // members
    x = jax.random.normal(jax.random.PRNGKey(1), (members, rows, network.input_size), jnp.float32)
    layers = state.params["layers"]
    out_shape = jax.ShapeDtypeStruct((members, rows, network.layer_sizes[-1]), jnp.float32)
    bf16_network = build(dataclasses.replace(config.ensemble, precision="bfloat16"))
    flat = [a for layer in layers for a in (layer["w"], layer["b"])]

    def via_callback(dtype):
        fn = torch_layer_stack(torch, dtype)
        return jax.jit(lambda x, flat: jax.pure_callback(fn, out_shape, x, *flat))

    cases = {
        "xla f32": jax.jit(lambda x, layers: layer_stack(network, layers, x)),
        "xla bf16": jax.jit(lambda x, layers: layer_stack(bf16_network, layers, x)),
        "callback f32": via_callback(torch.float32),
        "callback bf16": via_callback(torch.bfloat16),
    }
    calls = {
        name: (lambda f=f, name=name: f(x, flat) if name.startswith("callback") else f(x, layers))
        for name, f in cases.items()
    }
    timed = C.time_interleaved(calls, rounds=rounds)
    reference = np.asarray(timed["xla f32"]["last"])
    sizes = network.layer_sizes
    flops = 2 * members * rows * sum(i * o for i, o in zip(sizes[:-1], sizes[1:]))
    base = timed["xla f32"]["median"]
    result = {
        "preset": preset,
        "env": env_name,
        "layer_sizes": list(sizes),
        "members": members,
        "rows_per_member": rows,
        "cases": {},
    }
    for name, t in timed.items():
        err = float(np.abs(np.asarray(t["last"]) - reference).max() / np.abs(reference).max())
        result["cases"][name] = {
            "ms": 1e3 * t["median"],
            "gflops": flops / t["median"] / 1e9,
            "speedup_vs_xla_f32": base / t["median"],
            "max_relative_error": err,
            "n": t["n"],
        }
    return result


def markdown(results: list[dict], info: dict, torch_version: str) -> list[str]:
    lines = [
        "# One planning step's ensemble forward pass: XLA vs oneDNN (PyTorch) through `jax.pure_callback`",
        "",
        f"{C.describe_machine(info)} PyTorch {torch_version}. One core, the four cases interleaved.",
        "",
    ]
    for r in results:
        lines += [
            f"**`{r['preset']}` preset, {r['env']}**: {r['members']} members x {r['rows_per_member']} rows, "
            f"layers {' -> '.join(map(str, r['layer_sizes']))}",
            "",
        ]
        rows = [{"case": name, **c} for name, c in r["cases"].items()]
        lines += C.md_table(
            rows,
            [
                ("case", "case"),
                ("ms", "ms / forward"),
                ("gflops", "GFLOP/s"),
                ("speedup_vs_xla_f32", "vs xla f32"),
                ("max_relative_error", "max rel. error"),
            ],
        )
        lines.append("")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--presets", default="paper,cpu")
    p.add_argument("--env", default="pusher", choices=envs.names())
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--out", default=os.path.join("benchmarks", "results", "onednn_bf16"))
    args = p.parse_args(argv)
    try:
        import torch
    except ImportError:
        print(
            "onednn_bf16: error: PyTorch is not installed (pip install torch); it is not a fitjax dependency",
            file=sys.stderr,
        )
        return 2
    torch.set_num_threads(1)
    presets = args.presets.split(",")
    C.check_choices(presets, ("paper", "pets", "cpu", "smoke"), "preset")
    info = C.machine_info()
    results = [measure(preset, args.env, args.rounds, torch) for preset in presets]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "onednn_bf16.json"), "w") as f:
        json.dump({"machine": info, "torch": torch.__version__, "results": results}, f, indent=2)
    lines = markdown(results, info, torch.__version__)
    C.write_markdown(os.path.join(args.out, "onednn_bf16.md"), lines)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    fitjax.configure_cpu()
    sys.exit(main())
