"""What the matrix's fits would take if every fit took exactly its target (docs/performance.md).

    .venv/bin/python benchmarks/fit_target_budget.py [--study matrix] [--cores 2]

The fit-time targets are 5 s a fit on LASA and the 3-D sets and 30 s in 7-D. This counts the
study's score jobs (one fit each) per learner and case dimension and prints the sum of their
targets: the fit seconds a study whose every fit met its target exactly could still take,
against the 3-hour budget on ``--cores`` cores. No job runs.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter

from dsbench.data.catalogue import load_case
from dsbench.study.studies import load_study

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from fit_time import target_for  # noqa: E402  (the targets fit_time.py checks the fits against)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", default="matrix")
    p.add_argument("--cores", type=int, default=2)
    args = p.parse_args(argv)
    dims = {}
    fits: Counter = Counter()
    for _row, job in load_study(args.study).jobs():
        if job.task == "score":
            if job.case not in dims:
                dims[job.case] = load_case(job.case).d
            fits[job.method, dims[job.case] >= 7] += 1
    print("| learner | fits (LASA, 3-D) | fits (7-D) | at target (CPU-s) |\n|---|---:|---:|---:|")
    total = 0.0
    for method in sorted({m for m, _ in fits}):
        lo, hi = fits[method, False], fits[method, True]
        t = target_for(2) * lo + target_for(7) * hi
        total += t
        print(f"| {method} | {lo:,} | {hi:,} | {t:,.0f} |")
    budget = 3 * 3600 * args.cores
    print(f"\n{sum(fits.values()):,} fits at target: {total:,.0f} CPU-s, {total / args.cores / 3600:.1f} h "
          f"on {args.cores} cores; the 3-hour budget there is {budget:,} CPU-s.")


if __name__ == "__main__":
    main()
