"""Does this machine reproduce the committed Table I? Its stored seed-0 jobs against the table.

    .venv/bin/python benchmarks/table1_on_this_machine.py --cache results/cache
    .venv/bin/python benchmarks/table1_on_this_machine.py --archive results/ranking.rows.xz

Table I's jobs (``study table1``) are also jobs of other studies: the ranking's and the sweep's
in-sample seed-0 jobs of the same learners are the very same jobs, with the same cache entries.
For every Table I row (learner, case) whose job is stored in ``--cache`` (from ``make table1``,
``make ranking`` or ``make sweep`` run here), the script prints the SEA and DTWD means of the
stored rows beside the committed ``tables/table1.csv`` and their relative difference, and the
floating-point platform the stored rows were computed on (``platform``; ``docs/protocol.md``:
the same code, versions and seed can give other numbers on another kind of CPU). With
``--archive`` the rows come from a rows-only archive instead (the ranking's holds every Table I
job), matched by job as ``report --archive`` matches them, whatever code computed them.
"""

from __future__ import annotations

import argparse

import pandas as pd

from dsbench.run.cache import Cache, archived_results, read_archive
from dsbench.run.machine import UNRECORDED_PLATFORM
from dsbench.study.studies import load_study


def compare(cache_dir: str, table: str = "tables/table1.csv", archive: str | None = None
            ) -> pd.DataFrame:
    committed = pd.read_csv(table)
    if archive is not None:
        stored = archived_results(read_archive(archive, any_platform=True))[0]
        lookup = stored.get
    else:
        cache = Cache(cache_dir)
        lookup = lambda job: cache.get(job, rows_ok=True)  # noqa: E731
    out = []
    for row, job in load_study("table1").jobs():
        res = lookup(job)
        ref = committed[(committed["method"] == row.label) & (committed["case"] == job.case)]
        if res is None or ref.empty:
            continue
        rows = pd.DataFrame(res.rows)
        rec = {"method": row.label, "case": job.case,
               "platform": rows["platform"].iloc[0] if "platform" in rows else UNRECORDED_PLATFORM}
        for m in ("sea", "dtwd"):
            here, then = float(rows[m].mean()), float(ref[f"{m}_mean"].iloc[0])
            rec |= {f"{m}_committed": then, f"{m}_here": here, f"{m}_rel": here / then - 1}
        out.append(rec)
    return pd.DataFrame(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cache", default="results/cache", help="cache folder holding Table I's jobs")
    p.add_argument("--archive", default=None, help="a rows-only archive to read instead of the cache")
    p.add_argument("--table", default="tables/table1.csv", help="the committed Table I")
    args = p.parse_args()
    t = compare(args.cache, args.table, args.archive)
    if t.empty:
        print(f"no Table I job is stored in {args.archive or args.cache}")
        return
    with pd.option_context("display.width", 200, "display.max_rows", 500):
        print(t.to_string(index=False, float_format=lambda v: f"{v:.6g}"))
    print("\nlargest |relative difference| per method (SEA, DTWD):")
    for method, g in t.groupby("method", sort=False):
        print(f"  {method}: {g['sea_rel'].abs().max():.2e}, {g['dtwd_rel'].abs().max():.2e} "
              f"({len(g)} cases)")


if __name__ == "__main__":
    main()
