"""Benchmark the MJX tasks: compile time and env-steps/s of the batched jitted rollout, next to
C MuJoCo (``mujoco.rollout``, one thread) on the same model in the same run.

    python benchmarks/envs.py --tasks cartpole,pusher,reacher --batches 1,8,128

Then Reacher's compile time with and without the rolled RK4 and the persistent compilation
cache, each in a fresh process (``--no-compile-study`` skips it). ``--quick``: tiny sizes, a
smoke test of the script. Writes ``envs.csv`` and ``envs.md`` under ``--out`` (default
``benchmarks/results``).
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

import jax
import mujoco
import mujoco.rollout
import numpy as np

import _common as C
import fitjax
from fitjax import envs
from fitjax.core.rollout import batched_episodes, uniform_random_policy


def make_rollout(env, num_envs):
    policy = uniform_random_policy(env)
    return jax.jit(lambda key: batched_episodes(env, policy, None, key, num_envs))


def best_time(fn, reps):
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return min(times)


def mjx_rollout_speed(env, num_envs, reps):
    """(compile seconds, env-steps/s) of the jitted vmapped ``env.horizon``-step episode."""
    key = jax.random.PRNGKey(0)
    compiled, compile_s = C.timed_compile(make_rollout(env, num_envs), key)
    jax.block_until_ready(compiled(key))  # warm-up
    seconds = best_time(lambda: compiled(jax.random.PRNGKey(1)), reps)
    return compile_s, num_envs * env.horizon / seconds


def c_rollout_speed(env, num_envs, reps):
    """env-steps/s of C MuJoCo ``mujoco.rollout`` (one MjData: one thread), random actions."""
    m = env.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    rng = np.random.default_rng(0)
    actions = rng.uniform(env.action_low, env.action_high, (num_envs, env.horizon, env.action_size))
    control = np.repeat(actions, env.config.frame_skip, axis=1).astype(np.float64)
    initial = np.tile(state, (num_envs, 1))
    mujoco.rollout.rollout(m, d, initial, control)  # warm-up
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        mujoco.rollout.rollout(m, d, initial, control)
        times.append(time.perf_counter() - t0)
    return num_envs * env.horizon / min(times)


def _compile_probe(rolled: bool, cache_dir: str, horizon: int) -> float:
    """Seconds to lower+compile Reacher's batch-1 rollout in this (fresh) process."""
    if cache_dir:
        fitjax.enable_compilation_cache(cache_dir)
    env = envs.make("reacher", horizon=horizon, rolled_rk4=rolled)
    return C.timed_compile(make_rollout(env, 1), jax.random.PRNGKey(0))[1]


def reacher_compile_study(horizon):
    """Reacher RK4 compile seconds, each in a fresh process: stock ``mjx.step`` (3 RK stages
    unrolled) vs the rolled RK4 of ``envs/base.py``; without, cold and warm persistent cache."""
    rows = []
    for rolled in (False, True):
        with tempfile.TemporaryDirectory() as cache:
            for phase, cache_dir in (("no cache", ""), ("cold cache", cache), ("warm cache", cache)):
                probe = f"{int(rolled)},{cache_dir},{horizon}"
                out = subprocess.run(
                    [sys.executable, os.path.abspath(__file__), "--compile-probe", probe],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                seconds = float(out.stdout.strip().splitlines()[-1])
                variant = "rolled RK4 (base.py)" if rolled else "stock mjx.step"
                rows.append({"variant": f"{variant}, {phase}", "compile_s": round(seconds, 2)})
                print(rows[-1], flush=True)
    return rows


def measure_tasks(tasks, batches, horizon, reps) -> list[dict]:
    """One row per (task, batch): MJX compile time and env-steps/s, C MuJoCo's, their ratio."""
    rows = []
    for task in tasks:
        env = envs.make(task, horizon=horizon)
        for b in batches:
            compile_s, mjx_sps = mjx_rollout_speed(env, b, reps)
            c_sps = c_rollout_speed(env, b, reps)
            rows.append(
                {
                    "task": task,
                    "batch": b,
                    "horizon": horizon,
                    "compile_s": round(compile_s, 2),
                    "mjx_steps_per_s": round(mjx_sps),
                    "c_steps_per_s": round(c_sps),
                    "c_over_mjx": round(c_sps / mjx_sps, 2),
                }
            )
            print(rows[-1], flush=True)
    return rows


def markdown(args, rows, study) -> list[str]:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        "# MJX environment benchmark",
        "",
        f"jax {jax.__version__}, mujoco {mujoco.__version__}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, load average {load:.1f} at the end, XLA_FLAGS=`{os.environ.get('XLA_FLAGS', '')}`.",
        f"MJX: float32, jitted `{args.horizon}`-step episode vmapped over the batch, uniform random actions, "
        f"solver 4/4 iterations; compile = `jax.jit(f).lower(key).compile()` (persistent cache off). "
        f"C: `mujoco.rollout`, one thread, the XML's solver settings. Best of {args.reps}.",
        "",
        "| task | batch | compile (s) | MJX env-steps/s | C env-steps/s | C / MJX |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {r['task']} | {r['batch']} | {r['compile_s']} | {r['mjx_steps_per_s']:,} | {r['c_steps_per_s']:,} | "
        f"{r['c_over_mjx']} |"
        for r in rows
    ]
    if study:
        lines += ["", "Reacher batch-1 rollout compile time:", "", "| variant | compile (s) |", "|---|---:|"]
        lines += [f"| {r['variant']} | {r['compile_s']} |" for r in study]
    return lines


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="tiny sizes (batches 1,2; 10 steps; 1 rep)")
    p.add_argument("--tasks", default=",".join(envs.names()))
    p.add_argument("--batches", default="1,8,128")
    p.add_argument("--horizon", type=int, default=150)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--no-compile-study", action="store_true", help="skip the Reacher RK4 compile study")
    p.add_argument("--out", default=C.RESULTS)
    p.add_argument("--compile-probe", help=argparse.SUPPRESS)  # internal: rolled,cache,horizon
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.compile_probe:
        rolled, cache_dir, horizon = args.compile_probe.split(",")
        print(_compile_probe(bool(int(rolled)), cache_dir, int(horizon)))
        return
    if args.quick:
        args.batches, args.horizon, args.reps = "1,2", 10, 1
    tasks = args.tasks.split(",")
    for t in tasks:
        envs.env_class(t)  # clear error for unknown names
    rows = measure_tasks(tasks, [int(b) for b in args.batches.split(",")], args.horizon, args.reps)
    study = [] if (args.no_compile_study or "reacher" not in tasks) else reacher_compile_study(args.horizon)
    C.write_csv(os.path.join(args.out, "envs.csv"), rows)
    lines = markdown(args, rows, study)
    C.write_markdown(os.path.join(args.out, "envs.md"), lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
