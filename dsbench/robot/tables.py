"""The robot study's tables and figures from its closed-loop jobs (``task: robot``).

The jobs are run and cached by the runner (:mod:`dsbench.scoring.closed_loop` executes them);
this module only reads their results: :func:`robot_runs` gathers one row per run (and the paths
for the figures) in the order of the study's cases and rows, :func:`scenario_table` sums them up
per (label, case, scenario), :func:`write_outputs` writes ``<name>.csv``, ``<name>_runs.csv`` and
the Fig. 17/19-style figures (the ``robot`` artefact, :mod:`dsbench.report.artefacts`).
A learner whose fit failed, whose DS raised, drove a joint to its limit or blew the simulation up
has rows with that status.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import pandas as pd

from dsbench.data.catalogue import case_info, load_case
from dsbench.run.files import atomic_write_text
from dsbench.scoring.closed_loop import (
    CONSTRAINED_SUFFIX,
    ROBOT_TASK,
    RunOutcome,
    Tolerances,
    demo_rows,
)
from dsbench.scoring.jobs import Job, JobResult
from dsbench.scoring.scenarios import SCENARIOS, Run, robot_meta

__all__ = ["robot_runs", "scenario_table", "write_outputs", "STATUS_KEYS", "SHOWN"]

#: the columns of the scenario table a study run prints
SHOWN = ["label", "case", "scenario", "n_runs", "status", "success", "time_to_goal_s", "sea", "dtwd",
         "vertical_share", "push_deviation", "push_recovery_s", "cyl_violations", "joint_limit_runs",
         "query_mean_ms", "query_p99_ms", "query_cpu_mean_ms", "query_cpu_p99_ms"]

#: the keys of a closed-loop job's status row (a failed fit, an error) the run table keeps
STATUS_KEYS = ("scenario", "run", "status", "reason")


#: the scenarios of a learner's own fit, in the order of the run table
OWN_ORDER = {s: i for i, s in enumerate(s for s in SCENARIOS if s != "cylinder")}


def _scenario(job: Job) -> str:
    return dict(job.task_params).get("scenario", "")


def _outcomes(res: JobResult) -> list[RunOutcome] | None:
    outs = res.artifacts.get("outcomes") if isinstance(res.artifacts, dict) else None
    return list(outs) if outs else None


def _job_rows(base: dict, res: JobResult) -> tuple[list[dict], list[RunOutcome]]:
    """The rows of one closed-loop job under ``base``: its runs', or its status rows."""
    outs = _outcomes(res)
    if outs is not None:
        return [{**base, **o.row} for o in outs], outs
    return [{**base, **{k: r[k] for k in STATUS_KEYS if k in r}} for r in res.rows], []


def _cylinder_checks(rows: list[dict], outs: list[RunOutcome]) -> tuple[list[dict], list[RunOutcome]]:
    """The reproduction runs read again as ``cylinder`` rows (mode ``check``: no constraint)."""
    c_rows = [{**r, "scenario": "cylinder"} for r in rows if r.get("scenario") == "reproduction"]
    c_outs = [RunOutcome(row={**o.row, "scenario": "cylinder"}, path=o.path, t=o.t,
                         run=Run("cylinder", o.run.key, o.run.q0, o.run.goal_shift, demo=o.run.demo),
                         extra=o.extra)
              for o in outs if o.run.scenario == "reproduction"]
    return c_rows, c_outs


def robot_runs(pairs: Sequence[tuple[object, Job]], result_of: dict[Job, JobResult],
               cases: Sequence[str], protocol: str = "paper",
               tol: Tolerances | None = None) -> tuple[pd.DataFrame, dict]:
    """The per-run table and the outcomes ``{(label, case): [RunOutcome, ...]}`` of the ``robot``
    jobs among ``pairs`` ((study row, job); a study row has a ``label``): per robot case the demos'
    own rows, then per label its scenarios' runs in :data:`~dsbench.scoring.scenarios.SCENARIOS`
    order, the reproductions read against the cylinder, and the runs of its constrained refit
    (label ``<label>+cylinder``). More than one seed or protocol: all runs, a ``seed`` column."""
    mine = [(row.label, job) for row, job in pairs if job.task == ROBOT_TASK]
    several = len({(j.seed, j.protocol) for _, j in mine}) > 1
    rows: list[dict] = []
    outcomes: dict = {}
    for case in cases:
        if case_info(case).family != "robot":
            continue
        demos = load_case(case, protocol)
        task_space = robot_meta(demos)["space"] == "task"
        rows += demo_rows(demos, tol)
        labels = list(dict.fromkeys(label for label, j in mine if j.case == case))
        for label in labels:
            jobs = [j for lab, j in mine if lab == label and j.case == case]
            own = sorted((j for j in jobs if _scenario(j) in OWN_ORDER),
                         key=lambda j: (j.seed, j.protocol, OWN_ORDER[_scenario(j)]))
            l_rows, l_outs = [], []
            for j in own:
                res = result_of[j]
                base = {"label": label, "learner": j.method, "case": case, "fit_s": res.fit_time,
                        **({"seed": j.seed} if several else {})}
                r, o = _job_rows(base, res)
                l_rows += r
                l_outs += o
            if task_space:
                c_rows, c_outs = _cylinder_checks(l_rows, l_outs)
                l_rows += c_rows
                l_outs += c_outs
            rows += l_rows
            if l_outs:
                outcomes[(label, case)] = l_outs
            for j in (j for j in jobs if _scenario(j) == "cylinder"):
                res = result_of[j]
                c_label = label + CONSTRAINED_SUFFIX
                base = {"label": c_label, "learner": j.method, "case": case, "fit_s": res.fit_time,
                        **({"seed": j.seed} if several else {})}
                r, o = _job_rows(base, res)
                rows += r
                if o:
                    outcomes.setdefault((c_label, case), []).extend(o)
    return pd.DataFrame(rows), outcomes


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


def write_outputs(runs: pd.DataFrame, outcomes: dict, table_stem: str, figure_stem: str,
                  protocol: str = "paper") -> list[str]:
    """``<table_stem>.csv`` (the scenario table), ``<table_stem>_runs.csv`` (every run) and the
    figures ``<figure_stem>_assembly`` / ``_scan`` (.png, .pdf) of the cases in ``outcomes``."""
    from dsbench.robot.figures import fig_assembly, fig_scan, save

    os.makedirs(os.path.dirname(table_stem) or ".", exist_ok=True)
    written = []
    for path, t in ((f"{table_stem}_runs.csv", runs), (f"{table_stem}.csv", scenario_table(runs))):
        atomic_write_text(path, t.to_csv(index=False, float_format="%.6g"))
        written.append(path)
    by_case: dict[str, dict] = {}
    for (label, case), outs in outcomes.items():
        by_case.setdefault(case, {})[label] = outs
    for case, per_label in by_case.items():
        demos = load_case(case, protocol)
        task_space = robot_meta(demos)["space"] == "task"
        fig = fig_assembly(demos, per_label) if task_space else fig_scan(demos, per_label)
        written += save(fig, f"{figure_stem}_{'assembly' if task_space else 'scan'}")
    return written
