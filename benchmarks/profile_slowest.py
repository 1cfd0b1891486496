"""Profile the slowest learner end to end (fit + evaluation on one Table I case) with cProfile.

    .venv/bin/python benchmarks/profile_slowest.py [--method NAME] [--case BendedLine] [--top 25]

Without ``--method`` the learner is picked from ``results/bench/control_step.json`` (written by
``benchmarks/control_step.py`` on the same case): the largest estimated end-to-end time, fit time
+ (samples of the evaluated demos) x (median single-point step), since ``dsbench.scoring.evaluate``
rolls each demo out one point per step. Without that file it falls back to ``--fallback``.

Prints the fit and evaluation wall times, then the functions with the largest own time
(``tottime``) and the largest cumulative time, grouped into fit and evaluation.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from control_step import machine_info, make_learner, single_thread  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STEP_JSON = os.path.join(ROOT, "results", "bench", "control_step.json")


def pick_slowest(case: str, fallback: str) -> tuple[str, str]:
    """(method, why) from control_step.json: max of fit + eval samples x single step."""
    if not os.path.exists(STEP_JSON):
        return fallback, f"no {os.path.relpath(STEP_JSON, ROOT)}; fallback"
    with open(STEP_JSON) as f:
        data = json.load(f)
    if data.get("case") != case or not data.get("results"):
        return fallback, f"{os.path.relpath(STEP_JSON, ROOT)} is for another case; fallback"
    import dsbench

    demos = dsbench.load_case(case, "paper")
    n_steps = sum(tr.T - 1 for tr in demos.trajectories)
    # rollouts evaluate velocity on (1, d) batches, not control_step
    est = {r["method"]: r.get("fit_cpu_s", r["fit_s"])
           + n_steps * r.get("velocity_single_median_us", r["single_median_us"]) * 1e-6
           for r in data["results"]}
    name = max(est, key=est.get)
    ranking = ", ".join(f"{k} {v:.0f} s" for k, v in sorted(est.items(), key=lambda kv: -kv[1]))
    return name, f"estimated end to end (fit + {n_steps} steps x single step): {ranking}"


def profile_stats(pr: cProfile.Profile, key: str, top: int) -> str:
    s = io.StringIO()
    st = pstats.Stats(pr, stream=s)
    st.strip_dirs().sort_stats(key).print_stats(top)
    text = s.getvalue()
    # keep the table, drop pstats' header noise
    i = text.find("   ncalls")
    return text[i:] if i >= 0 else text


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", default=None)
    ap.add_argument("--fallback", default="fdm-ds")
    ap.add_argument("--case", default="BendedLine")
    ap.add_argument("--top", type=int, default=20)
    a = ap.parse_args(argv)
    single_thread()
    import dsbench
    from dsbench.scoring.evaluate import evaluate

    name, why = (a.method, "given with --method") if a.method else pick_slowest(a.case, a.fallback)
    print(machine_info() + "\n")
    print(f"Profiling `{name}` on `{a.case}` (paper protocol): {why}.\n")
    demos = dsbench.load_case(a.case, "paper")
    learner, params = make_learner(name, a.case)
    pr_fit, pr_eval = cProfile.Profile(), cProfile.Profile()
    t0, c0 = time.perf_counter(), time.process_time()
    pr_fit.enable()
    learner.fit(demos)
    pr_fit.disable()
    t_fit, c_fit = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    pr_eval.enable()
    rows, _ = evaluate(learner, demos)
    pr_eval.disable()
    t_eval, c_eval = time.perf_counter() - t0, time.process_time() - c0
    print(f"settings {params}; fit {c_fit:.1f} s CPU ({t_fit:.1f} s wall), evaluation {c_eval:.1f} s CPU "
          f"({t_eval:.1f} s wall) for {len(rows)} demos, under cProfile (which adds overhead per call)\n")
    for label, pr in (("fit", pr_fit), ("evaluation", pr_eval)):
        for key in ("tottime", "cumulative"):
            print(f"--- {label}: top {a.top} by {key} ---")
            print(profile_stats(pr, key, a.top))


if __name__ == "__main__":
    main()
