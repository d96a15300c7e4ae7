"""Studies as resumable cells: the paper's Table 1 and Figures 1-2, and FIT and PETS on MuJoCo
Playground's control suite.

    python -m fitjax.study table1 --out benchmarks/results/table1 [--tasks reacher pusher]
        [--learners linear mlp] [--seeds 0 1 2 3 4] [--final-episodes 20] [--preset cpu] [--iterations 100] [--jobs 1]
        [--seeds-per-job N] [--runs-dir runs/table1] [--regret-states 30] [--no-pets]
        [--render-only] [-- EXTRA TRAIN.PY SETTINGS]
    python -m fitjax.study suite --out benchmarks/results/control_suite [--tasks playground:CartpoleSwingup ...]
        [--seeds 0 1 2] [--final-episodes 10] [--iterations 20] [...as table1, without the regret]

One *cell* per task x {FIT linear, FIT MLP, PETS} x seed, each an ordinary run folder
(``runs-dir/<cell>``, with checkpoints: resume, evaluate and plot it like any run). A cell
whose compact results are already in ``--out/<cell>/`` (committed to git, say) is done and
skipped; an interrupted one resumes from its checkpoints.

The unfinished seeds of one (task, algo, learner) form a *job*: they train as one vmapped
program (:func:`fitjax.runs.train` with several seeds), in a process of its own pinned to
its share of the cores, ``--jobs`` at a time (``--seeds-per-job N``: at most N seeds per
program; 1: one process per cell). Seeds whose run folders only partly exist, or stand at
different checkpoints, resume one job per seed. The settings after ``--`` (``train.py``'s
settings flags, e.g. ``-- --supervisor-rollouts-every 5``) apply to every cell. After every
job the study copies its finished cells' compact results (``metrics.jsonl``,
``config.json``, ``versions.json``, ``summary.json``, ``regret.json``; never checkpoints) to
``--out/<cell>/`` and renders, from whatever has finished:

* ``table1.md`` (:mod:`fitjax.analysis.table1`): the paper's Table 1 beside ours (the final
  evaluation of learner, supervisor and PETS on ``--final-episodes`` shared goals: mean, sample
  std and 95% interval over seeds), the paper's claims as holds / does not hold / inconclusive
  on paired comparisons, a PETS-normalised aggregate and the regret's growth verdicts;
* ``figure1.png`` (Reacher and Pusher regret of the linear learner; training curves of the
  linear learner, its supervisor and PETS) and ``figure2.png`` (the curves for the MLP
  learner): mean and 95% bootstrap band over seeds, the paper's final values as marks and the
  zero-action return as a baseline;
* ``summary.json``: every cell's seed, iterations completed, final returns, final goal
  distance, success rate, wall-clock and commit.

The ``suite`` study renders ``suite.md`` and ``curves.png`` instead
(:mod:`fitjax.analysis.suite`: final returns of both learners, their supervisors and PETS, the
paired claims, and brax's SAC from ``--out/sac/`` at equal environment steps and wall-clock);
its FIT cells compute no regret.

Cells are grouped by *version*: the run configuration (without algo, learner and seed) and
``fitjax.ALGORITHM_VERSION``. Cells of different versions are never mixed in one row: each
version gets its own table, labelled with its commits.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import multiprocessing
import multiprocessing.connection
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable
from typing import Any

import fitjax
from fitjax import cli, envs, runs
from fitjax.algorithms import evaluation
from fitjax.algorithms.config import RunConfig, config_from_dict
from fitjax.analysis import run_regret, statistics, suite, table1
from fitjax.protocols import has_goal_distance
from fitjax.runs import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    RunFolderError,
    checkpoint,
    read_metrics,
    read_run_config,
    return_on_first_episodes,
)
from fitjax.runs.plotting import robust_lower_limit
from fitjax.supervisor.presets import PRESETS

COMPACT_FILES = (
    "metrics.jsonl",
    "config.json",
    "versions.json",
    "summary.json",
    "evaluation.json",
    "regret.json",
    "compile.json",
)
BASELINES_FILE = "baselines.json"
TASKS_FILE = "tasks.json"
SUITE_TABLE, SUITE_FIGURE = "suite.md", "curves.png"
DISTANCE_SUFFIX = "_final_distance"
# The learning curves evaluate the learner on 5 goals and MPC (supervisor, PETS) on the first 3:
# the figures draw the learner on those same 3 goals (its metrics rows get this who-name in
# :func:`load_cell`).
SAME_GOALS = "learner_same_goals"


@dataclasses.dataclass(frozen=True)
class Cell:
    """One run of the study."""

    task: str
    algo: str  # "fit" | "pets"
    learner: str | None  # FIT's learner kind; None for PETS
    seed: int

    @property
    def kind(self) -> str:
        return f"fit-{self.learner}" if self.algo == "fit" else "pets"

    @property
    def name(self) -> str:
        return f"{task_slug(self.task)}-{self.kind}-s{self.seed}"


def task_slug(task: str) -> str:
    """A task name as it appears in folder names (``playground:CartpoleSwingup`` ->
    ``playground-CartpoleSwingup``)."""
    return task.replace(":", "-")


def make_cells(tasks: Iterable[str], learners: Iterable[str], seeds: Iterable[int], pets: bool = True) -> list[Cell]:
    """Every cell, seed-major (a finished seed gives a whole row first): per seed and task,
    FIT with each learner, then PETS (unless ``pets`` is False: a study of a FIT variant whose
    PETS cells are the main study's)."""
    out = []
    for seed in seeds:
        for task in tasks:
            out += [Cell(task, "fit", learner, seed) for learner in learners]
            if pets:
                out.append(Cell(task, "pets", None, seed))
    return out


@dataclasses.dataclass(frozen=True)
class Job:
    """Cells of one (task, algo, learner) trained as one vmapped program (one process)."""

    task: str
    algo: str
    learner: str | None
    seeds: tuple[int, ...]
    resume: bool = False

    @property
    def cells(self) -> list[Cell]:
        return [Cell(self.task, self.algo, self.learner, s) for s in self.seeds]

    @property
    def kind(self) -> str:
        return self.cells[0].kind

    @property
    def name(self) -> str:
        """The cell's name for one seed; ``reacher-pets-s{0,1,2}`` for several."""
        if len(self.seeds) == 1:
            return self.cells[0].name
        return f"{task_slug(self.task)}-{self.kind}-s{{{','.join(map(str, self.seeds))}}}"

    def out_dir(self, runs_dir: str) -> str:
        """The driver's ``out_dir``: each seed's folder is ``runs_dir/<cell.name>``."""
        return os.path.join(runs_dir, f"{task_slug(self.task)}-{self.kind}-s{{seed}}")

    def one_per_seed(self, runs_dir: str) -> list[Job]:
        """A job per seed, each resumed when its run folder exists."""
        return [
            Job(self.task, self.algo, self.learner, (s,), _has_run(runs_dir, c)) for s, c in zip(self.seeds, self.cells)
        ]

    def train_config(
        self,
        preset: str,
        iterations: int,
        extra: Iterable[str] = (),
        saved: RunConfig | None = None,
        final_episodes: int = 0,
    ) -> RunConfig:
        """The configuration the job trains: ``train.py``'s flags for the task, algo, learner,
        preset, iterations and final evaluation episodes, then ``extra`` (settings only), over
        ``saved`` when resuming."""
        extra = list(extra)
        parser = cli.build_parser()
        own = vars(parser.parse_args(extra))
        settings = set(cli.flag_paths()) | {"learner.kind", "env_option", "set"}
        run_flags = sorted(d for d, v in own.items() if d not in settings and v != parser.get_default(d))
        if run_flags:
            flags = ", ".join("--" + d.replace("_", "-") for d in run_flags)
            raise ValueError(f"after --: {flags}: the study sets these; pass settings only (RunConfig flags, --set)")
        argv = ["--env", self.task, "--algo", self.algo, "--preset", preset, "--iterations", str(iterations)]
        if final_episodes:
            argv += ["--final-eval-episodes", str(final_episodes)]
        if self.algo == "fit":
            argv += ["--learner", self.learner]
        config = cli.config_from_args(parser.parse_args(argv + extra), saved)
        want = {"env": self.task, "algo": self.algo, "preset": preset, "iterations": iterations}
        got = {k: getattr(config, k) for k in want}
        if self.algo == "fit":
            want["learner"], got["learner"] = self.learner, config.learner.kind
        if got != want:
            changed = ", ".join(k for k in want if got[k] != want[k])
            raise ValueError(f"after --: {changed}: set by the study's own flags, not after --")
        return config


def _has_run(runs_dir: str, cell: Cell) -> bool:
    return os.path.exists(os.path.join(runs_dir, cell.name, CONFIG_FILE))


def _resumes_together(runs_dir: str, cells: list[Cell]) -> bool:
    """Whether the cells' run folders stand at one checkpoint with one saved configuration."""
    steps, configs = set(), []
    for cell in cells:
        folder = os.path.join(runs_dir, cell.name)
        steps.add(checkpoint.latest_step(os.path.join(folder, CHECKPOINT_DIR)) or 0)
        try:
            saved = _read_json(os.path.join(folder, CONFIG_FILE))["config"]
        except (OSError, ValueError, KeyError, TypeError):
            return False
        configs.append({k: v for k, v in saved.items() if k != "iterations"})
    return len(steps) == 1 and all(c == configs[0] for c in configs)


def make_jobs(cells: list[Cell], runs_dir: str, seeds_per_job: int | None = None) -> list[Job]:
    """The unfinished ``cells`` as jobs, in :func:`start_order`: per (task, algo, learner), its
    seeds in chunks of ``seeds_per_job`` (None: all), resumed when their run folders exist. A
    group whose folders only partly exist, or stand at different checkpoints, runs one job per
    seed."""
    groups: dict[tuple, list[Cell]] = {}
    for cell in cells:
        groups.setdefault((cell.task, cell.algo, cell.learner), []).append(cell)
    jobs = []
    for (task, algo, learner), group in groups.items():
        group = sorted(group, key=lambda c: c.seed)
        existing = [_has_run(runs_dir, c) for c in group]
        together = not any(existing) or (all(existing) and _resumes_together(runs_dir, group))
        size = (seeds_per_job or len(group)) if together else 1
        for i in range(0, len(group), size):
            chunk = group[i : i + size]
            jobs.append(Job(task, algo, learner, tuple(c.seed for c in chunk), all(existing[i : i + size])))
    return start_order(jobs)


def start_order(jobs: list[Job]) -> list[Job]:
    """The order jobs start in: each group's first job (its lowest seeds) before any group's
    second, PETS jobs first among those (a PETS cell takes about twice a FIT cell's time, an
    MPC episode per iteration, so with parallel jobs starting it first keeps a core from idling
    at the end). One seed per job: seed by seed, PETS first within a seed."""
    rank: dict[Job, int] = {}
    seen: dict[tuple, int] = {}
    for job in sorted(jobs, key=lambda j: min(j.seeds)):
        group = (job.task, job.algo, job.learner)
        rank[job] = seen.get(group, 0)
        seen[group] = rank[job] + 1
    return sorted(jobs, key=lambda j: (rank[j], j.algo != "pets", min(j.seeds)))


# ------------------------------------------------------------------------ reading results
def _read_json(path: str) -> Any:
    with open(path) as f:
        return json.load(f)


def _with_defaults(config: dict) -> dict:
    """A saved configuration with every setting added since it was saved at its default, so a
    new option that is off keeps old and new cells in one table."""
    try:
        return json.loads(config_from_dict(config).to_json())
    except (TypeError, KeyError, ValueError):
        return config  # written by other code: compared as it is


def version_key(config: dict, versions: dict) -> str:
    """What must agree for two cells to share a table: the run configuration without the
    algorithm, learner and seed, and the code's algorithm version."""
    shared = {k: v for k, v in _with_defaults(config).items() if k not in ("algo", "learner")}
    blob = json.dumps({"config": shared, "algorithm": versions.get("fitjax-algorithm", "?")}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:10]


def load_cell(folder: str) -> dict | None:
    """A finished or partial cell's compact results, or None if it has no summary."""
    if not os.path.exists(os.path.join(folder, "summary.json")):
        return None
    saved = _read_json(os.path.join(folder, "config.json"))
    versions_path = os.path.join(folder, "versions.json")
    versions = _read_json(versions_path) if os.path.exists(versions_path) else {}
    regret_path = os.path.join(folder, "regret.json")
    compile_path = os.path.join(folder, "compile.json")
    metrics = read_metrics(folder)
    goals = saved["config"].get("eval_supervisor_episodes", 3)
    for r in metrics:
        if r.get("learner_episode_returns") is not None:
            r[f"{SAME_GOALS}_return"] = return_on_first_episodes(r, "learner", goals)
    return {
        "name": os.path.basename(os.path.normpath(folder)),
        "config": saved["config"],
        "seed": saved["seed"],
        "summary": _read_json(os.path.join(folder, "summary.json")),
        "metrics": metrics,
        "regret": _read_json(regret_path) if os.path.exists(regret_path) else None,
        "compile": _read_json(compile_path) if os.path.exists(compile_path) else None,
        "version": version_key(saved["config"], versions),
        "algorithm": versions.get("fitjax-algorithm", "?"),
        "commit": versions.get("fitjax-commit", "unknown"),
    }


def is_finished(results_dir: str, cell: Cell, iterations: int, regret: bool = True) -> bool:
    """The cell's compact results are in ``results_dir`` for the whole run (and, with
    ``regret``, a FIT cell's regret)."""
    path = os.path.join(results_dir, cell.name, "summary.json")
    if not os.path.exists(path):
        return False
    s = _read_json(path)
    done = s.get("finished") and s.get("iterations") == iterations
    if cell.algo == "fit" and regret:
        done = done and os.path.exists(os.path.join(results_dir, cell.name, "regret.json"))
    return bool(done)


def collect(run_dir: str, dest: str) -> list[str]:
    """Copy a run folder's compact results (never checkpoints) to ``dest``."""
    os.makedirs(dest, exist_ok=True)
    copied = []
    for name in COMPACT_FILES:
        src = os.path.join(run_dir, name)
        if os.path.exists(src):
            shutil.copyfile(src, os.path.join(dest, name))
            copied.append(name)
    return copied


# ------------------------------------------------------------------------ rendering
def study_summary(cells: list[dict]) -> list[dict]:
    """Every cell: seed, iterations, final evaluations (returns, distances, success, episodes),
    wall-clock, commit and its regret's growth verdict."""
    out = []
    for c in sorted(cells, key=lambda c: c["name"]):
        s = c["summary"]
        regret = c["regret"] or {}
        growth = regret.get("growth") or (regret and run_regret.growth_of(regret["regret"], regret["n"])) or {}
        out.append(
            {
                "cell": c["name"],
                "task": c["config"]["env"],
                "algo": c["config"]["algo"],
                "learner": c["config"]["learner"]["kind"] if c["config"]["algo"] == "fit" else None,
                "seed": c["seed"],
                "preset": c["config"]["preset"],
                "version": c["version"],
                "iterations": s.get("iterations"),
                "iterations_completed": s.get("iterations_completed"),
                "finished": s.get("finished"),
                "final": s.get("final"),
                f"final_{SAME_GOALS}_return": _final_same_goals(c),
                "train_seconds": s.get("train_seconds"),
                "commit": c["commit"],
                "regret_final": c["regret"]["regret"][-1] if c["regret"] else None,
                "regret_growth": growth.get("verdict"),
            }
        )
    return out


def _final_same_goals(cell: dict) -> float | None:
    """A FIT cell's final learner return on the goals of the curves' MPC evaluations."""
    last = [r for r in cell["metrics"] if r.get("iteration") == cell["summary"].get("iterations")]
    return last[-1].get(f"{SAME_GOALS}_return") if last and cell["config"]["algo"] == "fit" else None


def _curve(cells: list[dict], key: str):
    """Iterations, the mean over cells of a metric and its 95% bootstrap interval over cells
    (only where all have it)."""
    import numpy as np

    per = [{r["iteration"]: r[key] for r in c["metrics"] if r.get(key) is not None} for c in cells]
    common = sorted(set.intersection(*(set(p) for p in per))) if per else []
    if not common:
        return None
    vals = np.asarray([[p[i] for i in common] for p in per], np.float64)
    return (np.asarray(common), *_band(vals))


def _band(vals):
    """The mean over rows of ``[cells, points]`` and its 95% bootstrap interval at each point."""
    import numpy as np

    bands = [statistics.mean_interval(vals[:, j], reps=2000) for j in range(vals.shape[1])]
    return vals.mean(0), np.array([b.low for b in bands]), np.array([b.high for b in bands])


def _draw_curves(ax, cells: list[dict], task: str, learner: str, baseline: float | None) -> None:
    fit = [
        c
        for c in cells
        if c["config"]["env"] == task and c["config"]["algo"] == "fit" and c["config"]["learner"]["kind"] == learner
    ]
    pets = [c for c in cells if c["config"]["env"] == task and c["config"]["algo"] == "pets"]
    styles = (
        (f"{SAME_GOALS}_return", fit, "learner, on MPC's episodes", "C0"),
        ("supervisor_return", fit, "supervisor", "C1"),
        ("pets_return", pets, "PETS", "C2"),
    )
    shown = []
    for key, group, label, color in styles:
        curve = _curve(group, key) if group else None
        if curve is None:
            continue
        x, mean, lo, hi = curve
        shown += list(mean)
        ax.plot(
            x,
            mean,
            color=color,
            marker="." if x.size < 30 else None,
            label=f"{label} ({len(group)} seed{'s' * (len(group) != 1)})",
        )
        ax.fill_between(x, lo, hi, color=color, alpha=0.2)
    paper = table1.PAPER_TABLE1.get((task, learner))
    if paper:
        for value, color in zip(paper, ("C0", "C1", "C2")):
            ax.plot([100], [value], marker="*", ms=11, color=color, ls="none", mec="k", mew=0.5)
        ax.plot([], [], marker="*", color="gray", ls="none", label="paper, final (Table 1)")
    if baseline is not None:
        ax.axhline(baseline, color="gray", ls=":", lw=1, label="zero action")
    ax.set_title(f"{task.capitalize()} returns, {'linear' if learner == 'linear' else 'MLP'} learner")
    ax.set_xlabel("iteration")
    ax.set_ylabel("return")
    floor = robust_lower_limit(shown)  # an early blow-up (-3500) would flatten every curve
    if floor is not None:
        hidden = int(sum(bool(y < floor) for y in shown))
        top = max(max(shown), *(table1.PAPER_TABLE1.get((task, learner)) or ()))
        ax.set_ylim(floor, top + 0.05 * (top - floor))
        ax.set_ylabel(f"return (mean; {hidden} point{'s' * (hidden != 1)} below {floor:.0f} not shown)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def _draw_regret(ax, cells: list[dict], task: str) -> None:
    import numpy as np

    fit = [
        c
        for c in cells
        if c["config"]["env"] == task
        and c["config"]["algo"] == "fit"
        and c["config"]["learner"]["kind"] == "linear"
        and c["regret"]
    ]
    ax.set_title(f"Empirical regret of FIT on {task.capitalize()} (linear learner)")
    ax.set_xlabel("iteration n")
    ax.set_ylabel("Regret$_n$")
    ax.grid(alpha=0.3)
    if not fit:
        ax.text(0.5, 0.5, "no finished cell yet", ha="center", transform=ax.transAxes)
        return
    n = np.asarray(fit[0]["regret"]["n"])
    same = [c for c in fit if c["regret"]["n"] == list(n)]
    vals = np.asarray([c["regret"]["regret"] for c in same])
    try:
        verdict = statistics.growth_verdict(vals, n).verdict
    except ValueError:
        verdict = "inconclusive"
    ax.plot(n, vals.mean(0), label=f"mean of {len(same)} seed{'s' * (len(same) != 1)} (growth: {verdict})")
    _, lo, hi = _band(vals)
    ax.fill_between(n, lo, hi, alpha=0.2)
    ax.plot(n, vals.mean(0)[-1] * n / n[-1], ":", color="gray", label="linear reference")
    ax.legend(fontsize=7)


def figure_cells(cells: list[dict]) -> list[dict]:
    """The finished cells the figures draw: per task, those of the version (configuration and
    algorithm version) with the most cells there; the table shows every version. Each task has
    its own configuration, so the choice is made per task."""
    finished = [c for c in cells if c["summary"].get("finished")]
    out = []
    for task in dict.fromkeys(c["config"]["env"] for c in finished):
        here = [c for c in finished if c["config"]["env"] == task]
        counts = {}
        for c in here:
            counts[c["version"]] = counts.get(c["version"], 0) + 1
        main_version = max(counts, key=counts.get)  # ties: the first seen
        out += [c for c in here if c["version"] == main_version]
    return out


def render_figures(cells: list[dict], out_dir: str, baselines: dict) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    finished = figure_cells(cells)

    def save(fig, title, name):
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, name), dpi=110)
        plt.close(fig)
        return os.path.join(out_dir, name)

    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    for ax, task in zip(axes[0], ("reacher", "pusher")):
        _draw_regret(ax, finished, task)
    for ax, task in zip(axes[1], ("reacher", "pusher")):
        _draw_curves(ax, finished, task, "linear", baselines.get(task))
    paths = [save(fig, "Figure 1: FIT with a linear learner (a, b: regret; c, d: returns)", "figure1.png")]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.3))
    for ax, task in zip(axes, ("reacher", "pusher")):
        _draw_curves(ax, finished, task, "mlp", baselines.get(task))
    paths.append(save(fig, "Figure 2: FIT with a neural-network learner", "figure2.png"))
    return paths


def zero_action_baselines(out_dir: str, tasks: Iterable[str], seeds: Iterable[int], episodes: int = 5) -> dict:
    """Mean zero-action return (``task``) and, where the task has a goal distance, the final
    one (``task + DISTANCE_SUFFIX``; on Pusher the unpushed object's distance) over ``seeds``'
    evaluation episodes. Each seed's values are cached in baselines.json, so a table that gains
    a seed computes that seed only."""
    seeds = sorted({int(s) for s in seeds})
    if not seeds:
        raise ValueError("zero-action baselines need at least one seed")
    path = os.path.join(out_dir, BASELINES_FILE)
    cached = _read_json(path) if os.path.exists(path) else {}
    if cached.get("episodes") != episodes or not isinstance(cached.get("per_seed"), dict):
        cached = {"episodes": episodes, "per_seed": {}}  # another protocol, or the file of an older layout
    per_seed = cached["per_seed"]
    missing = {t: [s for s in seeds if str(s) not in per_seed.get(t, {})] for t in tasks}
    if any(missing.values()):
        import jax
        import jax.numpy as jnp

        for task, todo in missing.items():
            if not todo:
                continue
            env = envs.make(task)
            zero = lambda p, obs, k, a=env.action_size: jnp.zeros((a,), jnp.float32)
            episodes_of = jax.jit(
                lambda r, env=env, zero=zero: evaluation.policy_episodes(env, zero, None, r, jax.random.PRNGKey(0))
            )
            for seed in todo:
                resets = evaluation.reset_keys(evaluation.evaluation_key(jax.random.PRNGKey(seed)), episodes)
                traj = episodes_of(resets)
                values = {"return": float(traj.returns.mean())}
                if has_goal_distance(env):
                    values["final_distance"] = float(env.goal_distance(traj.next_obs[:, -1]).mean())
                per_seed.setdefault(task, {})[str(seed)] = values
        os.makedirs(out_dir, exist_ok=True)
        with open(path, "w") as f:
            json.dump(cached, f, indent=2, sort_keys=True)
    baselines = {}
    for task in tasks:
        values = [per_seed[task][str(s)] for s in seeds]
        baselines[task] = sum(v["return"] for v in values) / len(values)
        if all("final_distance" in v for v in values):
            baselines[task + DISTANCE_SUFFIX] = sum(v["final_distance"] for v in values) / len(values)
    return baselines


def task_facts(out_dir: str, tasks: Iterable[str]) -> dict:
    """Per task: episode length, action repeat and horizon (what turns a cell's transitions into
    control steps), cached in ``tasks.json`` so that rendering builds a task once."""
    path = os.path.join(out_dir, TASKS_FILE)
    cached = _read_json(path) if os.path.exists(path) else {}
    missing = [t for t in tasks if t not in cached]
    for task in missing:
        env = envs.make(task)
        repeat = int(getattr(env, "action_repeat", 1))
        cached[task] = {
            "horizon": int(env.horizon),
            "action_repeat": repeat,
            "episode_length": int(getattr(env, "episode_length", env.horizon * repeat)),
        }
    if missing:
        os.makedirs(out_dir, exist_ok=True)
        with open(path, "w") as f:
            json.dump(cached, f, indent=2, sort_keys=True)
    return {t: cached[t] for t in tasks}


def _load_cells(out_dir: str) -> list[dict]:
    cells = []
    for name in sorted(os.listdir(out_dir)) if os.path.isdir(out_dir) else []:
        folder = os.path.join(out_dir, name)
        if os.path.isdir(folder):
            cell = load_cell(folder)
            if cell is not None:
                cells.append(cell)
    return cells


def render_suite(out_dir: str, tasks: Iterable[str], seeds: Iterable[int]) -> dict:
    """``suite.md``, ``curves.png`` and ``summary.json`` of the control-suite study from every
    cell folder under ``out_dir`` and the SAC records in ``out_dir/sac``."""
    cells = _load_cells(out_dir)
    sac = suite.load_sac(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    seeds = sorted({int(c["seed"]) for c in cells}) or list(seeds)
    tasks = sorted({c["config"]["env"] for c in cells}) or list(tasks)
    facts = task_facts(out_dir, tasks)
    baselines = zero_action_baselines(out_dir, tasks, seeds)
    rows = suite.suite_rows(cells, facts, sac)
    with open(os.path.join(out_dir, SUITE_TABLE), "w") as f:
        f.write(suite.render_table(rows, facts, baselines))
    with open(os.path.join(out_dir, "summary.json"), "w") as f:
        json.dump(study_summary(cells), f, indent=2)
    suite.render_figure(cells, facts, sac, os.path.join(out_dir, SUITE_FIGURE), baselines)
    return {"cells": len(cells), "finished": sum(bool(c["summary"].get("finished")) for c in cells), "rows": rows}


def render(out_dir: str, tasks: Iterable[str], seeds: Iterable[int]) -> dict:
    """Table, figures and summary from every cell folder under ``out_dir``."""
    cells = _load_cells(out_dir)
    rows = table1.table_rows(cells)
    os.makedirs(out_dir, exist_ok=True)
    seeds = sorted({int(c["seed"]) for c in cells}) or list(seeds)  # the seeds the table holds
    # the baselines of the tasks the table holds, whichever this call trained
    tasks = sorted({c["config"]["env"] for c in cells}) or list(tasks)
    baselines = zero_action_baselines(out_dir, [t for t in tasks if t in ("reacher", "pusher")] or list(tasks), seeds)
    with open(os.path.join(out_dir, "table1.md"), "w") as f:
        f.write(table1.render_table(rows, cells, baselines))
    with open(os.path.join(out_dir, "summary.json"), "w") as f:
        json.dump(study_summary(cells), f, indent=2)
    render_figures(cells, out_dir, baselines)
    return {"cells": len(cells), "finished": sum(bool(c["summary"].get("finished")) for c in cells), "rows": rows}


# ------------------------------------------------------------------------ running
# Five vmapped PETS seeds take ~6 min an iteration on one core (Reacher, cpu preset): a job
# that is stopped (a killed process, a machine taken back) loses at most two iterations.
CHECKPOINT_EVERY = 2
SPLIT_EXIT = 3  # a job's seeds stand at different checkpoints: the study reruns them one per job


def free_slot(taken: list[int], jobs: int) -> int:
    """The lowest job slot no running job holds (a finished job's slot is reused, so two
    jobs never share the cores of one slot while another slot's cores idle)."""
    for slot in range(jobs):
        if slot not in taken:
            return slot
    raise ValueError(f"all {jobs} job slots are taken")


def job_cpus(slot: int, jobs: int, cores: int) -> set[int]:
    """The cores of one job slot, as indices into the ``cores`` the study may use:
    ``cores // jobs`` consecutive ones (at least one)."""
    per_job = max(1, cores // jobs)
    first = (slot * per_job) % max(cores, 1)
    return set(range(first, min(cores, first + per_job)))


def run_job(
    config: RunConfig,
    out_dir: str,
    seeds: tuple[int, ...],
    resume: bool,
    regret_states: int | None,
    progress: bool,
    cpus: set[int] | None,
    name: str,
    regret: bool = True,
    trainer: Callable | None = None,
) -> None:
    """A job's process: pinned to ``cpus``, it trains ``seeds`` as one program with
    ``trainer`` (default :func:`fitjax.runs.train`), FIT with its regret (``regret_states``
    states per iteration) unless ``regret`` is False; exits 2 on a :class:`TrainError`, :data:`SPLIT_EXIT` when the
    seeds' checkpoints stand at different iterations."""
    if cpus:
        os.sched_setaffinity(0, cpus)
    fitjax.configure_cpu()
    try:
        (trainer or runs.train)(
            config,
            out_dir,
            seeds=list(seeds),
            resume=resume,
            checkpoint_every=CHECKPOINT_EVERY,
            plot=False,
            on_finish=[cli.regret_finisher(regret_states)] if config.algo == "fit" and regret else [],
            progress=progress,
            echo=lambda text: print("\n".join(f"[{name}] {line}" for line in text.splitlines()), flush=True),
        )
    except runs.TrainError as err:
        if len(seeds) > 1 and "different iterations" in str(err):
            sys.exit(SPLIT_EXIT)
        print(f"[{name}] error: {err}", file=sys.stderr, flush=True)
        sys.exit(2)
    except KeyboardInterrupt:
        print(f"[{name}] interrupted: its last checkpoints are kept", file=sys.stderr, flush=True)
        sys.exit(130)


def _saved_config(job: Job, runs_dir: str) -> RunConfig | None:
    """The configuration saved in the job's first run folder (resuming), else None."""
    if not job.resume:
        return None
    path = os.path.join(runs_dir, job.cells[0].name)
    try:
        return config_from_dict(read_run_config(path)["config"])
    except (KeyError, TypeError) as err:
        raise ValueError(f"{os.path.join(path, CONFIG_FILE)}: not a configuration fitjax reads ({err!r})") from None


def run_cells(cells: list[Cell], args, extra: list[str], target: Callable = run_job, context=None) -> int:
    """Run every unfinished cell, one process per :class:`Job` (``args.jobs`` at a time, the
    ``target`` in a ``context`` process, default spawn), collecting and rendering after each."""
    regret = getattr(args, "regret", True)
    render_now = functools.partial(RENDERERS[args.study], args.out, args.tasks, args.seeds)
    todo = [c for c in cells if not is_finished(args.out, c, args.iterations, regret)]
    for c in cells:
        if c not in todo:
            print(f"[study] {c.name}: finished (results in {os.path.join(args.out, c.name)}), skipped")
    # a run that finished after the study stopped (e.g. killed with its cells still running)
    for c in [c for c in todo if is_finished(args.runs_dir, c, args.iterations, regret)]:
        copied = collect(os.path.join(args.runs_dir, c.name), os.path.join(args.out, c.name))
        render_now()
        print(f"[study] {c.name}: its run folder had finished; copied {', '.join(copied)}; rendered", flush=True)
        todo.remove(c)
    context = context or multiprocessing.get_context("spawn")
    queue = make_jobs(todo, args.runs_dir, getattr(args, "seeds_per_job", None))
    durations: list[float] = []
    running: list[tuple[Job, Any, float, int]] = []
    failures = started = 0
    pin = hasattr(os, "sched_setaffinity")
    cores = sorted(os.sched_getaffinity(0)) if pin else []  # the cores this process may use

    def eta(remaining: int) -> str:
        if not durations:
            return "ETA unknown until a job finishes"
        per = sum(durations) / len(durations)
        return f"ETA {per * remaining / max(args.jobs, 1) / 60:.0f} min for {remaining} job(s)"

    while queue or running:
        while queue and len(running) < args.jobs:
            job = queue.pop(0)
            started += 1
            try:
                config = job.train_config(
                    args.preset, args.iterations, extra, _saved_config(job, args.runs_dir), args.final_episodes
                )
            except (ValueError, RunFolderError) as err:
                failures += 1
                print(f"[study] {job.name}: FAILED before starting ({err})", flush=True)
                continue
            slot = free_slot([s for *_, s in running], args.jobs)
            cpus = {cores[i] for i in job_cpus(slot, args.jobs, len(cores))} if args.jobs > 1 and pin else None
            seeds = f"{len(job.seeds)} seeds as one program; " if len(job.seeds) > 1 else ""
            print(
                f"[study] {job.name}: {'resuming' if job.resume else 'starting'} "
                f"({seeds}job {started}/{started + len(queue)}; {eta(len(queue) + len(running) + 1)})",
                flush=True,
            )
            out_dir = job.out_dir(args.runs_dir)
            progress = args.jobs == 1  # parallel jobs' progress bars would overwrite each other
            job_args = (config, out_dir, job.seeds, job.resume, args.regret_states, progress, cpus, job.name, regret)
            proc = context.Process(target=target, args=job_args, name=job.name)
            proc.start()
            running.append((job, proc, time.perf_counter(), slot))
        if running:
            multiprocessing.connection.wait([proc.sentinel for _, proc, _, _ in running])
        for item in list(running):
            job, proc, t0, _ = item
            if proc.exitcode is None:
                continue
            proc.join()
            running.remove(item)
            if proc.exitcode == SPLIT_EXIT:
                queue[:0] = job.one_per_seed(args.runs_dir)
                print(
                    f"[study] {job.name}: the seeds' checkpoints stand at different iterations; "
                    "resuming each seed alone",
                    flush=True,
                )
                continue
            finished = [c for c in job.cells if is_finished(args.runs_dir, c, args.iterations, regret)]
            copied: set[str] = set()
            for c in finished:
                copied |= set(collect(os.path.join(args.runs_dir, c.name), os.path.join(args.out, c.name)))
            if finished:
                render_now()
            collected = f"copied {', '.join(sorted(copied))} of {', '.join(c.name for c in finished)}; rendered"
            if proc.exitcode != 0 or len(finished) < len(job.cells):
                failures += 1
                left = [os.path.join(args.runs_dir, c.name) for c in job.cells if c not in finished]
                kept = f"run folder(s) {', '.join(left)} kept, rerun the study to resume them" if left else ""
                print(
                    f"[study] {job.name}: FAILED (exit {proc.exitcode}); "
                    + "; ".join(part for part in (collected if finished else "", kept) if part),
                    flush=True,
                )
                continue
            durations.append(time.perf_counter() - t0)
            print(
                f"[study] {job.name}: finished in {durations[-1] / 60:.1f} min; {collected} the table, "
                f"figures, summary.json ({eta(len(queue) + len(running))})",
                flush=True,
            )
    return 1 if failures else 0


# The control-suite study's default tasks (whose cells are committed: benchmarks/results/control_suite).
SUITE_TASKS = ("playground:CartpoleSwingup", "playground:ReacherEasy", "playground:PendulumSwingup")


def _add_cell_arguments(t: argparse.ArgumentParser, name: str, tasks, task_choices, seeds, final_episodes, iterations):
    t.add_argument(
        "--out",
        default=os.path.join("benchmarks", "results", name),
        help="compact results, table and figures (default: %(default)s)",
    )
    t.add_argument(
        "--runs-dir",
        default=os.path.join("runs", name),
        help="full run folders with checkpoints (default: %(default)s)",
    )
    t.add_argument("--tasks", nargs="+", default=list(tasks), choices=task_choices)
    t.add_argument("--learners", nargs="+", default=["linear", "mlp"], choices=["linear", "mlp"])
    t.add_argument("--seeds", nargs="+", type=int, default=list(seeds))
    t.add_argument(
        "--final-episodes",
        type=int,
        default=final_episodes,
        help="episodes of every cell's final evaluation, learner, supervisor and PETS alike (default: %(default)s)",
    )
    t.add_argument("--preset", default="cpu", choices=list(PRESETS))
    t.add_argument("--iterations", type=int, default=iterations)
    t.add_argument(
        "--jobs", type=int, default=1, help="jobs run in parallel, each pinned to cores/jobs cores (default: 1)"
    )
    t.add_argument(
        "--seeds-per-job",
        type=int,
        default=None,
        metavar="N",
        help="seeds of a (task, algo, learner) trained as one vmapped program (default: all; 1: a process per cell)",
    )
    t.add_argument(
        "--no-pets",
        action="store_true",
        help="FIT cells only (a FIT variant through train.py flags after --, e.g. "
        "-- --supervisor-rollouts-every 5, which PETS does not take)",
    )
    t.add_argument("--render-only", action="store_true", help="only render the table, figures and summary.json")
    t.add_argument(
        "extra",
        nargs=argparse.REMAINDER,
        help="after --: more train.py settings for every cell (e.g. -- --env-option horizon=50)",
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m fitjax.study", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="study", required=True)
    t = sub.add_parser("table1", help="Table 1 and Figures 1-2 of the paper")
    _add_cell_arguments(t, "table1", ["reacher", "pusher"], envs.names(), range(5), 20, 100)
    t.add_argument(
        "--regret-states",
        type=int,
        default=30,
        help="states per iteration the final supervisor relabels for the regret (default: %(default)s; 0: all)",
    )
    t.set_defaults(regret=True)
    s = sub.add_parser(
        "suite",
        help="FIT and PETS on MuJoCo Playground's control suite, beside SAC (needs fitjax[playground])",
        description="FIT (linear and MLP learners) and PETS on control-suite tasks, 3 seeds each: suite.md "
        "(final returns, paired claims, SAC at equal steps and wall-clock) and curves.png, from cells that "
        "run, resume and skip as Table 1's. SAC records (benchmarks/sac_baseline.py) go in OUT/sac/.",
    )
    _add_cell_arguments(s, "control_suite", SUITE_TASKS, None, range(3), 10, 20)
    s.set_defaults(regret=False, regret_states=0)
    return p


RENDERERS = {"table1": render, "suite": render_suite}
OUTPUTS = {"table1": "table1.md, figure1.png, figure2.png", "suite": f"{SUITE_TABLE}, {SUITE_FIGURE}"}


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    extra = [a for a in args.extra if a != "--"]
    per_job = args.seeds_per_job
    bad = args.iterations < 1 or args.jobs < 1 or args.regret_states < 0 or args.final_episodes < 0
    if bad or (per_job is not None and per_job < 1):
        print(
            "study: error: --iterations, --jobs and --seeds-per-job must be >= 1, --regret-states and "
            "--final-episodes >= 0",
            file=sys.stderr,
        )
        return 2
    args.regret_states = args.regret_states or None
    fitjax.configure_cpu()  # the zero-action baselines roll MJX out in this process
    code = 0
    if not args.render_only:
        cells = make_cells(args.tasks, args.learners, args.seeds, pets=not args.no_pets)
        try:  # the tasks and the settings after -- are checked before any job starts
            for task in args.tasks:
                envs.make(task)
            for task, algo, learner in dict.fromkeys((c.task, c.algo, c.learner) for c in cells):
                Job(task, algo, learner, (0,)).train_config(
                    args.preset, args.iterations, extra, None, args.final_episodes
                )
        except (ValueError, ImportError) as err:
            print(f"study: error: {err}", file=sys.stderr)
            return 2
        code = run_cells(cells, args, extra)
    result = RENDERERS[args.study](args.out, args.tasks, args.seeds)
    print(
        f"[study] {result['finished']} of {result['cells']} cell(s) in {args.out} finished; "
        f"wrote {OUTPUTS[args.study]}, summary.json"
    )
    return code


if __name__ == "__main__":
    sys.exit(main())
