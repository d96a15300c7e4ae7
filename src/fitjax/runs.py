"""Run folders: config and versions beside the metrics (JSONL), checkpoints and plots."""

from __future__ import annotations

import json
import math
import os
import platform
from typing import Any, Iterable

import numpy as np

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"
VERSIONS_FILE = "versions.json"
CHECKPOINT_DIR = "checkpoints"


def versions() -> dict[str, str]:
    """Versions of the packages and machine a run used."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "machine": platform.machine(),
           "processor": platform.processor() or platform.machine(), "cpus": str(os.cpu_count())}
    for pkg in ("fitjax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax",
                "orbax-checkpoint", "numpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def to_python(metrics: dict[str, Any]) -> dict[str, Any]:
    """Device arrays -> JSON-friendly Python scalars/lists (NaN becomes None)."""
    out = {}
    for k, v in metrics.items():
        a = np.asarray(v)
        if a.ndim == 0:
            x = a.item()
            out[k] = None if isinstance(x, float) and not math.isfinite(x) else x
        else:
            out[k] = [None if isinstance(x, float) and not math.isfinite(x) else x
                      for x in a.reshape(-1).tolist()]
    return out


def append_metrics(run_dir: str, rows: Iterable[dict[str, Any]]) -> None:
    with open(os.path.join(run_dir, METRICS_FILE), "a") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")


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
        for row in rows:
            f.write(json.dumps(row) + "\n")


def summarize_returns(rows: list[dict[str, Any]], key: str, last: int = 3) -> str | None:
    """One line on how ``key`` moved over a run: first value, mean of the last ``last``, best."""
    points = [(r["iteration"], r[key]) for r in rows
              if r.get(key) is not None and math.isfinite(r[key])]
    if not points:
        return None
    tail = [v for _, v in points[-last:]]
    best_it, best = max(points, key=lambda p: p[1])
    return (f"{key}: iteration {points[0][0]} {points[0][1]:.1f} -> mean of the last "
            f"{len(tail)} evaluated {sum(tail) / len(tail):.1f} (best {best:.1f} at iteration {best_it})")


def restore_run(run_dir: str):
    """``(config, env, state, iteration)`` from a run folder's config and last checkpoint.

    Raises ``FileNotFoundError`` (not a run folder) or ``CheckpointError`` (no/corrupt
    checkpoint) with a message naming the folder.
    """
    import jax

    from fitjax import checkpoint
    from fitjax.cli import make_algorithm
    from fitjax.config import config_from_dict

    path = os.path.join(run_dir, CONFIG_FILE)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{run_dir!r} is not a run folder (missing {CONFIG_FILE})")
    with open(path) as f:
        saved = json.load(f)
    cfg = config_from_dict(saved["config"])
    env, init, _ = make_algorithm(cfg)
    like = jax.eval_shape(init, jax.random.PRNGKey(0))
    state, step = checkpoint.restore(os.path.join(os.path.abspath(run_dir), CHECKPOINT_DIR), like)
    return cfg, env, state, step
