"""The ranking's jobs that select a hyperparameter inside their fit, and what they cost.

    .venv/bin/python benchmarks/ranking_selection_cost.py [results/ranking.rows.xz]

A fold whose fit demos are not those a committed selection was made on selects again inside its
fit, on its own fit demos (the ``selection`` of its rows says ``inside the job's fit``;
``docs/selection.md``). For each learner with such jobs, per stage, this prints the jobs with and
without an in-fit selection and their CPU seconds in their child process (``job_cpu``): min,
median, max and sum, from the study's rows-only archive.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict

import numpy as np

from dsbench.report.artefacts import job_seconds
from dsbench.run.cache import archived_results, read_archive
from dsbench.study.studies import stage_of


def selects_in_fit(res) -> bool:
    """Whether the job's fit ran a selection of its own (its rows' ``selection`` says so)."""
    sel = json.loads((res.rows[0].get("selection") if res.rows else None) or "[]")
    return any(s.get("where") == "inside the job's fit" for s in sel)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("archive", nargs="?", default="results/ranking.rows.xz")
    args = p.parse_args(argv)
    by_job, _ = archived_results(read_archive(args.archive, any_platform=True))
    groups: dict[tuple, list[float]] = defaultdict(list)
    for job, res in by_job.items():
        t = job_seconds(res, "job_cpu")
        if not math.isnan(t):
            groups[(job.method, stage_of(job), selects_in_fit(res))].append(t)
    selecting = sorted({(m, s) for m, s, inside in groups if inside})
    print("| learner | stage | in-fit selection | jobs | CPU-s min | median | max | sum |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for method, stage in selecting:
        for inside in (True, False):
            d = groups.get((method, stage, inside), [])
            if d:
                print(f"| {method} | {stage} | {'yes' if inside else 'no'} | {len(d)} | {min(d):.1f} | "
                      f"{np.median(d):.1f} | {max(d):.1f} | {sum(d):,.0f} |")


if __name__ == "__main__":
    main()
