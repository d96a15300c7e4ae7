"""The control-suite study's table and curves: FIT (linear and MLP learners, each with its
supervisor) and PETS on tasks nobody here wrote (MuJoCo Playground's DM Control Suite), with the
model-free policy a user would train instead (brax's SAC, ``benchmarks/sac_baseline.py``) beside
them at equal environment steps and at equal wall-clock.

The rules are fixed before any cell is read, as Table 1's (:mod:`fitjax.analysis.table1`):

* **The final measure** is each cell's evaluation after its last iteration on the first ``G`` of
  the run's fixed evaluation episodes (``G`` the fewest any cell of the row was scored on):
  learner, supervisor and PETS of one seed start from the same initial states.
* **A column** is the mean over seeds of each seed's mean, the sample std of the seed means and
  the 95% bootstrap interval of the mean.
* **The claims**, paired per seed and episode: *within 16% of PETS*: learner / PETS > 0.84 (the
  control suite's returns are positive); *the learner beats its supervisor*: learner -
  supervisor > 0; *the MLP beats the linear learner*: MLP - linear > 0. Three-way verdicts by
  :func:`~fitjax.analysis.statistics.claim_verdict`; on fewer than ``table1.MIN_SEEDS`` seeds a
  claim is inconclusive whatever its interval.
* **Environment steps** are the control steps of the transitions a cell collected (the random
  start rollouts and one episode per iteration: the model's transitions times the action
  repeat); evaluation episodes count for no method.
* **Wall-clock** is training time: a cell's compilation before its first iteration
  (``compile.json``'s ``ready``) plus its iterations with the MPC evaluations taken out
  (:func:`fitjax.runs.training_seconds`; they are measurement, and FIT's and PETS's cost minutes);
  SAC's seconds run from its start, compilation and brax's cheap policy evaluations included.
* **SAC at equal steps** is its last evaluation at or before a cell's environment steps; **at
  equal wall-clock**, its last evaluation at or before the cell's training seconds.
  SAC's evaluation (brax's evaluator: deterministic actions, random initial states) is not
  FIT's (fixed initial states); both are mean episode returns of the same task, episode length
  and action repeat.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from fitjax.analysis import statistics as st
from fitjax.analysis import table1
from fitjax.runs import training_seconds

WITHIN = 1.0 - table1.WITHIN  # positive returns: the learner reaches at least 84% of PETS
FIT_KINDS = ("linear", "mlp")
SAC_DIR = "sac"


def environment_steps(cell: dict, action_repeat: int) -> list[tuple[int, int]]:
    """``(iteration, control steps collected by then)`` for each metrics row that says."""
    return [
        (r["iteration"], int(r["model_size"]) * action_repeat)
        for r in cell["metrics"]
        if r.get("model_size") is not None
    ]


def elapsed_seconds(cell: dict) -> dict[int, float]:
    """Seconds of training (module docstring) at the end of each iteration."""
    rows = sorted(cell["metrics"], key=lambda r: r["iteration"])
    total = float((cell.get("compile") or {}).get("ready", 0.0))
    out = {}
    for r, seconds in zip(rows, training_seconds(rows)):
        total += float(seconds)
        out[r["iteration"]] = total
    return out


def load_sac(out_dir: str) -> list[dict]:
    """The SAC records (``benchmarks/sac_baseline.py``'s JSON) under ``out_dir/sac``."""
    folder = os.path.join(out_dir, SAC_DIR)
    records = []
    for name in sorted(os.listdir(folder)) if os.path.isdir(folder) else []:
        if name.endswith(".json"):
            with open(os.path.join(folder, name)) as f:
                record = json.load(f)
            if record.get("curve"):
                records.append(record)
    return records


def sac_task(record: dict) -> str:
    """The fitjax task name of a SAC record."""
    return record.get("env") or f"playground:{record['task']}"


def sac_at(record: dict, key: str, limit: float) -> float | None:
    """SAC's return at its last evaluation with ``key`` (``control_steps`` or ``seconds``) at or
    before ``limit``; None if it had not evaluated by then."""
    before = [row for row in record["curve"] if row[key] <= limit]
    return float(before[-1]["return"]) if before else None


def suite_rows(cells: list[dict], facts: dict, sac: list[dict] | None = None) -> list[dict]:
    """One row per (version, task) of finished cells: every column, the claims, and the
    environment steps and wall-clock of each side with SAC at the same steps and seconds."""
    finished = [c for c in cells if c["summary"].get("finished")]
    rows = []
    for version in sorted({c["version"] for c in finished}):
        group = [c for c in finished if c["version"] == version]
        for task in sorted({table1.cell_task(c) for c in group}):
            here = [c for c in group if table1.cell_task(c) == task]
            pets_cells = [c for c in here if c["config"]["algo"] == "pets"]
            sides = {"pets": table1.final_returns_by_seed(pets_cells, "pets")}
            for kind in FIT_KINDS:
                fit = [c for c in here if table1.cell_learner(c) == kind]
                sides[f"{kind}_learner"] = table1.final_returns_by_seed(fit, "learner")
                sides[f"{kind}_supervisor"] = table1.final_returns_by_seed(fit, "supervisor")
            counts = [len(r) for side in sides.values() for r in side.values()]
            goals = min(counts) if counts else 0
            repeat = int(facts.get(task, {}).get("action_repeat", 1))
            row = {
                "version": version,
                "task": task,
                "section": (here[0]["config"]["preset"], here[0]["config"]["iterations"], here[0]["algorithm"]),
                "commits": sorted({c["commit"][:8] for c in here}),
                "goals": goals,
                "returns": {},
                "claims": {},
                "budget": _budgets(here, repeat),
            }
            for who, side in sides.items():
                seeds = sorted(side)
                matrix = table1.returns_matrix(side, seeds, goals)
                row["returns"][who] = table1.describe(matrix, seeds) if seeds and goals else None
            if goals:
                row["claims"] = _claims(sides, goals)
            row["sac"] = _sac_beside(row["budget"], [r for r in sac or [] if sac_task(r) == task])
            rows.append(row)
    return rows


def _claims(sides: dict[str, dict[int, list[float]]], goals: int) -> dict:
    out = {}

    def paired(a: str, b: str):
        seeds = sorted(set(sides[a]) & set(sides[b]))
        if not seeds:
            return None, seeds
        return (table1.returns_matrix(sides[a], seeds, goals), table1.returns_matrix(sides[b], seeds, goals)), seeds

    for kind in FIT_KINDS:
        pair, seeds = paired(f"{kind}_learner", "pets")
        if pair and pair[1].mean() > 0:  # the ratio reads "at least 84% of PETS" for positive returns
            out[f"{kind}_within"] = table1.paired_claim(st.paired_ratio(*pair), WITHIN, True, seeds, goals)
        pair, seeds = paired(f"{kind}_learner", f"{kind}_supervisor")
        if pair:
            diff = st.paired_difference(*pair)
            out[f"{kind}_beats_supervisor"] = table1.paired_claim(diff, 0.0, True, seeds, goals)
    pair, seeds = paired("mlp_learner", "linear_learner")
    if pair:
        out["mlp_beats_linear"] = table1.paired_claim(st.paired_difference(*pair), 0.0, True, seeds, goals)
    return out


def _budgets(cells: list[dict], repeat: int) -> dict:
    """Per side (``linear``, ``mlp``, ``pets``): mean control steps and training seconds at the end."""
    out = {}
    for side in (*FIT_KINDS, "pets"):
        group = [c for c in cells if (table1.cell_learner(c) or "pets") == side]
        steps = [environment_steps(c, repeat) for c in group]
        steps = [s[-1][1] for s in steps if s]
        if steps:
            seconds = [max(elapsed_seconds(c).values()) for c in group]
            out[side] = {"control_steps": float(np.mean(steps)), "seconds": float(np.mean(seconds))}
    return out


def _sac_beside(budget: dict, records: list[dict]) -> dict:
    """SAC's mean return over its seeds at each side's steps and seconds, and at its own end."""
    if not records:
        return {}
    out = {
        "seeds": sorted(r["seed"] for r in records),
        "final": {
            "return": float(np.mean([r["curve"][-1]["return"] for r in records])),
            "control_steps": float(np.mean([r["curve"][-1]["control_steps"] for r in records])),
            "seconds": float(np.mean([r["curve"][-1]["seconds"] for r in records])),
            "stopped": [r["seed"] for r in records if not r.get("finished", True)],
        },
    }
    for side, b in budget.items():
        at = {}
        for key, limit in (("control_steps", b["control_steps"]), ("seconds", b["seconds"])):
            values = [sac_at(r, key, limit) for r in records]
            at[key] = float(np.mean(values)) if all(v is not None for v in values) else None
        out[side] = at
    return out


# ------------------------------------------------------------------------ rendering
COLUMNS = (
    ("linear_learner", "FIT linear: learner"),
    ("linear_supervisor", "its supervisor"),
    ("mlp_learner", "FIT MLP: learner"),
    ("mlp_supervisor", "its supervisor"),
    ("pets", "PETS"),
)
SIDES = {"linear": "FIT linear learner", "mlp": "FIT MLP learner", "pets": "PETS"}


def _steps(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x / 1000:.0f}k" if x >= 10_000 else f"{x:.0f}"


def render_table(rows: list[dict], facts: dict, baselines: dict | None = None) -> str:
    """``suite.md``: the final returns, the claims and the side-by-side with SAC."""
    baselines = baselines or {}
    fmt = table1.format_number
    lines = [
        "# FIT and PETS on the control suite: final returns after the last iteration",
        "",
        "Each cell's evaluation after its last iteration (the final measure) on the first *G* of the run's fixed "
        "evaluation episodes, learner, supervisor and PETS of one seed from the same initial states. A column: "
        "mean over seeds ± sample std of the seed means [95% bootstrap interval of the mean]. Claims are paired "
        "per seed and episode and get one of three verdicts by rules fixed before the runs were read "
        "(`fitjax.analysis.suite`); on fewer than "
        f"{table1.MIN_SEEDS} seeds every verdict is *inconclusive*. Returns are the control suite's "
        "(summed over an episode's control steps; at most the episode length).",
        "",
    ]
    tasks = sorted({r["task"] for r in rows} | set(facts))
    described = [
        f"{t}: {facts[t]['episode_length']} control steps, action repeat {facts[t]['action_repeat']} "
        f"({facts[t]['horizon']} decisions)" + (f", zero action {baselines[t]:.1f}" if t in baselines else "")
        for t in tasks
        if t in facts
    ]
    if described:
        lines += ["Tasks: " + "; ".join(described) + ".", ""]
    for section in sorted(dict.fromkeys(r["section"] for r in rows)):
        here = [r for r in rows if r["section"] == section]
        commits = sorted({c for r in here for c in r["commits"]})
        lines += [
            f"## Preset `{section[0]}`, {section[1]} iterations, algorithm version {section[2]} "
            f"(commits {', '.join(commits)})",
            "",
            "| task | config | seeds × episodes | " + " | ".join(title for _, title in COLUMNS) + " |",
            "|---|---|---|" + "---:|" * len(COLUMNS),
        ]
        for r in here:
            seeds = max((d["seeds"] for d in r["returns"].values() if d), default=0)
            cols = " | ".join(table1.format_column(r["returns"][who]) for who, _ in COLUMNS)
            lines.append(f"| {r['task']} | {r['version']} | {seeds} × {r['goals']} | {cols} |")
        lines += [
            "",
            "### Claims",
            "",
            f"| task | linear learner / PETS > {WITHIN:.2f} | MLP learner / PETS > {WITHIN:.2f} | "
            "linear learner − supervisor > 0 | MLP learner − supervisor > 0 | MLP − linear learner > 0 |",
            "|---|---|---|---|---|---|",
        ]
        keys = ("linear_within", "mlp_within", "linear_beats_supervisor", "mlp_beats_supervisor", "mlp_beats_linear")
        for r in here:
            digits = (2, 2, 1, 1, 1)
            cells = " | ".join(table1.format_claim(r["claims"].get(k), None, d) for k, d in zip(keys, digits))
            lines.append(f"| {r['task']} | {cells} |")
        lines += [
            "",
            "### Beside SAC (brax), the policy a user would train instead",
            "",
            "Each side's control steps and training wall-clock at its last iteration (means over seeds), and SAC's "
            "mean return over its seeds at its last evaluation within the same steps and within the same seconds "
            "(— : SAC had not evaluated by then); SAC's own last evaluation in the last column.",
            "",
            "| task | side | final return | control steps | seconds | SAC at equal steps | SAC at equal seconds | "
            "SAC at its end (steps, s) |",
            "|---|---|---:|---:|---:|---:|---:|---:|",
        ]
        for r in here:
            sac = r["sac"]
            for side, b in r["budget"].items():
                who = "pets" if side == "pets" else f"{side}_learner"
                final = (r["returns"].get(who) or {}).get("mean")
                at = sac.get(side, {})
                end = sac.get("final")
                end_text = "no run"
                if end:
                    end_text = f"{fmt(end['return'])} ({_steps(end['control_steps'])}, {end['seconds']:.0f})"
                    if end["stopped"]:
                        end_text += f", seed(s) {','.join(map(str, end['stopped']))} stopped early"
                lines.append(
                    f"| {r['task']} | {SIDES[side]} | {fmt(final)} | {_steps(b['control_steps'])} | "
                    f"{b['seconds']:.0f} | {fmt(at.get('control_steps'))} | {fmt(at.get('seconds'))} | {end_text} |"
                )
        plain = [line for r in here for line in who_wins(r)]
        if plain:
            lines += ["", "Which wins (means over seeds, beside each other; not a paired test):", ""] + plain
        lines.append("")
    if not rows:
        lines.append("No cell has finished yet.")
    return "\n".join(lines) + "\n"


def who_wins(row: dict) -> list[str]:
    """One line per comparison of a row: the sides ranked at equal environment steps (FIT and PETS
    collect the same steps per iteration; SAC at those steps), and each side against SAC at its
    own wall-clock."""
    finals = {}
    for side in row["budget"]:
        d = row["returns"].get("pets" if side == "pets" else f"{side}_learner")
        if d:
            finals[SIDES[side]] = d["mean"]
    if not finals:
        return []
    sac = row["sac"]
    fewest = min(row["budget"], key=lambda side: row["budget"][side]["control_steps"])
    steps = row["budget"][fewest]["control_steps"]
    ranked = dict(finals)
    if sac and sac.get(fewest, {}).get("control_steps") is not None:
        ranked["SAC"] = sac[fewest]["control_steps"]  # by the fewest steps any side used
    order = " > ".join(f"{name} ({value:.1f})" for name, value in sorted(ranked.items(), key=lambda kv: -kv[1]))
    lines = [f"- {row['task']}, at {_steps(steps)} control steps: {order}."]
    for side, b in row["budget"].items():
        name, mine = SIDES[side], finals.get(SIDES[side])
        theirs = sac.get(side, {}).get("seconds") if sac else None
        if mine is None or theirs is None:
            continue
        verdict = "beats" if mine > theirs else "does not beat"
        lines.append(f"- {row['task']}, in {b['seconds']:.0f} s: {name} ({mine:.1f}) {verdict} SAC ({theirs:.1f}).")
    return lines


def _mean_curve(points: list[dict[float, float]]):
    """Mean and 95% bootstrap band over runs at the x values every run has."""
    common = sorted(set.intersection(*(set(p) for p in points))) if points else []
    if not common:
        return None
    vals = np.asarray([[p[x] for x in common] for p in points], np.float64)
    bands = [st.mean_interval(vals[:, j], reps=2000) for j in range(vals.shape[1])]
    return np.asarray(common), vals.mean(0), np.array([b.low for b in bands]), np.array([b.high for b in bands])


def cell_curve(cell: dict, who: str, action_repeat: int, axis: str) -> dict[float, float]:
    """``who``'s evaluated return of one cell against control steps (``axis="steps"``) or
    training seconds (``axis="seconds"``)."""
    if axis == "steps":
        at = dict(environment_steps(cell, action_repeat))
    else:
        at = elapsed_seconds(cell)
    return {at[r["iteration"]]: r[f"{who}_return"] for r in cell["metrics"] if r.get(f"{who}_return") is not None}


def render_figure(cells: list[dict], facts: dict, sac: list[dict], path: str, baselines: dict | None = None) -> str:
    """Learning curves per task: returns against control steps (top) and wall-clock (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    baselines = baselines or {}
    finished = [c for c in cells if c["summary"].get("finished")]
    tasks = sorted({table1.cell_task(c) for c in finished})
    fig, axes = plt.subplots(2, max(len(tasks), 1), figsize=(5.2 * max(len(tasks), 1), 8), squeeze=False)
    styles = (
        ("linear", "learner", "FIT linear: learner", "C0", "-"),
        ("linear", "supervisor", "FIT linear: supervisor", "C1", "-"),
        ("mlp", "learner", "FIT MLP: learner", "C0", "--"),
        ("mlp", "supervisor", "FIT MLP: supervisor", "C1", "--"),
        (None, "pets", "PETS", "C2", "-"),
    )
    for j, task in enumerate(tasks):
        repeat = int(facts.get(task, {}).get("action_repeat", 1))
        for i, axis in enumerate(("steps", "seconds")):
            ax = axes[i][j]
            for kind, who, label, color, ls in styles:
                group = [c for c in finished if table1.cell_task(c) == task and table1.cell_learner(c) == kind]
                curves = [cell_curve(c, who, repeat, axis) for c in group]
                if axis == "seconds":  # each seed's seconds are its own: drawn alone
                    for k, points in enumerate(p for p in curves if p):
                        xs = sorted(points)
                        name = f"{label}, each seed ({len(group)})" if k == 0 else None
                        ax.plot(xs, [points[x] for x in xs], color=color, ls=ls, lw=1, alpha=0.7, label=name)
                    continue
                curve = _mean_curve(curves) if group else None
                if curve is None:
                    continue
                x, mean, lo, hi = curve
                ax.plot(x, mean, color=color, ls=ls, label=f"{label} ({len(group)})")
                ax.fill_between(x, lo, hi, color=color, alpha=0.15)
            runs = [r for r in sac if sac_task(r) == task]
            if runs:
                key = "control_steps" if axis == "steps" else "seconds"
                if axis == "steps":  # a log axis: SAC's evaluation before any step is left out
                    points = [{row[key]: row["return"] for row in r["curve"] if row[key] > 0} for r in runs]
                    curve = _mean_curve(points)
                else:  # seconds differ between seeds: each seed drawn alone
                    curve = None
                    for k, r in enumerate(runs):
                        xs = [row[key] for row in r["curve"]]
                        label = f"SAC, each seed ({len(runs)})" if k == 0 else None
                        ax.plot(xs, [row["return"] for row in r["curve"]], color="C3", alpha=0.6, lw=1, label=label)
                if curve is not None:
                    x, mean, lo, hi = curve
                    ax.plot(x, mean, color="C3", label=f"SAC ({len(runs)})")
                    ax.fill_between(x, lo, hi, color="C3", alpha=0.15)
            if task in baselines:
                ax.axhline(baselines[task], color="gray", ls=":", lw=1, label="zero action")
            ax.set_xscale("log" if axis == "steps" and runs else "linear")
            ax.set_xlabel("control steps collected" if axis == "steps" else "training wall-clock (s)")
            ax.set_ylabel("return (mean over seeds, 95% band)" if axis == "steps" else "return (each seed)")
            ax.set_title(task)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    if not tasks:
        axes[0][0].text(0.5, 0.5, "no finished cell yet", ha="center", transform=axes[0][0].transAxes)
    fig.suptitle("FIT, PETS and SAC on the control suite")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
