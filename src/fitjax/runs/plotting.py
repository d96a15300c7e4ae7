"""Training curves (the paper's Figures 1c/1d/2): learner, supervisor and PETS return per
iteration on the run's fixed evaluation episodes (``fitjax.algorithms.evaluation``), plus the return of
each iteration's collection rollout (faint), several runs overlaid.
``python -m fitjax.runs.plotting RUN [RUN ...] --out FIG.png``."""

from __future__ import annotations

import argparse
import os
import sys

from fitjax.runs import read_metrics

# (metric, label, line style, alpha)
CURVES = (
    ("learner_return", "learner", "-", 1.0),
    ("supervisor_return", "supervisor", "--", 1.0),
    ("pets_return", "PETS", ":", 1.0),
    ("collection_return", "collection rollout", "-", 0.35),
)


def robust_lower_limit(values, spread: float = 6.0) -> float | None:
    """A y-axis floor that keeps rare blow-ups (e.g. one saturated-torque episode at -4000
    among returns near -60) from flattening every curve; None when nothing is that far out."""
    import numpy as np

    v = np.asarray([x for x in values if np.isfinite(x)], np.float64)
    if v.size < 5:
        return None
    q25, q50, q75 = np.percentile(v, [25, 50, 75])
    # Far out both relative to the spread and to the typical magnitude (a flat curve near -60
    # keeps its -150 start on the axis).
    floor = min(q25 - spread * (q75 - q25), q50 - 0.5 * spread * max(abs(q50), 1.0))
    return float(floor) if v.min() < floor else None


def _extended_from(run_dir: str) -> list[int]:
    import json

    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            return [int(n) for n in json.load(f).get("extended_from", [])]
    except (OSError, ValueError):
        return []


def plot_returns(run_dirs: list[str], out_path: str, title: str | None = None) -> str:
    """Plot every return curve found in the runs' metrics; returns the PNG path. Points far
    below the bulk are left off-axis and counted in the axis label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    drawn = 0
    all_ys = []
    for run in run_dirs:
        rows = read_metrics(run)
        name = os.path.basename(os.path.normpath(run))
        for key, label, style, alpha in CURVES:
            pts = [(r["iteration"], r[key]) for r in rows if r.get(key) is not None]
            if pts:
                xs, ys = zip(*pts)
                episodes = next((len(r[e]) for r in rows if r.get(e := key.replace("_return", "_episode_returns"))), 0)
                # the learner is scored on more episodes than MPC: say how many each curve averages
                label_n = f"{label}, {episodes} episodes" if episodes else label
                all_ys.extend(ys)
                ax.plot(
                    xs,
                    ys,
                    style,
                    marker="." if len(xs) < 30 else None,
                    alpha=alpha,
                    lw=1.0 if alpha < 1 else 1.5,
                    label=f"{label_n} ({name})" if len(run_dirs) > 1 else label_n,
                )
                drawn += 1
    for run in run_dirs:  # where a run was extended (docs/training.md)
        for at in _extended_from(run):
            ax.axvline(at + 0.5, color="gray", ls=":", lw=1)
            ax.text(
                at + 0.5,
                1.0,
                f" extended from {at}",
                transform=ax.get_xaxis_transform(),
                fontsize=7,
                color="gray",
                va="top",
            )
    if not drawn:
        plt.close(fig)
        raise ValueError(f"no return curves in {run_dirs}")
    ax.set_xlabel("iteration")
    ax.set_ylabel("return")
    floor = robust_lower_limit(all_ys)
    if floor is not None:
        hidden = sum(y < floor for y in all_ys)
        top = max(all_ys)
        ax.set_ylim(floor, top + 0.05 * (top - floor))
        ax.set_ylabel(f"return ({hidden} point{'s' * (hidden != 1)} below {floor:.0f} not shown)")
    ax.set_title(title or ", ".join(os.path.basename(os.path.normpath(r)) for r in run_dirs))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
    fig.savefig(out_path, dpi=120)
    plt.close(fig)
    return out_path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="fitjax-plot", description=__doc__)
    p.add_argument("runs", nargs="+", help="run folders (written by train.py)")
    p.add_argument("--out", default=None, help="PNG path (default: FIRST_RUN/returns.png)")
    p.add_argument("--title", default=None)
    args = p.parse_args(argv)
    try:
        path = plot_returns(args.runs, args.out or os.path.join(args.runs[0], "returns.png"), args.title)
    except (FileNotFoundError, ValueError) as err:
        print(f"fitjax-plot: error: {err}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
