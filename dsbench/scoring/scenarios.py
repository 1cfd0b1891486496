"""The scenarios of Sec. VI (Figs. 17 and 19) as closed-loop runs, a pure function of the case
(run by :mod:`dsbench.scoring.closed_loop`, one job per scenario).

- ``reproduction``: from every selected demo's start configuration (Fig. 17c, Fig. 19);
- ``new_starts``: from 4 seeded starts the demos do not contain (Fig. 17d): in task space drawn
  like the demos' starts but wider (lateral radius 0.1-0.28 m, height 0.1-0.32 m, direction
  +-75 deg of +x2, reachable with the tool down), in joint space q_g + the demos' nominal offset
  scaled by 0.6-1.3 plus 0.2 rad noise per joint, inside the limits by 0.1 rad;
- ``moved_goal``: the first 3 selected demos' starts with the goal moved (Fig. 17e): by
  (+8, +6, 0), (-6, +8, +4), (+5, -6, -3) cm in task space, by 0.15-0.2 rad on every joint in
  joint space; the DS is queried at the state minus the moved goal;
- ``push``: the first 2 selected demos' starts with a 0.3 s push from t = 1 s (Fig. 17f): 20 N
  along +x1 on the tool link (task space), 30 N along +x2 on link 4, the elbow (joint space);
- ``cylinder`` (task space only): the reproduction starts, for a learner that takes a position
  constraint refitted with the paper's cylinder P = diag(1, 1, 0), r_thres = 0.1 m, eta = 0.1
  (Fig. 17g); for the others the reproduction paths are checked against the same cylinder.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsbench.data.robot import SCAN_OFFSET, TOOL_DOWN
from dsbench.sim.arm import SimulatedArm
from dsbench.sim.ik import IKError, solve_ik
from dsbench.sim.loop import Push

__all__ = ["Run", "SCENARIOS", "CYLINDER", "scenario_runs", "robot_meta", "N_NEW_STARTS"]

SCENARIOS = ("reproduction", "new_starts", "moved_goal", "push", "cylinder")
#: the paper's position constraint of Fig. 17(g)
CYLINDER = {"P": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]], "r_thres": 0.1, "eta": 0.1}
N_NEW_STARTS = 4
TASK_GOAL_SHIFTS = np.array([[0.08, 0.06, 0.0], [-0.06, 0.08, 0.04], [0.05, -0.06, -0.03]])
JOINT_GOAL_SHIFTS = np.array([[0.2, 0.15, -0.15, 0.15, 0.2, -0.15, 0.2],
                              [-0.2, 0.15, 0.2, -0.15, -0.2, 0.15, -0.2],
                              [0.15, -0.15, 0.15, 0.2, -0.15, 0.2, 0.15]])
PUSH_TASK = Push(start=1.0, duration=0.3, force=(20.0, 0.0, 0.0), link=6)
PUSH_JOINT = Push(start=1.0, duration=0.3, force=(0.0, 30.0, 0.0), link=3)
SCENARIO_SEED = 1000


@dataclass(frozen=True)
class Run:
    """One closed-loop run: start configuration ``q0``, goal moved by ``goal_shift`` (in the DS's
    coordinates), the demo whose start it is (full index) or None, an optional push."""

    scenario: str
    key: str
    q0: np.ndarray
    goal_shift: np.ndarray
    demo: int | None = None
    push: Push | None = None


def robot_meta(demos) -> dict:
    """The recorded geometry of a robot case (``meta['robot']``); a clear error for other cases."""
    meta = demos.meta.get("robot")
    if not meta:
        raise ValueError(f"case {demos.name!r} is not a robot case (no meta['robot'])")
    return meta


def scenario_runs(demos, arm: SimulatedArm) -> list[Run]:
    """Every run of every scenario but ``cylinder`` (which reuses the reproduction starts)."""
    meta = robot_meta(demos)
    space, d = meta["space"], demos.d
    q0s = [np.asarray(q) for q in meta["q0"]]
    zero = np.zeros(d)
    runs = [Run("reproduction", f"demo{i + 1}", q0s[i], zero, demo=i) for i in demos.indices]
    rng = np.random.default_rng(SCENARIO_SEED)
    if space == "task":
        starts = _new_task_starts(arm, rng, np.asarray(meta["x_goal"]), np.asarray(meta["q_goal"]))
        shifts, push = TASK_GOAL_SHIFTS, PUSH_TASK
    else:
        starts = _new_joint_starts(arm, rng, np.asarray(meta["q_goal"]))
        shifts, push = JOINT_GOAL_SHIFTS, PUSH_JOINT
    runs += [Run("new_starts", f"new{k + 1}", q, zero) for k, q in enumerate(starts)]
    first = list(demos.indices)
    for k, (i, s) in enumerate(zip(first[: len(shifts)], shifts)):
        shift = np.asarray(s, dtype=float)
        runs.append(Run("moved_goal", f"demo{i + 1}+goal{k + 1}", q0s[i], shift, demo=None))
    for i in first[:2]:
        runs.append(Run("push", f"demo{i + 1}+push", q0s[i], zero, demo=i, push=push))
    return runs


def _new_task_starts(arm, rng, x_goal, q_goal, n: int = N_NEW_STARTS, max_draws: int = 50):
    out = []
    while len(out) < n:
        for _ in range(max_draws):
            r0, h0 = rng.uniform(0.10, 0.28), rng.uniform(0.10, 0.32)
            ang = np.pi / 2 + rng.uniform(-5 * np.pi / 12, 5 * np.pi / 12)
            x0 = x_goal + np.array([r0 * np.cos(ang), r0 * np.sin(ang), h0])
            try:
                out.append(solve_ik(arm, x0, TOOL_DOWN, q_goal))
                break
            except IKError:
                continue
        else:  # pragma: no cover - the drawn region is reachable
            raise RuntimeError("no reachable new start in the drawn region")
    return out


def _new_joint_starts(arm, rng, q_goal, n: int = N_NEW_STARTS, margin: float = 0.1):
    out = []
    while len(out) < n:
        q = q_goal + SCAN_OFFSET * rng.uniform(0.6, 1.3) + rng.normal(0.0, 0.2, size=7)
        if np.all(q > arm.lower + margin) and np.all(q < arm.upper - margin):
            out.append(q)
    return out
