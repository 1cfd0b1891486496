"""The simulated arm (dsbench.sim), the closed-loop scenario code (dsbench.scoring.closed_loop):
controller tracking, pushes, demo recording, statuses.

Bounds are the measured values (docs/robot.md, "Controller") with a margin, so a change to the
gains or the loop that degrades tracking fails here.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")

import dsbench  # noqa: E402
from dsbench.data.robot import REST_POSTURE, TOOL_DOWN, load_robot_case, robot_set  # noqa: E402
from dsbench.scoring import loop_measures as measures  # noqa: E402
from dsbench.sim.arm import CONTROL_DT, SimulatedArm  # noqa: E402
from dsbench.sim.controller import ImpedanceGains  # noqa: E402
from dsbench.sim.ik import solve_ik  # noqa: E402
from dsbench.sim.loop import Push, run_loop  # noqa: E402

Q_OFFSET = np.array([0.5, -0.3, 0.4, 0.3, -0.4, 0.3, 0.5])
X_GOAL = np.array([0.55, 0.0, 0.2])


@pytest.fixture(scope="module")
def arm():
    with SimulatedArm() as a:
        yield a


@pytest.fixture(scope="module")
def line_setup(arm):
    """Start and goal configurations of a straight task-space line 0.22 m long."""
    q_goal = solve_ik(arm, X_GOAL, TOOL_DOWN, REST_POSTURE)
    x0 = X_GOAL + np.array([-0.1, 0.12, 0.15])
    return x0, solve_ik(arm, x0, TOOL_DOWN, q_goal)


def line_ds(state, t):
    return -(state.x - X_GOAL)


@pytest.fixture(scope="module")
def free_line(arm, line_setup):
    return run_loop(arm, line_ds, line_setup[1], 4.0, "task", axis_des=TOOL_DOWN, q_rest=REST_POSTURE)


def test_joint_space_controller_tracks_xdot_minus_x(arm):
    """qdot = -(q - q_g) has the solution q_g + (q0 - q_g) e^-t; the arm, starting at rest,
    follows it within 0.0108 rad (measured at t = 50 ms: the start-up transient, which the
    contracting DS then shrinks as e^-t), and its velocity matches the DS at its own state
    within 1.8e-3 rad/s after 0.2 s (measured; 0.0125 without the acceleration feed-forward,
    the velocity loop's lag 1 / D = 12.5 ms times |qddot|)."""
    q0 = REST_POSTURE + Q_OFFSET
    res = run_loop(arm, lambda s, t: -(s.q - REST_POSTURE), q0, 3.0, "joint")
    assert res.status == "ok" and len(res.t) == 601
    exact = REST_POSTURE + Q_OFFSET * np.exp(-res.t)[:, None]
    err = np.linalg.norm(res.q - exact, axis=1)
    assert err.max() < 0.012
    assert err[res.t > 1.0].max() < 0.0045  # 0.0108 e^-1 = 0.0040
    resid = np.linalg.norm(res.qd + (res.q - REST_POSTURE), axis=1)
    assert resid[res.t > 0.2].max() < 0.0025
    # without the feed-forward the lag is 7x larger (the test fails if the feed-forward is lost)
    slow = run_loop(arm, lambda s, t: -(s.q - REST_POSTURE), q0, 1.0, "joint",
                    gains=ImpedanceGains(feedforward=False))
    resid_slow = np.linalg.norm(slow.qd + (slow.q - REST_POSTURE), axis=1)
    assert resid_slow[slow.t > 0.2].max() > 0.01


def test_task_space_controller_tracks_a_straight_line(arm, line_setup, free_line):
    """xdot = -(x - x_g): the tool stays within 0.11 mm of the straight line and 2.3 mm of the
    exact solution (measured; the start-up transient), and ends as the exact solution does
    (0.22 e^-4 = 4.0 mm from the goal after 4 s), the tool axis held down."""
    x0, _ = line_setup
    res = free_line
    assert res.status == "ok"
    d = res.x - X_GOAL
    u = (x0 - X_GOAL) / np.linalg.norm(x0 - X_GOAL)
    off_line = np.linalg.norm(d - (d @ u)[:, None] * u, axis=1)
    assert off_line.max() < 0.0002
    exact = (x0 - X_GOAL) * np.exp(-res.t)[:, None]
    assert np.linalg.norm(d - exact, axis=1).max() < 0.0025
    assert np.linalg.norm(d[-1] - exact[-1]) < 0.0002
    assert arm.tool_pose()[1][:, 2] @ TOOL_DOWN > np.cos(np.radians(0.1))


def test_push_deflects_the_arm_and_the_ds_brings_it_back(arm, line_setup, free_line):
    """20 N on the tool link for 0.3 s moves the tool 7.8 cm off the unpushed path (measured; the
    impedance resists with damping only); the DS returns it to within 5 mm of that path 2.70 s
    after the push (measured)."""
    _, q0 = line_setup
    free = free_line
    push = Push(start=0.5, duration=0.3, force=(20.0, 0.0, 0.0), link=6)
    pushed = run_loop(arm, line_ds, q0, 4.0, "task", axis_des=TOOL_DOWN, q_rest=REST_POSTURE, push=push)
    assert pushed.status == "ok"
    before = pushed.t < push.start
    np.testing.assert_allclose(pushed.x[before], free.x[before], atol=1e-12)  # same run until the push
    dev, rec = measures.push_response(pushed.t, pushed.x - X_GOAL, free.x - X_GOAL, push.start, push.end,
                                      0.005)
    assert 0.05 < dev < 0.12
    assert 1.0 < rec < 3.2


@pytest.fixture(scope="module")
def scan2():
    return load_robot_case("IiwaScan7D", "all-demos", n_demos=2)


def test_demo_recording_is_deterministic_and_inside_the_limits(arm, scan2):
    again = robot_set.__wrapped__("IiwaScan7D", 0, 2)  # not the cached one
    for tr, p in zip(scan2.trajectories, again.pos):
        np.testing.assert_array_equal(tr.pos, p - p[-1])
    assert again.end_offset < 1e-5
    meta = scan2.meta["robot"]
    q_goal = np.asarray(meta["q_goal"])
    for i, tr in enumerate(scan2):
        q = tr.pos + q_goal
        assert np.all(q > arm.lower + 0.1) and np.all(q < arm.upper - 0.1)
        np.testing.assert_allclose(tr.pos[0], np.asarray(meta["q0"][i]) - q_goal, atol=1e-6)
    # joint 5 holds its start for the first 40 % of the motion (it moves by the tracking lag only)
    for tr in scan2:
        assert np.ptp(tr.pos[: int(0.35 * 3.5 / CONTROL_DT), 4]) < 1e-3
    other = robot_set.__wrapped__("IiwaScan7D", 1, 1)
    assert not np.allclose(other.pos[0], again.pos[0])


def test_assembly_demos_end_with_a_vertical_insertion(arm):
    rs = robot_set("IiwaAssembly3D", 0, 2)
    assert rs.min_limit_margin >= 0.1 and rs.end_offset < 1e-5
    for p in rs.pos:
        rel = p - p[-1]
        assert measures.vertical_share(rel, radius=0.03) > 0.99
        assert np.linalg.norm(rel[0, :2]) >= 0.03 and rel[0, 2] >= 0.15


def test_robot_cases_are_in_the_catalogue():
    assert dsbench.cases("robot") == ["IiwaAssembly3D", "IiwaScan7D"]
    assert dsbench.case_info("IiwaScan7D").family == "robot"


class _Gain(dsbench.DSLearner):
    """xdot = gain * x (toward the goal for gain < 0), or a non-finite velocity."""

    def __init__(self, gain: float = -1.5, nan: bool = False):
        self.gain = gain
        self.nan = nan

    def fit(self, demos):
        self.dim_ = demos.d
        return self

    def velocity(self, X):
        X = np.atleast_2d(X)
        return np.full_like(X, np.nan) if self.nan else self.gain * X


def test_a_short_closed_loop_scenario(arm, scan2):
    """xdot = -1.5 x on the 2-demo scan set, run from demo 1's start through the scenario code."""
    from dsbench.scoring.closed_loop import Tolerances, execute, measure
    from dsbench.scoring.scenarios import scenario_runs

    learner = _Gain(-1.5).fit(scan2)
    run = scenario_runs(scan2, arm)[0]
    assert run.scenario == "reproduction" and run.demo == 0
    tol = Tolerances(horizon=6.0)
    res = execute(arm, learner, run, scan2, tol)
    out = measure(res, run, scan2, arm, tol)
    row = out.row
    assert row["status"] == "ok" and row["reached"]
    assert 0 < row["time_to_goal_s"] < 6.0 and row["final_dist"] < tol.goal_joint
    # the simulated run against the harness's own Euler rollout of the same DS
    euler = dsbench.rollout(learner, scan2[0].pos[0], CONTROL_DT, scan2[0].T - 1).path[:, 0]
    n = min(len(out.path), len(euler))
    assert np.max(np.linalg.norm(out.path[:n] - euler[:n], axis=1)) < 0.05  # measured 0.026
    assert np.isfinite(row["sea"]) and np.isfinite(row["dtwd"])
    assert row["query_mean_ms"] < 5.0 and row["limit_margin_rad"] > 0


def test_a_blow_up_or_a_bad_ds_is_a_status_row(arm, scan2):
    from dsbench.scoring.closed_loop import Tolerances, execute, measure
    from dsbench.scoring.scenarios import scenario_runs

    run = scenario_runs(scan2, arm)[0]
    tol = Tolerances(horizon=3.0)
    res = execute(arm, _Gain(20.0).fit(scan2), run, scan2, tol)
    assert res.status in ("overspeed", "joint_limit") and res.reason
    assert res.t[-1] < 3.0  # stopped early
    row = measure(res, run, scan2, arm, tol).row
    assert row["status"] == res.status and not row["reached"] and np.isnan(row["sea"])
    res = execute(arm, _Gain(nan=True).fit(scan2), run, scan2, tol)
    assert res.status == "ds_error" and "finite" in res.reason and len(res.t) == 1

    def raises(state, t):
        raise RuntimeError("solver failed")

    res = run_loop(arm, raises, np.asarray(scan2.meta["robot"]["q0"][0]), 1.0, "joint")
    assert res.status == "ds_error" and "solver failed" in res.reason


def test_measures_by_hand():
    # an L-shaped approach: x1 from 6 cm to 0 in 1 cm steps at x3 = 2 cm, then 2 cm straight down
    lat = np.column_stack([np.linspace(0.06, 0.0, 7), np.zeros(7), np.full(7, 0.02)])
    down = np.column_stack([np.zeros(10), np.zeros(10), np.linspace(0.018, 0.0, 10)])
    path = np.vstack([lat, down])
    # from the last point farther than 3 cm (x1 = 3 cm: 3.6 cm; x1 = 2 cm is at 2.8 cm) to the
    # goal: 3 cm lateral and 2 cm down, share 2 / 5
    assert measures.vertical_share(path, radius=0.03, tol=0.0) == pytest.approx(0.4)
    # within 1.01 cm of the goal first at x3 = 1.0 cm, sample 7 + 4 = 11
    assert measures.time_to_goal(np.arange(17) * 0.1, path, 0.0101) == pytest.approx(1.1)
    # a path entering a 0.1 m cylinder, leaving it to 0.13 m, coming back
    rad = np.array([0.2, 0.09, 0.13, 0.05, 0.0])
    cyl = np.column_stack([rad, np.zeros(5), np.linspace(0.2, 0.0, 5)])
    P = np.diag([1.0, 1.0, 0.0])
    assert measures.cylinder_exit(cyl, P, 0.1) == pytest.approx(0.03)
    assert np.isnan(measures.cylinder_exit(cyl[:1], P, 0.1))
    assert measures.cylinder_band(0.1, 0.1) == pytest.approx(0.1 * (np.sqrt(1.1) - 1))
    # push: a detour of 0.05 off a straight reference, back after t = 0.4 (push ends at 0.2)
    t = np.arange(8) * 0.1
    ref = np.column_stack([np.linspace(1, 0, 101), np.zeros(101)])  # samples every 0.01
    pushed = np.column_stack([1 - t, [0, 0, 0.05, 0.03, 0.01, 0.0, 0.0, 0.0]])
    dev, rec = measures.push_response(t, pushed, ref, 0.1, 0.2, 0.005)
    assert dev == pytest.approx(0.05)
    assert rec == pytest.approx(0.3)
    # reaching the goal counts as recovered where the unpushed run stalled away from it: the
    # pushed path is 0.2 m or more from the stalled one and reaches the goal at t = 0.7
    stalled = np.column_stack([np.linspace(1, 0.5, 51), np.zeros(51)])
    home = np.column_stack([np.linspace(0.3, 0.0, 8), [0.05] * 4 + [0.0] * 4])
    assert measures.push_response(t, home, stalled, 0.1, 0.2, 0.005)[1] == pytest.approx(0.5)
    stats = measures.query_stats(np.array([0.001, 0.002, 0.006]), 0.005)
    assert stats["query_mean_ms"] == pytest.approx(3.0) and stats["query_over_budget"] == pytest.approx(1 / 3)


def test_scenario_table_by_hand():
    import pandas as pd

    from dsbench.robot.tables import scenario_table

    runs = pd.DataFrame([
        {"label": "a", "case": "C", "scenario": "reproduction", "status": "ok", "reached": True,
         "time_to_goal_s": 2.0, "sea": 1.0, "fit_s": 3.0, "query_p99_ms": 0.5, "limit_margin_rad": 0.3},
        {"label": "a", "case": "C", "scenario": "reproduction", "status": "ok", "reached": False,
         "time_to_goal_s": np.nan, "sea": 3.0, "fit_s": 3.0, "query_p99_ms": 0.7, "limit_margin_rad": 0.2},
        {"label": "a", "case": "C", "scenario": "reproduction", "status": "joint_limit", "reached": True,
         "time_to_goal_s": 9.0, "sea": 100.0, "fit_s": 3.0, "query_p99_ms": 9.0, "limit_margin_rad": 0.0},
        {"label": "a", "case": "C", "scenario": "cylinder", "status": "ok", "reached": True,
         "cyl_violation": True, "cyl_mode": "check", "fit_s": 3.0},
        {"label": "a", "case": "C", "scenario": "cylinder", "status": "ok", "reached": True,
         "cyl_violation": False, "cyl_mode": "check", "fit_s": 3.0},
    ])
    t = scenario_table(runs).set_index("scenario")
    rep = t.loc["reproduction"]
    assert rep["n_runs"] == 3 and rep["status"] == "ok: 2, joint_limit: 1"
    assert rep["success"] == pytest.approx(1 / 3)  # reached and ok
    assert rep["time_to_goal_s"] == pytest.approx(2.0) and rep["sea"] == pytest.approx(2.0)  # ok runs only
    assert rep["joint_limit_runs"] == 1 and rep["limit_margin_rad"] == 0.0
    assert rep["query_p99_ms"] == pytest.approx(9.0)  # the worst run's
    assert t.loc["cylinder", "cyl_violations"] == 1 and t.loc["cylinder", "cyl_mode"] == "check"


def test_the_robot_command_is_the_robot_study():
    from dsbench.cli import build_parser

    args = build_parser().parse_args(["robot", "-j", "1", "--cases", "IiwaScan7D"])
    assert args.command == "robot" and args.jobs == 1 and args.cases == "IiwaScan7D"
