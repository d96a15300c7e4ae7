"""Are two runs bit-identical? Compares their ``metrics.jsonl`` line by line, every metric but
those about the machine (``seconds``, ``load_average``, ``cores``), exactly (floats as written).

    python benchmarks/compare_runs.py RUN_A RUN_B [--out FILE.md]

Used to show that a refactor did not change what a run computes (CONTRIBUTING.md). Exit code 0
when identical, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import sys

from fitjax.runs import MACHINE_KEYS, read_metrics

IGNORED = MACHINE_KEYS


def differences(a: str, b: str) -> list[str]:
    rows_a, rows_b = read_metrics(a), read_metrics(b)
    out = []
    if len(rows_a) != len(rows_b):
        out.append(f"{len(rows_a)} vs {len(rows_b)} iterations")
    for i, (x, y) in enumerate(zip(rows_a, rows_b), start=1):
        for key in sorted((set(x) | set(y)) - set(IGNORED)):
            if x.get(key) != y.get(key):
                out.append(f"iteration {i}: {key}: {x.get(key)!r} vs {y.get(key)!r}")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_a")
    p.add_argument("run_b")
    p.add_argument("--out", help="also write the verdict as markdown to this file")
    args = p.parse_args(argv)
    diff = differences(args.run_a, args.run_b)
    rows = len(read_metrics(args.run_a))
    keys = len(set().union(*map(set, read_metrics(args.run_a)))) - len(IGNORED) if rows else 0
    verdict = (
        f"identical: {rows} iterations x {keys} metrics (all but {', '.join(IGNORED)})"
        if not diff
        else f"DIFFERENT in {len(diff)} place(s):\n" + "\n".join(diff[:50])
    )
    print(verdict)
    if args.out:
        with open(args.out, "w") as f:
            f.write(
                f"`python benchmarks/compare_runs.py {os.path.basename(args.run_a)} "
                f"{os.path.basename(args.run_b)}`: {verdict}\n"
            )
    return 0 if not diff else 1


if __name__ == "__main__":
    sys.exit(main())
