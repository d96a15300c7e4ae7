"""Table 1 from the study's cells: final returns with their spread and intervals, the paper's
claims as three-way verdicts on paired comparisons, a PETS-normalised aggregate and the regret's
growth verdicts.

The rules are fixed before any cell is read (:mod:`fitjax.analysis.statistics`,
``docs/evaluation.md``):

* **The final measure** is each cell's evaluation after its last iteration, on the first ``G``
  goals of the run's evaluation episodes, ``G`` the fewest that any cell of the row was scored
  on: learner, supervisor and PETS of one seed on the same goals.
* **A column** is the mean over seeds of each seed's mean over its ``G`` goals, the sample std of
  those seed means, the 95% bootstrap interval of the mean (seeds resampled, a seed's goals kept
  together) and the IQM of all seed x goal returns.
* **The claims**, each paired per seed and goal over the seeds both sides have:
  *within 16%*: learner / PETS < 1.16 (negative returns: the learner at most 16% worse);
  *the learner beats its supervisor*: learner - supervisor > 0;
  *the MLP beats the linear learner* (per task): MLP - linear > 0.
  Each holds, does not hold or is inconclusive by :func:`~fitjax.analysis.statistics.claim_verdict`;
  on fewer than ``MIN_SEEDS`` seeds it is inconclusive whatever its interval (a percentile
  bootstrap of 3 seeds has 10 distinct resamples and covers far less than 95%).
* **The aggregate** is the PETS-normalised score ``(R - R_zero) / (R_PETS - R_zero)`` of a
  learner per seed (1: PETS, 0: doing nothing), its mean and IQM over tasks x seeds with a bootstrap
  stratified by task.
* **Regret growth** is :func:`~fitjax.analysis.statistics.growth_verdict` of each (task, learner)'s
  seeds together, and of each seed alone.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from fitjax.analysis import statistics as st

PAPER_TABLE1 = {  # (learner, supervisor, PETS) final training returns after 100 iterations
    ("reacher", "linear"): (-34.70, -45.20, -44.08),
    ("reacher", "mlp"): (-31.67, -49.21, -44.08),
    ("pusher", "linear"): (-77.33, -98.63, -59.41),
    ("pusher", "mlp"): (-70.48, -61.72, -59.41),
}
WITHIN = 0.16  # the paper's claim: FIT's learner within 16% of PETS
WHO = ("learner", "supervisor", "pets")
MIN_SEEDS = 5  # the fewest seeds a claim's verdict rests on


def final_episode_returns(cell: dict, who: str) -> list[float] | None:
    """``who``'s per-episode returns of the evaluation after the cell's last iteration."""
    last = cell["summary"].get("iterations")
    rows = [r for r in cell["metrics"] if r.get("iteration") == last and r.get(f"{who}_episode_returns")]
    if not rows:
        return None
    returns = rows[-1][f"{who}_episode_returns"]
    if any(x is None or not math.isfinite(x) for x in returns):
        return None
    return [float(x) for x in returns]


def cell_task(cell: dict) -> str:
    """A cell's task name."""
    return cell["config"]["env"]


def cell_learner(cell: dict) -> str | None:
    """A FIT cell's learner kind; None for PETS."""
    return cell["config"]["learner"]["kind"] if cell["config"]["algo"] == "fit" else None


def final_returns_by_seed(cells: list[dict], who: str) -> dict[int, list[float]]:
    out = {}
    for c in cells:
        returns = final_episode_returns(c, who)
        if returns is not None:
            out[c["seed"]] = returns
    return out


def returns_matrix(by_seed: dict[int, list[float]], seeds: Iterable[int], goals: int) -> np.ndarray:
    return np.asarray([by_seed[s][:goals] for s in seeds], np.float64)


def describe(returns: np.ndarray, seeds: list[int]) -> dict:
    """A column of ``[seeds, goals]`` returns of ``seeds`` (module docstring)."""
    seed_means = returns.mean(axis=1)
    interval = st.mean_interval(returns)
    return {
        "mean": float(seed_means.mean()),
        "std": st.sample_std(seed_means),
        "interval": interval.as_dict(),
        "iqm": st.iqm(returns),
        "seeds": int(returns.shape[0]),
        "goals": int(returns.shape[1]),
        "seed_ids": list(seeds),
        "seed_means": [float(x) for x in seed_means],
    }


def paired_claim(interval: st.Interval, threshold: float, greater: bool, seeds: list[int], goals: int) -> dict:
    return {
        "estimate": interval.estimate,
        "interval": interval.as_dict(),
        "threshold": threshold,
        "greater": greater,
        "verdict": st.claim_verdict(interval, threshold, greater) if len(seeds) >= MIN_SEEDS else st.INCONCLUSIVE,
        "seeds": seeds,
        "goals": goals,
    }


def _paper_verdict(holds: bool) -> str:
    return st.HOLDS if holds else st.FAILS


def table_rows(cells: list[dict]) -> list[dict]:
    """One row per (version, task, learner) of finished cells: the columns and the row's claims."""
    finished = [c for c in cells if c["summary"].get("finished")]
    rows = []
    for version in sorted({c["version"] for c in finished}):
        group = [c for c in finished if c["version"] == version]
        for task in sorted({cell_task(c) for c in group}, key=lambda t: (t != "reacher", t)):
            here = [c for c in group if cell_task(c) == task]
            pets = final_returns_by_seed([c for c in here if c["config"]["algo"] == "pets"], "pets")
            kinds = sorted({cell_learner(c) for c in here if c["config"]["algo"] == "fit"})
            for kind in kinds or ([None] if pets else []):
                fit = [c for c in here if c["config"]["algo"] == "fit" and cell_learner(c) == kind]
                returns = {
                    "learner": final_returns_by_seed(fit, "learner"),
                    "supervisor": final_returns_by_seed(fit, "supervisor"),
                    "pets": pets,
                }
                counts = [len(r) for side in returns.values() for r in side.values()]
                goals = min(counts) if counts else 0
                some = fit + [c for c in here if c["config"]["algo"] == "pets"]
                row = {
                    "version": version,
                    "task": task,
                    "learner": kind,
                    "section": (some[0]["config"]["preset"], some[0]["config"]["iterations"], some[0]["algorithm"]),
                    "commits": sorted({c["commit"][:8] for c in some}),
                    "goals": goals,
                    "paper": PAPER_TABLE1.get((task, kind)),
                    "returns": {},
                    "claims": {},
                }
                for who, side in returns.items():
                    seeds = sorted(side)
                    row["returns"][who] = (
                        describe(returns_matrix(side, seeds, goals), seeds) if seeds and goals else None
                    )
                if goals:
                    row["claims"] = _row_claims(returns, goals)
                rows.append(row)
    return rows


def _row_claims(returns: dict[str, dict[int, list[float]]], goals: int) -> dict:
    out = {}
    learner, supervisor, pets = (returns[w] for w in WHO)
    matched = sorted(set(learner) & set(pets))
    if matched:
        a, b = returns_matrix(learner, matched, goals), returns_matrix(pets, matched, goals)
        if b.mean() < 0:  # the ratio reads "at most 16% worse" for negative returns only
            out["within"] = paired_claim(st.paired_ratio(a, b), 1 + WITHIN, False, matched, goals)
    both = sorted(set(learner) & set(supervisor))
    if both:
        diff = st.paired_difference(returns_matrix(learner, both, goals), returns_matrix(supervisor, both, goals))
        out["beats_supervisor"] = paired_claim(diff, 0.0, True, both, goals)
    return out


def mlp_claims(rows: list[dict], cells: list[dict]) -> list[dict]:
    """Per (version, task) with both learners: MLP - linear > 0, paired per seed and goal."""
    out = []
    finished = [c for c in cells if c["summary"].get("finished") and c["config"]["algo"] == "fit"]
    for row in rows:
        if row["learner"] != "mlp":
            continue
        same = [c for c in finished if c["version"] == row["version"] and cell_task(c) == row["task"]]
        mlp = final_returns_by_seed([c for c in same if cell_learner(c) == "mlp"], "learner")
        linear = final_returns_by_seed([c for c in same if cell_learner(c) == "linear"], "learner")
        seeds = sorted(set(mlp) & set(linear))
        if not seeds:
            continue
        goals = min(len(v) for side in (mlp, linear) for s, v in side.items() if s in seeds)
        diff = st.paired_difference(returns_matrix(mlp, seeds, goals), returns_matrix(linear, seeds, goals))
        claim = paired_claim(diff, 0.0, True, seeds, goals)
        paper_mlp, paper_linear = PAPER_TABLE1.get((row["task"], "mlp")), PAPER_TABLE1.get((row["task"], "linear"))
        claim["paper"] = _paper_verdict(paper_mlp[0] > paper_linear[0]) if paper_mlp and paper_linear else None
        out.append({"version": row["version"], "task": row["task"], "section": row["section"], **claim})
    return out


def normalised_aggregate(rows: list[dict], baselines: dict) -> list[dict]:
    """Per (section, learner): the PETS-normalised score's mean and IQM over tasks x seeds
    (module docstring), intervals stratified by task."""
    out = []
    for section in sorted(dict.fromkeys(r["section"] for r in rows)):
        for kind in sorted({r["learner"] for r in rows if r["section"] == section and r["learner"]}):
            strata, tasks = [], []
            for r in rows:
                zero = baselines.get(r["task"])
                learner, pets = r["returns"].get("learner"), r["returns"].get("pets")
                if r["section"] != section or r["learner"] != kind or zero is None or not (learner and pets):
                    continue
                by_seed_pets = dict(zip(_seeds_of(r, "pets"), pets["seed_means"]))
                scores = [
                    (x - zero) / (by_seed_pets[s] - zero)
                    for s, x in zip(_seeds_of(r, "learner"), learner["seed_means"])
                    if s in by_seed_pets and by_seed_pets[s] != zero
                ]
                if scores:
                    strata.append(np.asarray(scores))
                    tasks.append(r["task"])
            if not strata:
                continue
            mean = st.stratified_bootstrap(strata, lambda s: np.concatenate(s, axis=1).mean(axis=1))
            iqm = st.stratified_bootstrap(strata, lambda s: st.iqm(np.concatenate(s, axis=1), axis=-1))
            out.append(
                {
                    "section": section,
                    "learner": kind,
                    "tasks": tasks,
                    "scores": [[float(x) for x in s] for s in strata],
                    "mean": mean.as_dict(),
                    "iqm": iqm.as_dict(),
                }
            )
    return out


def _seeds_of(row: dict, who: str) -> list[int]:
    return row["returns"][who]["seed_ids"]


def regret_rows(cells: list[dict]) -> list[dict]:
    """Per (version, task, learner) of finished FIT cells with a regret: the growth verdict of
    the seeds together and of each seed, the final average regret and the supervisor's change
    (mean f_i over the second half of the run) beside its label-noise floor."""
    out = []
    fit = [c for c in cells if c["summary"].get("finished") and c["config"]["algo"] == "fit" and c.get("regret")]

    def key_of(c):
        return c["version"], cell_task(c), cell_learner(c)

    for key in sorted({key_of(c) for c in fit}, key=lambda k: (k[1] != "reacher", k)):
        group = sorted((c for c in fit if key_of(c) == key), key=lambda c: c["seed"])
        n = group[0]["regret"]["n"]
        same = [c for c in group if c["regret"]["n"] == n]
        curves = np.asarray([c["regret"]["regret"] for c in same], np.float64)
        try:
            together = st.growth_verdict(curves, n).as_dict()
            alone = [st.growth_verdict(curve, n).verdict for curve in curves]
        except ValueError as err:  # too few points for a quarter each
            together, alone = {"verdict": "inconclusive", "reason": str(err)}, []
        half = len(n) // 2
        out.append(
            {
                "version": key[0],
                "task": key[1],
                "learner": key[2],
                "seeds": [c["seed"] for c in same],
                "growth": together,
                "per_seed": alone,
                "supervisor_change": _late_mean(same, "supervisor_convergence", half),
                "noise_floor": _late_mean(same, "label_noise_floor", half),
            }
        )
    return out


def _late_mean(cells: list[dict], key: str, start: int) -> float | None:
    values = [v for c in cells for v in (c["regret"].get(key) or [])[start:] if v is not None and math.isfinite(v)]
    return float(np.mean(values)) if values else None


# ------------------------------------------------------------------------ rendering
def format_number(x: float | None, digits: int = 1) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def format_column(d: dict | None) -> str:
    if not d:
        return "—"
    iv = d["interval"]
    low, high = format_number(iv["low"]), format_number(iv["high"])
    return f"{format_number(d['mean'])} ± {format_number(d['std'])} [{low}, {high}]"


def format_interval(iv: dict, digits: int = 2) -> str:
    estimate, low, high = (format_number(iv[k], digits) for k in ("estimate", "low", "high"))
    return f"{estimate} [{low}, {high}]"


def format_claim(claim: dict | None, paper: str | None, digits: int = 2, all_seeds: list[int] | None = None) -> str:
    if not claim:
        return "—"
    seeds = "" if all_seeds is None or claim["seeds"] == all_seeds else f" (seeds {','.join(map(str, claim['seeds']))})"
    few = f" ({len(claim['seeds'])} < {MIN_SEEDS} seeds)" if len(claim["seeds"]) < MIN_SEEDS else ""
    text = f"{format_interval(claim['interval'], digits)}: **{claim['verdict']}**{few}{seeds}"
    return text + (f" (paper: {paper})" if paper else "")


def render_table(rows: list[dict], cells: list[dict], baselines: dict | None = None) -> str:
    """``table1.md``: the table, the claims, the aggregate and the regret verdicts."""
    baselines = baselines or {}
    lines = [
        "# Table 1: final returns after the last iteration",
        "",
        "Each cell's evaluation after its last iteration (the final measure), on the first *G* goals of "
        "the run's fixed evaluation episodes: learner, supervisor and PETS of one seed on the same goals "
        "(`fitjax.algorithms.evaluation`). A column: mean over seeds ± sample std of the seed means, "
        "[95% bootstrap interval of the mean]. Claims are paired per seed and goal and get one of three "
        "verdicts, by rules fixed before the runs were read (`fitjax.analysis.table1`, "
        "`docs/evaluation.md`): *holds* when the whole 95% interval lies on the claimed side of the "
        "threshold, *does not hold* when it lies on the other side, *inconclusive* when it contains it. "
        "The paper's verdicts are read off its means.",
        "",
    ]
    zero = [
        f"{task} {baselines[task]:.1f} (final distance {baselines[task + '_final_distance']:.3f} m)"
        for task in sorted(baselines)
        if not task.endswith("_final_distance") and task + "_final_distance" in baselines
    ]
    if zero:
        lines += [f"Doing nothing (zero action) on the same episodes: {'; '.join(zero)}.", ""]
    mlp = mlp_claims(rows, cells)
    aggregate = normalised_aggregate(rows, baselines)
    regret = regret_rows(cells)
    for section in sorted(dict.fromkeys(r["section"] for r in rows)):
        vrows = sorted(
            (r for r in rows if r["section"] == section),
            key=lambda r: (r["task"] != "reacher", r["task"], r["learner"] or "", r["version"]),
        )
        versions = {r["version"] for r in vrows}
        commits = sorted({c for r in vrows for c in r["commits"]})
        lines += [
            f"## Preset `{section[0]}`, {section[1]} iterations, algorithm version {section[2]} "
            f"(commits {', '.join(commits)})",
            "",
            "Rows of one task and learner with different configurations (column *config*) are never averaged together.",
            "",
            "| task | learner | config | seeds × goals | paper: learner / supervisor / PETS | ours: learner | "
            "ours: supervisor | ours: PETS (`cpu` preset) |",
            "|---|---|---|---|---|---:|---:|---:|",
        ]
        for r in vrows:
            paper = " / ".join(f"{v:.2f}" for v in r["paper"]) if r["paper"] else "—"
            learner = r["returns"]["learner"]
            seeds = learner["seeds"] if learner else (r["returns"]["pets"] or {}).get("seeds", 0)
            lines.append(
                f"| {r['task']} | {r['learner'] or '—'} | {r['version']} | {seeds} × {r['goals']} | {paper} | "
                + " | ".join(format_column(r["returns"][w]) for w in WHO)
                + " |"
            )
        fit_rows = [r for r in vrows if r["learner"]]
        if fit_rows:
            lines += [
                "",
                "IQM of all seed × goal returns, learner / supervisor / PETS: "
                + "; ".join(
                    f"{r['task']} {r['learner']}: "
                    + " / ".join(format_number((r["returns"][w] or {}).get("iqm")) for w in WHO)
                    for r in fit_rows
                )
                + ".",
                "",
                "### Claims",
                "",
                f"| task | learner | learner / PETS < {1 + WITHIN:.2f} (within 16%) | learner − supervisor > 0 |",
                "|---|---|---|---|",
            ]
        for r in fit_rows:
            paper = r["paper"]
            within_paper = _paper_verdict(paper[0] / paper[2] < 1 + WITHIN) if paper else None
            beats_paper = _paper_verdict(paper[0] > paper[1]) if paper else None
            lines.append(
                f"| {r['task']} | {r['learner']} | {format_claim(r['claims'].get('within'), within_paper)} | "
                f"{format_claim(r['claims'].get('beats_supervisor'), beats_paper, 1)} |"
            )
        here = [m for m in mlp if m["section"] == section and m["version"] in versions]
        if here:
            lines += ["", "| task | MLP learner − linear learner > 0 |", "|---|---|"]
            lines += [f"| {m['task']} | {format_claim(m, m.get('paper'), 1)} |" for m in here]
        agg = [a for a in aggregate if a["section"] == section]
        if agg:
            lines += [
                "",
                "### Aggregate",
                "",
                "PETS-normalised score (R − R_zero) / (R_PETS − R_zero) of the learner, per seed (1: PETS's "
                "return, 0: doing nothing), over tasks × seeds; intervals from a bootstrap stratified by task:",
                "",
                "| learner | tasks | mean | IQM |",
                "|---|---|---:|---:|",
            ]
            lines += [
                f"| {a['learner']} | {', '.join(a['tasks'])} | "
                f"{format_interval(a['mean'])} | {format_interval(a['iqm'])} |"
                for a in agg
            ]
        reg = [g for g in regret if g["version"] in versions]
        if reg:
            lines += [
                "",
                "### Regret growth",
                "",
                "Growth verdict of Regret_n (`fitjax.analysis.statistics.growth_verdict`: ρ = mean increment over "
                "the last quarter / over the second quarter; linear when its interval lies above "
                f"{st.LINEAR_RHO:.2f}, sublinear below, bounded when the last quarter adds ≤ "
                f"{st.BOUNDED_SHARE:.0%} of the final regret), the seeds together and each alone; the supervisor's "
                "change f_i and the label-noise floor, means over the second half of the run:",
                "",
                "| task | learner | seeds | verdict | ρ [95%] | R_N / N [95%] | per-quarter increments | "
                "per seed | f_i | noise floor |",
                "|---|---|---|---|---|---|---|---|---:|---:|",
            ]
            for g in reg:
                growth = g["growth"]
                rho = format_interval(growth["rho"]) if "rho" in growth else "—"
                avg = format_interval(growth["average_regret"], 3) if "average_regret" in growth else "—"
                inc = ", ".join(format_number(x, 3) for x in growth.get("quarter_increments", [])) or "—"
                lines.append(
                    f"| {g['task']} | {g['learner']} | {','.join(map(str, g['seeds']))} | **{growth['verdict']}** | "
                    f"{rho} | {avg} | {inc} | {', '.join(g['per_seed']) or '—'} | "
                    f"{format_number(g['supervisor_change'], 2)} | {format_number(g['noise_floor'], 2)} |"
                )
        lines.append("")
    if not rows:
        lines.append("No cell has finished yet.")
    return "\n".join(lines) + "\n"
