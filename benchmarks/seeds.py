"""Per-seed cost of training N seeds as one vmapped program against N separate single-seed runs.

    python benchmarks/seeds.py --tasks reacher pusher --preset cpu --seeds 5 --iterations 3

For each task, in this one process: the run config of ``--preset`` (no evaluations, so only the
training step is timed) is built with :func:`fitjax.algorithms.build.make_algorithm`, then

* **vmapped**: ``jax.jit(jax.vmap(algorithm.step))`` is compiled on the stacked start states of
  the N seeds and run for ``--iterations`` steps;
* **single**: ``jax.jit(algorithm.step)`` is compiled once (N separate runs with a warm
  persistent cache share one compile) and run for ``--iterations`` steps on each seed in turn.

An iteration's seconds are the median over the iterations after the first (each blocked until
ready); the ratio is (vmapped seconds / N) / (single seconds), target at most 0.6. Compile
seconds are reported apart. The load average at the start and the end of each task and the CPU
(``fitjax.runs.folder.cpu_identity``) go beside the numbers. ``--quick``: a smoke check (Cartpole,
``smoke`` preset, 2 seeds, 2 iterations of 10 steps, persistent compilation cache on).
Writes ``--out`` (JSON, default ``benchmarks/results/seeds.json``; with ``--quick`` only where
asked) and a markdown table beside it (same name, ``.md``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import jax
import numpy as np

import _common as C
import fitjax
from fitjax.algorithms.build import make_algorithm
from fitjax.algorithms.config import make_config
from fitjax.runs.folder import cpu_identity, machine_load

TARGET_RATIO = 0.6
QUICK = {"tasks": ["cartpole"], "preset": "smoke", "seeds": 2, "iterations": 2, "horizon": 10}


# ----------------------------------------------------------------------------- arithmetic


def per_iteration(seconds: list[float]) -> float:
    """The median of an iteration's seconds after the first (the only one if there is one)."""
    return statistics.median(seconds[1:] if len(seconds) > 1 else seconds)


def summarize(task: str, seeds: int, vmapped: dict, single: dict) -> dict:
    """One task's row from its two measurements (``compile_s``, ``init_s`` and
    ``iteration_s``: the vmapped run's list, the single runs' list per seed)."""
    vmapped_s = per_iteration(vmapped["iteration_s"])
    single_s = statistics.median(per_iteration(times) for times in single["iteration_s"])
    ratio = (vmapped_s / seeds) / single_s
    return {
        "task": task,
        "seeds": seeds,
        "vmapped_compile_s": vmapped["compile_s"],
        "vmapped_init_s": vmapped["init_s"],
        "vmapped_iteration_s": vmapped["iteration_s"],
        "vmapped_per_iteration_s": vmapped_s,
        "vmapped_per_seed_iteration_s": vmapped_s / seeds,
        "single_compile_s": single["compile_s"],
        "single_init_s": single["init_s"],
        "single_iteration_s": single["iteration_s"],
        "single_per_iteration_s": single_s,
        "ratio": ratio,
        "within_target": ratio <= TARGET_RATIO,
    }


def markdown(result: dict) -> list[str]:
    """The result as a markdown table, the setup and the machine above it."""
    cpu = result["cpu"]
    lines = [
        "# N seeds as one vmapped program vs N single-seed runs",
        "",
        f"`{result['command']}`: preset `{result['preset']}`, {result['seeds']} seeds, "
        f"{result['iterations']} iterations per run, no evaluations. Seconds per iteration are the median "
        "over the iterations after the first; ratio = (vmapped / N) / single, target "
        f"≤ {TARGET_RATIO:g}. Compile seconds are apart (single: once for all seeds); the persistent "
        f"compilation cache was {'on' if result['cache'] else 'off'}.",
        "",
        f"CPU: {cpu['cpu_model']} ({cpu['cpu_features']}), {result['cores']} cores. "
        + C.describe_machine(result["machine"]),
        "",
        "| task | seeds | vmapped s / iteration | per seed | single s / iteration | ratio | within target "
        "| compile s: vmapped / single | load average: start → end |",
        "|---|---:|---:|---:|---:|---:|---|---|---|",
    ]
    for r in result["rows"]:
        load = f"{r['load_start'][0]:.2f} → {r['load_end'][0]:.2f}" if r.get("load_start") else "–"
        lines.append(
            f"| {r['task']} | {r['seeds']} | {C.fmt(r['vmapped_per_iteration_s'])} | "
            f"{C.fmt(r['vmapped_per_seed_iteration_s'])} | {C.fmt(r['single_per_iteration_s'])} | "
            f"{r['ratio']:.2f} | {'yes' if r['within_target'] else 'no'} | "
            f"{C.fmt(r['vmapped_compile_s'])} / {C.fmt(r['single_compile_s'])} | {load} |"
        )
    return lines


# ----------------------------------------------------------------------------- measurement


def _seconds(fn, *args):
    """``(fn(*args) blocked until ready, seconds)``."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - t0


def _iterate(step, state, iterations: int) -> list[float]:
    """Seconds of each of ``iterations`` calls of a compiled ``step``, each fed the last state."""
    times = []
    for _ in range(iterations):
        (state, _), seconds = _seconds(step, state)
        times.append(seconds)
    return times


def time_vmapped(algorithm, keys, iterations: int) -> dict:
    """Compile and run the vmapped step on the stacked start states of ``keys [N, 2]``."""
    states, init_s = _seconds(jax.jit(jax.vmap(algorithm.init)), keys)
    step, compile_s = C.timed_compile(jax.jit(jax.vmap(algorithm.step)), states)
    return {"compile_s": compile_s, "init_s": init_s, "iteration_s": _iterate(step, states, iterations)}


def time_single(algorithm, keys, iterations: int) -> dict:
    """Compile the single-seed step once, then run it for each key in turn."""
    init = jax.jit(algorithm.init)
    first, init_s = _seconds(init, keys[0])
    step, compile_s = C.timed_compile(jax.jit(algorithm.step), first)
    times = [_iterate(step, first, iterations)]
    for key in keys[1:]:
        times.append(_iterate(step, jax.block_until_ready(init(key)), iterations))
    return {"compile_s": compile_s, "init_s": init_s, "iteration_s": times}


def measure_task(task: str, preset: str, seeds: int, iterations: int, horizon: int = 0) -> dict:
    """Both measurements of one task, with the load average at their start and end."""
    overrides = (("horizon", horizon),) if horizon else ()
    config = make_config(
        env=task, preset=preset, iterations=iterations, eval_every=0, eval_supervisor_every=0, env_overrides=overrides
    )
    env, algorithm = make_algorithm(config)
    keys = np.stack([np.asarray(jax.random.PRNGKey(s)) for s in range(seeds)])
    load_start = list(os.getloadavg())
    t0 = time.perf_counter()
    vmapped = time_vmapped(algorithm, keys, iterations)
    single = time_single(algorithm, keys, iterations)
    row = summarize(task, seeds, vmapped, single)
    row.update(
        horizon=env.horizon,
        iterations=iterations,
        load_start=load_start,
        load_end=list(os.getloadavg()),
        wall_s=time.perf_counter() - t0,
    )
    return row


# ----------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["reacher", "pusher"])
    p.add_argument("--preset", default="cpu")
    p.add_argument("--seeds", type=int, default=5, help="N: seeds 0 .. N-1")
    p.add_argument("--iterations", type=int, default=3, help="iterations of each run (at least 2)")
    p.add_argument("--horizon", type=int, default=0, help="env horizon override (0: the task's)")
    p.add_argument("--out", default=None, help="JSON result (default benchmarks/results/seeds.json; --quick: none)")
    p.add_argument(
        "--cache",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="persistent compilation cache (default: off, so compiles are cold; on with --quick)",
    )
    p.add_argument(
        "--quick", action="store_true", help="smoke check: " + ", ".join(f"{k} {v}" for k, v in QUICK.items())
    )
    return p


def parse_args(argv=None) -> argparse.Namespace:
    args = build_parser().parse_args(argv)
    if args.quick:
        for name, value in QUICK.items():
            setattr(args, name, value)
    if args.seeds < 2 or args.iterations < 2:
        raise SystemExit("seeds.py: --seeds and --iterations must be at least 2")
    args.cache = args.quick if args.cache is None else args.cache
    args.out = args.out or (None if args.quick else os.path.join(C.RESULTS, "seeds.json"))
    return args


def measure(args, command: str) -> dict:
    """Every task's row, with the settings and the machine beside them."""
    result = {
        "command": command,
        "preset": args.preset,
        "seeds": args.seeds,
        "iterations": args.iterations,
        "cache": bool(args.cache),
        "target_ratio": TARGET_RATIO,
        "cpu": cpu_identity(),
        "cores": machine_load()["cores"],
        "machine": C.machine_info(),
        "rows": [],
    }
    for task in args.tasks:
        print(f"[{task}] {args.seeds} seeds, {args.iterations} iterations", flush=True)
        row = measure_task(task, args.preset, args.seeds, args.iterations, args.horizon)
        result["rows"].append(row)
        print(
            f"  vmapped {row['vmapped_per_iteration_s']:.3f} s, single {row['single_per_iteration_s']:.3f} s, "
            f"ratio {row['ratio']:.2f}",
            flush=True,
        )
    return result


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.cache:
        fitjax.enable_compilation_cache()
    command = " ".join(["python benchmarks/seeds.py", *(sys.argv[1:] if argv is None else argv)])
    result = measure(args, command)
    lines = markdown(result)
    print("\n".join(lines))
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        C.write_json(args.out, result)
        C.write_markdown(os.path.splitext(args.out)[0] + ".md", lines)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
