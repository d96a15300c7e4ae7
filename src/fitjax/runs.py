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
