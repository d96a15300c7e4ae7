"""A run folder: config and versions beside the metrics (JSONL), summaries and checkpoints."""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import secrets
import socket
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"
VERSIONS_FILE = "versions.json"
SUMMARY_FILE = "summary.json"
EVALUATED = ("learner", "supervisor", "pets")  # the policies of fitjax.algorithms.evaluation's protocol
CHECKPOINT_DIR = "checkpoints"
MACHINE_KEYS = ("seconds", "load_average", "cores", "vmapped_seeds")  # metrics about the machine, not the computation
LOCK_FILE = ".lock"


class RunFolderError(ValueError):
    """A run folder cannot be created, locked or read; the message is one line naming the path."""


def write_json_atomic(path: str, obj: Any, *, indent: int | None = 2, sort_keys: bool = False) -> None:
    """Write ``obj`` as JSON to ``path`` so that a reader (or a crash) sees either the old file
    or the whole new one: a temporary file in the same folder is written, synced and then
    renamed over ``path``."""
    text = json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n"  # fails before any file is touched
    _replace_file(os.fspath(path), text.encode())


def _replace_file(path: str, data: bytes) -> None:
    """Replace ``path`` by a file holding ``data``, atomically (write a temporary file beside it,
    sync it, rename it over ``path``, sync the folder)."""
    folder = os.path.dirname(path) or "."
    tmp = os.path.join(folder, f".{os.path.basename(path)}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)


def _fsync_dir(folder: str) -> None:
    """Make a rename in ``folder`` durable (best effort: not every system can sync a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def prepare_run_dir(path: str) -> str:
    """Create the run folder ``path`` (and its parents) if missing and return ``path``. Raises
    :class:`RunFolderError` when ``path`` or a parent is a file, or the folder cannot be
    created or written."""
    path = os.fspath(path)
    if not path:
        raise RunFolderError("cannot create run folder '': the path is empty")
    try:
        os.makedirs(path, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as err:
        raise RunFolderError(f"cannot create run folder {path!r}: {_blocking_component(path, err)}") from err
    except PermissionError as err:
        where = f" in {os.path.dirname(err.filename)!r}" if err.filename else ""
        raise RunFolderError(f"cannot create run folder {path!r}: permission denied{where}") from err
    except OSError as err:
        raise RunFolderError(f"cannot create run folder {path!r}: {err.strerror or err}") from err
    if not os.access(path, os.W_OK | os.X_OK):
        raise RunFolderError(f"cannot write to run folder {path!r}: permission denied")
    return path


def _blocking_component(path: str, err: OSError) -> str:
    """Why ``path`` cannot be a folder: the first of it and its parents that exists and is not one."""
    chain, p = [], os.path.normpath(path)
    while p and p not in chain:
        chain.append(p)
        p = os.path.dirname(p)
    for p in reversed(chain):
        if os.path.lexists(p) and not os.path.isdir(p):
            return f"{p!r} is a file" if os.path.isfile(p) else f"{p!r} is not a folder"
    return err.strerror or str(err)


def _lock_holder(fd: int) -> str:
    """``pid N on HOST`` as the holder of a lock wrote it into the lock file, or ``pid unknown``."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        pid, _, host = os.read(fd, 512).decode("utf-8", "replace").strip().partition(" ")
    except OSError:
        pid, host = "", ""
    if not pid.isdigit():
        return "pid unknown"
    return f"pid {pid} on {host}" if host else f"pid {pid}"


@contextlib.contextmanager
def lock_run(run_dir: str) -> Iterator[str]:
    """Hold an exclusive lock on the run folder ``run_dir`` (which must exist) while this
    process writes it; yields the lock file's path.

    The lock is an ``fcntl.flock`` on ``run_dir/.lock``, taken without waiting: when another
    process (or another ``lock_run`` of this one) holds it, :class:`RunFolderError` names that
    process at once. It is released on leaving the block, exceptions included, and by the
    system when the process dies, so a ``.lock`` file left behind never blocks a later run."""
    import fcntl

    run_dir = os.fspath(run_dir)
    if not os.path.isdir(run_dir):
        raise RunFolderError(f"cannot lock run folder {run_dir!r}: no such folder")
    path = os.path.join(run_dir, LOCK_FILE)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as err:
        raise RunFolderError(f"cannot lock run folder {run_dir!r}: {path!r}: {err.strerror or err}") from err
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as err:
            raise RunFolderError(
                f"{run_dir!r} is being written by another process ({_lock_holder(fd)}); "
                "wait for it to finish or use another --out"
            ) from err
        except OSError as err:
            raise RunFolderError(f"cannot lock run folder {run_dir!r}: {path!r}: {err.strerror or err}") from err
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}\n".encode(), 0)
        except OSError:
            pass  # the note is only for the message; the flock is the lock
        try:
            yield path
        finally:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)  # still locked: nobody reads a half-cleared note
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def git_state(directory: str | None = None) -> dict[str, str]:
    """``fitjax-commit`` (``git rev-parse HEAD``) and ``fitjax-tree`` (``clean``/``dirty``) of
    the git checkout holding ``directory`` (default: this package's source), or ``unknown``
    for both when it is not a git checkout of fitjax or git is missing. ``dirty``: a tracked file
    differs from the commit; untracked files (the results a study writes as it runs) do not
    count. Never raises."""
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
    status = git("status", "--porcelain", "--untracked-files=no")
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
    from fitjax.algorithms.config import ALGORITHM_VERSION  # here: reading a run folder needs no JAX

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
    write_json_atomic(path, saved)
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


def _read_rows(path: str) -> list[dict[str, Any]]:
    """The rows of the metrics file ``path``, leaving out a partial last line: one without its
    newline that is not a JSON object (what a crash mid-write leaves)."""
    with open(path, "rb") as f:
        lines = f.read().split(b"\n")
    tail = lines.pop()  # after the last newline: b"" when the file ends with one
    rows = [_metrics_row(path, n, raw) for n, raw in enumerate(lines, 1) if raw.strip()]
    if tail.strip():
        with contextlib.suppress(RunFolderError):
            rows.append(_metrics_row(path, len(lines) + 1, tail))
    return rows


def _metrics_row(path: str, n: int, raw: bytes) -> dict[str, Any]:
    try:
        row = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RunFolderError(f"{path}:{n}: corrupt metrics line ({err})") from err
    if not isinstance(row, dict):
        raise RunFolderError(f"{path}:{n}: corrupt metrics line (a JSON {type(row).__name__}, not an object)")
    return row


def repair_metrics(run_dir: str) -> int:
    """Drop a partial last line of ``run_dir``'s metrics (no newline and not a JSON object: what
    a crash mid-write leaves) so that appending continues on a line of its own; a whole last
    row that lacks its newline gets one. Returns the number of bytes dropped (0 when there was
    nothing to repair or there is no metrics file). Only the last line is looked at: a corrupt
    line before it still makes :func:`read_metrics` raise."""
    path = os.path.join(run_dir, METRICS_FILE)
    try:
        f = open(path, "r+b")
    except FileNotFoundError:
        return 0
    with f:
        size = f.seek(0, os.SEEK_END)
        start, chunk = size, 1 << 16
        while start > 0:  # find where the last line begins, reading backwards
            step = min(chunk, start)
            f.seek(start - step)
            newline = f.read(step).rfind(b"\n")
            if newline >= 0:
                start = start - step + newline + 1
                break
            start -= step
        f.seek(start)
        tail = f.read()
        if not tail:
            return 0
        try:
            _metrics_row(path, 0, tail)
        except RunFolderError:
            f.truncate(start)
            dropped = len(tail)
        else:
            f.seek(0, os.SEEK_END)
            f.write(b"\n")
            dropped = 0
        f.flush()
        os.fsync(f.fileno())
    return dropped


def append_metrics(run_dir: str, rows: Iterable[dict[str, Any]]) -> None:
    """Append ``rows`` to ``run_dir``'s metrics, one JSON object a line, in a single synced
    write: a crash leaves at most one partial line, which :func:`read_metrics` ignores and the
    next append drops first (see :func:`repair_metrics`)."""
    path = os.path.join(run_dir, METRICS_FILE)
    data = "".join(json.dumps(row) + "\n" for row in rows).encode()  # fails before the file is touched
    fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o666)
    try:
        size = os.fstat(fd).st_size
        if size and os.pread(fd, 1, size - 1) != b"\n":
            repair_metrics(run_dir)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    finally:
        os.close(fd)


def read_metrics(run_dir: str) -> list[dict[str, Any]]:
    """The rows of ``run_dir``'s metrics file, oldest first. A partial last line (no newline and
    not valid JSON: a crash mid-write) was never written and is left out; any other line that is
    not a JSON object raises :class:`RunFolderError` naming the file and line. Raises
    ``FileNotFoundError`` when there is no metrics file."""
    path = os.path.join(run_dir, METRICS_FILE)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no {METRICS_FILE} in {run_dir!r}: is it a fitjax run folder?")
    return _read_rows(path)


def truncate_metrics(run_dir: str, iterations: int) -> None:
    """Keep only the metrics of the first ``iterations`` iterations (used when resuming); a
    partial last line goes too. The file is replaced whole, never left half-written."""
    path = os.path.join(run_dir, METRICS_FILE)
    if not os.path.exists(path):
        return
    rows = [r for r in read_metrics(run_dir) if r.get("iteration", 0) <= iterations]
    _replace_file(path, "".join(json.dumps(row) + "\n" for row in rows).encode())


def read_run_config(run_dir: str) -> dict[str, Any]:
    """The saved ``config.json`` of the run folder ``run_dir``: a JSON object with at least
    ``config`` (an object) and ``seed`` (an integer). Raises :class:`RunFolderError` when the
    file is missing, unreadable, not JSON or lacks those."""
    path = os.path.join(run_dir, CONFIG_FILE)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError as err:
        raise RunFolderError(f"{run_dir!r} is not a run folder (missing {CONFIG_FILE})") from err
    except OSError as err:
        raise RunFolderError(f"{path}: cannot be read ({err.strerror or err})") from err
    try:
        saved = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise RunFolderError(
            f"{path}: not UTF-8 text (byte {err.start}); the run's configuration is unreadable"
        ) from err
    except json.JSONDecodeError as err:
        raise RunFolderError(
            f"{path}: not valid JSON (line {err.lineno}, column {err.colno}): {err.msg}; "
            "the run's configuration is unreadable"
        ) from err
    if not isinstance(saved, dict):
        raise RunFolderError(f"{path}: a JSON {type(saved).__name__}, not an object with 'config' and 'seed'")
    missing = [k for k in ("config", "seed") if k not in saved]
    if missing:
        keys = " and ".join(repr(k) for k in missing)
        raise RunFolderError(f"{path}: missing {keys}; not a fitjax run configuration")
    if not isinstance(saved["config"], dict):
        raise RunFolderError(f"{path}: 'config' is a JSON {type(saved['config']).__name__}, not an object")
    if not isinstance(saved["seed"], int) or isinstance(saved["seed"], bool):
        raise RunFolderError(f"{path}: 'seed' is {saved['seed']!r}, not an integer")
    return saved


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
    write_json_atomic(os.path.join(run_dir, SUMMARY_FILE), summary)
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


# The MPC evaluations a metrics row may hold (measurement, not training), and how far around an
# evaluating iteration training_seconds looks for iterations that trained alike.
EVALUATION_KEYS = ("supervisor_return", "pets_return")
TRAINING_WINDOW = 5


TRAINING_EPISODE_KEY = "supervisor_rollout_return"  # FIT's own supervisor episode: training, kept


def training_seconds(rows: list[dict]) -> np.ndarray:
    """Each iteration's seconds with the MPC evaluations taken out (an estimate: the driver times
    an iteration's step and evaluations together): an evaluating iteration
    gets the median of the non-evaluating ones within ``TRAINING_WINDOW`` iterations of it that did the
    same training (with or without a supervisor episode of ``supervisor_rollouts_every``, with
    the same label CEM iterations under a label schedule; the nearest such ones when none is
    that close)."""
    raw = np.asarray([float(r.get("seconds") or 0.0) for r in rows])
    evaluating = np.asarray([any(r.get(k) is not None for k in EVALUATION_KEYS) for r in rows])
    training = [(r.get(TRAINING_EPISODE_KEY) is not None, r.get("label_cem_iterations")) for r in rows]
    out = raw.copy()
    for i in np.nonzero(evaluating)[0]:
        alike = [j for j in range(len(rows)) if not evaluating[j] and training[j] == training[i]]
        near = [j for j in alike if abs(j - i) <= TRAINING_WINDOW] or sorted(alike, key=lambda j: abs(j - i))[:2]
        if near:
            out[i] = float(np.median(raw[near]))
    return out
