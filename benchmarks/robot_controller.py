"""The simulated arm's controller, measured (the numbers of docs/robot.md, "Controller").

    .venv/bin/python benchmarks/robot_controller.py

Prints: the largest eigenvalue of M(q)^-1 D dt of a constant diagonal joint impedance scaled by
the home posture's inertias (against the inertia-shaped impedance the controller uses, where it
is D dt) at four postures; the tracking of a known joint-space DS (qdot = -(q - q_g)) and of a
straight task-space line (xdot = -(x - x_g)); the deflection and recovery under a 20 N push;
the simulation cost per 5 ms control step; the last three without and with the acceleration
feed-forward.
"""

from __future__ import annotations

import os
import time

import numpy as np

for _k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

from dsbench.data.robot import REST_POSTURE, TOOL_DOWN  # noqa: E402
from dsbench.scoring.loop_measures import push_response  # noqa: E402
from dsbench.sim.arm import PHYSICS_DT, SimulatedArm  # noqa: E402
from dsbench.sim.controller import ImpedanceGains  # noqa: E402
from dsbench.sim.ik import solve_ik  # noqa: E402
from dsbench.sim.loop import Push, run_loop  # noqa: E402

POSTURES = {
    "rest": REST_POSTURE,
    "bent": np.array([0.3, 0.6, 0.0, -1.5, 0.0, 1.0, 0.0]),
    "stretched": np.array([0.0, 0.2, 0.0, -0.5, 0.0, 0.5, 0.0]),
    "zero": np.zeros(7),
}


def gain_stability(arm: SimulatedArm, gains: ImpedanceGains) -> None:
    m_home = np.diag(arm.mass_matrix(REST_POSTURE))
    D_diag = np.diag(gains.D * m_home)
    print(f"damping D = {gains.D:.0f} 1/s (omega = {gains.omega:.0f} rad/s, zeta = {gains.zeta}); "
          f"inertia diagonal at rest: {np.array2string(m_home, precision=4)} kg m^2")
    print("| posture | constant diagonal: max eig M^-1 D dt | inertia-shaped: D dt |")
    print("|---|---:|---:|")
    for name, q in POSTURES.items():
        M = arm.mass_matrix(q)
        ev = np.max(np.linalg.eigvals(np.linalg.solve(M, D_diag)).real) * PHYSICS_DT
        print(f"| {name} | {ev:.3f} | {gains.D * PHYSICS_DT:.3f} |")


def joint_tracking(arm: SimulatedArm, gains: ImpedanceGains) -> None:
    off = np.array([0.5, -0.3, 0.4, 0.3, -0.4, 0.3, 0.5])
    t0 = time.perf_counter()
    res = run_loop(arm, lambda s, t: -(s.q - REST_POSTURE), REST_POSTURE + off, 3.0, "joint", gains=gains)
    wall = time.perf_counter() - t0
    exact = REST_POSTURE + off * np.exp(-res.t)[:, None]
    err = np.linalg.norm(res.q - exact, axis=1)
    resid = np.linalg.norm(res.qd + (res.q - REST_POSTURE), axis=1)
    k = int(np.argmax(err))
    print(f"[feedforward {gains.feedforward}] joint DS qdot = -(q - q_g),"
          f" |q0 - q_g| = {np.linalg.norm(off):.3f} rad, 3 s: max |q - q_exact| "
          f"{err.max():.4f} rad at t = {res.t[k]:.3f} s, {err[res.t > 0.5].max():.4f} rad after 0.5 s; "
          f"max |qdot - f(q)| after 0.2 s {resid[res.t > 0.2].max():.4f} rad/s; "
          f"{1e3 * wall / (len(res.t) - 1):.2f} ms wall per control step")


def task_tracking(arm: SimulatedArm, gains: ImpedanceGains) -> None:
    xg = np.array([0.55, 0.0, 0.2])
    q_goal = solve_ik(arm, xg, TOOL_DOWN, REST_POSTURE)
    x0 = xg + np.array([-0.1, 0.12, 0.15])
    q0 = solve_ik(arm, x0, TOOL_DOWN, q_goal)

    def ds(s, t):
        return -(s.x - xg)

    t0 = time.perf_counter()
    free = run_loop(arm, ds, q0, 4.0, "task", gains=gains, axis_des=TOOL_DOWN, q_rest=REST_POSTURE)
    wall = time.perf_counter() - t0
    d = free.x - xg
    u = (x0 - xg) / np.linalg.norm(x0 - xg)
    off_line = np.linalg.norm(d - (d @ u)[:, None] * u, axis=1)
    exact = (x0 - xg) * np.exp(-free.t)[:, None]
    print(f"[feedforward {gains.feedforward}] task DS xdot = -(x - x_g),"
          f" |x0 - x_g| = {np.linalg.norm(x0 - xg):.3f} m, 4 s: max distance to "
          f"the straight line {1e3 * off_line.max():.2f} mm, max |x - x_exact| "
          f"{1e3 * np.linalg.norm(d - exact, axis=1).max():.2f} mm; "
          f"{1e3 * wall / (len(free.t) - 1):.2f} ms wall per control step")
    push = Push(start=0.5, duration=0.3, force=(20.0, 0.0, 0.0), link=6)
    pushed = run_loop(arm, ds, q0, 4.0, "task", gains=gains, axis_des=TOOL_DOWN, q_rest=REST_POSTURE,
                      push=push)
    dev, rec = push_response(pushed.t, pushed.x - xg, free.x - xg, push.start, push.end, 0.005)
    print(f"[feedforward {gains.feedforward}] push 20 N along x1 on the tool link, 0.5-0.8 s:"
          f" deviation {100 * dev:.1f} cm from the unpushed "
          f"path, back within 5 mm {rec:.2f} s after the push")


def main() -> None:
    with SimulatedArm() as arm:
        gain_stability(arm, ImpedanceGains(omega=50.0))
        gain_stability(arm, ImpedanceGains())
        for ff in (False, True):
            joint_tracking(arm, ImpedanceGains(feedforward=ff))
            task_tracking(arm, ImpedanceGains(feedforward=ff))


if __name__ == "__main__":
    main()
