"""A study's artefacts (tables and figures) from its results; ``report`` never refits.

:func:`run_study` runs (or, with ``refit=False``, only loads from the cache) every job of a
study, writes the tidy rows to ``results/<name>.csv`` and then each artefact the study lists,
each built by one function of :data:`ARTEFACT_BUILDERS` (:data:`ARTEFACTS` holds their names):

- ``summary``: mean ± std of every metric per (label, case) → ``tables/<name>_summary.csv``
- ``table1``: SEA/DTWD beside the paper's values with ratios → ``tables/<name>.csv/.tex``
- ``energy_table``: E1/E2 per (case, energy) → ``tables/<name>_energy.csv/.tex``
- ``ranking``: each learner's mean rank over cases by SEA and by DTWD → ``tables/<name>_ranking.csv``
- ``offdemo``: the audit task's off-demo metrics (``tasks: [score, audit]``) →
  ``tables/<name>_offdemo.csv`` and ``_offdemo_summary.csv``, the audit rows' provenance →
  ``_offdemo.provenance.json``
- ``tradeoff``: SEA on the demos against the time to the goal from off-demo starts →
  ``tables/<name>.csv``, ``figures/<name>.png/.pdf``
- ``oneshot``: Fig. 15, one demo against all → ``tables/<name>.csv``, ``figures/<name>_oneshot``
- ``rank_tests``: per ranked metric and setting (a protocol, or every fold of ``lodo``), the
  Friedman / Nemenyi ranking → ``tables/<name>_<metric>_<setting>.csv``, its CD diagram
  ``figures/<name>_<metric>_<setting>.png/.pdf``, all settings side by side →
  ``tables/<name>_overview.csv``
- ``intervals``: bootstrap 95 % intervals per (label, case), seed spread apart →
  ``tables/<name>_ci_<setting>.csv``
- ``robot``: the closed-loop scenarios (``tasks: [score, robot]``, docs/robot.md) →
  ``tables/<name>.csv`` (per label, case, scenario), ``tables/<name>_runs.csv`` (per run),
  ``figures/<name>_assembly`` and ``figures/<name>_scan`` (Figs. 17 and 19)
- ``reproductions``, ``streamlines`` (reproductions over the learned field), ``energy_bars``,
  ``energy_contours``, ``joints`` (each coordinate against time, for d > 2): figures in ``figures/``.

Canonical files: ``<name>`` is the study's name when the run uses the study file's seeds, cases
and protocol. A run that overrides any of them writes every output under a name that says so,
``<study>@cases=Snake``, ``<study>@seeds=0,1@protocol=dense``, so it never writes over the
canonical results, tables and figures.

Exit status (:attr:`StudyResult.exit_status`): 0 when every row is ok; 1 when a method failed
(a row with status error, nan, diverged, ...; the artefacts are written and count only ok rows);
3 when a job is unfinished because of the harness (timeout, crashed, harness-error; also written,
rerun to finish them); 1 when ``refit=False`` finds jobs with no stored result and ``partial``
is off (nothing written). Rows marked ``missing`` by ``partial=True`` are not failures.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import pandas as pd

from dsbench.data.catalogue import load_case
from dsbench.data.protocol import PROTOCOL_FAMILIES
from dsbench.report import tables as reports
from dsbench.run.cache import DEFAULT_CACHE_DIR, Cache
from dsbench.run.files import atomic_write_csv, atomic_write_text
from dsbench.run.options import EXIT_METHOD_FAILED, EXIT_OK, EXIT_UNFINISHED, exit_status
from dsbench.run.runner import DEFAULT_TIMEOUT, run_jobs
from dsbench.scoring.jobs import HARNESS_FAILURES, Job, JobResult, score_job_of
from dsbench.study.studies import Study, load_study

__all__ = ["run_study", "build_study", "StudyResult", "ARTEFACTS", "ARTEFACT_BUILDERS", "output_name",
           "ranking", "offdemo_table", "offdemo_summary", "oneshot_table", "job_seconds"]

# --- tables that only this module builds -------------------------------------------------------
def ranking(scores: pd.DataFrame) -> pd.DataFrame:
    """Mean rank (1 = best) of each label over the cases, by SEA and by DTWD, from the score rows:
    per case the mean over a label's rows, a label that failed on a case ranked last there, the
    cases every label finished (:func:`dsbench.report.ranking.case_scores`, as the rank tests)."""
    from dsbench.report.ranking import case_ranks, case_scores

    out = {}
    for m in ("sea", "dtwd"):
        if m not in scores or not len(scores):
            continue
        ranks = case_ranks(case_scores(scores, m, method_col="label"))
        out[f"{m}_mean_rank"] = ranks.mean()
        out[f"{m}_cases"] = ranks.notna().sum()
    return pd.DataFrame(out).sort_values(list(out)[0]).reset_index() if out else pd.DataFrame()


def offdemo_table(audit_df: pd.DataFrame) -> pd.DataFrame:
    """Off-demo metrics per (label, case, start box) from the audit's ``rollout`` rows at the
    finest step: shares reached / stalled / moving / diverged and the time to the goal relative to
    the demos' duration (median, 90th percentile)."""
    if audit_df.empty or "check" not in audit_df:
        return pd.DataFrame()
    r = audit_df[(audit_df["check"] == "rollout") & (audit_df["status"] == "ok")]
    if "dt_divisor" in r:
        r = r[r["dt_divisor"] == r.groupby(["label", "case"])["dt_divisor"].transform("max")]
    cols = ["label", "case", "factor", "dt_divisor", "n_starts", "share_reached", "share_stalled",
            "share_moving", "share_diverged", "t_reach_median_rel", "t_reach_p90_rel",
            "claim_violated", "integration_unstable"]
    return r[[c for c in cols if c in r]].reset_index(drop=True)


def offdemo_summary(audit_df: pd.DataFrame) -> pd.DataFrame:
    """Per (label, start box) over the cases, from the audit rows at the finest step: cases
    audited and failed, mean and worst share reached, mean shares stalled / still moving /
    diverged, the median over cases of the median time to the goal, and the cases where a
    declared guarantee was contradicted (``claim_violated`` in any row of that case's audit),
    the cases whose explicit-Euler paths leave V's sublevel sets although the continuous-time
    claim stands (``integration_unstable``), and the cases whose audit failed (error, timeout)
    or has not run (``report --partial``)."""
    t = offdemo_table(audit_df)
    if t.empty:
        return t
    g = t.groupby(["label", "factor"], sort=False)
    out = g.agg(n_cases=("case", "nunique"), share_reached_mean=("share_reached", "mean"),
                share_reached_min=("share_reached", "min"), share_stalled_mean=("share_stalled", "mean"),
                share_moving_mean=("share_moving", "mean"), share_diverged_mean=("share_diverged", "mean"),
                t_reach_median_of_medians=("t_reach_median_rel", "median")).reset_index()
    cv = audit_df.get("claim_violated", pd.Series(False, index=audit_df.index))
    viol = audit_df[cv.fillna(False).astype(bool)]
    iu = audit_df.get("integration_unstable", pd.Series(False, index=audit_df.index))
    unstable = audit_df[iu.fillna(False).astype(bool)]
    bad = audit_df[~audit_df["status"].isin(["ok", "missing"])]
    missing = audit_df[audit_df["status"] == "missing"]
    for col, sub in (("cases_claim_violated", viol), ("cases_integration_unstable", unstable),
                     ("cases_audit_failed", bad),
                     ("cases_audit_missing", missing)):
        out[col] = out["label"].map(sub.groupby("label")["case"].nunique()).fillna(0).astype(int)
    return out


def oneshot_table(df: pd.DataFrame, full: str = "paper") -> pd.DataFrame:
    """Fig. 15: per (label, case, demo), SEA and E2 of the model learned from every demo (protocol
    ``full``) against the model learned from that demo alone (protocol ``demo-K``)."""
    ok = df[df["status"] == "ok"]
    out = []
    one = ok[ok["protocol"].str.startswith("demo-")]
    for (label, case, proto), g in one.groupby(["label", "case", "protocol"], sort=False):
        k = int(proto[5:])
        f = ok[(ok["label"] == label) & (ok["case"] == case) & (ok["protocol"] == full)
               & (ok["demo"] == k - 1)]
        row = {"label": label, "case": case, "demo": k}
        for m in ("sea", "e2"):
            if m in g:
                row[f"{m}_oneshot"] = float(g[m].mean())
                row[f"{m}_full"] = float(f[m].mean()) if len(f) else float("nan")
        out.append(row)
    return pd.DataFrame(out).sort_values(["label", "case", "demo"]).reset_index(drop=True)


# --- what every artefact builder gets ----------------------------------------------------------
@dataclass
class StudyOutputs:
    """A study's results, ready for the artefact builders, and where their files go."""

    study: Study
    name: str  # the output name: the study's name, with the overrides when there are any
    frame: pd.DataFrame  # every row of every job, labelled
    scores: pd.DataFrame  # the score task's rows
    audits: pd.DataFrame  # the audit task's rows
    summary: pd.DataFrame  # reports.summarise(scores)
    by_label: dict[tuple[str, str], JobResult]  # (label, case) -> the first seed's score result
    tables: str
    figures: str
    pairs: list = field(default_factory=list)  # (study row, job) of every job
    result_of: dict = field(default_factory=dict)  # job -> its result
    label_of: dict[Job, str] = field(default_factory=dict)  # a job's (first) study row label
    stage_walls: dict[str, float] = field(default_factory=dict)  # measured wall s per stage run
    ran: frozenset = frozenset()  # the jobs this invocation ran (not served from the cache)
    n_workers: int = 2

    def table(self, suffix: str = "", ext: str = "csv") -> str:
        return os.path.join(self.tables, f"{self.name}{suffix}.{ext}")

    def figure(self, suffix: str = "") -> str:
        """A figure's path without its extension (:func:`dsbench.report.plots.save` adds them)."""
        return os.path.join(self.figures, f"{self.name}{suffix}")

    def panel_grid(self) -> list[list[tuple[str, JobResult | None]]]:
        """(label, result) per (label row, case column), for the labels with any result."""
        labels = list(dict.fromkeys(r.label for r in self.study.rows))
        cases = self.study.cases
        return [[(lab, self.by_label.get((lab, case))) for case in cases] for lab in labels
                if any((lab, c) in self.by_label for c in cases)]


def _print_frame(t: pd.DataFrame, digits: int = 3) -> None:
    with pd.option_context("display.width", 220, "display.max_rows", 500, "display.max_colwidth", 50):
        print(blank_missing(t.round(digits), "-").to_string(index=False))


def blank_missing(t: pd.DataFrame, blank: str) -> pd.DataFrame:
    """``t`` with ``blank`` in its missing cells, for printing: the float columns become object
    columns first (pandas is to refuse a string in a float column), the others keep their dtype."""
    return t.astype({c: object for c in t.columns if t[c].dtype.kind == "f"}).fillna(blank)


def _write_table(t: pd.DataFrame, path: str, digits: int = 3) -> list[str]:
    """Write a table as CSV (atomically) and print it, "-" for cells that do not apply."""
    atomic_write_csv(t.round(digits + 1), path)
    _print_frame(t, digits)
    return [path]


def _write_significant(t: pd.DataFrame, path: str, show: bool = True) -> list[str]:
    """Write a table as CSV with 6 significant digits (p-values of 1e-4 and SEAs of 1e4 alike
    keep their precision) and print it unless ``show`` is off."""
    atomic_write_text(path, t.to_csv(index=False, float_format="%.6g"))
    if show:
        _print_frame(t, 3)
    return [path]


# --- the artefact builders: each writes its files and returns their paths ----------------------
def _summary(o: StudyOutputs) -> list[str]:
    p = o.table("_summary")
    atomic_write_csv(o.summary.round(5), p)
    cols = [c for c in ("label", "case", "n_ok", "n", "sea_mean", "dtwd_mean", "e1_mean",
                        "e2_mean", "final_dist_mean", "note") if c in o.summary]
    _print_frame(o.summary[cols])
    return [p]


def _table1(o: StudyOutputs) -> list[str]:
    t = reports.write_table1(o.scores, o.tables, o.name, rows=o.study.rows)
    print(reports.print_table1(t))
    return [o.table(ext="csv"), o.table(ext="tex")]


def _energy_table(o: StudyOutputs) -> list[str]:
    t = reports.write_energy_table(o.scores, o.tables, f"{o.name}_energy", rows=o.study.rows)
    with pd.option_context("display.width", 220, "display.max_rows", 500):
        print(t.round(3).to_string(index=False))
    return [o.table("_energy", "csv"), o.table("_energy", "tex")]


def _ranking(o: StudyOutputs) -> list[str]:
    return _write_table(ranking(o.scores), o.table("_ranking"), 2)


def _tradeoff(o: StudyOutputs) -> list[str]:
    from dsbench.report import plots

    study = o.study
    box = float(study.task_params.get("factors", [2.0])[0]) if study.task_params else 2.0
    t = reports.tradeoff_table(o.audits, factor=box)
    t["paper_setting"] = t["label"].isin({r.label for r in study.rows if r.paper})
    written = _write_table(t.drop(columns=["hyperparameters"]), o.table())
    fig = plots.fig_tradeoff(t, title=f"{o.name}: SEA on the demos against the median time to the "
                                      f"goal from the {box:g}x box ({study.protocol})")
    return written + plots.save(fig, o.figure())


def _offdemo(o: StudyOutputs) -> list[str]:
    """The off-demo tables and their own provenance: the audit rows' commits, platforms and jobs
    (``<name>.provenance.json`` covers the score rows, and a study's audits can be computed at
    other commits than its scores, as the matrix's are)."""
    prov = o.table("_offdemo", ext="provenance.json")
    atomic_write_text(prov, json.dumps(reports.provenance(o.audits), indent=1, default=str))
    return (_write_table(offdemo_table(o.audits), o.table("_offdemo"))
            + _write_table(offdemo_summary(o.audits), o.table("_offdemo_summary")) + [prov])


def _oneshot(o: StudyOutputs) -> list[str]:
    from dsbench.report import plots

    t = oneshot_table(o.scores, o.study.protocol)
    written = _write_table(t, o.table())
    return written + plots.save(plots.fig_oneshot(t, title=f"{o.name}: one-shot vs full"),
                                o.figure("_oneshot"))


def _joints(o: StudyOutputs) -> list[str]:
    from dsbench.report import plots

    written = []
    for (label, case), res in o.by_label.items():
        if res.paths and load_case(case, o.study.protocol).d > 2:
            fig = plots.fig_joints(res, title=f"{label} on {case} ({o.study.protocol})")
            safe = "".join(ch if ch.isalnum() else "_" for ch in f"{label}_{case}")
            written += plots.save(fig, o.figure(f"_joints_{safe}"))
    return written


def _robot(o: StudyOutputs) -> list[str]:
    from dsbench.robot.tables import SHOWN, robot_runs, scenario_table, write_outputs
    from dsbench.scoring.closed_loop import Tolerances

    tol = Tolerances(**o.study.task_options("robot"))
    runs, outcomes = robot_runs(o.pairs, o.result_of, o.study.cases, o.study.protocol, tol)
    if runs.empty:
        print(f"{o.name}: no robot case, no closed-loop runs")
        return []
    written = write_outputs(runs, outcomes, os.path.join(o.tables, o.name), o.figure(), o.study.protocol)
    table = scenario_table(runs)
    _print_frame(table[[c for c in SHOWN if c in table]], 4)
    return written


def _reproduction_figure(streamlines: bool) -> Callable[[StudyOutputs], list[str]]:
    art = "streamlines" if streamlines else "reproductions"

    def build(o: StudyOutputs) -> list[str]:
        from dsbench.report import plots

        fig = plots.fig_reproductions(o.panel_grid(), cases=o.study.cases, streamlines=streamlines,
                                      title=f"{o.name}: {art} ({o.study.protocol})")
        return plots.save(fig, o.figure(f"_{art}"))

    build.__name__ = f"_{art}"
    return build


def _energy_bars(o: StudyOutputs) -> list[str]:
    from dsbench.report import plots

    fig = plots.fig_energy_bars(o.summary, title=f"{o.name}: E1 and E2 (mean ± std)")
    return plots.save(fig, o.figure("_energy_bars"))


def _energy_contours(o: StudyOutputs) -> list[str]:
    from dsbench.report import plots

    fig = plots.fig_energy_contours(o.panel_grid(), cases=o.study.cases,
                                    title=f"{o.name}: learned energies")
    return plots.save(fig, o.figure("_energy_contours"))


def _settings(o: StudyOutputs) -> tuple[pd.DataFrame, list[str]]:
    """The score rows with their ``setting`` (protocol, or family for folds) and the settings in
    the study's protocol order."""
    from dsbench.report.ranking import with_settings

    scores = with_settings(o.scores) if len(o.scores) else o.scores.assign(setting=[])
    order = [s for s in dict.fromkeys(scores["setting"].dropna()) if s]
    return scores, order


def _rank_tests(o: StudyOutputs) -> list[str]:
    """Per (metric, setting): the ranking table (mean rank, Friedman p, Nemenyi CD, groups,
    not-different sets) → ``tables/<name>_<metric>_<setting>.csv`` and its critical-difference
    diagram → ``figures/<name>_<metric>_<setting>.png/.pdf``; all settings side by side →
    ``tables/<name>_overview.csv``. A (metric, setting) that cannot be ranked (fewer than 3
    labels or 2 complete cases) is named and skipped."""
    from matplotlib.figure import Figure

    from dsbench.report import plots
    from dsbench.report.ranking import RANKED_METRICS, cd_diagram, rank_methods, ranking_frame, side_by_side

    scores, settings = _settings(o)
    written, rankings = [], {}
    for metric in [m for m in RANKED_METRICS if m in scores]:
        for setting in settings:
            rows = scores[scores["setting"] == setting]
            try:
                r = rank_methods(rows, metric, method_col="label")
            except ValueError as e:
                print(f"{o.name}: no ranking by {metric} under {setting}: {e}")
                continue
            rankings[metric, setting] = r
            print(f"\n{metric}, {setting}: Friedman chi2 = {r.friedman_statistic:.3g}, "
                  f"p = {r.friedman_pvalue:.3g}, Nemenyi CD = {r.cd:.3g}, {r.scores.shape[0]} cases")
            written += _write_significant(ranking_frame(r), o.table(f"_{metric}_{setting}"))
            fig = Figure(figsize=(7, 0.9 + 0.3 * len(r.table)))
            ax = fig.subplots()
            cd_diagram(r, ax=ax)
            ax.set_title(f"{o.name}, {setting}{' (held out)' if setting in PROTOCOL_FAMILIES else ''}"
                         f"\n{ax.get_title()}", fontsize=9, pad=18)
            written += plots.save(fig, o.figure(f"_{metric}_{setting}"))
    if rankings:
        written += _write_significant(side_by_side(rankings, settings), o.table("_overview"))
    return written


def _intervals(o: StudyOutputs) -> list[str]:
    """Per setting: mean and 95 % bootstrap interval of each ranked metric per (label, case)
    over the setting's rows (seeds x demos, or folds), the seed spread beside it →
    ``tables/<name>_ci_<setting>.csv``."""
    from dsbench.report.ranking import RANKED_METRICS, interval_table

    scores, settings = _settings(o)
    written = []
    for setting in settings:
        rows = scores[scores["setting"] == setting]
        parts = [interval_table(rows, m) for m in RANKED_METRICS if m in rows]
        t = pd.concat([p for p in parts if len(p)], ignore_index=True) if parts else pd.DataFrame()
        path = o.table(f"_ci_{setting}")
        written += _write_significant(t, path, show=False)  # long: label x case x metric
        print(f"{path}: {len(t)} intervals")
    return written


def _conventions(o: StudyOutputs) -> list[str]:
    """SEA and DTWD of every reproduction under every convention of docs/metrics.md
    (:mod:`dsbench.report.sensitivity`): the Table-I-style means per convention →
    ``tables/<name>_conventions.csv``; the rankings under each (mean rank, group, Friedman p) →
    ``tables/<name>_conventions_ranks.csv``; per metric, scope (a case, or ``mean rank``) and
    pair of labels, the better one under each convention, whether it is the same under all
    (``survives``) and, over the cases, whether the post-hoc test separates the pair under every
    one (``significant_everywhere``) → ``tables/<name>_conventions_orderings.csv``."""
    from dsbench.report.sensitivity import (
        METRIC_FUNCTIONS,
        convention_frame,
        convention_sensitivity,
        records_from_results,
    )

    results = [o.result_of[j] for _, j in o.pairs if j.task == "score" and j in o.result_of]
    frame = convention_frame(records_from_results(results, names=o.label_of))
    if frame.empty:  # energies only, or no reproduction finished: nothing to score again
        print(f"{o.name}: no reproductions to score under the other conventions")
        return []
    means, ranks, orderings = [], [], []
    for metric in METRIC_FUNCTIONS:
        s = convention_sensitivity(frame, metric)
        for conv, t in s.tables.items():
            means.append(t.rename(columns={"method": "label"}).assign(metric=metric, convention=conv))
        for conv, r in s.rankings.items():
            ranks.append(r.table[["method", "mean_rank", "group", "n_cases"]].rename(
                columns={"method": "label"}).assign(metric=metric, convention=conv,
                                                   friedman_p=r.friedman_pvalue, cd=r.cd))
        orderings.append(s.orderings.assign(metric=metric))
        case_rows = s.orderings[s.orderings["scope"] != "mean rank"]
        over = s.orderings[s.orderings["scope"] == "mean rank"]
        print(f"{o.name}, {metric}: {int(case_rows['survives'].sum())} of {len(case_rows)} "
              f"per-case orderings hold under every convention ({', '.join(s.conventions)}); "
              f"over the cases {int(over['survives'].sum())} of {len(over)} by mean rank, "
              f"{int(over.get('significant_everywhere', pd.Series(dtype=bool)).fillna(False).sum())}"
              " of them significant under every one")

    def first(t: pd.DataFrame, cols: list[str]) -> pd.DataFrame:
        return t[cols + [c for c in t.columns if c not in cols]]

    written = _write_significant(first(pd.concat(means, ignore_index=True), ["metric", "convention"]),
                                 o.table("_conventions"), show=False)
    if ranks:
        written += _write_significant(first(pd.concat(ranks, ignore_index=True), ["metric", "convention"]),
                                      o.table("_conventions_ranks"), show=False)
    written += _write_significant(first(pd.concat(orderings, ignore_index=True), ["metric"]),
                                  o.table("_conventions_orderings"), show=False)
    return written


def job_seconds(res: JobResult, column: str = "job_time") -> float:
    """The job's own seconds in its child process: wall (``job_time`` of its rows) or CPU
    (``job_cpu``); NaN for a result without them (one cached before CPU seconds were kept)."""
    t = [r.get(column) for r in res.rows if r.get(column) is not None]
    return float(t[0]) if t else float("nan")


#: the worker counts of the simulated stage times (``cpu_lpt_N``): a laptop, this machine, a
#: workstation and a small cluster
LPT_WORKERS: tuple[int, ...] = (1, 2, 8, 32)


def stage_table(o: StudyOutputs) -> pd.DataFrame:
    """Per stage (:data:`dsbench.study.studies.STAGES`) and learner (study row label): jobs,
    jobs run by this invocation, job-seconds (the sum of the jobs' own times, ``job_time``),
    their CPU seconds (``job_cpu``; NaN when a job lacks them), fit and audit seconds within
    them, the longest job; and per stage a row ``all`` with the
    stage's measured wall time in this invocation (``wall_seconds``, NaN when it ran nothing),
    the wall time its job times give on 2 workers under LPT (``wall_lpt_2``), and the time its
    jobs' CPU seconds give on N workers of a core each (``cpu_lpt_N`` for N in
    :data:`LPT_WORKERS`; NaN when a job lacks them), all simulated (:mod:`dsbench.report.schedule`)."""
    from dsbench.report.schedule import lpt_makespan
    from dsbench.study.studies import STAGES, stage_of

    recs = []
    for job, res in o.result_of.items():
        audit_t = [r.get("audit_time") for r in res.rows if r.get("audit_time") is not None]
        own_fit = any(r.get("fit_source", "own fit") == "own fit" for r in res.rows)
        recs.append({"stage": stage_of(job), "label": o.label_of.get(job, job.label),
                     "job_seconds": job_seconds(res), "cpu_seconds": job_seconds(res, "job_cpu"),
                     "ran": job in o.ran,
                     "fit_seconds": float(res.fit_time) if own_fit else 0.0,
                     "audit_seconds": float(audit_t[0]) if audit_t else 0.0})
    if not recs:
        return pd.DataFrame()
    df = pd.DataFrame(recs)
    out = []
    for stage in [s for s in STAGES if s in set(df["stage"])]:
        g = df[df["stage"] == stage]
        for label, h in [*g.groupby("label", sort=False), ("all", g)]:
            row = {"stage": stage, "label": label, "n_jobs": len(h), "n_run": int(h["ran"].sum()),
                   "job_seconds": float(h["job_seconds"].sum()),
                   "cpu_seconds": float(h["cpu_seconds"].sum(skipna=False)),
                   "fit_seconds": float(h["fit_seconds"].fillna(0).sum()),
                   "audit_seconds": float(h["audit_seconds"].sum()),
                   "job_seconds_max": float(h["job_seconds"].max())}
            if label == "all":
                row["wall_seconds"] = o.stage_walls.get(stage, float("nan"))
                row["wall_lpt_2"] = lpt_makespan(h["job_seconds"].fillna(0), 2)
                cpu = h["cpu_seconds"]
                for n in LPT_WORKERS:
                    row[f"cpu_lpt_{n}"] = float("nan") if cpu.isna().any() else lpt_makespan(cpu, n)
            out.append(row)
    return pd.DataFrame(out)


def _stage_times(o: StudyOutputs) -> list[str]:
    """Per-stage times → ``tables/<name>_stages.csv`` (:func:`stage_table`)."""
    t = stage_table(o)
    written = _write_table(t, o.table("_stages"), digits=1)
    if len(t):
        total = t[t["label"] == "all"]
        print(f"{o.name}: {total['job_seconds'].sum():.0f} job-seconds over {total['n_jobs'].sum()} "
              f"jobs; measured wall of the stages run now: "
              + ", ".join(f"{s} {w:.0f} s" for s, w in o.stage_walls.items()))
    return written


#: artefact name -> the function that builds it
ARTEFACT_BUILDERS: dict[str, Callable[[StudyOutputs], list[str]]] = {
    "summary": _summary,
    "table1": _table1,
    "energy_table": _energy_table,
    "ranking": _ranking,
    "tradeoff": _tradeoff,
    "offdemo": _offdemo,
    "oneshot": _oneshot,
    "joints": _joints,
    "reproductions": _reproduction_figure(streamlines=False),
    "streamlines": _reproduction_figure(streamlines=True),
    "energy_bars": _energy_bars,
    "energy_contours": _energy_contours,
    "robot": _robot,
    "rank_tests": _rank_tests,
    "intervals": _intervals,
    "conventions": _conventions,
    "stage_times": _stage_times,
}
#: the artefacts a study may list
ARTEFACTS: tuple[str, ...] = tuple(ARTEFACT_BUILDERS)
#: the artefacts built from result rows alone (no reproduction, artefact or model): a study that
#: lists only these is served imported rows-only results (:mod:`dsbench.run.cache`)
ROWS_ONLY_ARTEFACTS = frozenset({"summary", "ranking", "rank_tests", "intervals", "offdemo",
                                 "stage_times"})


def reads_rows_only(study: Study) -> bool:
    """Whether every artefact of ``study`` is built from result rows alone."""
    return set(study.artefacts) <= ROWS_ONLY_ARTEFACTS


# --- naming, statuses, results -----------------------------------------------------------------
def _override_label(key: str, values: list) -> str:
    """``key=v1,v2``; a long list is named by its length and a hash instead (file-name limits)."""
    text = ",".join(str(v) for v in values)
    if len(text) > 60:
        text = f"{len(values)}-{hashlib.sha1(text.encode()).hexdigest()[:8]}"
    return f"{key}={text}"


def output_name(study: Study, canonical: Study) -> str:
    """The study's name, plus ``@key=values`` for each of seeds, cases and protocol that differ
    from the study file (``canonical``)."""
    parts = [study.name]
    if list(study.seeds) != list(canonical.seeds):
        parts.append(_override_label("seeds", study.seeds))
    if list(study.cases) != list(canonical.cases):
        parts.append(_override_label("cases", study.cases))
    if (study.protocol, list(study.protocols)) != (canonical.protocol, list(canonical.protocols)):
        parts.append(_override_label("protocol", [study.protocol]))
    return "@".join(parts)


@dataclass
class StudyResult:
    """What :func:`run_study` did: the labelled rows of every job (``frame``), the files it
    wrote, its exit status (module doc), the output name and each job's result."""

    study: Study
    name: str
    frame: pd.DataFrame
    written: list[str] = field(default_factory=list)
    exit_status: int = EXIT_OK
    results: dict[Job, JobResult] = field(default_factory=dict)


def _missing_result(job: Job) -> JobResult:
    """Rows for a job with no stored result (``report --partial``): counted, never scored."""
    from dsbench.scoring.jobs import error_result

    return error_result(job, "missing", "no stored result: the job has not run")


def _stored_results(jobs: list[Job], cache_dir: str, name: str, partial: bool, rows_ok: bool = False,
                    archive: dict[Job, JobResult] | None = None) -> dict[Job, JobResult] | None:
    """The cached result of each job (an imported rows-only one with ``rows_ok``), or with
    ``archive`` its result there (:func:`~dsbench.run.cache.archived_results`); None (after
    saying why) when some are missing and ``partial`` is off, else the missing ones as
    ``missing`` rows."""
    if archive is not None:
        stored = {j: archive.get(j) for j in jobs}
    else:
        cache = Cache(cache_dir)
        stored = {j: cache.get(j, rows_ok=rows_ok) for j in jobs}
    missing = [j for j, r in stored.items() if r is None]
    if missing and not partial:
        where = ("the archive holds none" if archive is not None
                 else f"run 'python -m dsbench study {name}' first")
        print(f"dsbench report: {len(missing)} of {len(jobs)} jobs have no stored result "
              f"(e.g. {missing[0].label} on {missing[0].case}); {where}, or add --partial",
              file=sys.stderr)
        return None
    if missing:
        print(f"dsbench report --partial: {len(missing)} of {len(jobs)} jobs have no stored "
              f"result; they are rows with status 'missing'", file=sys.stderr)
    return {j: r if r is not None else _missing_result(j) for j, r in stored.items()}


def _stages(study: Study, jobs: list[Job]) -> list[tuple[str | None, list[Job]]]:
    """The runs of a study: one per stage in :data:`~dsbench.study.studies.STAGES` order with
    ``by_stage``, else one run of every job (stage ``None``)."""
    if not study.by_stage:
        return [(None, jobs)]
    from dsbench.study.studies import STAGES, stage_of

    of = {j: stage_of(j) for j in jobs}
    return [(s, [j for j in jobs if of[j] == s]) for s in STAGES if s in of.values()]


def _labelled_frame(pairs, result_of: dict[Job, JobResult]) -> pd.DataFrame:
    """Every row of every (study row, job) pair under the study row's label: a job that two
    study rows resolve to appears under both labels."""
    return pd.DataFrame([{**r, "label": row.label} for row, job in pairs for r in result_of[job].rows])


#: run_study's backend names -> the runner's (``local``: worker processes on this machine)
def run_study(name: str, *, seeds: list[int] | None = None, cases: list[str] | None = None,
              protocol: str | None = None, n_jobs: int = 2, backend: str = "local",
              scheduler: str | None = None, cache_dir: str = DEFAULT_CACHE_DIR, force: bool = False,
              timeout: float | None = DEFAULT_TIMEOUT, tables: str = "tables", figures: str = "figures",
              results_dir: str = "results", refit: bool = True, partial: bool = False,
              archive: dict[Job, JobResult] | None = None) -> StudyResult:
    """Run study ``name`` (``studies/<name>.yaml`` or a YAML path) and build its artefacts.

    ``seeds``, ``cases``, ``protocol`` override the study file (and name the outputs so, module
    doc); ``n_jobs``, ``backend`` (``local``, ``dask``, or any joblib backend), ``scheduler``
    (a dask address), ``cache_dir``, ``force``, ``timeout`` (seconds per job) go to the runner;
    ``refit=False`` builds from the cache only (``partial``: the jobs not stored are rows with
    status ``missing``); ``archive`` (with ``refit=False``): the results by job of a rows-only
    archive (:func:`~dsbench.run.cache.archived_results`) instead of the cache. Raises
    ValueError for an artefact the study lists that no builder makes, before any job runs."""
    t0 = time.perf_counter()
    study = load_study(name, seeds=seeds, cases=cases, protocol=protocol)
    unknown = [a for a in study.artefacts if a not in ARTEFACT_BUILDERS]
    if unknown:
        raise ValueError(f"study {study.name}: unknown artefact(s) {', '.join(map(repr, unknown))}; "
                         f"valid: {', '.join(ARTEFACTS)}")
    out_name = output_name(study, load_study(name))
    for row, why in study.skipped():
        print(f"skipping {row.label} ({row.method}): {why}", file=sys.stderr)
    pairs = study.jobs()
    jobs = list(dict.fromkeys(j for _, j in pairs))  # two study rows may resolve to one job
    stage_walls: dict[str, float] = {}
    to_run: set[Job] = set()
    rows_ok = reads_rows_only(study)
    if archive is not None and (refit or not rows_ok):
        raise ValueError("results from a rows-only archive build a report (refit=False) of a study "
                         "that reads rows only")
    if refit:
        runner = dict(n_jobs=n_jobs, backend=backend, scheduler=scheduler, cache_dir=cache_dir,
                      force=force, timeout=timeout, rows_ok=rows_ok)
        cache = Cache(cache_dir)
        to_run = set(jobs) if force else {j for j in jobs if not cache.has(j, rows_ok)}
        result_of = {}
        for stage, stage_jobs in _stages(study, jobs):
            t_stage = time.perf_counter()
            audited = {score_job_of(j) for j in jobs if j.task == "audit"}
            result_of.update(zip(stage_jobs, run_jobs(stage_jobs, keep_models_of=audited, **runner)))
            if stage is not None and to_run & set(stage_jobs):
                stage_walls[stage] = time.perf_counter() - t_stage
                print(f"stage {stage}: {len(stage_jobs)} jobs, {stage_walls[stage]:.1f} s",
                      file=sys.stderr)
    else:
        result_of = _stored_results(jobs, cache_dir, name, partial, rows_ok, archive)
        if result_of is None:
            return StudyResult(study, out_name, pd.DataFrame(), exit_status=EXIT_METHOD_FAILED)
    for res in result_of.values():  # error rows cached before they carried the task
        for r in res.rows:
            r.setdefault("task", res.job.task)
    frame = _labelled_frame(pairs, result_of)
    results_csv = os.path.join(results_dir, f"{out_name}.csv")
    atomic_write_csv(frame, results_csv)
    task = frame["task"] if "task" in frame else pd.Series("score", index=frame.index)
    scores = frame[task.fillna("score") == "score"]
    outputs = StudyOutputs(
        study=study, name=out_name, frame=frame, scores=scores, audits=frame[task == "audit"],
        summary=reports.summarise(scores),
        by_label={(row.label, j.case): result_of[j] for row, j in pairs
                  if j.seed == study.seeds[0] and j.protocol == study.protocol and j.task == "score"},
        tables=tables, figures=figures, pairs=pairs, result_of=result_of,
        label_of={j: row.label for row, j in reversed(pairs)}, stage_walls=stage_walls,
        ran=frozenset(to_run), n_workers=n_jobs)
    written = [results_csv]
    for art in study.artefacts:
        written += ARTEFACT_BUILDERS[art](outputs)
    prov = outputs.table(ext="provenance.json")
    scored = scores if len(scores) else frame  # an audit-only study has no score rows
    atomic_write_text(prov, json.dumps(reports.provenance(scored), indent=1, default=str))
    written.append(prov)
    status = exit_status(frame["status"].dropna() if "status" in frame else [])
    n_bad = int((scored["status"] != "ok").sum()) if "status" in scored else 0
    print(f"\nstudy {out_name}: {len(jobs)} jobs, protocol {study.protocol}, seeds {study.seeds}; "
          f"{n_bad} of {len(scored)} rows not ok")
    print("wrote: " + ", ".join(written))
    print(f"total time: {time.perf_counter() - t0:.1f} s")
    if status == EXIT_UNFINISHED:
        unfinished = [r for r in result_of.values() if r.status in HARNESS_FAILURES]
        print(f"dsbench study {out_name}: {len(unfinished)} of {len(jobs)} jobs unfinished "
              f"({', '.join(sorted({r.status for r in unfinished}))}); rerun to finish them",
              file=sys.stderr)
    return StudyResult(study, out_name, frame, written, status, result_of)


def build_study(name: str, args, refit: bool = True) -> int:
    """The CLI's entry: :func:`run_study` with the fields of ``args`` (an argparse Namespace);
    returns the exit status."""
    seeds = [int(s) for s in args.seeds.split(",")] if getattr(args, "seeds", None) else None
    cases = args.cases.split(",") if getattr(args, "cases", None) else None
    return run_study(
        name, seeds=seeds, cases=cases, protocol=getattr(args, "protocol", None),
        n_jobs=args.jobs, backend=args.backend, scheduler=getattr(args, "scheduler", None),
        cache_dir=args.cache, force=args.force, timeout=args.timeout, tables=args.tables,
        figures=args.figures, refit=refit, partial=getattr(args, "partial", False),
        archive=getattr(args, "archive_results", None)).exit_status
