"""Is a stall on the arm the learned DS's or the loop's? The same starts under the harness's Euler.

    .venv/bin/python benchmarks/robot_generalisation.py [--case IiwaAssembly3D] [--methods neum,clf-dm]

For each learner (per-case settings, random_state 0, the ``paper`` protocol, as
``python -m dsbench robot``) and every run of the robot scenarios without a push, prints the
distance to the goal after 10 s of the harness's Euler rollout (dt = 5 ms) from the run's start
in the DS's coordinates. With two or more learners, also the largest difference of the first
two learners' velocities on the demo points and on 2,000 seeded points of the demos' 2x box
(numbers of docs/robot.md).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

for _k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import dsbench  # noqa: E402
from dsbench.scoring.scenarios import robot_meta, scenario_runs  # noqa: E402
from dsbench.sim.arm import CONTROL_DT, SimulatedArm  # noqa: E402
from dsbench.study.configs import case_params as case_settings  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="IiwaAssembly3D")
    ap.add_argument("--methods", default="neum,clf-dm")
    args = ap.parse_args()
    demos = dsbench.load_case(args.case, "paper")
    meta = robot_meta(demos)
    fitted = {}
    for name in args.methods.split(","):
        params = {**case_settings(name, args.case), "random_state": 0}
        fitted[name] = dsbench.get_method(name, **params).fit(demos)
    with SimulatedArm() as arm:
        runs = [r for r in scenario_runs(demos, arm) if r.push is None]
        if meta["space"] == "task":
            starts = [arm.forward(r.q0)[0] - np.asarray(meta["x_goal"]) - r.goal_shift for r in runs]
        else:
            starts = [r.q0 - np.asarray(meta["q_goal"]) - r.goal_shift for r in runs]
    n_steps = int(round(10.0 / CONTROL_DT))
    for name, learner in fitted.items():
        res = dsbench.rollout(learner, np.array(starts), CONTROL_DT, n_steps)
        print(f"{name} on {args.case}: Euler, distance to the goal after 10 s")
        for r, x0, xT in zip(runs, starts, res.path[-1]):
            d0, dT = np.linalg.norm(x0), np.linalg.norm(xT)
            print(f"  {r.scenario:<13} {r.key:<14} start {d0:.3f} -> {dT:.4f}")
    names = list(fitted)
    if len(names) >= 2:
        a, b = fitted[names[0]], fitted[names[1]]
        X = np.concatenate([tr.pos for tr in demos.trajectories])
        lo, hi = demos.box(2.0)
        Y = np.random.default_rng(0).uniform(lo, hi, size=(2000, demos.d))
        on_demos = np.abs(a.velocity(X) - b.velocity(X)).max()
        in_box = np.abs(a.velocity(Y) - b.velocity(Y)).max()
        print(f"max |f_{names[0]} - f_{names[1]}|: demo points {on_demos:.3g} "
              f"(max |f| {np.abs(a.velocity(X)).max():.3g}), 2x box {in_box:.3g}")


if __name__ == "__main__":
    main()
