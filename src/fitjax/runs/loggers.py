"""Optional experiment loggers beside ``metrics.jsonl``: TensorBoard or Weights & Biases.

``make_logger(kind, run_dir, config)`` returns an object with ``log_metrics(step, metrics)``,
``log_image(tag, png_path, step)`` and ``close()``. ``kind`` is one of :data:`KINDS`:

* ``none``: does nothing (``metrics.jsonl`` is always written by :mod:`fitjax.runs`);
* ``tensorboard``: event files in the run folder (``tensorboard --logdir runs``), through the
  light ``tensorboardX`` package (``pip install 'fitjax[tensorboard]'``);
* ``wandb``: a Weights & Biases run in offline mode under ``RUN/wandb`` (upload later with
  ``wandb sync``), ``pip install 'fitjax[wandb]'``.

Neither package is a dependency of fitjax; this module imports them only when asked.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import uuid
from typing import Any

KINDS = ("none", "tensorboard", "wandb")
_PACKAGES = {
    "tensorboard": ("tensorboardX", "tensorboard", "tensorboardX"),
    "wandb": ("wandb", "wandb", "wandb"),
}  # kind: (module, extra, pip package)


class LoggerUnavailable(ImportError):
    """The package a logger needs is not installed (the message says what to install)."""


def require(kind: str) -> None:
    """Raise :class:`LoggerUnavailable` (or ``ValueError`` for an unknown ``kind``) unless the
    package of logger ``kind`` imports; callers check this before any work starts."""
    if kind not in KINDS:
        raise ValueError(f"unknown logger {kind!r} (choose from {', '.join(KINDS)})")
    if kind == "none":
        return
    module, extra, package = _PACKAGES[kind]
    try:
        importlib.import_module(module)
    except ImportError as err:
        missing = isinstance(err, ModuleNotFoundError) and err.name == module
        why = "which is not installed" if missing else f"which does not import ({err})"
        raise LoggerUnavailable(
            f"--logger {kind} needs the {package} package, {why}: "
            f"pip install 'fitjax[{extra}]' (or: pip install {package})"
        ) from None


def scalars(metrics: dict[str, Any]) -> dict[str, float]:
    """The loggable scalars of a metrics row: every finite number (bools as 0/1); a list of
    numbers becomes its mean over the finite entries; None, NaN, strings are left out."""
    out = {}
    for key, value in metrics.items():
        if isinstance(value, (list, tuple)):
            xs = [float(x) for x in value if isinstance(x, (int, float)) and math.isfinite(float(x))]
            if not xs:
                continue
            value = sum(xs) / len(xs)
        if isinstance(value, (int, float)) and math.isfinite(float(value)):
            out[key] = float(value)
    return out


def config_text(config: dict[str, Any]) -> str:
    """The run config as Markdown (TensorBoard renders text summaries as Markdown)."""
    body = json.dumps(config, indent=2, sort_keys=True, default=str)
    return "\n".join("    " + line for line in body.splitlines())


class NullLogger:
    """Logs nothing."""

    def log_metrics(self, step: int, metrics: dict[str, Any]) -> None:
        pass

    def log_image(self, tag: str, png_path: str, step: int) -> None:
        pass

    def close(self) -> None:
        pass


class TensorBoardLogger:
    """Scalars, the config (text) and PNG images as TensorBoard events in ``run_dir``.

    Each call is flushed, so an interrupted run keeps everything logged so far. When resuming
    from iteration ``resume_step``, TensorBoard drops the older events after that iteration
    (those iterations run again), as ``metrics.jsonl`` is truncated.
    """

    def __init__(self, run_dir: str, config: dict[str, Any], resume_step: int | None = None):
        from tensorboardX import SummaryWriter

        purge = None if resume_step is None else resume_step + 1
        # event files are named by the second they were opened (and overwritten if the name is
        # taken): a unique suffix keeps an earlier invocation's file
        suffix = f".{os.getpid()}.{uuid.uuid4().hex[:8]}"
        self._writer = SummaryWriter(logdir=run_dir, purge_step=purge, filename_suffix=suffix)
        if resume_step is None:
            self._writer.add_text("config", config_text(config), global_step=0)
            self._writer.flush()

    def log_metrics(self, step: int, metrics: dict[str, Any]) -> None:
        for key, value in scalars(metrics).items():
            self._writer.add_scalar(key, value, global_step=step)
        self._writer.flush()

    def log_image(self, tag: str, png_path: str, step: int) -> None:
        from matplotlib.image import imread

        image = imread(png_path)  # H x W x (3|4), floats in [0, 1]
        self._writer.add_image(tag, image[..., :3], global_step=step, dataformats="HWC")
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


class WandbLogger:
    """The same, as an offline Weights & Biases run under ``run_dir/wandb``."""

    def __init__(self, run_dir: str, config: dict[str, Any], resume_step: int | None = None):
        import wandb

        self._wandb = wandb
        name = os.path.basename(os.path.normpath(run_dir))
        if resume_step is not None:
            name += f"-resumed-{resume_step}"
        self._run = wandb.init(mode="offline", dir=run_dir, name=name, config=config)

    def log_metrics(self, step: int, metrics: dict[str, Any]) -> None:
        self._run.log(scalars(metrics), step=step)

    def log_image(self, tag: str, png_path: str, step: int) -> None:
        self._run.log({tag: self._wandb.Image(png_path)}, step=step)

    def close(self) -> None:
        self._run.finish()


def make_logger(kind: str, run_dir: str, config: dict[str, Any], resume_step: int | None = None):
    """A logger of ``kind`` (one of :data:`KINDS`) writing into ``run_dir``; ``config`` (a
    JSON-able dict) is recorded once, unless the run is resumed from ``resume_step``.

    Raises :class:`LoggerUnavailable` naming what to ``pip install`` when the package is missing.
    """
    require(kind)
    if kind == "tensorboard":
        return TensorBoardLogger(run_dir, config, resume_step)
    if kind == "wandb":
        return WandbLogger(run_dir, config, resume_step)
    return NullLogger()
