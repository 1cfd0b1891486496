"""The full matrix's score stages estimated from a finished sweep's own job times.

    .venv/bin/python benchmarks/matrix_from_sweep.py [results/sweep.csv] [--workers 1,2,8,32] [--cpu]

The sweep (``make sweep``) runs, for every learner and case, the matrix's in-sample score job of
seed 0 (paper protocol) and a reduced audit of that fit, each in its own child process with its
``job_time``. This script takes those times, for every learner on every case:

- **score in-sample** (the matrix's 5 seeds): 5 x the seed-0 job's ``job_time``, measured on the
  very job the matrix runs for seed 0 (seeds 1-4 are assumed to cost the same); 1 x for a learner
  whose fit takes no seed, which the matrix scores under seed 0 only
  (:func:`dsbench.study.studies.takes_a_seed`);
- **score held-out** (every leave-one-demo-out fold of the case): per fold, the seed-0 fit time
  scaled by (N - 1) / N (a fold fits on N - 1 of the N demos; fits here cost at most linearly in
  the points) plus 1 / N of the job's scoring time (a fold scores one demo): an estimate, not a
  measurement;
- **reduced audit** (the sweep's: 5 x 5 grid + 10 draws per box, horizon 10 demo durations): the
  sweep's audit ``job_time`` as measured. The matrix's full-size audit (7 x 7 + 30, horizon 20) is
  not extrapolated from it.

The last column and row, the fits within both score stages alone, are a floor on them that no
cut in scoring, rollout or audit can lower (only faster fits can).

Stage totals (job-seconds) and wall times on N workers by LPT scheduling of the per-job times
(:mod:`dsbench.report.schedule`; simulated). The times carry the load of the machine the sweep
ran on: read them with the sweep's provenance and the load it was measured under. With ``--cpu``
every job counts its CPU seconds (``job_cpu``) instead, which carry no wait for a core; a fit's
share of its job is then its share of the job's wall time (``fit_time / job_time``).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import pandas as pd

from dsbench.data.catalogue import load_case
from dsbench.report.schedule import lower_bound, lpt_makespan
from dsbench.study.studies import takes_a_seed

SEEDS = 5
#: the fits inside both score stages, per job (5 seeds in-sample, each fold's at (N - 1) / N)
FITS = "their fits alone"


def job_times(rows: pd.DataFrame, cpu: bool = False) -> pd.DataFrame:
    """One row per (learner, case): the score job's time and its fit's, the audit's time (wall
    seconds, ``job_time``; with ``cpu``, CPU seconds, ``job_cpu``, the fit's scaled by the job's
    CPU-to-wall ratio)."""
    clock = "job_cpu" if cpu else "job_time"
    ok = rows[rows[clock].notna()]
    score = ok[ok["task"] == "score"].groupby(["label", "case"]).agg(
        score_s=(clock, "first"), fit_s=("fit_time", "first"), wall_s=("job_time", "first"),
        method=("method", "first"))
    if cpu:
        score["fit_s"] = score["fit_s"] * score["score_s"] / score["wall_s"]
    audit = ok[ok["task"] == "audit"].groupby(["label", "case"]).agg(audit_s=(clock, "first"))
    return score.drop(columns="wall_s").join(audit, how="outer").reset_index()


def stage_durations(t: pd.DataFrame) -> dict[str, dict[str, list[float]]]:
    """stage -> learner -> the per-job durations of that stage (module doc)."""
    n_demos = {c: len(load_case(c, "all-demos")) for c in t["case"].unique()}
    out: dict[str, dict[str, list[float]]] = {"score in-sample": {}, "score held-out": {},
                                              "reduced audit": {}, FITS: {}}
    for r in t.itertuples():
        n = n_demos[r.case]
        fit = 0.0 if not np.isfinite(r.fit_s) else float(r.fit_s)
        seeds = SEEDS if takes_a_seed(r.method, {}) else 1
        out["score in-sample"].setdefault(r.label, []).extend([float(r.score_s)] * seeds)
        fold = fit * (n - 1) / n + max(float(r.score_s) - fit, 0.0) / n
        out["score held-out"].setdefault(r.label, []).extend([fold] * n)
        out[FITS].setdefault(r.label, []).extend([fit] * seeds + [fit * (n - 1) / n] * n)
        if np.isfinite(r.audit_s):
            out["reduced audit"].setdefault(r.label, []).append(float(r.audit_s))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="?", default="results/sweep.csv")
    ap.add_argument("--workers", default="1,2,8,32")
    ap.add_argument("--cpu", action="store_true", help="CPU seconds (job_cpu) instead of wall times")
    args = ap.parse_args(argv)
    rows = pd.read_csv(args.results, low_memory=False)
    commits = sorted(set(rows["git_commit"].dropna()))
    if args.cpu and "job_cpu" not in rows:
        print(f"matrix_from_sweep: {args.results} has no job_cpu column (rows before it was recorded)",
              file=sys.stderr)
        return 2
    t = job_times(rows, args.cpu)
    stages = stage_durations(t)
    workers = [int(w) for w in args.workers.split(",")]
    unit = "CPU seconds (job_cpu)" if args.cpu else "wall seconds (job_time)"
    print(f"from {args.results}: {len(t)} (learner, case) pairs, commit(s) {', '.join(commits)}, "
          f"{unit}\n")
    per = "CPU-s" if args.cpu else "job-s"
    print("| learner | " + " | ".join(f"{s} ({per})" for s in stages) + " | longest job (s) |")
    print("|---|" + "---:|" * (len(stages) + 1))
    for label in sorted(t["label"].unique()):
        d = [stages[s].get(label, []) for s in stages]
        longest = max((max(x) for x in d if x), default=float("nan"))
        print(f"| {label} | " + " | ".join(f"{sum(x):,.0f}" for x in d) + f" | {longest:,.0f} |")
    clock = "CPU" if args.cpu else "job"
    print(f"\n| stage | jobs | {clock}-seconds | " + " | ".join(f"{w} workers (h, LPT)" for w in workers)
          + " |\n|---|---:|---:|" + "---:|" * len(workers))
    every = {s: [x for v in stages[s].values() for x in v] for s in stages}
    score = every["score in-sample"] + every["score held-out"]
    rows = [(s, d) for s, d in every.items() if s != FITS]
    for name, d in [*rows, ("both score stages", score), (FITS, every[FITS])]:
        print(f"| {name} | {len(d):,} | {sum(d):,.0f} | "
              + " | ".join(f"{lpt_makespan(d, w) / 3600:.2f}" for w in workers) + " |")
    print(f"\n(simulated: longest job first on each free worker; lower bound of both score stages "
          f"on 2 workers {lower_bound(score, 2) / 3600:.2f} h)")
    print(json.dumps({s: round(sum(d)) for s, d in every.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
