"""Do the sweep's score jobs give the ranking's numbers? Each against the same job in the archive.

    .venv/bin/python benchmarks/sweep_against_ranking.py --cache results/cache \
        [--archive results/ranking.rows.xz]

The sweep's score jobs (every learner, paper protocol, seed 0, in-sample) are jobs of the ranking
study too. The ranking's archive (``results/ranking.rows.xz``) holds them as computed at the
ranking's commits; the sweep's cache holds them as computed at the sweep's. For every sweep score
job stored in ``--cache``, the script matches the archived result by job (as ``report --archive``
does, whatever code computed it) and compares every column of every row but the ones that record
when, where and how fast it was computed (:data:`PROVENANCE`; ``fit_info`` without its
timings). Two runs of the same job on the
same kind of CPU give the same numbers; the script prints, per learner, how many jobs agree in
every compared column, and the first columns that differ where a job does not.
"""

from __future__ import annotations

import argparse
import json

import pandas as pd

from dsbench.run.cache import Cache, archived_results, read_archive
from dsbench.study.studies import load_study

#: columns recording the computation, not its result (times, commit, versions, platform, the
#: fitted components' cache keys)
PROVENANCE = frozenset({"fit_time", "eval_time", "job_time", "job_cpu", "git_commit", "versions",
                        "platform", "components", "component_source", "fit_source"})


def _untimed(value):
    """A ``fit_info`` JSON without its timings (keys naming a time or seconds), for comparison."""
    def strip(o):
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if "time" not in k and "seconds" not in k}
        return [strip(v) for v in o] if isinstance(o, list) else o
    return json.dumps(strip(json.loads(value)), sort_keys=True) if isinstance(value, str) else value


def _differing(a: pd.DataFrame, b: pd.DataFrame) -> list[str]:
    """The compared columns in which two results' rows differ (NaN equals NaN)."""
    if len(a) != len(b):
        return ["<number of rows>"]
    cols = sorted((set(a) | set(b)) - PROVENANCE)
    out = []
    for c in cols:
        if c not in a or c not in b:
            out.append(c)
            continue
        x, y = a[c].reset_index(drop=True), b[c].reset_index(drop=True)
        if c == "fit_info":
            x, y = x.map(_untimed), y.map(_untimed)
        same = (x == y) | (x.isna() & y.isna())
        if not bool(same.all()):
            out.append(c)
    return out


def compare(cache_dir: str, archive: str) -> pd.DataFrame:
    ranked = archived_results(read_archive(archive, any_platform=True))[0]
    cache = Cache(cache_dir)
    out = []
    for row, job in load_study("sweep").jobs():
        if job.task != "score":
            continue
        here, there = cache.get(job, rows_ok=True), ranked.get(job)
        if here is None or there is None:
            continue
        a, b = pd.DataFrame(here.rows), pd.DataFrame(there.rows)
        out.append({"learner": row.label, "case": job.case,
                    "platforms": " / ".join(sorted({str(a["platform"].iloc[0]) if "platform" in a else "?",
                                                    str(b["platform"].iloc[0]) if "platform" in b else "?"})),
                    "differs": ", ".join(_differing(a, b))})
    return pd.DataFrame(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cache", default="results/cache", help="cache folder holding the sweep's jobs")
    p.add_argument("--archive", default="results/ranking.rows.xz", help="the ranking's archive")
    args = p.parse_args()
    t = compare(args.cache, args.archive)
    if t.empty:
        raise SystemExit("no sweep score job is both in the cache and in the archive")
    t["same"] = t["differs"] == ""
    print(t.groupby("learner").agg(jobs=("case", "size"), identical=("same", "sum")).to_string())
    print(f"\n{int(t['same'].sum())} of {len(t)} jobs identical in every compared column")
    bad = t[~t["same"]]
    if len(bad):
        print(bad[["learner", "case", "platforms", "differs"]].to_string(index=False))


if __name__ == "__main__":
    main()
