"""What forgetting ``fitjax.configure_cpu()`` costs, and whether the user is told.

    python benchmarks/cpu_flags.py --tasks reacher,pusher --batches 1,8 --reps 3

For each task and batch, two fresh processes run the same batched MJX rollout (uniform random
actions, the task's horizon): one calls ``fitjax.configure_cpu()`` first, as ``train.py``, the
benchmarks and the tests do; the other never calls it (the user who forgot). Each reports the
compile time, the steady-state seconds per batch (median of ``--reps`` calls), and the
``CpuConfigWarning`` fitjax raised. The table gives the slowdown ratio per case, measured in the
same run on the same machine (load average recorded). Writes ``--out`` (default
``benchmarks/results/cpu_flags.md``) and the numbers beside it (``cpu_flags.json``); exits 1
if a forgetful process was not warned (or a configured one was).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap

CHILD = textwrap.dedent(
    """
    import json, statistics, sys, time, warnings
    import fitjax
    task, batch, reps, configure = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
    if configure:
        fitjax.configure_cpu(cache=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        import jax
        from fitjax import envs
        from fitjax.core.rollout import batched_episodes, uniform_random_policy
        env = envs.make(task)
    policy = uniform_random_policy(env)
    fn = jax.jit(lambda key: batched_episodes(env, policy, None, key, batch))
    key = jax.random.PRNGKey(0)
    t0 = time.perf_counter()
    compiled = fn.lower(key).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(key))
    times = []
    for i in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(jax.random.PRNGKey(i + 1)))
        times.append(time.perf_counter() - t0)
    told = [str(w.message) for w in caught if type(w.message).__name__ == "CpuConfigWarning"]
    print("@@" + json.dumps({"compile_s": compile_s, "seconds": statistics.median(times),
                             "warnings": told}))
    """
)


def run_case(task: str, batch: int, reps: int, configure: bool) -> dict:
    env = dict(os.environ)
    env.pop("FITJAX_NO_XLA_FLAGS", None)
    env.pop("XLA_FLAGS", None)  # the user who forgot has no flags of their own either
    done = subprocess.run(
        [sys.executable, "-c", CHILD, task, str(batch), str(reps), "1" if configure else "0"],
        env=env,
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if done.returncode != 0:
        raise RuntimeError(f"child failed ({task}, batch {batch}):\n{done.stderr[-3000:]}")
    line = [x for x in done.stdout.splitlines() if x.startswith("@@")][-1]
    return json.loads(line[2:])


def measure(tasks: list[str], batches: list[int], reps: int) -> list[dict]:
    """One row per (task, batch): the configured and the forgetful process, and the slowdown."""
    rows = []
    for task in tasks:
        for batch in batches:
            with_flags = run_case(task, batch, reps, True)
            forgot = run_case(task, batch, reps, False)
            rows.append(
                {
                    "task": task,
                    "batch": batch,
                    "configured": with_flags,
                    "forgot": forgot,
                    "slowdown": forgot["seconds"] / with_flags["seconds"],
                }
            )
            print(
                f"{task} batch {batch}: configured {with_flags['seconds']:.3f} s, forgot "
                f"{forgot['seconds']:.3f} s ({rows[-1]['slowdown']:.1f}x); warned: "
                f"{bool(forgot['warnings'])} (configured: {bool(with_flags['warnings'])})",
                flush=True,
            )
    return rows


def markdown(args, rows: list[dict], load: tuple[float, float, float]) -> list[str]:
    lines = [
        "# Forgetting `fitjax.configure_cpu()`",
        "",
        f"`python benchmarks/cpu_flags.py --tasks {args.tasks} --batches {args.batches} "
        f"--reps {args.reps}`; load average at the end {load[0]:.2f} / {load[1]:.2f} / "
        f"{load[2]:.2f} ({os.cpu_count()} cores). Batched MJX rollouts of uniform random actions, the task's "
        "horizon; each case in a fresh process, `XLA_FLAGS` unset.",
        "",
        "| task | batch | configured: s / batch | forgot: s / batch | slowdown "
        "| configured: compile s | forgot: compile s | forgot: warned |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        c, f = r["configured"], r["forgot"]
        lines.append(
            f"| {r['task']} | {r['batch']} | {c['seconds']:.3f} | {f['seconds']:.3f} | "
            f"{r['slowdown']:.1f}x | {c['compile_s']:.1f} | {f['compile_s']:.1f} | "
            f"{'yes' if f['warnings'] else 'NO'} |"
        )
    told = next((r["forgot"]["warnings"][0] for r in rows if r["forgot"]["warnings"]), None)
    if told:
        lines += ["", "The warning the user sees:", "", f"> {told}"]
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", default="reacher,pusher")
    p.add_argument("--batches", default="1,8")
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "cpu_flags.md"))
    args = p.parse_args(argv)
    rows = measure(args.tasks.split(","), [int(b) for b in args.batches.split(",")], args.reps)
    load = os.getloadavg()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        f.write("\n".join(markdown(args, rows, load)) + "\n")
    with open(os.path.splitext(args.out)[0] + ".json", "w") as f:
        json.dump({"rows": rows, "load_average": load}, f, indent=2)
    print(f"wrote {args.out}")
    return 0 if all(r["forgot"]["warnings"] and not r["configured"]["warnings"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
