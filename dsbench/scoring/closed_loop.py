"""Closed-loop scenarios on the simulated arm: the ``robot`` task of a job (docs/robot.md).

A ``robot`` job is (learner spec, robot case, scenario, seed): :func:`close_loop` runs every run of
one scenario of :mod:`dsbench.scoring.scenarios` with a fitted learner on a fresh
:class:`~dsbench.sim.arm.SimulatedArm` and returns one row per run (measures of
:mod:`dsbench.scoring.loop_measures`) and the paths (``artifacts["outcomes"]``, for the figures).
:func:`robot_jobs` lists the jobs of one (learner, case, protocol, seed): every scenario; in task
space the ``cylinder`` job only for a learner that takes the paper's position constraint, refitted
with it (its params carry the cylinder, so it never reuses the unconstrained fit). The other
learners' reproductions are read against the same cylinder by the table (``cyl_mode = check``).

A run that blows up, leaves the joint limits, overspeeds or whose DS raises stops with that status
(:mod:`dsbench.sim.loop`): a row, never an exception; the job runner turns an exception of the fit
or of this module into an ``error`` row (:func:`dsbench.scoring.jobs.run_job`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields

import numpy as np

from dsbench.api.registry import get_method
from dsbench.data.catalogue import case_info, load_case
from dsbench.data.robot import REST_POSTURE, TOOL_DOWN
from dsbench.scoring import metrics
from dsbench.scoring.jobs import Job
from dsbench.scoring.loop_measures import (
    cylinder_band,
    cylinder_exit,
    joint_limit_margin,
    push_response,
    query_stats,
    time_to_goal,
    vertical_share,
)
from dsbench.scoring.scenarios import CYLINDER, SCENARIOS, Run, robot_meta, scenario_runs
from dsbench.sim.arm import CONTROL_DT, SimulatedArm
from dsbench.sim.loop import LoopResult, run_loop

__all__ = ["ROBOT_TASK", "SCENARIOS", "CYLINDER", "Tolerances", "RunOutcome", "robot_option_names",
           "supports_position_constraint", "ds_command", "settled", "execute", "measure", "demo_rows",
           "close_loop", "robot_jobs", "scenarios_for", "CONSTRAINED_SUFFIX"]

#: the task name of a closed-loop job (``Job.task``)
ROBOT_TASK = "robot"
#: the label suffix of the rows of a learner refitted with the paper's cylinder
CONSTRAINED_SUFFIX = "+cylinder"


@dataclass(frozen=True)
class Tolerances:
    """Success tolerance (m in task space, rad in joint space), horizon (s), push recovery
    tolerance, the radius of the final approach (task space, m), and how long a run must stay
    within the goal tolerance before it is ended early (s; never before the demos' duration)."""

    goal_task: float = 0.005
    goal_joint: float = 0.02
    horizon: float = 10.0
    recover_task: float = 0.005
    recover_joint: float = 0.02
    approach_radius: float = 0.03
    settle: float = 0.25

    def goal(self, space: str) -> float:
        return self.goal_task if space == "task" else self.goal_joint

    def recover(self, space: str) -> float:
        return self.recover_task if space == "task" else self.recover_joint


def robot_option_names() -> tuple[str, ...]:
    """The options a study's ``task_params`` may give the robot task (the :class:`Tolerances`)."""
    return tuple(f.name for f in fields(Tolerances))


@dataclass
class RunOutcome:
    """One run's row (``row``) and its path in the DS's coordinates relative to the case's goal
    (``path``, the moved goal not subtracted), kept for the figures."""

    row: dict
    path: np.ndarray
    t: np.ndarray
    run: Run
    extra: dict = field(default_factory=dict)


def supports_position_constraint(learner) -> bool:
    """A learner takes the paper's position constraint (47b) if it has P, r_thres and eta."""
    return {"P", "r_thres", "eta"} <= set(learner.get_params(deep=False))


def ds_command(learner, space: str, goal: np.ndarray):
    """The DS at the measured state minus ``goal`` (tool position or joint angles) by the learner's
    one-point ``control_step`` (``velocity`` on a (1, d) batch for an object without one), called
    once at the goal first so that building the step (compiling a numba kernel) is not in the loop."""
    step = getattr(learner, "control_step", None)
    query = step if callable(step) else (lambda z: learner.velocity(z[None])[0])
    goal = np.asarray(goal, dtype=float)
    query(np.zeros_like(goal))

    def command(state, t: float) -> np.ndarray:
        return query((state.x if space == "task" else state.q) - goal)

    return command


def settled(space: str, goal: np.ndarray, tol: float, t_min: float, hold: float):
    """A stop rule: true once t >= t_min and the state has been within ``tol`` of ``goal`` for ``hold`` s."""
    since = [None]

    def rule(state, t: float) -> bool:
        z = (state.x if space == "task" else state.q) - goal
        if np.linalg.norm(z) > tol:
            since[0] = None
            return False
        since[0] = t if since[0] is None else since[0]
        return t >= t_min and t - since[0] >= hold

    return rule


def _origin(demos) -> tuple[str, np.ndarray]:
    meta = robot_meta(demos)
    space = meta["space"]
    return space, np.asarray(meta["x_goal"] if space == "task" else meta["q_goal"], dtype=float)


def execute(arm: SimulatedArm, learner, run: Run, demos, tol: Tolerances) -> LoopResult:
    """Close the loop of ``run`` with ``learner`` (goal moved by ``run.goal_shift``)."""
    space, origin = _origin(demos)
    goal = origin + run.goal_shift
    t_demo = max(tr.t[-1] for tr in demos.trajectories)
    t_min = max(t_demo, run.push.end if run.push is not None else 0.0)
    stop = settled(space, goal, tol.goal(space) / 2, t_min, tol.settle)
    return run_loop(arm, ds_command(learner, space, goal), run.q0, tol.horizon, space,
                    axis_des=TOOL_DOWN, q_rest=REST_POSTURE, push=run.push, stop=stop)


def _cylinder_measures(path: np.ndarray) -> dict:
    """The largest excursion past the paper's cylinder after entering it, and whether it passes
    the softened band of Remark 2 (:func:`~dsbench.scoring.loop_measures.cylinder_band`)."""
    exit_ = cylinder_exit(path, np.asarray(CYLINDER["P"]), CYLINDER["r_thres"])
    return {"cyl_exit_m": exit_,
            "cyl_violation": bool(exit_ > cylinder_band(CYLINDER["r_thres"], CYLINDER["eta"]))}


def measure(res: LoopResult, run: Run, demos, arm: SimulatedArm, tol: Tolerances,
            reference: LoopResult | None = None, cylinder: bool = False) -> RunOutcome:
    """The row of one run (module :mod:`dsbench.scoring.loop_measures`)."""
    space, origin = _origin(demos)
    path = (res.x if space == "task" else res.q) - origin
    rel = path - run.goal_shift
    row = {"scenario": run.scenario, "run": run.key, "demo": None if run.demo is None else run.demo + 1,
           "status": res.status, "reason": res.reason, "sim_time_s": float(res.t[-1])}
    ttg = time_to_goal(res.t, rel, tol.goal(space))
    row["reached"] = bool(np.isfinite(ttg))
    row["time_to_goal_s"] = ttg
    row["final_dist"] = float(np.linalg.norm(rel[-1]))
    row["sea"] = row["dtwd"] = float("nan")
    if run.demo is not None and not run.goal_shift.any():
        demo = demos.trajectories[demos.indices.index(run.demo)]
        if len(rel) >= demo.T:
            row["sea"] = metrics.sea(rel[: demo.T], demo.pos)
            row["dtwd"] = metrics.dtwd(rel[: demo.T], demo.pos)
    if space == "task":
        row["vertical_share"] = vertical_share(rel, tol.approach_radius, tol.goal(space))
        row.update(_cylinder_measures(rel))
        row["cyl_mode"] = "constrained" if cylinder else "check"
    row["push_deviation"] = row["push_recovery_s"] = float("nan")
    if run.push is not None and reference is not None:
        ref_path = (reference.x if space == "task" else reference.q) - origin
        row["push_deviation"], row["push_recovery_s"] = push_response(
            res.t, path, ref_path, run.push.start, run.push.end, tol.recover(space))
    row["limit_margin_rad"] = joint_limit_margin(res.q, arm.lower, arm.upper)
    row.update(query_stats(res.query_s, CONTROL_DT))
    row.update(query_stats(res.query_cpu_s, CONTROL_DT, prefix="query_cpu"))
    return RunOutcome(row=row, path=path, t=res.t, run=run)


def demo_rows(demos, tol: Tolerances | None = None) -> list[dict]:
    """The measures that need no learner, on the recorded demos themselves (label ``demos``):
    the reference for the vertical share and the cylinder violations."""
    tol = tol or Tolerances()
    space = robot_meta(demos)["space"]
    rows = []
    for i, tr in zip(demos.indices, demos.trajectories):
        row = {"label": "demos", "learner": "", "case": demos.name, "scenario": "reproduction",
               "run": f"demo{i + 1}", "demo": i + 1, "status": "ok", "reached": True,
               "time_to_goal_s": time_to_goal(tr.t, tr.pos, tol.goal(space)),
               "final_dist": float(np.linalg.norm(tr.pos[-1]))}
        if space == "task":
            row.update(vertical_share=vertical_share(tr.pos, tol.approach_radius, tol.goal(space)),
                       **_cylinder_measures(tr.pos))
        rows.append(row)
        if space == "task":
            rows.append({**row, "scenario": "cylinder", "cyl_mode": "check"})
    return rows


def _timed(arm, learner, run: Run, demos, tol: Tolerances, reference=None, cylinder=False) -> RunOutcome:
    t0 = time.perf_counter()
    res = execute(arm, learner, run, demos, tol)
    wall = time.perf_counter() - t0
    out = measure(res, run, demos, arm, tol, reference=reference, cylinder=cylinder)
    out.row["wall_s"] = wall
    return out


def close_loop(learner, demos, scenario: str, **options) -> tuple[list[dict], dict]:
    """Every run of ``scenario`` with the fitted ``learner`` on the robot case ``demos``.

    ``options``: :class:`Tolerances` fields (``horizon`` ...). ``push``: each pushed run is
    measured against the unpushed run from the same start, run here again (the simulation is
    deterministic, so it is the ``reproduction`` job's run). ``cylinder``: the reproduction starts
    with the learner as given (a refit with :data:`CYLINDER`, see :func:`robot_jobs`), rows
    ``cyl_mode = constrained``. Returns the rows and ``{"outcomes": [RunOutcome, ...]}``.
    """
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid scenarios: {', '.join(SCENARIOS)}")
    tol = Tolerances(**options)
    space = robot_meta(demos)["space"]
    if scenario == "cylinder" and space != "task":
        raise ValueError(f"the cylinder scenario is a task-space one; {demos.name} is in joint space")
    with SimulatedArm() as arm:
        runs = scenario_runs(demos, arm)
        if scenario == "cylinder":
            mine = [Run("cylinder", r.key, r.q0, r.goal_shift, demo=r.demo)
                    for r in runs if r.scenario == "reproduction"]
            outs = [_timed(arm, learner, r, demos, tol, cylinder=True) for r in mine]
        elif scenario == "push":
            free = {r.demo: r for r in runs if r.scenario == "reproduction"}
            outs = []
            for r in (r for r in runs if r.scenario == "push"):
                reference = execute(arm, learner, free[r.demo], demos, tol)
                outs.append(_timed(arm, learner, r, demos, tol, reference=reference))
        else:
            outs = [_timed(arm, learner, r, demos, tol) for r in runs if r.scenario == scenario]
    return [dict(o.row) for o in outs], {"outcomes": outs}


def constrained(params: dict) -> dict:
    """``params`` with the paper's cylinder of Fig. 17(g) as the position constraint."""
    return {**params, **CYLINDER}


def scenarios_for(method: str, params: dict, case: str) -> list[tuple[str, dict]]:
    """(scenario, params of its fit) of every closed-loop job of ``method`` on ``case``: none for a
    case that is not a robot case; in joint space every scenario but ``cylinder``; in task space
    also ``cylinder`` for a learner that takes a position constraint, refitted with it."""
    if case_info(case).family != "robot":
        return []
    space = robot_meta(load_case(case))["space"]
    out = [(s, dict(params)) for s in SCENARIOS if s != "cylinder"]
    if space == "task" and supports_position_constraint(get_method(method, **params)):
        out.append(("cylinder", constrained(params)))
    return out


def robot_jobs(method: str, case: str, protocol: str, seed: int, params: dict,
               options: dict | None = None) -> list[Job]:
    """The ``robot`` jobs of (``method`` with ``params``, ``case``, ``protocol``, ``seed``), one per
    scenario of :func:`scenarios_for`; ``options`` go to every job's ``task_params``."""
    return [Job.make(method, case, protocol, seed, p, task=ROBOT_TASK,
                     task_params={"scenario": s, **(options or {})})
            for s, p in scenarios_for(method, params, case)]
