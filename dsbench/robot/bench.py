"""Fit learners on the robot sets and close the loop on the simulated arm in every scenario.

:func:`robot_study` is the entry point (``python -m dsbench.robot`` calls it): for every case
and learner it fits the learner (registry name, per-case settings of
``dsbench/resources/configs``), runs every scenario of :mod:`dsbench.robot.scenarios`, and
returns one row per run and one row per
(learner, case, scenario); :func:`write_outputs` writes them with the Fig. 17/19-style figures.
A learner that fails to fit, raises in the loop, drives a joint to its limit or blows the
simulation up gives rows with that status; nothing here raises for a learner's behaviour.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from dsbench.api.registry import get_method
from dsbench.api.specs import parse_method_spec
from dsbench.data.catalogue import load_case
from dsbench.data.robot import REST_POSTURE, TOOL_DOWN
from dsbench.robot.measures import (
    cylinder_band,
    cylinder_exit,
    joint_limit_margin,
    push_response,
    query_stats,
    time_to_goal,
    vertical_share,
)
from dsbench.robot.scenarios import CYLINDER, SCENARIOS, Run, robot_meta, scenario_runs
from dsbench.scoring import metrics
from dsbench.sim.arm import CONTROL_DT, SimulatedArm
from dsbench.sim.loop import LoopResult, run_loop
from dsbench.study.configs import case_params

__all__ = ["DEFAULT_LEARNERS", "DEFAULT_CASES", "Tolerances", "RunOutcome", "ds_command",
           "supports_position_constraint", "robot_study", "scenario_table", "write_outputs"]

DEFAULT_LEARNERS = ("linear", "seds", "clf-dm", "neum")
DEFAULT_CASES = ("IiwaAssembly3D", "IiwaScan7D")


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


def _fit(name: str, demos, params: dict, seed: int = 0):
    """Fit ``name`` with ``params``; ``random_state`` = ``seed`` unless given (as the job runner)."""
    t0 = time.perf_counter()
    try:
        learner = get_method(name, **params)
        if "random_state" in learner.get_params() and "random_state" not in params:
            learner.set_params(random_state=seed)
        learner = learner.fit(demos)
    except Exception as e:  # a failed fit is a row
        return None, time.perf_counter() - t0, f"{type(e).__name__}: {e}"
    return learner, time.perf_counter() - t0, ""


def case_settings(name: str, case: str) -> dict:
    """Per-case hyperparameters from the configs (``dsbench.study.configs.case_params``)."""
    return case_params(name, case)


def execute(arm: SimulatedArm, learner, run: Run, demos, tol: Tolerances) -> LoopResult:
    """Close the loop of ``run`` with ``learner`` (goal moved by ``run.goal_shift``)."""
    meta = robot_meta(demos)
    space = meta["space"]
    origin = np.asarray(meta["x_goal"] if space == "task" else meta["q_goal"], dtype=float)
    goal = origin + run.goal_shift
    t_demo = max(tr.t[-1] for tr in demos.trajectories)
    t_min = max(t_demo, run.push.end if run.push is not None else 0.0)
    stop = settled(space, goal, tol.goal(space) / 2, t_min, tol.settle)
    return run_loop(arm, ds_command(learner, space, goal), run.q0, tol.horizon, space,
                    axis_des=TOOL_DOWN, q_rest=REST_POSTURE, push=run.push, stop=stop)


def measure(res: LoopResult, run: Run, demos, arm: SimulatedArm, tol: Tolerances,
            reference: LoopResult | None = None, cylinder: bool = False) -> RunOutcome:
    """The row of one run (module :mod:`dsbench.robot.measures`)."""
    meta = robot_meta(demos)
    space = meta["space"]
    origin = np.asarray(meta["x_goal"] if space == "task" else meta["q_goal"], dtype=float)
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
        exit_ = cylinder_exit(rel, np.asarray(CYLINDER["P"]), CYLINDER["r_thres"])
        row["cyl_exit_m"] = exit_
        row["cyl_violation"] = bool(exit_ > cylinder_band(CYLINDER["r_thres"], CYLINDER["eta"]))
        row["cyl_mode"] = "constrained" if cylinder else "check"
    row["push_deviation"] = row["push_recovery_s"] = float("nan")
    if run.push is not None and reference is not None:
        ref_path = (reference.x if space == "task" else reference.q) - origin
        row["push_deviation"], row["push_recovery_s"] = push_response(
            res.t, path, ref_path, run.push.start, run.push.end, tol.recover(space))
    row["limit_margin_rad"] = joint_limit_margin(res.q, arm.lower, arm.upper)
    row.update(query_stats(res.query_s, CONTROL_DT))
    row.update(query_stats(res.query_cpu_s, CONTROL_DT, prefix="query_cpu"))
    return RunOutcome(row=row, path=path, t=res.t, run=run, extra={"query_s": res.query_s})


def demo_rows(demos, tol: Tolerances) -> list[dict]:
    """The measures that need no learner, on the recorded demos themselves (label ``demos``):
    the reference for the vertical share and the cylinder violations."""
    space = robot_meta(demos)["space"]
    rows = []
    for i, tr in zip(demos.indices, demos.trajectories):
        row = {"label": "demos", "learner": "", "case": demos.name, "scenario": "reproduction",
               "run": f"demo{i + 1}", "demo": i + 1, "status": "ok", "reached": True,
               "time_to_goal_s": time_to_goal(tr.t, tr.pos, tol.goal(space)),
               "final_dist": float(np.linalg.norm(tr.pos[-1]))}
        if space == "task":
            exit_ = cylinder_exit(tr.pos, np.asarray(CYLINDER["P"]), CYLINDER["r_thres"])
            row.update(vertical_share=vertical_share(tr.pos, tol.approach_radius, tol.goal(space)),
                       cyl_exit_m=exit_,
                       cyl_violation=bool(exit_ > cylinder_band(CYLINDER["r_thres"], CYLINDER["eta"])))
        rows.append(row)
        if space == "task":
            rows.append({**row, "scenario": "cylinder", "cyl_mode": "check"})
    return rows


def _error_rows(label: str, name: str, case: str, status: str, reason: str, scenarios) -> list[dict]:
    return [{"label": label, "learner": name, "case": case, "scenario": s, "run": "", "status": status,
             "reason": reason} for s in scenarios]


def robot_study(learners: Sequence[str] = DEFAULT_LEARNERS, cases: Sequence[str] = DEFAULT_CASES,
                protocol: str = "paper", tol: Tolerances | None = None, seed: int = 0,
                log=print) -> tuple[pd.DataFrame, dict]:
    """Every learner on every robot case in every scenario.

    ``learners``: method specs, ``name`` or ``name[key=value,...]`` (the spec is the row's
    label; its values go over the per-case settings of ``dsbench/resources/configs``). ``seed``: the learners'
    ``random_state``. Returns the per-run table and the outcomes
    ``{(label, case): [RunOutcome, ...]}`` for the figures.
    """
    tol = tol or Tolerances()
    specs = [(spec, *parse_method_spec(spec)) for spec in learners]
    rows: list[dict] = []
    outcomes: dict = {}
    with SimulatedArm() as arm:
        for case in cases:
            demos = load_case(case, protocol)
            space = robot_meta(demos)["space"]
            runs = scenario_runs(demos, arm)
            rows += demo_rows(demos, tol)
            for spec, name, spec_params in specs:
                settings = {**case_settings(name, case), **spec_params}
                learner, fit_s, err = _fit(name, demos, settings, seed)
                base = {"label": spec, "learner": name, "case": case, "fit_s": fit_s}
                if learner is None:
                    log(f"{case} {spec}: fit failed ({err})")
                    errs = _error_rows(spec, name, case, "fit_error", err, SCENARIOS)
                    rows += [{**base, **r} for r in errs]
                    continue
                log(f"{case} {spec}: fitted in {fit_s:.1f} s")
                outs = _run_all(arm, learner, runs, demos, tol)
                if space == "task":
                    outs += _cylinder_checks(arm, outs, demos, tol)
                outcomes[(spec, case)] = outs
                rows += [{**base, **o.row} for o in outs]
                if space == "task" and supports_position_constraint(learner):
                    label = f"{spec}+cylinder"
                    c_settings = {**settings, **CYLINDER}
                    c_learner, c_fit, c_err = _fit(name, demos, c_settings, seed)
                    c_base = {"label": label, "learner": name, "case": case, "fit_s": c_fit}
                    if c_learner is None:
                        errs = _error_rows(label, name, case, "fit_error", c_err, ["cylinder"])
                        rows += [{**c_base, **r} for r in errs]
                        continue
                    c_outs = []
                    for run in (r for r in runs if r.scenario == "reproduction"):
                        c_run = Run("cylinder", run.key, run.q0, run.goal_shift, demo=run.demo)
                        c_outs.append(measure(execute(arm, c_learner, c_run, demos, tol), c_run, demos, arm,
                                              tol, cylinder=True))
                    outcomes[(label, case)] = c_outs
                    rows += [{**c_base, **o.row} for o in c_outs]
                    log(f"{case} {label}: fitted in {c_fit:.1f} s, {len(c_outs)} constrained runs")
    return pd.DataFrame(rows), outcomes


def _run_all(arm, learner, runs: list[Run], demos, tol: Tolerances) -> list[RunOutcome]:
    done: dict[int, LoopResult] = {}
    outs = []
    for run in runs:
        t0 = time.perf_counter()
        res = execute(arm, learner, run, demos, tol)
        wall = time.perf_counter() - t0
        reference = done.get(run.demo) if run.push is not None else None
        out = measure(res, run, demos, arm, tol, reference=reference)
        out.row["wall_s"] = wall
        if run.scenario == "reproduction":
            done[run.demo] = res
        outs.append(out)
    return outs


def _cylinder_checks(arm, outs: list[RunOutcome], demos, tol: Tolerances) -> list[RunOutcome]:
    """The reproduction runs read again as ``cylinder`` rows (mode ``check``: no constraint)."""
    checks = []
    for o in outs:
        if o.run.scenario == "reproduction":
            run = Run("cylinder", o.run.key, o.run.q0, o.run.goal_shift, demo=o.run.demo)
            row = {**o.row, "scenario": "cylinder"}
            checks.append(RunOutcome(row=row, path=o.path, t=o.t, run=run, extra=o.extra))
    return checks


# --- the scenario table ------------------------------------------------------------------------
def _status_counts(s: pd.Series) -> str:
    c = s.value_counts()
    return ", ".join(f"{k}: {int(v)}" for k, v in c.items())


def scenario_table(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (label, case, scenario): statuses, success share, means of the measures."""
    out = []
    for (label, case, scen), g in runs.groupby(["label", "case", "scenario"], sort=False):
        ok = g[g["status"] == "ok"] if "status" in g else g
        fit = pd.to_numeric(g["fit_s"], errors="coerce") if "fit_s" in g else pd.Series(dtype=float)
        row = {"label": label, "case": case, "scenario": scen, "n_runs": len(g),
               "status": _status_counts(g["status"]),
               "fit_s": float(fit.iloc[0]) if fit.notna().any() else float("nan")}
        if "reached" in g:
            reached = g["reached"].fillna(False).astype(bool) & (g["status"] == "ok")
            row["success"] = float(reached.mean())
        for col in ("time_to_goal_s", "final_dist", "sea", "dtwd", "vertical_share", "push_deviation",
                    "push_recovery_s", "cyl_exit_m"):
            if col in g:
                vals = pd.to_numeric(ok[col], errors="coerce")
                row[col] = float(vals.mean()) if vals.notna().any() else float("nan")
        if "cyl_violation" in g and scen == "cylinder":
            row["cyl_violations"] = int(g["cyl_violation"].fillna(False).astype(bool).sum())
            row["cyl_mode"] = str(g["cyl_mode"].iloc[0])
        row["joint_limit_runs"] = int((g["status"] == "joint_limit").sum())
        if "limit_margin_rad" in g:
            row["limit_margin_rad"] = float(pd.to_numeric(g["limit_margin_rad"], errors="coerce").min())
        for col, how in (("query_mean_ms", "mean"), ("query_p99_ms", "max"), ("query_over_budget", "mean"),
                         ("query_cpu_mean_ms", "mean"), ("query_cpu_p99_ms", "max")):
            if col in g:
                vals = pd.to_numeric(g[col], errors="coerce")
                row[col] = float(getattr(vals, how)()) if vals.notna().any() else float("nan")
        out.append(row)
    return pd.DataFrame(out)


def write_outputs(runs: pd.DataFrame, outcomes: dict, tables: str = "tables", figures: str = "figures",
                  protocol: str = "paper") -> list[str]:
    """tables/robot.csv (scenario table), tables/robot_runs.csv (every run) and the figures."""
    from dsbench.robot.figures import fig_assembly, fig_scan, save

    os.makedirs(tables, exist_ok=True)
    written = []
    p = os.path.join(tables, "robot_runs.csv")
    runs.to_csv(p, index=False, float_format="%.6g")
    written.append(p)
    p = os.path.join(tables, "robot.csv")
    scenario_table(runs).to_csv(p, index=False, float_format="%.6g")
    written.append(p)
    by_case: dict[str, dict] = {}
    for (label, case), outs in outcomes.items():
        by_case.setdefault(case, {})[label] = outs
    for case, per_label in by_case.items():
        demos = load_case(case, protocol)
        space = robot_meta(demos)["space"]
        fig = fig_assembly(demos, per_label) if space == "task" else fig_scan(demos, per_label)
        stem = os.path.join(figures, "robot_assembly" if space == "task" else "robot_scan")
        written += save(fig, stem)
    return written
