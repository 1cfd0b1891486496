"""How a study's time falls with the number of workers, from its own measured jobs.

    .venv/bin/python benchmarks/ranking_schedule.py [ARCHIVE ...] [--study ranking] [--workers 1,2,8,32]
        [--without-audit-fits] [--fits-only] [--by-learner]

Reads rows-only archives of the study (``python -m dsbench cache export``; default
``results/ranking.rows.xz``; several for a study whose jobs were run apart, such as the matrix:
the ranking's archive and the audit stage's), takes each stored job's CPU seconds in its child
process (``job_cpu``: its cost on a core of its own, without the load it ran under) and
schedules them, stage by stage (in-sample, held out, audit) and for the whole study, on N workers
in two ways (:mod:`dsbench.report.schedule`; simulated):

- **study order**: each job, in the order the runner starts them (the study's order, score jobs
  first), to the worker that frees first; what a run with N workers takes if every job costs
  what it cost here;
- **LPT**: the same jobs longest first, and beside it the bound no schedule beats,
  max(sum / N, longest job).

A study without ``by_stage`` (the ranking) runs its stages together, so its whole-study row is
scheduled as one list; one with ``by_stage`` (the matrix) runs them one after another, so its
row is the sum of the stages' rows. ``--without-audit-fits``: an audit job that fitted its own
model (``fit_source`` ``own fit``, as in study ``matrix_audit``) counts without that fit (its
CPU seconds times 1 - fit_time / job_time), as in the matrix, whose audits reuse the score
stage's fits. ``--fits-only`` counts each job's fit alone (its CPU seconds times fit_time /
job_time: the fit's share of the job's wall time taken as its share of the CPU seconds; an
estimate; all of a job that failed in its fit; a hyperparameter selection inside the job,
whose inner fits ``fit_time`` does not hold, is left out), with ``--without-audit-fits`` none
for those audits. ``--by-learner`` adds each learner's jobs and CPU seconds per stage. Jobs the
archives do not hold are counted and left out: on a partial archive the times are those of the
jobs it holds. The times are those of the platform the rows name (printed); on another machine
they are another machine's.
"""

from __future__ import annotations

import argparse
import math
from collections import Counter

from dsbench.report.artefacts import job_seconds
from dsbench.report.schedule import list_makespan, lower_bound, lpt_makespan
from dsbench.run.cache import read_archive
from dsbench.run.machine import UNRECORDED_PLATFORM
from dsbench.study.studies import STAGES, load_study, stage_of


def job_cpu_seconds(archive: str, without_audit_fits: bool = False,
                    fits_only: bool = False) -> tuple[dict, Counter]:
    """Job -> its ``job_cpu`` (less an audit's own fit with ``without_audit_fits``; its fit's
    share alone with ``fits_only``), and the platforms its rows name."""
    entries = read_archive(archive, any_platform=True)  # times only: the platform is printed
    cpu, platforms = {}, Counter()
    for res in entries.values():
        t = job_seconds(res, "job_cpu")
        if not math.isnan(t):
            row = res.rows[0]
            fit_time = float(row.get("fit_time", math.nan))
            # a job with no fit time failed in its fit (2 of the ranking's): all of it was fitting
            fit_share = fit_time / job_seconds(res) if math.isfinite(fit_time) else 1.0
            reused = without_audit_fits and res.job.task == "audit" and row.get("fit_source") == "own fit"
            if fits_only:
                t *= 0.0 if reused else fit_share
            elif reused:
                t *= 1.0 - fit_share
            cpu[res.job] = t
        platforms[str(res.rows[0].get("platform", UNRECORDED_PLATFORM)) if res.rows else "no rows"] += 1
    return cpu, platforms


def _cells(d: list[float], workers: list[int]) -> list[tuple[float, float, float]]:
    """(study order, LPT, bound) in hours on each number of workers."""
    return [(list_makespan(d, n) / 3600, lpt_makespan(d, n) / 3600, lower_bound(d, n) / 3600)
            for n in workers]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("archives", nargs="*", default=["results/ranking.rows.xz"])
    ap.add_argument("--study", default="ranking")
    ap.add_argument("--workers", default="1,2,8,32")
    ap.add_argument("--without-audit-fits", action="store_true")
    ap.add_argument("--fits-only", action="store_true")
    ap.add_argument("--by-learner", action="store_true")
    a = ap.parse_args(argv)
    workers = [int(w) for w in a.workers.split(",")]
    cpu, platforms = {}, Counter()
    for archive in a.archives:
        c, p = job_cpu_seconds(archive, a.without_audit_fits, a.fits_only)
        cpu.update(c)
        platforms.update(p)
    study = load_study(a.study)
    jobs = list(dict.fromkeys(j for _, j in study.jobs()))
    held = [j for j in jobs if j in cpu]
    print(f"{', '.join(a.archives)}: {len(held)} of the {len(jobs)} jobs of study {a.study!r} with CPU "
          f"seconds; rows' platforms: {dict(platforms)}")
    groups = {s: [j for j in held if stage_of(j) == s] for s in STAGES if s in set(map(stage_of, held))}
    rows = {stage: (len(js), [cpu[j] for j in js]) for stage, js in groups.items()}
    print("| stage | jobs | CPU-seconds | longest job (s) | "
          + " | ".join(f"{n} workers (h): study order / LPT / bound" for n in workers) + " |")
    print("|---|---:|---:|---:|" + "---:|" * len(workers))
    table = {stage: _cells(d, workers) for stage, (_, d) in rows.items()}
    everything = [cpu[j] for j in held]
    if study.by_stage:  # stages one after another: the sum of their times
        table["whole study"] = [tuple(sum(t[i][k] for t in table.values()) for k in range(3))
                                for i in range(len(workers))]
    else:
        table["whole study"] = _cells(everything, workers)
    rows["whole study"] = (len(everything), everything)
    for stage, cells in table.items():
        n, d = rows[stage]
        print(f"| {stage} | {n:,} | {sum(d):,.0f} | {max(d):.0f} | "
              + " | ".join(f"{o:.2f} / {lpt:.2f} / {b:.2f}" for o, lpt, b in cells) + " |")
    if a.by_learner:
        print("\n| learner | " + " | ".join(f"{s}: jobs, CPU-s, longest (s)" for s in groups) + " |")
        print("|---|" + "---:|" * len(groups))
        for method in sorted({j.method for j in held}):
            cells = []
            for js in groups.values():
                d = [cpu[j] for j in js if j.method == method]
                cells.append(f"{len(d)}, {sum(d):,.0f}, {max(d):.0f}" if d else "0")
            print(f"| {method} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
