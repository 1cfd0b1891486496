"""What a full-size off-demo audit costs, per learner, and where the time goes.

Each learner is fitted on the case (paper protocol, its per-case settings, ``random_state=0``),
then audited with :func:`dsbench.scoring.audit.audit` at its defaults (7 x 7 grid + 30 draws in
each of the 1x, 2x and 3x boxes, horizon 20 demo durations), with ``m.velocity`` wrapped to count
its calls and points. Printed per learner: the audit's CPU and wall seconds, the velocity calls
and points, and each step's share of the audit's wall time (``AuditResult.step_seconds``).

    python benchmarks/audit_cost.py --methods linear,plyds,seds,fdm-ds --case Snake
    python benchmarks/audit_cost.py --methods sds-ef --case JShape_2 --reduced   # the sweep's size

``--reduced``: the sweep's audit (5 x 5 grid + 10 draws per box, horizon 10 demo durations).

The figures go to docs/performance.md ("What an audit costs") with the machine's load: a timed
test would measure the machine, not the code.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import dsbench
from dsbench.scoring.audit import audit

STEPS = ("euler_dt1", "euler_dt2", "rk45", "euler_dt10", "path_check", "demo_reproduction",
         "energy_minima")


#: the sweep's reduced audit (dsbench/resources/studies/sweep.yaml)
REDUCED = {"n_grid": 5, "n_random": 10, "horizon": 10.0}


def audit_cost(name: str, case: str, size: dict | None = None) -> dict:
    """Fit ``name`` on ``case`` and audit it, counting the velocity calls."""
    demos = dsbench.load_case(case, "paper")
    m = dsbench.get_method(name, case=case)  # class defaults and the per-case configs
    if "random_state" in m.get_params(deep=False) and m.random_state is None:
        m.set_params(random_state=0)
    m.fit(demos)
    calls, points = [0], [0]
    velocity = m.velocity

    def counted(X):
        calls[0] += 1
        points[0] += len(np.atleast_2d(X))
        return velocity(X)

    m.velocity = counted
    cpu0, t0 = time.process_time(), time.perf_counter()
    result = audit(m, demos, seed=0, **(size or {}))
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - t0
    shares = {s: result.step_seconds.get(s, 0.0) / wall for s in STEPS}
    return {"learner": name, "case": case, "cpu": cpu, "wall": wall, "calls": calls[0],
            "points": points[0], **shares}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default="linear,plyds,seds,fdm-ds")
    ap.add_argument("--case", default="Snake")
    ap.add_argument("--reduced", action="store_true", help="the sweep's audit size, not the default")
    args = ap.parse_args(argv)
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; case {args.case}; "
          f"audit size {REDUCED if args.reduced else 'default'}")
    print("| learner | audit CPU (s) | audit wall (s) | velocity calls | points | "
          + " | ".join(STEPS) + " |")
    print("|---|" + "---:|" * (5 + len(STEPS)))
    for name in args.methods.split(","):
        r = audit_cost(name.strip(), args.case, REDUCED if args.reduced else None)
        cells = [f"{r['cpu']:.1f}", f"{r['wall']:.1f}", f"{r['calls']:,}", f"{r['points'] / 1e6:.2f} M"]
        cells += [f"{100 * r[s]:.0f} %" for s in STEPS]
        print(f"| {r['learner']} | " + " | ".join(cells) + " |", flush=True)
    print(f"load average at end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
