"""Fit time of every learner at its default settings, on a LASA shape, a 3-D and a 7-D set.

    .venv/bin/python benchmarks/fit_time.py [--methods bc,seds] [--skip neum-ds,clf-dm]
        [--cases BendedLine,Snake,Assembly3D,Joint7D] [--baseline DIR] [--repeats 1]
        [--set 'nilc-ds:max_rounds=10'] [--profile] [--fit-timeout 300] [--json PATH]

Every learner of ``dsbench.methods(kind="learner")`` is built with ``dsbench.get_method(name,
case=case)`` (the class defaults with the per-case configs of ``dsbench/resources/configs/``),
fitted on ``dsbench.load_case(case, "paper")`` and timed: wall clock (``time.perf_counter``) and
process CPU (``time.process_time``) of ``fit`` alone, scoring excluded. Each fit runs in a fresh
Python process of its own (no warm caches shared between learners, one BLAS / OpenMP / torch
thread, RLIMIT_CPU at ``--fit-timeout`` s), so a slow method cannot stall the run.

``--baseline DIR``: a second source tree of dsbench (for instance ``git archive main`` unpacked in
DIR); each fit is then run under both trees alternately in the same run, so the "before" and
"after" columns see the same machine load, and the fitted fields are compared: the velocity of
both fits at 256 fixed points in 1.2x the demos' box, max |f_after - f_before| / max |f_before|
(0 when the change leaves the fit bit-identical).

``--set NAME:k=v[,k=v]``: extra hyperparameters for one learner (a faster setting, for the
side-by-side accuracy runs in docs/performance.md). ``--profile``: also print the ten functions
with the largest cumulative time inside each fit (cProfile; its clock is the wall clock).

Targets (docs/performance.md, "Fit time of every learner"): a LASA fit under 5 s, a 7-D fit under
30 s. Prints Markdown; raw numbers to ``results/bench/fit_time.json`` (not committed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from typing import Any

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CASES = ("BendedLine", "Snake", "Assembly3D", "Joint7D")
TARGET_S = {2: 5.0, 7: 30.0}  # LASA (2-D) and 7-D targets; 3-D is held to the LASA one
SCRIPT = os.path.abspath(__file__)  # the workers run this file (run_fit)
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def target_for(d: int) -> float:
    return TARGET_S[7] if d >= 7 else TARGET_S[2]


# --- one fit, in its own process -------------------------------------------------------------
def fingerprint_points(demos, n: int = 256, factor: float = 1.2, seed: int = 12345) -> np.ndarray:
    lo, hi = demos.box(factor)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, demos.d))


def fit_once(name: str, case: str, extra: dict[str, Any], profile: bool) -> dict[str, Any]:
    """Fit ``name`` on ``case`` once: wall and CPU seconds of ``fit``, the fitted velocity at the
    fingerprint points, and (``profile``) the top of cProfile's cumulative listing."""
    import dsbench

    demos = dsbench.load_case(case, "paper")
    learner = dsbench.get_method(name, case=case, **extra)
    if "random_state" in learner.get_params(deep=False) and learner.random_state is None:
        learner.set_params(random_state=0)  # a seeded fit, so that two trees' fits compare
    pr = None
    if profile:
        import cProfile

        pr = cProfile.Profile()
        pr.enable()
    c0, t0 = time.process_time(), time.perf_counter()
    learner.fit(demos)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out: dict[str, Any] = {"wall_s": wall, "cpu_s": cpu, "d": demos.d}
    if pr is not None:
        pr.disable()
        out["profile"] = profile_top(pr)
    V = np.asarray(learner.velocity(fingerprint_points(demos)), float)
    out["fingerprint"] = V.tolist()
    info = getattr(learner, "fit_info_", {}) or {}
    out["fit_info"] = {k: info[k] for k in ("rounds", "iterations", "function_evaluations", "n_iter")
                       if k in info and np.isscalar(info[k])}
    return out


def profile_top(pr, top: int = 10) -> str:
    import io
    import pstats

    s = io.StringIO()
    pstats.Stats(pr, stream=s).strip_dirs().sort_stats("cumulative").print_stats(top)
    text = s.getvalue()
    i = text.find("   ncalls")
    return text[i:] if i >= 0 else text


def worker(argv: list[str]) -> None:
    """``--worker SRC NAME CASE EXTRA_JSON PROFILE``: one fit, its JSON on the last stdout line."""
    src, name, case, extra, profile = argv
    if src:
        sys.path.insert(0, src)
    import torch

    torch.set_num_threads(1)
    res = fit_once(name, case, json.loads(extra), profile == "1")
    import dsbench

    res["src"] = os.path.dirname(os.path.dirname(os.path.abspath(dsbench.__file__)))
    print(json.dumps(res))


def run_fit(src: str, name: str, case: str, extra: dict[str, Any], profile: bool,
            cpu_limit: float) -> dict[str, Any]:
    env = dict(os.environ, **{k: "1" for k in THREAD_VARS})

    def limit() -> None:  # in the child: SIGXCPU past the CPU limit
        import resource

        resource.setrlimit(resource.RLIMIT_CPU, (int(np.ceil(cpu_limit)), resource.RLIM_INFINITY))

    cmd = [sys.executable, SCRIPT, "--worker", src, name, case, json.dumps(extra),
           "1" if profile else "0"]
    try:
        p = subprocess.run(cmd, env=env, capture_output=True, text=True, preexec_fn=limit,
                           timeout=10 * cpu_limit)
    except subprocess.TimeoutExpired:
        return {"status": "timeout"}
    if p.returncode != 0:
        tail = (p.stderr or "").strip().splitlines()[-1:] or [f"exit {p.returncode}"]
        status = "timeout" if p.returncode in (-24, 152) else "error"  # SIGXCPU
        return {"status": status, "reason": tail[0][:200]}
    res = json.loads(p.stdout.strip().splitlines()[-1])
    res["status"] = "ok"
    return res


# --- the table -------------------------------------------------------------------------------
def rel_diff(a: list, b: list) -> float:
    A, B = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(A - B)) / max(np.max(np.abs(B)), 1e-300))


def cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return ""
    if r["status"] != "ok":
        return r["status"]
    return f"{r['wall_s']:.1f} ({r['cpu_s']:.1f})"


def met(rs: list[dict[str, Any] | None]) -> str:
    """yes / no / ?: every case's CPU time under its target."""
    ok = [r for r in rs if r is not None and r["status"] == "ok"]
    if len(ok) < len([r for r in rs if r is not None]):
        return "no"
    return "yes" if all(r["cpu_s"] < target_for(r["d"]) for r in ok) else "no"


def table(rows: dict[str, dict[str, dict[str, Any]]], cases: list[str], baseline: bool) -> str:
    head = "| learner | " + " | ".join(cases) + " | targets met |"
    lines = []
    if baseline:
        lines.append("Fit wall (CPU) s, **before → after**; Δf = max |f_after − f_before| / max |f_before| "
                     "at 256 points in 1.2× the box (0 = bit-identical fit).\n")
        head = ("| learner | " + " | ".join(f"{c} before → after | Δf" for c in cases)
                + " | targets met (after) |")
        sep = "|---|" + "---:|---:|" * len(cases) + "---|"
    else:
        lines.append("Fit wall (CPU) s.\n")
        sep = "|---|" + "---:|" * len(cases) + "---|"
    lines += [head, sep]
    for name, per_case in rows.items():
        cells = []
        for c in cases:
            after = per_case.get(c, {}).get("after")
            if baseline:
                before = per_case.get(c, {}).get("before")
                dv = ""
                if before and after and before["status"] == after["status"] == "ok":
                    dv = f"{rel_diff(after['fingerprint'], before['fingerprint']):.1e}"
                cells += [f"{cell(before)} → {cell(after)}", dv]
            else:
                cells.append(cell(after))
        verdict = met([per_case.get(c, {}).get("after") for c in cases])
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {verdict} |")
    return "\n".join(lines)


def parse_sets(items: list[str]) -> dict[str, dict[str, Any]]:
    """``NAME:k=v,k=v`` -> {NAME: {k: v}} (values parsed as YAML scalars)."""
    import yaml

    out: dict[str, dict[str, Any]] = {}
    for item in items:
        name, _, kv = item.partition(":")
        for pair in filter(None, kv.split(",")):
            k, _, v = pair.partition("=")
            out.setdefault(name.strip(), {})[k.strip()] = yaml.safe_load(v)
    return out


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        worker(argv[1:])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default=None, help="comma-separated learners (default: every learner)")
    ap.add_argument("--skip", default="", help="comma-separated learners to leave out")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--baseline", default=None, help="a second dsbench source tree to time beside this one")
    ap.add_argument("--repeats", type=int, default=1, help="fits per cell; the median CPU time is kept")
    ap.add_argument("--set", action="append", default=[], help="NAME:k=v,... extra hyperparameters")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--fit-timeout", type=float, default=300.0, help="CPU seconds per fit")
    ap.add_argument("--json", default=os.path.join(ROOT, "results", "bench", "fit_time.json"))
    a = ap.parse_args(argv)
    for k in THREAD_VARS:
        os.environ[k] = "1"
    sys.path.insert(0, HERE)
    from control_step import machine_info, single_thread

    single_thread()
    import dsbench

    names = [m.name for m in dsbench.methods(kind="learner") if m.available]
    if a.methods:
        names = [s.strip() for s in a.methods.split(",") if s.strip()]
    skip = {s.strip() for s in a.skip.split(",") if s.strip()}
    names = [n for n in names if n not in skip]
    cases = [s.strip() for s in a.cases.split(",") if s.strip()]
    extras = parse_sets(a.set)
    print(machine_info() + "\n")
    trees = [("before", os.path.abspath(a.baseline)), ("after", ROOT)] if a.baseline else [("after", ROOT)]
    rows: dict[str, dict[str, dict[str, Any]]] = {}
    t_all = time.perf_counter()
    for name in names:
        for case in cases:
            for label, src in trees:
                runs = [run_fit(src, name, case, extras.get(name, {}), a.profile, a.fit_timeout)
                        for _ in range(max(1, a.repeats))]
                ok = sorted((r for r in runs if r["status"] == "ok"), key=lambda r: r["cpu_s"])
                r = ok[len(ok) // 2] if ok else runs[0]
                rows.setdefault(name, {}).setdefault(case, {})[label] = r
                msg = cell(r) + (f" {r.get('reason', '')}" if r["status"] != "ok" else "")
                print(f"# {name} {case} {label}: {msg}", file=sys.stderr, flush=True)
                if a.profile and r.get("profile"):
                    print(f"\ncProfile of `{name}` on {case} ({label}):\n```\n{r['profile']}```\n")
    extra_txt = "; ".join(f"`{n}` with {v}" for n, v in extras.items())
    print(f"Paper protocol, `get_method(name, case=case)` defaults{'; ' + extra_txt if extra_txt else ''}; "
          f"targets: LASA and 3-D < {TARGET_S[2]:.0f} s, 7-D < {TARGET_S[7]:.0f} s of CPU. "
          f"Whole run {time.perf_counter() - t_all:.0f} s.\n")
    print(table(rows, cases, bool(a.baseline)))
    os.makedirs(os.path.dirname(a.json), exist_ok=True)
    with open(a.json, "w") as f:
        json.dump({"cases": cases, "extras": extras, "rows": rows}, f, indent=1, default=str)


if __name__ == "__main__":
    main()
