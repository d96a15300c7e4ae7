"""Could FIT reuse a label instead of planning it? Nearest earlier states in a finished run's
DAgger aggregate, and how far their labels are from the new ones.

    python benchmarks/label_reuse.py RUN [RUN ...] [--out benchmarks/results/label_reuse.json]

For every iteration i >= 2 of a FIT run (its newest checkpoint's aggregate: the visited states
S_i and the labels the supervisor of iteration i gave them), each state of S_i is matched to
its nearest state among S_1 .. S_{i-1} (Euclidean, observations standardised over the whole
aggregate), and the squared distance between the two labels is recorded. The pairs are
binned by that state distance (quantiles over all pairs of the run). Reuse pays where a
distance threshold picks out pairs whose label distance is at the label noise floor: the
squared label distance between two plans of the *same* state by the *same* supervisor with
different keys (``regret.json``'s ``label_noise_floor``, the mean over iterations, where the
run has one). A bin far above the floor means planning anew gives a different label there,
whatever the supervisor's convergence.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

import _common as C
import fitjax
from fitjax import runs
from fitjax.runs.checkpoint import CheckpointError

BINS = 10


def nearest_earlier(obs: np.ndarray, iteration_of_row: np.ndarray, chunk: int = 512):
    """For every row of iteration >= 2: (row, nearest row of an earlier iteration, squared distance)."""
    rows, partners, dists = [], [], []
    for i in np.unique(iteration_of_row)[1:]:
        new = np.nonzero(iteration_of_row == i)[0]
        old = np.nonzero(iteration_of_row < i)[0]
        for start in range(0, new.size, chunk):
            block = new[start : start + chunk]
            d = ((obs[block, None, :] - obs[None, old, :]) ** 2).sum(-1)
            j = d.argmin(1)
            rows.append(block)
            partners.append(old[j])
            dists.append(d[np.arange(block.size), j])
    return np.concatenate(rows), np.concatenate(partners), np.concatenate(dists)


def analyse(run_dir: str) -> dict:
    cfg, _, state, iteration = runs.restore_run(run_dir)
    if cfg.algo != "fit":
        raise ValueError(f"{run_dir!r} is a {cfg.algo} run: label reuse needs a FIT run's aggregate")
    dagger = state.dagger
    n = int(dagger.size)
    obs = np.asarray(dagger.data["obs"][:n], np.float64)
    labels = np.asarray(dagger.data["first_label"][:n], np.float64)
    per_iteration = n // int(iteration)
    iteration_of_row = np.arange(n) // per_iteration + 1
    std = obs.std(0)
    z = (obs - obs.mean(0)) / np.where(std > 1e-8, std, 1.0)
    rows, partners, state_d2 = nearest_earlier(z, iteration_of_row)
    label_d2 = ((labels[rows] - labels[partners]) ** 2).sum(-1)
    edges = np.quantile(state_d2, np.linspace(0, 1, BINS + 1))
    which = np.clip(np.searchsorted(edges, state_d2, side="right") - 1, 0, BINS - 1)
    regret_file = os.path.join(run_dir, "regret.json")
    floor = None
    if os.path.exists(regret_file):
        with open(regret_file) as f:
            floor = float(np.mean(json.load(f)["label_noise_floor"]))
    bins = [
        {
            "state_distance_sq": [float(edges[b]), float(edges[b + 1])],
            "pairs": int((which == b).sum()),
            "label_distance_sq_mean": float(label_d2[which == b].mean()),
            "label_distance_sq_median": float(np.median(label_d2[which == b])),
            "at_noise_floor": None if floor is None else float((label_d2[which == b] <= floor).mean()),
        }
        for b in range(BINS)
    ]
    return {
        "run": os.path.relpath(run_dir),
        "env": cfg.env,
        "learner": cfg.learner.kind,
        "iterations": int(iteration),
        "states": n,
        "label_noise_floor": floor,
        "label_distance_sq_mean": float(label_d2.mean()),
        "all_at_noise_floor": None if floor is None else float((label_d2 <= floor).mean()),
        "bins": bins,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="finished FIT run folders (with checkpoints)")
    p.add_argument("--out", default=None, help="write the results as JSON here")
    args = p.parse_args(argv)
    try:
        results = [analyse(r) for r in args.runs]
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"label_reuse: error: {err}", file=sys.stderr)
        return 2
    for r in results:
        floor = r["label_noise_floor"]
        print(
            f"{r['run']} ({r['env']}, {r['iterations']} iterations, {r['states']} states): mean squared label "
            f"distance to the nearest earlier state's label {r['label_distance_sq_mean']:.2f}"
            + (f", noise floor {floor:.2f}, {r['all_at_noise_floor']:.0%} of pairs at or below it" if floor else "")
        )
        for b in r["bins"]:
            lo, hi = b["state_distance_sq"]
            share = "" if b["at_noise_floor"] is None else f", {b['at_noise_floor']:.0%} at the floor"
            print(
                f"  state distance^2 {lo:7.3f} .. {hi:7.3f}: label distance^2 mean "
                f"{b['label_distance_sq_mean']:.2f}, median {b['label_distance_sq_median']:.2f}{share}"
            )
    C.write_json(args.out, {"results": results})
    return 0


if __name__ == "__main__":
    fitjax.configure_cpu()
    sys.exit(main())
