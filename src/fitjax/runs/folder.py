"""A run folder: config and versions beside the metrics (JSONL), summaries and checkpoints."""

from __future__ import annotations

import json
import math
import os
import platform
from collections.abc import Iterable
from typing import Any

import numpy as np

from fitjax.algorithms.config import ALGORITHM_VERSION

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"
VERSIONS_FILE = "versions.json"
SUMMARY_FILE = "summary.json"
EVALUATED = ("learner", "supervisor", "pets")  # the policies of fitjax.algorithms.evaluation's protocol
CHECKPOINT_DIR = "checkpoints"
MACHINE_KEYS = ("seconds", "load_average", "cores")  # metrics about the machine, not the computation


def git_state(directory: str | None = None) -> dict[str, str]:
    """``fitjax-commit`` (``git rev-parse HEAD``) and ``fitjax-tree`` (``clean``/``dirty``) of
    the git checkout holding ``directory`` (default: this package's source), or ``unknown``
    for both when it is not a git checkout of fitjax or git is missing. Never raises."""
    import subprocess

    directory = directory or os.path.dirname(os.path.abspath(__file__))
    unknown = {"fitjax-commit": "unknown", "fitjax-tree": "unknown"}

    def git(*argv: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", "-C", directory, *argv], capture_output=True, text=True, timeout=10, stdin=subprocess.DEVNULL
            )
        except (OSError, subprocess.SubprocessError, ValueError):
            return None
        return done.stdout if done.returncode == 0 else None

    # the package must be tracked there: a non-editable install inside some other checkout
    # (a virtual env in the repository, say) must not report that checkout's commit
    if git("ls-files", "--error-unmatch", "--", "__init__.py") is None:
        return unknown
    commit = (git("rev-parse", "HEAD") or "").strip()
    status = git("status", "--porcelain")
    if not commit:
        return unknown
    tree = "unknown" if status is None else ("dirty" if status.strip() else "clean")
    return {"fitjax-commit": commit, "fitjax-tree": tree}


# CPU features that change what XLA:CPU and oneDNN can use (wall-clock differs across them)
CPU_FEATURES = ("avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16")


def cpu_identity(cpuinfo: str = "/proc/cpuinfo") -> dict[str, str]:
    """``cpu_model`` and ``cpu_features`` (those of :data:`CPU_FEATURES` it has) of this
    machine, from ``cpuinfo`` (Linux); ``unknown`` elsewhere. Timings taken on two CPUs are
    not comparable: ``benchmarks/wallclock.py`` says when a pair ran on different ones."""
    try:
        with open(cpuinfo) as f:
            text = f.read()
    except OSError:
        return {"cpu_model": "unknown", "cpu_features": "unknown"}
    fields = {}
    for line in text.splitlines():
        name, sep, value = line.partition(":")
        if sep and name.strip() not in fields:
            fields[name.strip()] = value.strip()
    flags = set(fields.get("flags", "").split())
    return {
        "cpu_model": fields.get("model name", "unknown"),
        "cpu_features": " ".join(f for f in CPU_FEATURES if f in flags) or "none of " + " ".join(CPU_FEATURES),
    }


def versions() -> dict[str, str]:
    """Versions of the packages and machine a run used, and the git commit of fitjax's
    source (see :func:`git_state`)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "cpus": str(os.cpu_count()),
        **cpu_identity(),
    }
    for pkg in ("fitjax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "orbax-checkpoint", "numpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    out.update(git_state())
    out["fitjax-algorithm"] = str(ALGORITHM_VERSION)
    return out


def record_resume(run_dir: str, iteration: int) -> dict:
    """Note in ``versions.json`` that the run continues from ``iteration`` with this code
    (``resumed``: one entry per resume with the commit, tree state and any package version
    that changed). Raises ``ValueError`` when this code's algorithm version differs from the
    run's: its iterations would not be comparable."""
    path = os.path.join(run_dir, VERSIONS_FILE)
    try:
        with open(path) as f:
            saved = json.load(f)
    except (OSError, ValueError):
        saved = {}
    now = versions()
    started = saved.get("fitjax-algorithm")
    if started is not None and started != now["fitjax-algorithm"]:
        raise ValueError(
            f"{run_dir!r} was started with fitjax algorithm version {started}; this code is version "
            f"{now['fitjax-algorithm']}: resuming would mix the two in one run (start a new run instead)"
        )
    entry = {"at_iteration": int(iteration), "fitjax-commit": now["fitjax-commit"], "fitjax-tree": now["fitjax-tree"]}
    entry.update({k: v for k, v in now.items() if k in saved and saved[k] != v and not k.startswith("fitjax-")})
    saved = {**now, **saved} if saved else now
    saved["resumed"] = [*saved.get("resumed", []), entry]
    with open(path, "w") as f:
        json.dump(saved, f, indent=2)
    return entry


def machine_load() -> dict[str, Any]:
    """What the machine was doing while an iteration ran: the 1-minute load average and the
    cores this process may use (a wall-clock is only comparable with this beside it)."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"load_average": None if load is None else round(load, 2), "cores": cores}


def to_python(metrics: dict[str, Any]) -> dict[str, Any]:
    """Device arrays -> JSON-friendly Python scalars/lists (NaN becomes None)."""
    out = {}
    for k, v in metrics.items():
        a = np.asarray(v)
        if a.ndim == 0:
            x = a.item()
            out[k] = None if isinstance(x, float) and not math.isfinite(x) else x
        else:
            out[k] = [None if isinstance(x, float) and not math.isfinite(x) else x for x in a.reshape(-1).tolist()]
    return out


def append_metrics(run_dir: str, rows: Iterable[dict[str, Any]]) -> None:
    with open(os.path.join(run_dir, METRICS_FILE), "a") as f:
        f.writelines(json.dumps(row) + "\n" for row in rows)


def read_metrics(run_dir: str) -> list[dict[str, Any]]:
    path = os.path.join(run_dir, METRICS_FILE)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no {METRICS_FILE} in {run_dir!r}: is it a fitjax run folder?")
    rows = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as err:
                raise ValueError(f"{path}:{n}: corrupt metrics line ({err})") from err
    return rows


def truncate_metrics(run_dir: str, iterations: int) -> None:
    """Keep only the metrics of the first ``iterations`` iterations (used when resuming)."""
    path = os.path.join(run_dir, METRICS_FILE)
    if not os.path.exists(path):
        return
    rows = [r for r in read_metrics(run_dir) if r.get("iteration", 0) <= iterations]
    with open(path, "w") as f:
        f.writelines(json.dumps(row) + "\n" for row in rows)


def summarize_returns(rows: list[dict[str, Any]], key: str, last: int = 3) -> str | None:
    """One line on how ``key`` moved over a run: first value, mean of the last ``last``, best."""
    points = [(r["iteration"], r[key]) for r in rows if r.get(key) is not None and math.isfinite(r[key])]
    if not points:
        return None
    tail = [v for _, v in points[-last:]]
    best_it, best = max(points, key=lambda p: p[1])
    return (
        f"{key}: iteration {points[0][0]} {points[0][1]:.1f} -> mean of the last "
        f"{len(tail)} evaluated {sum(tail) / len(tail):.1f} (best {best:.1f} at iteration {best_it})"
    )


def final_evaluations(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """For each evaluated policy, its newest evaluation in ``rows`` (fitjax.algorithms.evaluation's metrics)."""
    out = {}
    for who in EVALUATED:
        done = [r for r in rows if r.get(f"{who}_return") is not None]
        if not done:
            continue
        r = done[-1]
        episodes = [x for x in r.get(f"{who}_episode_returns") or [] if x is not None]
        out[who] = {
            "iteration": r["iteration"],
            "return_mean": r[f"{who}_return"],
            "return_std": r.get(f"{who}_return_std"),
            "final_distance_mean": r.get(f"{who}_final_distance"),
            "success_rate": r.get(f"{who}_success_rate"),
            "episodes": len(episodes),
        }
    return out


def return_on_first_episodes(row: dict[str, Any], who: str, episodes: int) -> float | None:
    """``who``'s mean return over the first ``episodes`` evaluation episodes of a metrics row, or
    None where it was not evaluated on that many. The learner is scored on ``eval_episodes``
    goals and MPC on the first ``eval_supervisor_episodes`` of them: the learner's mean over
    that prefix is its like-for-like number beside the supervisor's and PETS's."""
    returns = row.get(f"{who}_episode_returns") or []
    head = returns[:episodes]
    if episodes < 1 or len(head) < episodes or any(x is None or not math.isfinite(x) for x in head):
        return None
    return float(sum(head) / episodes)


def run_summary(config, seed: int, rows: list[dict[str, Any]], commit: str = "unknown") -> dict[str, Any]:
    """What a finished (or interrupted) run reached: its final evaluations, collection returns,
    wall-clock and the commit it ran at. Paths inside are never absolute."""
    completed = max((r.get("iteration", 0) for r in rows), default=0)
    collection = [r["collection_return"] for r in rows if r.get("collection_return") is not None]
    return {
        "algo": config.algo,
        "env": config.env,
        "learner": config.learner.kind if config.algo == "fit" else None,
        "preset": config.preset,
        "seed": seed,
        "iterations": config.iterations,
        "iterations_completed": completed,
        "finished": completed >= config.iterations,
        "final": final_evaluations(rows),
        "collection_return_last10_mean": (sum(collection[-10:]) / len(collection[-10:]) if collection else None),
        "train_seconds": float(sum(r.get("seconds") or 0.0 for r in rows)),
        "commit": commit,
    }


def write_summary(run_dir: str, config, seed: int, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Write :func:`run_summary` as ``summary.json`` beside the metrics; returns it."""
    commit = "unknown"
    try:  # the commit the run started at, as versions.json recorded it
        with open(os.path.join(run_dir, VERSIONS_FILE)) as f:
            commit = json.load(f).get("fitjax-commit", "unknown")
    except (OSError, ValueError):
        pass
    summary = run_summary(config, seed, rows, commit)
    with open(os.path.join(run_dir, SUMMARY_FILE), "w") as f:
        json.dump(summary, f, indent=2)
    return summary


def format_final(summary: dict[str, Any]) -> str:
    """One line per evaluated policy of a :func:`run_summary`."""
    lines = []
    for who, r in summary["final"].items():
        std = f" ± {r['return_std']:.1f}" if r.get("return_std") is not None else ""
        dist = f", final distance {r['final_distance_mean']:.3f} m" if r.get("final_distance_mean") is not None else ""
        lines.append(
            f"final {who} (iteration {r['iteration']}, {r['episodes']} evaluation "
            f"episodes): return {r['return_mean']:.1f}{std}{dist}"
        )
    return "\n".join(lines) or "final: no evaluation ran"
