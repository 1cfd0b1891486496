"""What the score stage's reproductions would cost through each learner's one-point path.

    .venv/bin/python benchmarks/score_rollout_paths.py [--methods all] [--cases Snake,Assembly3D,Joint7D]
        [--archive results/ranking.rows.xz]

A score job reproduces every demo it scores by one Euler rollout of one point
(:func:`dsbench.scoring.evaluate.reproduce`): ``T - 1`` calls of the learner's batched
``velocity`` on a (1, d) array, each paying the batched path's fixed per-call cost. The audit
already steps its last few running starts through the learner's ``control_step`` instead
(``rollout(point_steps_up_to=...)``); this script measures what the same option would save in
the reproductions, and how far it moves their scores, without changing any job:

- every learner is fitted on the case (paper protocol, its per-case settings, ``random_state``
  0), its one-point path is built by one warm-up call of each path (numba kernels load from the
  on-disk cache or compile there, not timed);
- each demo is reproduced twice, through ``velocity`` (what a score job does) and through
  ``control_step`` (``point_steps_up_to=1``), each timed in CPU seconds of this thread;
- the two reproductions are compared: largest relative difference of SEA and DTWD, the largest
  distance between the two paths over the demos' extent, and whether every rollout ended in the
  same status.

With ``--archive`` (the ranking's rows), a second table puts the measured ratios against the
ranking's own jobs: per learner its CPU seconds (``job_cpu``), the share of its jobs' wall time
spent scoring (``eval_time``: the reproductions and the metrics on them), the scoring's CPU
seconds at that share, and what they would be with the reproductions ``ratio`` times cheaper
(the sampled cases' ratio, weighted by their batched time): an **estimate**, which assumes the
scoring is all reproduction.

Prints Markdown tables; the raw numbers go to ``results/bench/score_rollout_paths.json``.
A learner whose ``control_step`` is ``velocity`` (no one-point path) shows a ratio near 1.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

from control_step import learner_names, machine_info, make_learner, single_thread  # noqa: E402


def _rel(a: float, b: float) -> float:
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def measure(name: str, case: str) -> dict:
    """Fit ``name`` on ``case`` and reproduce every demo through both paths (module doc)."""
    import dsbench
    from dsbench.scoring.evaluate import reproduce, shape_errors
    from dsbench.scoring.rollout import rollout

    demos = dsbench.load_case(case, "paper")
    learner, _ = make_learner(name, case)
    learner.fit(demos)
    x0 = demos.trajectories[0].pos[0]
    learner.control_step(x0)  # builds the one-point path
    learner.velocity(x0[None])  # and loads (or compiles) a batched path's kernels: neither is timed
    extent = float(np.max(np.ptp(np.concatenate([t.pos for t in demos.trajectories]), axis=0)))
    out = {"method": name, "case": case, "own_step": bool(getattr(learner, "has_own_control_step", False)),
           "batched_cpu": 0.0, "point_cpu": 0.0, "sea_rel": 0.0, "dtwd_rel": 0.0, "path_rel": 0.0,
           "same_status": True, "demos": len(demos.trajectories)}
    for tr in demos.trajectories:
        t0 = time.thread_time()
        batched = reproduce(learner, tr)
        t1 = time.thread_time()
        point = rollout(learner, tr.pos[0], tr.dt, tr.T - 1, point_steps_up_to=1)
        t2 = time.thread_time()
        out["batched_cpu"] += t1 - t0
        out["point_cpu"] += t2 - t1
        a, b = batched.path[:, 0, :], point.path[:, 0, :]
        out["same_status"] &= bool(batched.status[0] == point.status[0])
        if np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
            ea, eb = shape_errors(a, tr), shape_errors(b, tr)
            out["sea_rel"] = max(out["sea_rel"], _rel(ea["sea"], eb["sea"]))
            out["dtwd_rel"] = max(out["dtwd_rel"], _rel(ea["dtwd"], eb["dtwd"]))
            out["path_rel"] = max(out["path_rel"], float(np.max(np.abs(a - b))) / extent)
        else:
            out["path_rel"] = float("nan")
    return out


def against_archive(path: str, results: list[dict]) -> list[dict]:
    """Per learner: the archive's CPU seconds, scoring share and the estimated saving (module doc)."""
    from collections import defaultdict

    from dsbench.report.artefacts import job_seconds
    from dsbench.run.cache import archived_results, read_archive

    by_job, _ = archived_results(read_archive(path, any_platform=True))
    sums: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for job, res in by_job.items():
        if not res.rows:
            continue
        s = sums[job.method]
        s["jobs"] += 1
        s["cpu"] += job_seconds(res, "job_cpu")
        s["wall"] += job_seconds(res, "job_time")
        s["eval"] += sum(float(r.get("eval_time") or 0.0) for r in res.rows)
    out = []
    for method, s in sorted(sums.items()):
        mine = [r for r in results if r["method"] == method and "error" not in r]
        batched, point = sum(r["batched_cpu"] for r in mine), sum(r["point_cpu"] for r in mine)
        ratio = batched / point if point > 0 else float("nan")
        eval_cpu = s["cpu"] * s["eval"] / s["wall"]
        out.append({"method": method, "jobs": int(s["jobs"]), "cpu": s["cpu"],
                    "eval_share": s["eval"] / s["wall"], "eval_cpu": eval_cpu, "ratio": ratio,
                    "eval_cpu_point": eval_cpu / ratio if ratio == ratio else float("nan")})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", default=None, help="comma list of learners (default: all)")
    ap.add_argument("--cases", default="Snake,Assembly3D,Joint7D", help="comma list of cases")
    ap.add_argument("--archive", default=None, help="the ranking's rows-only archive, for the estimate")
    args = ap.parse_args(argv)
    if args.archive is not None and not os.path.isfile(args.archive):
        raise SystemExit(f"--archive {args.archive}: no such file")
    single_thread()
    names = learner_names(args.methods)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    print(machine_info() + "\n")
    results = []
    for name in names:
        for case in cases:
            try:
                results.append(measure(name, case))
            except Exception as e:  # one learner's failure is a row, not the end of the run
                results.append({"method": name, "case": case, "error": f"{type(e).__name__}: {e}"})
            print(f"  {name} {case} done", file=sys.stderr)
    print("| learner | case | one-point path | reproductions through `velocity`, CPU s | through "
          "`control_step`, CPU s | ratio | max rel. diff SEA | max rel. diff DTWD | max path diff / "
          "extent | same statuses |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---|")
    for r in results:
        if "error" in r:
            print(f"| {r['method']} | {r['case']} | error: {r['error']} |||||||")
            continue
        print(f"| {r['method']} | {r['case']} | {'yes' if r['own_step'] else 'no'} | "
              f"{r['batched_cpu']:.3f} | {r['point_cpu']:.3f} | "
              f"{r['batched_cpu'] / max(r['point_cpu'], 1e-9):.1f} | {r['sea_rel']:.1e} | "
              f"{r['dtwd_rel']:.1e} | {r['path_rel']:.1e} | {'yes' if r['same_status'] else 'no'} |")
    estimate = against_archive(args.archive, results) if args.archive else []
    if estimate:
        print(f"\nAgainst the jobs of {args.archive} (scoring CPU at its share of the jobs' wall "
              "time; with the one-point path: divided by the ratio above, an estimate):\n")
        print("| learner | jobs | CPU s | scoring share of wall | scoring CPU s | ratio (sampled) "
              "| scoring CPU s, one-point (est.) |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for e in estimate + [{"method": "all", "jobs": sum(e["jobs"] for e in estimate),
                              "cpu": sum(e["cpu"] for e in estimate), "eval_share": float("nan"),
                              "eval_cpu": sum(e["eval_cpu"] for e in estimate), "ratio": float("nan"),
                              "eval_cpu_point": sum(e["eval_cpu_point"] for e in estimate)}]:
            print(f"| {e['method']} | {e['jobs']:,} | {e['cpu']:,.0f} | {e['eval_share']:.2f} | "
                  f"{e['eval_cpu']:,.0f} | {e['ratio']:.1f} | {e['eval_cpu_point']:,.0f} |")
    os.makedirs(os.path.join(ROOT, "results", "bench"), exist_ok=True)
    with open(os.path.join(ROOT, "results", "bench", "score_rollout_paths.json"), "w") as f:
        json.dump({"machine": machine_info(), "results": results, "estimate": estimate}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
