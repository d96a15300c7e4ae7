"""One evaluation of several runs at one iteration, grouped: mean ± std over each group's
seeds, and whether the first group's mean is no worse than one standard deviation below the
second's (returns: higher is better; a better first group passes too).

    python benchmarks/returns_at.py --iteration 50 NAME=RUN,RUN,... NAME=RUN,... \
        [--key learner_return] [--episodes 3] [--out FILE.json]

Used for issue 19's "no loss of learner quality": the new ``cpu`` default's learner after 50
iterations (the Table 1 cells) against the previous default's (labels from scratch, PETS's
variance), seed for seed. Each run contributes its ``--key`` at ``--iteration`` from
``metrics.jsonl`` (the evaluation protocol of ``fitjax.algorithms.evaluation``: the learner on
the run's 5 fixed evaluation episodes; ``--episodes 3``: on the first 3, those MPC is scored
on, as the Table 1 study does).
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

import _common as C
from fitjax.runs import read_metrics, return_on_first_episodes


def value_at(run_dir: str, iteration: int, key: str, episodes: int | None = None) -> float:
    rows = [r for r in read_metrics(run_dir) if r.get("iteration") == iteration]
    if not rows or rows[-1].get(key) is None:
        raise ValueError(f"{run_dir!r} has no {key!r} at iteration {iteration}")
    if episodes is None:
        return float(rows[-1][key])
    value = return_on_first_episodes(rows[-1], key.removesuffix("_return"), episodes)
    if value is None:
        raise ValueError(f"{run_dir!r}: {key!r} at iteration {iteration} has fewer than {episodes} episodes")
    return value


def parse_group(text: str) -> tuple[str, list[str]]:
    name, sep, runs = text.partition("=")
    if not sep or not name or not runs:
        raise ValueError(f"bad group {text!r}: expected NAME=RUN,RUN,...")
    return name, [r for r in runs.split(",") if r]


def compare(groups: list[tuple[str, list[str]]], iteration: int, key: str, episodes: int | None = None) -> dict:
    out = {"iteration": iteration, "key": key, "episodes": episodes or "all", "groups": []}
    for name, runs in groups:
        values = [value_at(r, iteration, key, episodes) for r in runs]
        out["groups"].append(
            {
                "name": name,
                "runs": [os.path.relpath(r) for r in runs],
                "values": values,
                "mean": float(np.mean(values)),
                "std": float(np.std(values)),
            }
        )
    if len(out["groups"]) >= 2:
        a, b = out["groups"][:2]
        out["first_no_worse_than_second_minus_std"] = bool(a["mean"] >= b["mean"] - b["std"])
        out["first_minus_second"] = a["mean"] - b["mean"]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("groups", nargs="+", help="NAME=RUN,RUN,... (the first is compared with the second)")
    p.add_argument("--iteration", type=int, required=True)
    p.add_argument("--key", default="learner_return")
    p.add_argument("--episodes", type=int, default=None, help="the mean over the first N evaluation episodes only")
    p.add_argument("--out", default=None, help="write the result as JSON here")
    args = p.parse_args(argv)
    try:
        result = compare([parse_group(g) for g in args.groups], args.iteration, args.key, args.episodes)
    except (ValueError, FileNotFoundError) as err:
        print(f"returns_at: error: {err}", file=sys.stderr)
        return 2
    for g in result["groups"]:
        vals = ", ".join(f"{v:.1f}" for v in g["values"])
        print(f"{g['name']}: {g['mean']:.1f} ± {g['std']:.1f} over {len(g['values'])} runs ({vals})")
    if "first_no_worse_than_second_minus_std" in result:
        a, b = (g["name"] for g in result["groups"][:2])
        verdict = "no worse than" if result["first_no_worse_than_second_minus_std"] else "worse than"
        print(f"{a} - {b} = {result['first_minus_second']:+.1f}: {verdict} one std below {b}")
    C.write_json(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
