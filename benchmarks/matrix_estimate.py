"""Estimate the full matrix (``make matrix``, study ``matrix``) from a timed sample of its jobs.

    .venv/bin/python benchmarks/matrix_estimate.py [--methods all] [-j 2] [--workers 1,2,8,32]
        [--cases Snake,Multi_Models_3,Assembly3D,Joint7D] [--cache DIR]

Runs one job per learner and setting (``paper`` seed 0 in-sample, fold ``lodo-1`` held out, and
the full-size audit of the ``paper`` seed-0 fit) on each sample case, through the runner (each
job in its own child process, ``job_time`` of its rows; the audit reuses the in-sample fit, as in
the matrix). Every case of the matrix stands in for by the sample case of its kind: a LASA shape
by the mean over the 2-D LASA sample cases, a synthetic set by the sample case of its dimension
(the mean over the 2-D samples where none matches). Each job of the matrix then gets its stand-in's
measured time, and the stage totals (job-seconds) and the wall time on N workers follow by LPT
list scheduling of those durations (:mod:`dsbench.report.schedule`; simulated, not measured).

Prints Markdown; the raw numbers go to ``results/bench/matrix_estimate.json``. The per-job times
depend on the machine's load: run it on an idle machine, or read the figures as upper bounds.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def sample_jobs(study, methods: list[str], cases: list[str]):
    """(setting, Job) of the sample: the matrix's own jobs for (paper, 0), (lodo-1, 0) and the audit."""
    from dsbench.study.studies import stage_of

    out = []
    for _row, job in study.jobs():
        if job.method in methods and job.case in cases and (
                (job.protocol, job.seed) in {("paper", 0), ("lodo-1", 0)}):
            out.append((stage_of(job), job))
    return out


@functools.cache
def _dim(case: str) -> int:
    from dsbench.data.catalogue import load_case

    return load_case(case).d


def stand_in(case: str, sampled: tuple[str, ...]) -> str | list[str]:
    """The sample case(s) whose time a matrix case takes (module doc)."""
    from dsbench.data.catalogue import case_info

    info = case_info(case)
    lasa = [c for c in sampled if case_info(c).family == "lasa"]
    if case in sampled:
        return case
    if info.family == "lasa" and lasa:
        return lasa
    same_d = [c for c in sampled if _dim(c) == _dim(case)]
    return same_d[:1] or lasa or list(sampled)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--methods", default="all")
    p.add_argument("--cases", default="Snake,Multi_Models_3,Assembly3D,Joint7D")
    p.add_argument("--cache", default=os.path.join(ROOT, "results", "bench", "matrix_cache"))
    p.add_argument("-j", "--jobs", type=int, default=2)
    p.add_argument("--workers", default="1,2,8,32")
    p.add_argument("--timeout", type=float, default=900.0)
    a = p.parse_args()
    from dsbench.report.schedule import lower_bound, lpt_makespan
    from dsbench.run.runner import run_jobs
    from dsbench.study.studies import STAGES, load_study, stage_of

    study = load_study("matrix")
    methods = ([r.method for r in study.rows] if a.methods == "all" else a.methods.split(","))
    cases = a.cases.split(",")
    sample = sample_jobs(study, methods, cases)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    results = run_jobs([j for _, j in sample], n_jobs=a.jobs, cache_dir=a.cache, timeout=a.timeout,
                       keep_models_of=[j for s, j in sample if s == "score in-sample"])
    wall = time.perf_counter() - t0
    measured: dict[tuple[str, str, str], float] = {}
    for (stage, job), res in zip(sample, results):
        t = res.rows[0].get("job_time", float("nan")) if res.rows else float("nan")
        if res.status == "timeout":
            t = a.timeout
        measured[stage, job.method, job.case] = float(t)
    durations: dict[str, list[float]] = {s: [] for s in STAGES}
    per_learner: dict[tuple[str, str], float] = {}
    for _row, job in study.jobs():
        if job.method not in methods:
            continue
        stage = stage_of(job)
        src = stand_in(job.case, tuple(cases))
        src = src if isinstance(src, list) else [src]
        t = float(np.nanmean([measured.get((stage, job.method, c), np.nan) for c in src]))
        durations[stage].append(t)
        per_learner[stage, job.method] = per_learner.get((stage, job.method), 0.0) + t
    workers = [int(w) for w in a.workers.split(",")]
    print(f"sample: {len(sample)} jobs ({', '.join(methods)} on {', '.join(cases)}), {wall:.0f} s wall "
          f"at -j {a.jobs}; load average {load0[0]:.1f} before, {os.getloadavg()[0]:.1f} after\n")
    print("| learner | case | " + " | ".join(f"{s} (s)" for s in STAGES) + " |\n"
          "|---|---|" + "---:|" * len(STAGES))
    for m in methods:
        for c in cases:
            print(f"| {m} | {c} | " + " | ".join(f"{measured.get((s, m, c), float('nan')):.1f}"
                                                  for s in STAGES) + " |")
    print("\nEstimated job-seconds of the full matrix per learner and stage:\n")
    print("| learner | " + " | ".join(STAGES) + " | total |\n|---|" + "---:|" * (len(STAGES) + 1))
    for m in methods:
        v = [per_learner.get((s, m), 0.0) for s in STAGES]
        print(f"| {m} | " + " | ".join(f"{x:,.0f}" for x in v) + f" | {sum(v):,.0f} |")
    all_d = [t for s in STAGES for t in durations[s]]
    print("\n| stage | jobs | job-seconds | " + " | ".join(f"{w} workers (h, LPT)" for w in workers)
          + " |\n|---|---:|---:|" + "---:|" * len(workers))
    for s in [*STAGES, "all"]:
        d = all_d if s == "all" else durations[s]
        print(f"| {s} | {len(d)} | {sum(d):,.0f} | "
              + " | ".join(f"{lpt_makespan(d, w) / 3600:.2f}" for w in workers) + " |")
    print(f"\n(simulated: longest job first on each free worker; lower bound on 2 workers "
          f"{lower_bound(all_d, 2) / 3600:.2f} h)")
    out = os.path.join(ROOT, "results", "bench", "matrix_estimate.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump({"measured": {"|".join(k): v for k, v in measured.items()}, "load": load0,
                   "wall": wall, "stage_seconds": {s: sum(d) for s, d in durations.items()},
                   "lpt_hours": {w: lpt_makespan(all_d, w) / 3600 for w in workers}}, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
