"""Runner performance: a study from an empty cache with 1 and 2 workers, and a rerun with a full
cache, each timed end to end as a user runs it (a fresh `python -m dsbench study` process).

    .venv/bin/python benchmarks/runner_speed.py [study] [--cache DIR]   # default: table1

Prints a Markdown table for docs/performance.md. The 2-worker run and the rerun use ``--cache``
(default: a throw-away folder; give ``results/cache`` to fill the project's cache, which must
then be empty for the timing to mean "from an empty cache"); the 1-worker run always uses a
throw-away cache.
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time


def timed(cmd: list[str], cwd: str) -> float:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.stderr.write(out.stdout[-2000:] + out.stderr[-4000:])
        raise SystemExit(f"command failed: {' '.join(cmd)}")
    return time.perf_counter() - t0


def main(study: str = "table1", cache: str | None = None) -> None:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    work = tempfile.mkdtemp(prefix="dsbench-bench-")
    cache2 = os.path.abspath(cache) if cache else os.path.join(work, "cache2")
    if os.path.isdir(cache2) and os.listdir(cache2):
        raise SystemExit(f"{cache2} is not empty: the first run must start from an empty cache")
    base = [sys.executable, "-m", "dsbench", "study", study, "--tables", os.path.join(work, "t"),
            "--figures", os.path.join(work, "f")]
    res = {}
    res["empty cache, -j 2"] = timed(base + ["-j", "2", "--cache", cache2], root)
    res["full cache, -j 2 (rerun)"] = timed(base + ["-j", "2", "--cache", cache2], root)
    res["empty cache, -j 1"] = timed(base + ["-j", "1", "--cache", os.path.join(work, "cache1")], root)
    shutil.rmtree(work, ignore_errors=True)
    host = f"{platform.node()} ({os.cpu_count()} cores, Python {platform.python_version()})"
    print(f"study `{study}` on {host}\n")
    print("| run | wall time (s) |\n|---|---|")
    for k, v in res.items():
        print(f"| {k} | {v:.1f} |")
    print(f"\nspeed-up of 2 workers over 1: {res['empty cache, -j 1'] / res['empty cache, -j 2']:.2f}")


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser()
    p.add_argument("study", nargs="?", default="table1")
    p.add_argument("--cache", default=None)
    a = p.parse_args()
    main(a.study, a.cache)
