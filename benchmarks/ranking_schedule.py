"""How the ranking study's time falls with the number of workers, from its own measured jobs.

    .venv/bin/python benchmarks/ranking_schedule.py [results/ranking.rows.xz] [--workers 1,2,8,32]

Reads a rows-only archive of the study (``python -m dsbench cache export``), takes each stored
job's CPU seconds in its child process (``job_cpu``: its cost on a core of its own, without the
load it ran under) and schedules them, stage by stage (in-sample, held out) and for the whole
study, on N workers in two ways (:mod:`dsbench.report.schedule`; simulated):

- **study order**: each job, in the order the runner starts them (the study's order, score jobs
  first), to the worker that frees first; what a run with N workers takes if every job costs
  what it cost here;
- **LPT**: the same jobs longest first, and beside it the bound no schedule beats,
  max(sum / N, longest job).

The whole study runs its two stages together (the ranking has no ``by_stage``), so its row is
scheduled as one list, not as the sum of the stages. Jobs the archive does not hold are counted
and left out: on a partial archive the times are those of the jobs it holds. The times are those
of the platform the rows name (printed); on another machine they are another machine's.
"""

from __future__ import annotations

import argparse
import math
from collections import Counter

from dsbench.report.artefacts import job_seconds
from dsbench.report.schedule import list_makespan, lower_bound, lpt_makespan
from dsbench.run.cache import read_archive
from dsbench.run.machine import UNRECORDED_PLATFORM
from dsbench.study.studies import load_study, stage_of


def job_cpu_seconds(archive: str) -> tuple[dict, Counter]:
    """Job -> its ``job_cpu``, and the platforms its rows name."""
    entries = read_archive(archive, any_platform=True)  # times only: the platform is printed
    cpu, platforms = {}, Counter()
    for res in entries.values():
        t = job_seconds(res, "job_cpu")
        if not math.isnan(t):
            cpu[res.job] = t
        platforms[str(res.rows[0].get("platform", UNRECORDED_PLATFORM)) if res.rows else "no rows"] += 1
    return cpu, platforms


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("archive", nargs="?", default="results/ranking.rows.xz")
    ap.add_argument("--study", default="ranking")
    ap.add_argument("--workers", default="1,2,8,32")
    a = ap.parse_args(argv)
    workers = [int(w) for w in a.workers.split(",")]
    cpu, platforms = job_cpu_seconds(a.archive)
    jobs = list(dict.fromkeys(j for _, j in load_study(a.study).jobs()))
    held = [j for j in jobs if j in cpu]
    print(f"{a.archive}: {len(held)} of the {len(jobs)} jobs of study {a.study!r} with CPU seconds; "
          f"rows' platforms: {dict(platforms)}")
    groups = {s: [j for j in held if stage_of(j) == s] for s in dict.fromkeys(map(stage_of, held))}
    groups["whole study"] = held
    print("| stage | jobs | CPU-seconds | longest job (s) | "
          + " | ".join(f"{n} workers (h): study order / LPT / bound" for n in workers) + " |")
    print("|---|---:|---:|---:|" + "---:|" * len(workers))
    for stage, js in groups.items():
        d = [cpu[j] for j in js]
        cells = [f"{list_makespan(d, n) / 3600:.2f} / {lpt_makespan(d, n) / 3600:.2f} / "
                 f"{lower_bound(d, n) / 3600:.2f}" for n in workers]
        print(f"| {stage} | {len(d):,} | {sum(d):,.0f} | {max(d):.0f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
