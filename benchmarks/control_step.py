"""Control-loop cost of every learner: one ``control_step`` call at one point, and batched.

    .venv/bin/python benchmarks/control_step.py [--case BendedLine] [--methods neum,seds]
                                                [--calls 2000] [--batch 1000] [--fit-timeout 300]

Every learner of ``dsbench.methods(kind="learner")`` is fitted on a Table I case with the paper
protocol and its per-case settings (``dsbench.study.configs.case_params``), then timed:

- single: ``control_step(x)`` at one query point x (d,), the learner interface's one-point call
  (:meth:`dsbench.api.base.DSLearner.control_step`; the full control step, stabilisation
  included: for the NEUM learner the GPR original DS, the energy gradient and the correction
  (49)), the median and 99th percentile over ``--calls`` calls cycling over 100 points taken
  from the demonstrations, after the first call (timed apart: it builds the one-point step and,
  for the numba kernels, compiles them); ``velocity`` at one point (a (1, d) batch, the general
  path) beside it, over a quarter of the calls; the largest relative difference of the two;
- batched: ``velocity`` over ``--batch`` points drawn in 1.2x the demos' box, the median over
  repeats divided by the number of points.

Then the NEUM learner's step is split into its parts, and the closed-form correction (49) is
compared with the cvxopt QP (46)-(47) at the same points (time per point, max |u_cf - u_qp|).

Prints Markdown tables (for docs/performance.md). Timings use ``time.perf_counter_ns``; run
single-threaded (the Makefile's ``bench`` target sets OMP/MKL/OPENBLAS_NUM_THREADS=1).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PERIOD_US = 5000.0  # the paper's control period, 5 ms


# --- shared helpers (also imported by scaling.py and profile_slowest.py) -----------------------
def single_thread() -> None:
    """Pin BLAS and torch to one thread (the machine is shared)."""
    for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(k, "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def machine_info() -> str:
    """One Markdown paragraph: cores, CPU model, load, Python and library versions."""
    import cvxopt
    import scipy
    import sklearn
    import torch

    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    threads = {k: os.environ.get(k, "unset") for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    return (
        f"Machine: {os.cpu_count()} cores (`nproc`), {cpu}; load average at start "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1/5/15 min); Python {platform.python_version()}, "
        f"numpy {np.__version__}, scipy {scipy.__version__}, scikit-learn {sklearn.__version__}, "
        f"torch {torch.__version__} ({torch.get_num_threads()} thread), cvxopt {cvxopt.__version__}; "
        f"{', '.join(f'{k}={v}' for k, v in threads.items())}."
    )


def learner_names(methods: str | None = None) -> list[str]:
    import dsbench

    avail = [m.name for m in dsbench.methods(kind="learner") if m.available]
    if not methods:
        return avail
    want = [s.strip() for s in methods.split(",") if s.strip()]
    bad = [w for w in want if w not in avail]
    if bad:
        raise SystemExit(f"unknown or unavailable learner(s) {bad}; available: {avail}")
    return want


def make_learner(name: str, case: str, **extra: Any):
    """An unfitted learner with the case's configured hyperparameters (random_state 0 if it has one)."""
    import dsbench
    from dsbench.study.configs import case_params

    params = case_params(name, case)
    params.update(extra)
    cls = dsbench.method_info(name).cls
    if "random_state" in cls._get_param_names() and "random_state" not in params:
        params["random_state"] = 0
    return dsbench.get_method(name, **params), params


def _child(conn, fn, args, cpu_limit) -> None:
    try:
        import resource

        soft = int(np.ceil(cpu_limit))
        _, hard = resource.getrlimit(resource.RLIMIT_CPU)
        resource.setrlimit(resource.RLIMIT_CPU, (soft, hard))  # SIGXCPU ends the child
    except (ImportError, ValueError, OSError):  # no rlimit here: the wall limit still applies
        pass
    try:
        conn.send(("ok", fn(*args)))
    except BaseException as e:  # report any failure to the parent, never hang it
        conn.send(("error", f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=3)}"))
    finally:
        conn.close()


def _cpu_seconds(pid: int) -> float | None:
    """utime + stime of a live process from /proc (Linux), else None."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def run_limited(fn: Callable, args: tuple, cpu_limit: float, wall_factor: float = 10.0) -> tuple[str, Any]:
    """Run ``fn(*args)`` in a forked child limited to ``cpu_limit`` s of CPU (and ``wall_factor`` x
    that of wall time, as the machine may be shared); ("ok", result) | ("error", msg) |
    ("timeout", CPU seconds used or None).
    """
    import signal

    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(child, fn, args, cpu_limit), daemon=True)
    p.start()
    child.close()
    out: tuple[str, Any] = ("timeout", None)
    if parent.poll(cpu_limit * wall_factor):
        try:
            out = parent.recv()
        except EOFError:
            p.join(5.0)
            sigxcpu = getattr(signal, "SIGXCPU", None)
            if sigxcpu is not None and p.exitcode == -sigxcpu:
                out = ("timeout", None)
            else:
                out = ("error", f"child died (exit code {p.exitcode})")
    p.join(1.0)
    if p.is_alive():
        if out[0] == "timeout":
            out = ("timeout", _cpu_seconds(p.pid))
        p.terminate()
        p.join()
    return out


def time_calls(
    f: Callable[[np.ndarray], Any], points: np.ndarray, n_calls: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-call (wall, thread CPU) times (s) of ``f(points[i % len(points)])`` over ``n_calls`` calls.

    The CPU time (``CLOCK_THREAD_CPUTIME_ID``) is what the call costs on an idle core; the wall
    time also counts waiting for the core when the machine is shared.
    """
    for i in range(min(20, n_calls)):
        f(points[i % len(points)])
    wall, cpu = np.empty(n_calls), np.empty(n_calls)
    clock, tclock = time.perf_counter_ns, time.thread_time_ns
    for i in range(n_calls):
        x = points[i % len(points)]
        c0 = tclock()
        t0 = clock()
        f(x)
        wall[i] = clock() - t0
        cpu[i] = tclock() - c0
    return wall * 1e-9, cpu * 1e-9


def time_batch(f: Callable[[np.ndarray], Any], X: np.ndarray, min_time: float = 0.5) -> tuple[float, float]:
    """Median (wall, thread CPU) time (s) of ``f(X)`` over repeats (>= 3, about ``min_time`` s of CPU)."""
    f(X)
    c0 = time.thread_time()
    f(X)
    one = max(time.thread_time() - c0, 1e-6)
    reps = int(np.clip(min_time / one, 3, 200))
    wall, cpu = [], []
    for _ in range(reps):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        f(X)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def timed_fit(learner, *args) -> tuple[float, float]:
    """(wall, process CPU) seconds of ``learner.fit(*args)``."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    learner.fit(*args)
    return time.perf_counter() - t0, time.process_time() - c0


def query_points(demos, n: int = 100) -> np.ndarray:
    """``n`` single query points (1, d) spread along the demonstrations."""
    P = np.concatenate([tr.pos for tr in demos.trajectories])
    idx = np.linspace(0, len(P) - 1, n).astype(int)
    return P[idx][:, None, :]


def box_points(demos, n: int, factor: float = 1.2, seed: int = 0) -> np.ndarray:
    lo, hi = demos.box(factor)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, demos.d))


# --- the benchmark -----------------------------------------------------------------------------
def _bench_one(name: str, case: str, n_calls: int, n_batch: int) -> dict[str, Any]:
    import dsbench

    single_thread()
    demos = dsbench.load_case(case, "paper")
    learner, params = make_learner(name, case)
    fit_s, fit_cpu = timed_fit(learner, demos)
    Q = query_points(demos)  # (100, 1, d): one-point batches for velocity
    P = Q[:, 0, :]  # (100, d): single points for control_step
    c0 = time.thread_time()
    learner.control_step(P[0])
    first_ms = (time.thread_time() - c0) * 1e3
    step = learner.__dict__.get("_step")
    path = "velocity" if getattr(step, "__func__", None) is dsbench.DSLearner._batched_step else "one-point"
    tw, tc = time_calls(learner.control_step, P, n_calls)
    _, vc = time_calls(learner.velocity, Q, max(n_calls // 4, 1))
    ref = np.concatenate([learner.velocity(q) for q in Q])
    new = np.stack([learner.control_step(x) for x in P])
    rel = float(np.max(np.abs(new - ref)) / max(np.max(np.abs(ref)), 1e-300))
    hot = hot_spots(learner.control_step, P)
    X = box_points(demos, n_batch)
    bw, bc = time_batch(learner.velocity, X)
    v = learner.velocity(X)
    if not np.all(np.isfinite(v)):
        raise RuntimeError(f"{name}: non-finite velocity on the batch")
    out = {
        "method": name,
        "params": params,
        "fit_s": fit_s,
        "fit_cpu_s": fit_cpu,
        "path": path,
        "first_call_ms": first_ms,
        "max_rel_diff": rel,
        "velocity_single_median_us": float(np.median(vc) * 1e6),
        "single_median_us": float(np.median(tc) * 1e6),
        "single_p99_us": float(np.percentile(tc, 99) * 1e6),
        "single_wall_median_us": float(np.median(tw) * 1e6),
        "single_wall_p99_us": float(np.percentile(tw, 99) * 1e6),
        "batch_per_point_us": bc / n_batch * 1e6,
        "batch_wall_per_point_us": bw / n_batch * 1e6,
        "hot_spots": hot,
    }
    if name in ("neum", "neum-ds"):
        out["neum_parts"] = neum_parts(learner, demos, Q, n_calls)
        out["neum_fused_rel_diff"] = fused_difference(learner, demos, Q)
        out["qp_vs_closed_form"] = qp_vs_closed_form(learner, demos)
    return out


def hot_spots(f: Callable[[np.ndarray], Any], Q: np.ndarray, n_calls: int = 300, top: int = 3) -> str:
    """The functions with the largest own time in ``n_calls`` single-point calls (cProfile)."""
    import cProfile
    import pstats

    pts = [Q[i % len(Q)] for i in range(n_calls)]
    pr = cProfile.Profile()
    pr.enable()
    for x in pts:
        f(x)
    pr.disable()
    st = pstats.Stats(pr)
    total = sum(v[2] for v in st.stats.values()) or 1.0
    rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:top]
    out = []
    for (file, _line, func), v in rows:
        where = func if file == "~" else f"{os.path.basename(file)}:{func}"
        out.append(f"{where} {100 * v[2] / total:.0f} %")
    return ", ".join(out)


def neum_parts(learner, demos, Q: np.ndarray, n_calls: int) -> dict[str, float]:
    """Median single-point time (us) of each piece of the NEUM control step (eq. 39, 23, 57, 49)."""
    from dsbench.models.clf import closed_form_correction

    ds = learner.ds_
    med = {}
    def cpu_median(f):
        return np.median(time_calls(f, Q, n_calls)[1])

    med["velocity (whole step)"] = cpu_median(learner.velocity)
    med["GPR o(x) (eq. 39)"] = cpu_median(learner.original_.predict)
    med["NEUM grad V (eq. 23)"] = cpu_median(learner.energy_.grad)
    G1 = learner.energy_.grad(Q[0])
    med["rho (eq. 57)"] = cpu_median(lambda x: ds.rho(x, G1))
    O1, r1 = learner.original_.predict(Q[0]), ds.rho(Q[0], G1)
    med["closed-form u (eq. 49)"] = cpu_median(lambda x: closed_form_correction(O1, G1, r1))
    fused = fused_neum_step(learner, demos)
    if fused is not None:
        med["control_step (one-point path of the learner)"] = cpu_median(fused)
    return {k: float(v * 1e6) for k, v in med.items()}


def fused_difference(learner, demos, Q: np.ndarray) -> float | None:
    """max |fused(x) - velocity(x)| / max |velocity(x)| over the query points."""
    fused = fused_neum_step(learner, demos)
    if fused is None:
        return None
    ref = np.concatenate([learner.velocity(q) for q in Q])
    new = np.stack([fused(q) for q in Q])
    return float(np.max(np.abs(new - ref)) / np.max(np.abs(ref)))


def fused_neum_step(learner, demos) -> Callable[[np.ndarray], np.ndarray] | None:
    """The NEUM learner's fused one-point step, ``NEUMLearner.control_step`` (eq. 39, 23, the speed
    bound and 49 for one point; equal to ``velocity`` to rounding, tested in tests/test_neum.py);
    None when a position constraint is set (then ``control_step`` falls back to ``velocity``)."""
    if learner.ds_.position_constraint is not None:
        return None
    return learner.control_step


def qp_vs_closed_form(learner, demos, n: int = 400) -> dict[str, float]:
    """Closed form (49) vs the cvxopt QP (46)-(47), per point, on ``n`` points in 1.5x the box."""
    from dsbench.models.clf import closed_form_correction, solve_qp_correction

    ds = learner.ds_
    X = box_points(demos, n, factor=1.5, seed=1)
    _, O, G, rho = ds._parts(X)
    t_cf_batch = time_batch(lambda _: closed_form_correction(O, G, rho), X)[1] / n
    rows = [(O[i : i + 1], G[i : i + 1], rho[i : i + 1]) for i in range(n)]

    def each(f):
        t0 = time.thread_time()
        res = [f(*r) for r in rows]
        return (time.thread_time() - t0) / n, np.concatenate(res)

    each(closed_form_correction)
    t_cf_single, u_cf = each(closed_form_correction)
    t_qp, u_qp = each(solve_qp_correction)
    active = np.any(u_cf != 0, axis=1)
    t_qp_active = 0.0
    if active.any():
        t0 = time.thread_time()
        for i in np.flatnonzero(active):
            solve_qp_correction(*rows[i])
        t_qp_active = (time.thread_time() - t0) / active.sum()
    return {
        "n_points": n,
        "n_active": int(active.sum()),
        "cf_single_us": t_cf_single * 1e6,
        "cf_batch_us": t_cf_batch * 1e6,
        "qp_us": t_qp * 1e6,
        "qp_active_us": t_qp_active * 1e6,
        "max_abs_diff": float(np.max(np.abs(u_cf - u_qp))),
        "max_abs_u": float(np.max(np.abs(u_cf))),
    }


def report(results: list[dict[str, Any]], case: str, failures: dict[str, str]) -> str:
    lines = [
        f"Case `{case}`, paper protocol, per-case settings from `configs/`. Single = `control_step(x)` at "
        f"one point per call, median and p99 over calls of the thread CPU time (wall-clock median in "
        f"brackets); path = the learner's one-point kernels or its `velocity`; first call = building the "
        f"step (and compiling numba kernels), ms; velocity(x) = the general path at one point, median; "
        f"diff = max |control_step - velocity| / max |velocity|; batched = one `velocity` call on 1000 "
        f"points, CPU time per point; fit = wall (CPU) seconds.\n",
        "| learner | fit (s) | path | control_step, median (us) | p99 (us) | % of 5 ms | first call (ms) "
        "| velocity(x), median (us) | diff | batched, per point (us) "
        "| largest own time in the single step (cProfile) |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in sorted(results, key=lambda r: r["single_median_us"]):
        lines.append(
            f"| {r['method']} | {r['fit_s']:.1f} ({r['fit_cpu_s']:.1f}) | {r['path']} | "
            f"{r['single_median_us']:.1f} ({r['single_wall_median_us']:.1f}) | {r['single_p99_us']:.1f} | "
            f"{100 * r['single_median_us'] / PERIOD_US:.2f} | {r['first_call_ms']:.1f} | "
            f"{r['velocity_single_median_us']:.1f} | {r['max_rel_diff']:.1e} | {r['batch_per_point_us']:.3g} "
            f"| {r.get('hot_spots', '')} |"
        )
    for k, why in failures.items():
        lines.append(f"| {k} | {why} | | | | | | | | | |")
    over = [r["method"] for r in results if r["single_median_us"] >= 0.01 * PERIOD_US]
    lines.append("\nAll learners under 1 % of 5 ms (50 us) at the median." if not over else
                 f"\nOver 1 % of 5 ms (50 us) at the median: {', '.join(over)}.")
    neum = next((r for r in results if r["method"] in ("neum", "neum-ds")), None)
    if neum is not None:
        s = neum["velocity_single_median_us"]
        f = neum["neum_parts"].get("control_step (one-point path of the learner)")
        verdict = "meets" if s < 0.01 * PERIOD_US else "does NOT meet"
        lines += [
            f"\nNEUM general `velocity(x)` at one point {s:.1f} us = {100 * s / PERIOD_US:.2f} % of 5 ms: "
            f"{verdict} the 1 % (50 us) target"
            + ("." if f is None else
               f"; the learner's control step `control_step(x)` {f:.1f} us = {100 * f / PERIOD_US:.2f} %: "
               f"{'meets' if f < 0.01 * PERIOD_US else 'does NOT meet'} it.") + "\n",
            "| NEUM step part (one point) | CPU median (us) |",
            "|---|---:|",
        ]
        lines += [f"| {k} | {v:.1f} |" for k, v in neum["neum_parts"].items()]
        if neum.get("neum_fused_rel_diff") is not None:
            rel = neum["neum_fused_rel_diff"]
            lines.append(f"\n`control_step` agrees with `velocity` to {rel:.1e} (relative, max).")
        q = neum["qp_vs_closed_form"]
        lines += [
            f"\nCorrection on {q['n_points']} points in 1.5x the box ({q['n_active']} with u != 0):\n",
            "| correction | CPU time per point (us) |",
            "|---|---:|",
            f"| closed form (49), one point per call | {q['cf_single_us']:.2f} |",
            f"| closed form (49), batched | {q['cf_batch_us']:.3f} |",
            f"| cvxopt QP (46)-(47), one point per call, all points | {q['qp_us']:.1f} |",
            f"| cvxopt QP, points with u != 0 only | {q['qp_active_us']:.1f} |",
            f"\nQP / closed form per point: {q['qp_us'] / q['cf_single_us']:.0f}x one point per call "
            f"({q['qp_active_us'] / q['cf_single_us']:.0f}x where u != 0), "
            f"{q['qp_us'] / q['cf_batch_us']:.0f}x against the batched closed form (target >= 50x); "
            f"max |u_cf - u_qp| = {q['max_abs_diff']:.2e} (max |u| = {q['max_abs_u']:.2e}).",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="BendedLine")
    ap.add_argument("--methods", default=None, help="comma-separated learners (default: every learner)")
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--fit-timeout", type=float, default=300.0, help="CPU seconds per learner (fit + timing)")
    ap.add_argument("--json", default=os.path.join(ROOT, "results", "bench", "control_step.json"))
    a = ap.parse_args(argv)
    single_thread()
    print(machine_info() + "\n")
    results, failures = [], {}
    for name in learner_names(a.methods):
        t0 = time.perf_counter()
        status, res = run_limited(_bench_one, (name, a.case, a.calls, a.batch), a.fit_timeout)
        if status == "ok":
            results.append(res)
            msg = f"# {name}: fit {res['fit_s']:.1f} s, step {res['single_median_us']:.1f} us"
            print(msg, file=sys.stderr)
        else:
            failures[name] = "timed out" if status == "timeout" else "failed"
            print(f"# {name}: {status} after {time.perf_counter() - t0:.0f} s {res or ''}", file=sys.stderr)
    print(report(results, a.case, failures))
    os.makedirs(os.path.dirname(a.json), exist_ok=True)
    with open(a.json, "w") as f:
        json.dump({"case": a.case, "results": results, "failures": failures}, f, indent=1, default=str)


if __name__ == "__main__":
    main()
