"""Return against training wall-clock: FIT's learner vs PETS, from finished run folders.

    python benchmarks/wallclock.py --pairs benchmarks/results/table1_3_seeds --out benchmarks/results/table1_wallclock
    python benchmarks/wallclock.py --two-stage DIR --out DIR   # PETS, then distillation, against FIT

``--pairs DIR`` compares every finished FIT cell of a Table 1 folder (``fitjax.study``) with the
PETS cell of its task and seed (``--pets-from DIR``: the PETS cells of another folder, for a FIT
variant's cells) and writes ``pairs.md`` and ``pairs.json``; ``--fit RUN ... --pets RUN ...``
compares chosen runs (several of one kind: their mean over the evaluations they share) and
writes ``wallclock.png`` and ``wallclock.json``.

``--two-stage DIR`` weighs the alternative a user would pick for a cheap policy: PETS trained
to the end, then its final controller distilled into the learner (``train.py --supervisor-from``,
a cell named ``<task>-fit-<learner>-s<seed>-distil``), against FIT's cell of the same task, learner
and seed. The target is PETS's final return; a learner reaches "within x%" at the first
evaluation from which ``CONSECUTIVE`` evaluations in a row are at or above it (a sustained
crossing, not a lucky one), and the two-stage time is PETS's whole training plus the
distillation's time to that crossing. Both learners must be evaluated at the same frequency.
Writes ``two_stage.md`` and ``two_stage.json``.

Each run's wall-clock is the cumulative ``seconds`` of its ``metrics.jsonl`` (compile time
excluded). By default the periodic MPC evaluations are taken out, since they are measurement,
not training: an evaluating iteration's seconds (FIT's supervisor evaluation, PETS's
evaluation episodes) are replaced by the median of the non-evaluating iterations within 5 of it
in the same run (the learner's own evaluation, a few policy episodes, is kept);
``--with-evaluation`` uses the raw seconds. The curves are FIT's learner and PETS's controller
on the runs' fixed evaluation episodes (``fitjax.algorithms.evaluation``), the learner on the
same episodes as PETS (the first 3 of its 5: ``return_on_first_episodes``, like for like).

The target is the higher of PETS's final return and FIT's final return (means over the runs);
"time to target" is the first evaluation at or above it (seconds), and the ratio FIT / PETS is
the headline measure (the time goal: at most 1/3; PETS that never reaches the target: no ratio,
FIT wins outright); the same for "within 5% / 16% of the target" (the paper's claim is "within
16% of PETS"). "Iterations to target" are the iterations of those evaluations: time =
iterations x cost per iteration, so the time goal needs a PETS / FIT iteration cost >= 3 x FIT's
iterations / PETS's (``iteration_ratio_needed``; PETS is evaluated every k-th iteration, so its
count is an upper bound at that resolution). Also each run's median training iteration (PETS /
FIT: how much cheaper a FIT iteration is) and, where the run recorded them, the load average
beside it, its cores and its CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys

import numpy as np

from fitjax.runs import EVALUATION_KEYS, read_metrics, return_on_first_episodes, training_seconds

TOLERANCES = (0.05, 0.16)
CONSECUTIVE = 2  # evaluations in a row at or above a target: a sustained crossing
DISTIL = "distil"  # the cell-name variant of a distillation run


def curve(
    run_dir: str, key: str, with_evaluation: bool = False, episodes: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(iterations, cumulative seconds, returns) at the iterations where ``key`` was evaluated;
    with ``episodes``, the mean over the first ``episodes`` evaluation episodes only."""
    rows = read_metrics(run_dir)
    if not rows:
        raise ValueError(f"{run_dir!r} has no metrics")
    if with_evaluation:
        seconds = np.cumsum([float(r.get("seconds") or 0.0) for r in rows])
    else:
        seconds = np.cumsum(training_seconds(rows))
    at = [i for i, r in enumerate(rows) if r.get(key) is not None]
    if not at:
        raise ValueError(f"{run_dir!r} has no {key!r} evaluations")
    if episodes:
        who = key.removesuffix("_return")
        values = [return_on_first_episodes(rows[i], who, episodes) for i in at]
        if any(v is None for v in values):
            raise ValueError(f"{run_dir!r}: {key!r} was not evaluated on {episodes} episodes at every evaluation")
    else:
        values = [float(rows[i][key]) for i in at]
    return (np.asarray([rows[i]["iteration"] for i in at]), seconds[at], np.asarray(values, np.float64))


def mean_curve(runs: list[str], key: str, with_evaluation: bool = False, episodes: int | None = None) -> dict:
    """Mean over runs at the evaluated iterations they share (seconds and returns)."""
    curves = [curve(r, key, with_evaluation, episodes) for r in runs]
    common = sorted(set.intersection(*(set(c[0].tolist()) for c in curves)))
    pick = lambda c, j: np.asarray([c[j][list(c[0]).index(i)] for i in common])
    seconds = np.stack([pick(c, 1) for c in curves])
    returns = np.stack([pick(c, 2) for c in curves])
    return {
        "iterations": common,
        "seconds": seconds.mean(0),
        "return": returns.mean(0),
        "return_std": returns.std(0),
        "runs": len(runs),
    }


def time_to(c: dict, target: float, at: str = "seconds") -> float | None:
    """The seconds (or, with ``at="iterations"``, the iteration) of the first evaluation at or
    above ``target``; None if there is none."""
    hit = np.nonzero(np.asarray(c["return"]) >= target)[0]
    return float(np.asarray(c[at])[hit[0]]) if hit.size else None


def sustained_time_to(c: dict, level: float, consecutive: int = CONSECUTIVE, at: str = "seconds") -> float | None:
    """The seconds (or iteration) of the first evaluation from which ``consecutive`` evaluations
    in a row are at or above ``level``; None if there is no such run of evaluations."""
    above = np.asarray(c["return"]) >= level
    for i in range(len(above) - consecutive + 1):
        if above[i : i + consecutive].all():
            return float(np.asarray(c[at])[i])
    return None


def two_stage(pets_run: str, distil_run: str, fit_run: str, with_evaluation: bool = False) -> dict:
    """PETS's training plus the distillation of its final controller against FIT, to a learner
    within each of :data:`TOLERANCES` of PETS's final return (module docstring)."""
    episodes = min(evaluation_episodes(pets_run, "pets"), evaluation_episodes(fit_run, "learner"))
    pets = mean_curve([pets_run], "pets_return", with_evaluation)
    final_row = [r for r in read_metrics(pets_run) if r.get("pets_return") is not None][-1]
    target = return_on_first_episodes(final_row, "pets", episodes)
    if target is None:
        raise ValueError(f"{pets_run!r}: its final evaluation has fewer than {episodes} episodes")
    learners = {
        name: mean_curve([run], "learner_return", with_evaluation, episodes)
        for name, run in (("distil", distil_run), ("fit", fit_run))
    }
    every = {name: evaluated_every(c["iterations"]) for name, c in learners.items()}
    if every["distil"] != every["fit"]:
        raise ValueError(
            f"the learners are evaluated every {every['distil']} (distillation) and {every['fit']} (FIT) "
            "iterations: time to a sustained crossing needs the same frequency"
        )
    pets_seconds = float(pets["seconds"][-1])
    within = {}
    for tol in TOLERANCES:
        level = target - tol * abs(target)
        distil = sustained_time_to(learners["distil"], level)
        fit = sustained_time_to(learners["fit"], level)
        two = pets_seconds + distil if distil is not None else None
        within[f"{tol:g}"] = {
            "return": level,
            "distil_seconds": distil,
            "two_stage_seconds": two,
            "fit_seconds": fit,
            "fit_over_two_stage": (fit / two) if fit is not None and two else None,
            "distil_iterations": sustained_time_to(learners["distil"], level, at="iterations"),
            "fit_iterations": sustained_time_to(learners["fit"], level, at="iterations"),
        }
    return {
        "pets_run": os.path.relpath(pets_run),
        "distil_run": os.path.relpath(distil_run),
        "fit_run": os.path.relpath(fit_run),
        "evaluation_episodes": episodes,
        "evaluated_every": every["fit"],
        "target_return": target,
        "pets_training_seconds": pets_seconds,
        "distil_final_return": float(learners["distil"]["return"][-1]),
        "fit_final_return": float(learners["fit"]["return"][-1]),
        "within": within,
    }


def two_stage_pairs(results_dir: str, pets_dir: str | None = None, with_evaluation: bool = False) -> list[dict]:
    """:func:`two_stage` of every task, learner and seed with a distillation cell, its FIT cell
    and its PETS cell (from ``pets_dir`` when given)."""
    cells = _cells(results_dir)
    pets_cells = _cells(pets_dir) if pets_dir else cells
    out = []
    for (task, learner, seed, variant), distil in sorted(
        cells.items(), key=lambda kv: (kv[0][0], kv[0][1] or "", kv[0][2])
    ):
        fit, pets = cells.get((task, learner, seed, "")), pets_cells.get((task, None, seed, ""))
        if variant != DISTIL or learner is None or fit is None or pets is None:
            continue
        out.append({"task": task, "learner": learner, "seed": seed, **two_stage(pets, distil, fit, with_evaluation)})
    return out


def _minutes(seconds: float | None) -> str:
    return "never" if seconds is None else f"{seconds / 60:.1f}"


def two_stage_markdown(rows: list[dict], results_dir: str) -> str:
    """The two-stage pairs as a markdown table, and which wins at each tolerance."""
    lines = [
        f"# PETS then distillation, against FIT, in `{results_dir}`",
        "",
        "Per task, learner and seed: minutes of training (MPC evaluations taken out) until the learner "
        f"is within 5% / 16% of PETS's final return, read at a sustained crossing ({CONSECUTIVE} evaluations "
        "in a row, both learners evaluated at the same frequency). Two-stage = PETS's whole training + the "
        "distillation's time to the crossing (`benchmarks/wallclock.py`).",
        "",
        "| task | learner | seed | PETS final | PETS training min | within 5%: two-stage / FIT min | "
        "within 16%: two-stage / FIT min | final learner: distilled / FIT |",
        "|---|---|---:|---:|---:|---|---|---|",
    ]
    for r in rows:
        w = r["within"]
        lines.append(
            f"| {r['task']} | {r['learner']} | {r['seed']} | {r['target_return']:.1f} | "
            f"{r['pets_training_seconds'] / 60:.1f} | "
            + " | ".join(
                f"{_minutes(w[t]['two_stage_seconds'])} / {_minutes(w[t]['fit_seconds'])}" for t in ("0.05", "0.16")
            )
            + f" | {r['distil_final_return']:.1f} / {r['fit_final_return']:.1f} |"
        )
    if not rows:
        lines.append("No task, learner and seed has a distillation, a FIT and a PETS cell yet.")
    for tol in ("0.05", "0.16"):
        both = [r["within"][tol] for r in rows]
        if both:
            fit_wins = sum(
                w["fit_seconds"] is not None
                and (w["two_stage_seconds"] is None or w["fit_seconds"] < w["two_stage_seconds"])
                for w in both
            )
            lines += ["", f"Within {float(tol):.0%}: FIT is first in {fit_wins} of {len(both)} pairs."]
    return "\n".join(lines) + "\n"


def iteration_ratio_needed(fit_iterations: float | None, pets_iterations: float | None) -> float | None:
    """The PETS / FIT iteration cost at which FIT's ``fit_iterations`` would take a third of
    PETS's ``pets_iterations`` (time = iterations x cost per iteration): the time goal in iterations."""
    if fit_iterations is None or pets_iterations is None:
        return None
    return 3.0 * fit_iterations / pets_iterations


def machine(run_dir: str) -> dict:
    """A run's median training iteration (MPC evaluations out) and, where recorded (since
    ``fitjax.runs.machine_load``), the load average beside it, the cores it had and its CPU
    (``versions.json``; None for runs from before it was recorded)."""
    rows = read_metrics(run_dir)
    try:
        with open(os.path.join(run_dir, "versions.json")) as f:
            saved = json.load(f)
    except (OSError, ValueError):
        saved = {}
    cpu = " / ".join(saved[k] for k in ("cpu_model", "cpu_features") if k in saved) or None
    evaluating = [any(r.get(k) is not None for k in EVALUATION_KEYS) for r in rows]
    plain = [float(r["seconds"]) for r, e in zip(rows, evaluating) if not e and r.get("seconds")]
    loads = [r["load_average"] for r in rows if r.get("load_average") is not None]
    cores = sorted({r["cores"] for r in rows if r.get("cores") is not None})
    return {
        "median_iteration_seconds": float(np.median(plain)) if plain else None,
        "load_average_median": float(np.median(loads)) if loads else None,
        "load_average_max": float(np.max(loads)) if loads else None,
        "cores": cores or None,
        "cpu": cpu,
    }


def evaluation_episodes(run_dir: str, who: str) -> int:
    """How many episodes ``who``'s evaluations of a run have (the first evaluated row's)."""
    for r in read_metrics(run_dir):
        if r.get(f"{who}_episode_returns"):
            return len(r[f"{who}_episode_returns"])
    raise ValueError(f"{run_dir!r} has no {who!r} evaluation episodes")


def compare(fit_runs: list[str], pets_runs: list[str], with_evaluation: bool = False) -> dict:
    # like for like: the learner on the goals PETS is evaluated on (the first of its own)
    episodes = min(evaluation_episodes(r, "pets") for r in pets_runs)
    fit = mean_curve(fit_runs, "learner_return", with_evaluation, episodes)
    pets = mean_curve(pets_runs, "pets_return", with_evaluation)
    target = max(float(fit["return"][-1]), float(pets["return"][-1]))
    t_fit, t_pets = time_to(fit, target), time_to(pets, target)
    n_fit, n_pets = time_to(fit, target, "iterations"), time_to(pets, target, "iterations")
    near = {}
    for tol in TOLERANCES:  # "within x% of the target", as the paper's "within 16% of PETS"
        level = target - tol * abs(target)
        a, b = time_to(fit, level), time_to(pets, level)
        near[f"{tol:g}"] = {
            "return": level,
            "fit_seconds": a,
            "pets_seconds": b,
            "fit_over_pets": (a / b) if a and b else None,
            "fit_iterations": time_to(fit, level, "iterations"),
            "pets_iterations": time_to(pets, level, "iterations"),
        }
    machines = {r: machine(r) for r in (*fit_runs, *pets_runs)}
    per_iteration = {
        name: [machines[r]["median_iteration_seconds"] for r in group if machines[r]["median_iteration_seconds"]]
        for name, group in (("fit", fit_runs), ("pets", pets_runs))
    }
    fit_it = float(np.mean(per_iteration["fit"])) if per_iteration["fit"] else None
    pets_it = float(np.mean(per_iteration["pets"])) if per_iteration["pets"] else None
    return {
        "fit": {k: np.asarray(v).tolist() for k, v in fit.items()},
        "pets": {k: np.asarray(v).tolist() for k, v in pets.items()},
        "fit_runs": [os.path.relpath(r) for r in fit_runs],
        "pets_runs": [os.path.relpath(r) for r in pets_runs],
        "evaluation_seconds": "included" if with_evaluation else "excluded (estimated, see the docstring)",
        "evaluation_episodes": episodes,
        "target_return": target,
        "fit_seconds_to_target": t_fit,
        "pets_seconds_to_target": t_pets,
        "fit_over_pets_time_to_target": (t_fit / t_pets) if t_fit and t_pets else None,
        "fit_iterations_to_target": n_fit,
        "pets_iterations_to_target": n_pets,
        "iteration_ratio_needed": iteration_ratio_needed(n_fit, n_pets),
        "fit_total_seconds": float(fit["seconds"][-1]),
        "pets_total_seconds": float(pets["seconds"][-1]),
        "within": near,
        "fit_iteration_seconds": fit_it,
        "pets_iteration_seconds": pets_it,
        "pets_over_fit_iteration": (pets_it / fit_it) if fit_it and pets_it else None,
        "machine": {os.path.relpath(r): m for r, m in machines.items()},
        "same_cpu": same_cpu([m["cpu"] for m in machines.values()]),
    }


def same_cpu(cpus: list[str | None]) -> bool | None:
    """Whether every run had the same recorded CPU (None: some run did not record it)."""
    if any(c is None for c in cpus):
        return None
    return len(set(cpus)) == 1


# a study cell (``fitjax.study``), or a FIT variant's (``pusher-fit-mlp-s0-supervisor-rollouts-5``)
CELL_NAME = re.compile(r"^(?P<task>[a-z]+)-(?:fit-(?P<learner>[a-z]+)|pets)-s(?P<seed>\d+)(?:-(?P<variant>[\w.-]+))?$")


def _finished(folder: str) -> bool:
    path = os.path.join(folder, "summary.json")
    if not os.path.exists(path):
        return False
    with open(path) as f:
        return bool(json.load(f).get("finished"))


def _cells(folder: str) -> dict:
    """The finished cells of a folder by (task, learner or None for PETS, seed, variant or "")."""
    cells = {}
    for name in sorted(os.listdir(folder)):
        m = CELL_NAME.match(name)
        if m and _finished(os.path.join(folder, name)):
            cells[(m["task"], m["learner"], int(m["seed"]), m["variant"] or "")] = os.path.join(folder, name)
    return cells


def pairs(results_dir: str, with_evaluation: bool = False, pets_dir: str | None = None) -> list[dict]:
    """Every finished FIT cell of a Table 1 results folder (``fitjax.study``) against the PETS
    cell of the same task and seed (same goals): :func:`compare` of each pair. With
    ``pets_dir``, the PETS cells are that folder's (a FIT variant's cells against the main
    study's PETS)."""
    cells = _cells(results_dir)
    pets_cells = _cells(pets_dir) if pets_dir else cells
    out = []
    order = lambda kv: (kv[0][0], kv[0][1] or "", *kv[0][2:])  # noqa: E731
    for (task, learner, seed, variant), fit in sorted(cells.items(), key=order):
        pets = pets_cells.get((task, None, seed, ""))
        if learner is None or pets is None:
            continue
        r = compare([fit], [pets], with_evaluation)
        out.append(
            {
                "task": task,
                "learner": learner + (f" ({variant})" if variant else ""),
                "seed": seed,
                "fit_iteration_seconds": r["fit_iteration_seconds"],
                "pets_iteration_seconds": r["pets_iteration_seconds"],
                "pets_over_fit_iteration": r["pets_over_fit_iteration"],
                "fit_total_seconds": r["fit_total_seconds"],
                "pets_total_seconds": r["pets_total_seconds"],
                "fit_final_return": r["fit"]["return"][-1],
                "pets_final_return": r["pets"]["return"][-1],
                "target_return": r["target_return"],
                "fit_seconds_to_target": r["fit_seconds_to_target"],
                "pets_seconds_to_target": r["pets_seconds_to_target"],
                "fit_over_pets_time_to_target": r["fit_over_pets_time_to_target"],
                "meets_time_goal": meets_time_goal(r["fit_seconds_to_target"], r["pets_seconds_to_target"]),
                "fit_iterations_to_target": r["fit_iterations_to_target"],
                "pets_iterations_to_target": r["pets_iterations_to_target"],
                "iteration_ratio_needed": r["iteration_ratio_needed"],
                "pets_evaluated_every": evaluated_every(r["pets"]["iterations"]),
                "within": {
                    tol: {
                        k: w[k]
                        for k in ("fit_seconds", "pets_seconds", "fit_over_pets", "fit_iterations", "pets_iterations")
                    }
                    for tol, w in r["within"].items()
                },
                "load_average_median": {
                    "fit": r["machine"][os.path.relpath(fit)]["load_average_median"],
                    "pets": r["machine"][os.path.relpath(pets)]["load_average_median"],
                },
                "same_cpu": r["same_cpu"],
                "evaluation_episodes": r["evaluation_episodes"],
            }
        )
    return out


def evaluated_every(iterations: list) -> int | None:
    """The spacing of a run's evaluations (the first gap; None with fewer than two)."""
    return int(iterations[1] - iterations[0]) if len(iterations) > 1 else None


def meets_time_goal(fit_seconds: float | None, pets_seconds: float | None, share: float = 1 / 3) -> bool:
    """The time goal: FIT reaches the target in at most ``share`` of PETS's time (or PETS never does)."""
    if fit_seconds is None:
        return False
    return pets_seconds is None or fit_seconds <= share * pets_seconds


def _time_ratio(fit_seconds: float | None, pets_seconds: float | None) -> str:
    if fit_seconds is None:
        return "FIT never"
    if pets_seconds is None:
        return "PETS never (FIT wins)"
    return f"{fit_seconds / pets_seconds:.2f}"


def _iterations(p: dict) -> str:
    fit, pets = p.get("fit_iterations_to_target"), p.get("pets_iterations_to_target")
    every = f" (every {p['pets_evaluated_every']})" if p.get("pets_evaluated_every") else ""
    show = lambda n: "never" if n is None else f"{n:.0f}"  # noqa: E731
    return f"{show(fit)} / {show(pets)}{every}"


def pairs_markdown(rows: list[dict], results_dir: str, pets_dir: str | None = None) -> str:
    """The pairs as a markdown table: iteration cost, training time and time to target."""
    goals = "/".join(str(n) for n in sorted({p.get("evaluation_episodes", 3) for p in rows})) or "3"
    lines = [
        f"# FIT vs PETS in wall-clock, every Table 1 pair of `{results_dir}`"
        + (f" (PETS cells: `{pets_dir}`)" if pets_dir else ""),
        "",
        "One row per finished FIT cell and the PETS cell of the same task and seed (same goals; "
        f"the learner scored on PETS's {goals} evaluation episodes, the first of its own). "
        "Seconds are each run's own `metrics.jsonl` with the periodic MPC evaluations taken out "
        "(`benchmarks/wallclock.py`); the cells ran one core each, beside whatever the other core "
        "ran, so the two runs of a pair did not always run side by side: read the ratios as "
        "indicative. Target: the higher of the two final returns; time to target FIT / PETS is the "
        "headline measure (the time goal: ≤ 0.33), also for within 5% and 16% of the target. Iterations to "
        "target: the first evaluated iteration at or above it (PETS is evaluated every k-th "
        "iteration, so its count is an upper bound at that resolution); time = iterations × cost per "
        "iteration, so the time goal needs a PETS / FIT iteration cost of at least 3 × FIT's iterations / "
        "PETS's (the last column, against the measured one).",
        "",
        "| task | learner | seed | iteration s: FIT / PETS | PETS / FIT iteration | training min: FIT / PETS "
        "| final: learner / PETS | time to target FIT / PETS | within 5% | within 16% "
        "| iterations to target: FIT / PETS (every k) | PETS / FIT iteration the time goal needs |",
        "|---|---|---:|---|---:|---|---|---:|---:|---:|---|---:|",
    ]
    for p in rows:
        within = {k: _time_ratio(w["fit_seconds"], w["pets_seconds"]) for k, w in p["within"].items()}
        lines.append(
            f"| {p['task']} | {p['learner']} | {p['seed']} | {p['fit_iteration_seconds']:.1f} / "
            f"{p['pets_iteration_seconds']:.1f} | {p['pets_over_fit_iteration']:.2f}× | "
            f"{p['fit_total_seconds'] / 60:.1f} / {p['pets_total_seconds'] / 60:.1f} | "
            f"{p['fit_final_return']:.1f} / {p['pets_final_return']:.1f} | "
            f"{_time_ratio(p['fit_seconds_to_target'], p['pets_seconds_to_target'])} | {within.get('0.05', '—')} | "
            f"{within.get('0.16', '—')} | {_iterations(p)} | "
            + (f"{p['iteration_ratio_needed']:.1f}× |" if p.get("iteration_ratio_needed") else "— |")
        )
    if not rows:
        lines.append("No finished FIT / PETS pair yet.")
    ratios = [p["pets_over_fit_iteration"] for p in rows if p["pets_over_fit_iteration"]]
    if ratios:
        met = sum(p["meets_time_goal"] for p in rows)
        lines += [
            "",
            f"PETS / FIT iteration over {len(ratios)} pairs: mean {np.mean(ratios):.2f}×, min "
            f"{min(ratios):.2f}×. Time to target within a third of PETS's: {met} of {len(rows)} pairs.",
        ]
    differ = [p for p in rows if p.get("same_cpu") is False]
    unknown = [p for p in rows if p.get("same_cpu") is None]
    if differ:
        lines += ["", f"**{len(differ)} pair(s) ran on different CPUs** (`versions.json`): their times do not compare."]
    if unknown:
        lines += [
            "",
            f"{len(unknown)} pair(s) ran before the CPU was recorded: whether both ran on one CPU is unknown.",
        ]
    return "\n".join(lines) + "\n"


def plot(result: dict, path: str, title: str, x: str = "seconds") -> None:
    """Return against training wall-clock (``x="seconds"``) or against iterations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, label, style in (("fit", "FIT learner", "-"), ("pets", "PETS", ":")):
        c = result[name]
        s, r, sd = (np.asarray(c[k]) / (60 if k == "seconds" else 1) for k in (x, "return", "return_std"))
        ax.plot(s, r, style, marker=".", label=f"{label} ({c['runs']} run{'s' * (c['runs'] > 1)})")
        if c["runs"] > 1:
            ax.fill_between(s, r - sd, r + sd, alpha=0.2)
    ax.axhline(result["target_return"], color="gray", lw=0.8, ls="--", label=f"target {result['target_return']:.1f}")
    everything = np.concatenate([result["fit"]["return"], result["pets"]["return"]])
    lo = np.percentile(everything, 5)
    ax.set_ylim(min(lo, result["target_return"]) - 10, max(everything.max(), result["target_return"]) + 5)
    counted = "evaluation included" if result.get("evaluation_seconds") == "included" else "MPC evaluation excluded"
    ax.set_xlabel(f"training wall-clock (minutes, this machine; {counted})" if x == "seconds" else "iteration")
    ax.set_ylabel("return (fixed evaluation episodes)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--fit", nargs="+", help="FIT run folders")
    p.add_argument("--pets", nargs="+", help="PETS run folders")
    p.add_argument(
        "--pairs", metavar="TABLE1_DIR", help="every FIT / PETS pair of a Table 1 results folder (pairs.md, .json)"
    )
    p.add_argument(
        "--two-stage",
        metavar="DIR",
        help="every distillation cell (<task>-fit-<learner>-s<seed>-distil) of a folder against FIT and PETS "
        "(two_stage.md, .json)",
    )
    p.add_argument(
        "--pets-from",
        metavar="DIR",
        help="with --pairs or --two-stage: take the PETS cells from this folder (a FIT variant's pairs)",
    )
    p.add_argument("--out", default=os.path.join("benchmarks", "results", "wallclock"))
    p.add_argument("--title", default="FIT learner vs PETS: return against training wall-clock")
    p.add_argument("--with-evaluation", action="store_true", help="count the periodic MPC evaluations too")
    p.add_argument(
        "--x", choices=("seconds", "iterations"), default="seconds", help="the figure's axis (default: seconds)"
    )
    return p


def parse_args(argv=None) -> argparse.Namespace:
    p = build_parser()
    args = p.parse_args(argv)
    if args.pairs and args.two_stage:
        p.error("give one of --pairs and --two-stage")
    if args.pairs or args.two_stage:
        if args.fit or args.pets:
            p.error("--pairs and --two-stage take no --fit / --pets")
    elif not (args.fit and args.pets):
        p.error("give --fit and --pets run folders, --pairs TABLE1_DIR or --two-stage DIR")
    if args.pets_from and not (args.pairs or args.two_stage):
        p.error("--pets-from goes with --pairs or --two-stage")
    return args


def write_pairs(args, rows: list[dict]) -> None:
    """``pairs.json`` and ``pairs.md`` into ``--out``; the markdown printed."""
    with open(os.path.join(args.out, "pairs.json"), "w") as f:
        json.dump(rows, f, indent=2)
    text = pairs_markdown(rows, os.path.relpath(args.pairs), args.pets_from and os.path.relpath(args.pets_from))
    with open(os.path.join(args.out, "pairs.md"), "w") as f:
        f.write(text)
    print(text)


def _or_none(value, text: str) -> str:
    return text.format(value) if value is not None else ""


def write_comparison(args, result: dict) -> None:
    """``wallclock.json`` and ``wallclock.png`` into ``--out``; the numbers printed."""
    with open(os.path.join(args.out, "wallclock.json"), "w") as f:
        json.dump(result, f, indent=2)
    plot(result, os.path.join(args.out, "wallclock.png"), args.title, args.x)
    if result["pets_over_fit_iteration"] is not None:
        print(
            f"median training iteration: FIT {result['fit_iteration_seconds']:.1f} s, PETS "
            f"{result['pets_iteration_seconds']:.1f} s (PETS / FIT = {result['pets_over_fit_iteration']:.2f})"
        )
    print(
        f"target {result['target_return']:.1f}: FIT {result['fit_seconds_to_target']} s, PETS "
        f"{result['pets_seconds_to_target']} s"
        + _or_none(result["fit_over_pets_time_to_target"], ", FIT / PETS = {:.2f}")
    )
    print(
        f"iterations to target: FIT {result['fit_iterations_to_target']}, PETS {result['pets_iterations_to_target']}"
        + _or_none(result["iteration_ratio_needed"], " (the time goal needs PETS / FIT iteration >= {:.1f})")
    )
    for tol, w in result["within"].items():
        print(
            f"within {float(tol):.0%} ({w['return']:.1f}): FIT {w['fit_seconds']} s, PETS {w['pets_seconds']} s"
            + _or_none(w["fit_over_pets"], ", FIT / PETS = {:.2f}")
        )


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        for folder in (args.pairs, args.two_stage, args.pets_from):
            if folder and not os.path.isdir(folder):
                raise FileNotFoundError(f"{folder!r} is not a folder")
        if args.two_stage:
            result = two_stage_pairs(args.two_stage, args.pets_from, args.with_evaluation)
        elif args.pairs:
            result = pairs(args.pairs, args.with_evaluation, args.pets_from)
        else:
            result = compare(args.fit, args.pets, args.with_evaluation)
    except (ValueError, FileNotFoundError) as err:
        print(f"wallclock: error: {err}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    if args.two_stage:
        with open(os.path.join(args.out, "two_stage.json"), "w") as f:
            json.dump(result, f, indent=2)
        text = two_stage_markdown(result, os.path.relpath(args.two_stage))
        with open(os.path.join(args.out, "two_stage.md"), "w") as f:
            f.write(text)
        print(text)
    elif args.pairs:
        write_pairs(args, result)
    else:
        write_comparison(args, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
