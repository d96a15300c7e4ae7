"""Helpers shared by the benchmark scripts: timing, machine/version info, child processes that
report their own peak memory, and CSV/markdown output under ``benchmarks/results/``.

Importing it calls :func:`fitjax.configure_cpu` for the benchmark process (import it before
any JAX work); child processes can be started with or without fitjax's XLA settings
(:func:`child_env`).
"""

from __future__ import annotations

import csv
import datetime
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import jax

import fitjax
from fitjax import runs
from fitjax.cpu import DEFAULT_XLA_FLAGS

fitjax.configure_cpu(cache=False)  # this benchmark process; children configure their own

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
JSON_MARK = "@@BENCH_JSON@@ "  # prefix of the result line a child prints on stdout


# ----------------------------------------------------------------------------- timing


def parse_quick(parser, quick: dict, argv=None):
    """``parser``'s arguments with ``--quick``'s settings applied (a ``--child`` run's as given)."""
    args = parser.parse_args(argv)
    if not args.child and args.quick:
        for name, value in quick.items():
            setattr(args, name, value)
    return args


def timed_compile(fn, *args, **kwargs):
    """``(fn.lower(*args).compile(), seconds)`` for a jitted ``fn``."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args, **kwargs).compile()
    return compiled, time.perf_counter() - t0


def time_calls(
    fn: Callable[[], Any],
    reps: int = 3,
    budget_s: float | None = None,
    warmup: int | None = 1,
    auto_warmup_s: float = 1.0,
) -> dict:
    """Steady-state timing of ``fn()`` (blocked until ready): ``warmup`` untimed calls, then
    up to ``reps`` timed calls, stopping early (after at least one) once the timed calls have
    used ``budget_s`` seconds. ``warmup=None`` (for already compiled functions): the first call
    is a discarded warm-up only if it took under ``auto_warmup_s``, else it counts as the first
    timed call. Returns ``{"median", "min", "n", "times", "last"}`` (``last``: the last output)."""
    out = None
    times = []
    if warmup is None:
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        first = time.perf_counter() - t0
        if first >= auto_warmup_s:
            times.append(first)
    else:
        for _ in range(warmup):
            out = jax.block_until_ready(fn())
    while len(times) < max(1, reps) and not (times and budget_s is not None and sum(times) >= budget_s):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return {"median": statistics.median(times), "min": min(times), "n": len(times), "times": times, "last": out}


def time_interleaved(
    fns: dict[str, Callable[[], Any]], rounds: int = 5, budget_s: float | None = None
) -> dict[str, dict]:
    """Time several already-compiled calls in interleaved rounds (one warm-up call each, then
    ``rounds`` rounds of one call per function, stopping after a round once ``budget_s`` is
    spent), so that a noisy, shared machine slows all of them alike. Returns per name
    ``{"median", "min", "n", "times", "last"}`` as :func:`time_calls`."""
    out = {name: jax.block_until_ready(fn()) for name, fn in fns.items()}
    times: dict[str, list] = {name: [] for name in fns}
    t_start = time.perf_counter()
    for _ in range(max(1, rounds)):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            out[name] = jax.block_until_ready(fn())
            times[name].append(time.perf_counter() - t0)
        if budget_s is not None and time.perf_counter() - t_start >= budget_s:
            break
    return {
        name: {"median": statistics.median(t), "min": min(t), "n": len(t), "times": t, "last": out[name]}
        for name, t in times.items()
    }


def peak_rss_mb() -> float:
    """This process's peak resident set size in MiB (``VmHWM``, else ``ru_maxrss``)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def children_peak_rss_mb() -> float:
    """Largest peak RSS (MiB) of any terminated, waited-for child so far (``RUSAGE_CHILDREN``)."""
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


# ----------------------------------------------------------------------------- environment


MACHINE_COLUMNS = [
    "machine",
    "backend",
    "jax",
    "jaxlib",
    "mujoco",
    "mujoco_mjx",
    "fitjax",
    "python",
    "xla_flags",
    "load_avg_1m",
    "date",
]  # the keys of machine_info(), as CSV columns


def machine_info() -> dict:
    """Flat dict describing the machine, versions and XLA settings (one CSV column each)."""
    v = runs.versions()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return {
        "machine": f"{platform.node()} {v['cpu_model']} ({os.cpu_count()} CPUs)",
        "backend": f"{jax.default_backend()} x{jax.device_count()}",
        "jax": v["jax"],
        "jaxlib": v["jaxlib"],
        "mujoco": v["mujoco"],
        "mujoco_mjx": v["mujoco-mjx"],
        "fitjax": v["fitjax"],
        "python": platform.python_version(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "load_avg_1m": round(load, 2),
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
    }


def describe_machine(info: dict | None = None) -> str:
    """One markdown sentence from :func:`machine_info`."""
    i = info or machine_info()
    return (
        f"{i['machine']}, {i['backend']}; jax {i['jax']}, jaxlib {i['jaxlib']}, mujoco {i['mujoco']}, "
        f"mujoco-mjx {i['mujoco_mjx']}, fitjax {i['fitjax']}, Python {i['python']}; "
        f"XLA_FLAGS=`{i['xla_flags']}`; load average {i['load_avg_1m']} ({i['date']})."
    )


def _strip_fitjax_flags(flags: str) -> str:
    names = {f.split("=", 1)[0] for f in DEFAULT_XLA_FLAGS}
    return " ".join(t for t in flags.split() if t.split("=", 1)[0] not in names)


def child_env(fitjax_flags: bool = True, extra_xla_flags: Sequence[str] = (), **env_vars: str) -> dict:
    """Environment for a child process: the user's ``XLA_FLAGS`` (without fitjax's) plus
    ``extra_xla_flags``; the child's :func:`fitjax.configure_cpu` then appends fitjax's flags
    unless ``fitjax_flags`` is False (``FITJAX_NO_XLA_FLAGS=1``)."""
    env = dict(os.environ)
    user = _strip_fitjax_flags(env.get("XLA_FLAGS", ""))
    flags = " ".join([user, *extra_xla_flags]).strip()
    if flags:
        env["XLA_FLAGS"] = flags
    else:
        env.pop("XLA_FLAGS", None)
    env.pop("FITJAX_NO_XLA_FLAGS", None)
    if not fitjax_flags:
        env["FITJAX_NO_XLA_FLAGS"] = "1"
    env.update(env_vars)
    return env


def write_json(path: str | None, obj: Any) -> None:
    """Write a script's result as indented JSON where ``--out`` asked for it (None: nowhere)."""
    if path:
        with open(path, "w") as f:
            json.dump(obj, f, indent=2)


def emit_json(obj: dict) -> None:
    """Child side: print the result line that :func:`run_child` parses."""
    print(JSON_MARK + json.dumps(obj, default=float), flush=True)


def run_child(argv: Sequence[str], env: dict | None = None, timeout: float | None = None, echo: bool = True) -> dict:
    """Run ``python argv...`` and return the dict it printed with :func:`emit_json`; adds
    ``wall_s`` and ``children_peak_rss_mb``. Raises ``RuntimeError`` with the child's stderr
    tail if it failed or printed no result."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *argv], env=env, capture_output=True, text=True, timeout=timeout)
    result = None
    for line in proc.stdout.splitlines():
        if line.startswith(JSON_MARK):
            result = json.loads(line[len(JSON_MARK) :])
        elif echo:
            print("    " + line, flush=True)
    if proc.returncode != 0 or result is None:
        raise RuntimeError(
            f"child {' '.join(argv)} failed (rc {proc.returncode}):\n" + "\n".join(proc.stderr.splitlines()[-30:])
        )
    result["wall_s"] = time.perf_counter() - t0
    result["children_peak_rss_mb"] = children_peak_rss_mb()
    return result


# ----------------------------------------------------------------------------- output


def write_csv(path: str, rows: Sequence[dict], columns: Sequence[str] | None = None) -> None:
    """CSV with a header; ``columns`` defaults to the union of keys in first-seen order."""
    if columns is None:
        columns = []
        for r in rows:
            columns += [k for k in r if k not in columns]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def fmt(x: Any, digits: int = 3) -> str:
    """Compact number formatting for markdown tables (3 significant digits by default)."""
    if x is None or x == "":
        return "–"
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return str(x)
    if x != x:  # NaN
        return "–"
    if isinstance(x, int) or (abs(x) >= 1000 and float(x).is_integer()):
        return f"{int(x):,}"
    if x == 0:
        return "0"
    if abs(x) >= 10**digits:
        return f"{x:,.0f}"
    return f"{x:.{digits}g}" if abs(x) >= 1e-3 else f"{x:.2e}"


def md_table(rows: Iterable[dict], columns: Sequence[tuple[str, str]]) -> list[str]:
    """Markdown table lines; ``columns`` is ``[(key, header), ...]``."""
    lines = [
        "| " + " | ".join(h for _, h in columns) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(columns))) + "|",
    ]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(k)) for k, _ in columns) + " |")
    return lines


def write_markdown(path: str, lines: Sequence[str]) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def check_choices(values: Sequence[str], known: Sequence[str], what: str) -> None:
    """Exit with a clear message if any of ``values`` is not in ``known``."""
    for v in values:
        if v not in known:
            raise SystemExit(f"unknown {what} {v!r}; known: {tuple(known)}")
