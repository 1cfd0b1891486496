"""How much a comparison depends on the metric's convention (docs/metrics.md, "Other conventions").

Given reproductions (or a frame of per-convention scores), score each under every SEA and DTWD
convention, build a Table-I-style table (mean ± std over demos, per case and method) and a
ranking (:mod:`dsbench.report.ranking`) under each, and list which pairwise orderings hold under every
convention: per case (which method has the lower mean) and over the cases (mean rank, and
whether the post-hoc test separates the pair).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any

import numpy as np
import pandas as pd

from dsbench.report.ranking import Ranking, case_scores, rank_scores
from dsbench.scoring import metrics

__all__ = [
    "METRIC_FUNCTIONS",
    "records_from_results",
    "convention_frame",
    "convention_tables",
    "format_table",
    "ConventionSensitivity",
    "convention_sensitivity",
]

#: metric name -> (function(rep, demo, convention=...), its registry of conventions)
METRIC_FUNCTIONS: dict[str, tuple[Any, dict]] = {
    "sea": (metrics.sea, metrics.SEA_CONVENTIONS),
    "dtwd": (metrics.dtwd, metrics.DTWD_CONVENTIONS),
}

_KEYS = ("method", "case", "seed", "demo")


def records_from_results(results: Iterable[Any], method_key: str = "label",
                         names: Mapping[Any, str] | None = None) -> list[dict[str, Any]]:
    """Records for :func:`convention_frame` from the runner's ``JobResult`` objects (score jobs
    with their ``paths``): each reproduction beside its demo, loaded again under the job's
    protocol. A demo whose row is the method's failure (not ``ok``: a diverged reproduction)
    gives a record without a reproduction, which every convention scores as a failure, ranked
    last as the rankings rank it; a job the harness did not finish gives none. ``method_key``:
    ``"label"`` (the spec, hyperparameters included) or ``"method"``; ``names``: job -> the name
    to use instead (a study's row labels)."""
    from dsbench.data.catalogue import load_case
    from dsbench.scoring.jobs import HARNESS_FAILURES

    out, demos_of = [], {}
    for res in results:
        job = res.job
        if job.task != "score" or res.status in HARNESS_FAILURES:
            continue
        key = (job.case, job.protocol)
        if key not in demos_of:
            demos_of[key] = load_case(job.case, protocol=job.protocol)
        demos = demos_of[key]
        pos = dict(zip(demos.indices, (tr.pos for tr in demos.trajectories)))
        name = (names or {}).get(job) or (job.label if method_key == "label" else job.method)
        for row in sorted(res.rows, key=lambda r: r.get("demo", -1)):
            idx = row.get("demo")
            if idx not in pos:
                continue
            if row.get("status") == "ok" and idx not in res.paths:
                continue  # scored but its path not kept (a study without paths): nothing to rescore
            out.append({"method": name, "case": job.case, "seed": job.seed, "demo": idx,
                        "reproduction": res.paths.get(idx) if row.get("status") == "ok" else None,
                        "demo_pos": pos[idx]})
    return out


def convention_frame(records: Iterable[Mapping[str, Any]], metric_names: Sequence[str] = ("sea", "dtwd"),
                     conventions: Mapping[str, Sequence[str]] | None = None) -> pd.DataFrame:
    """Score reproductions under every convention: one row per record, metric and convention.

    ``records``: mappings with ``method``, ``case``, ``demo`` (and optionally ``seed``),
    ``reproduction`` and ``demo_pos``, both (T, d) arrays. ``conventions``: per metric the names
    to compute (default: all of its registry). A convention that is not defined for the data
    (2-D-only conventions on a 3-D case) gives NaN; a record without a reproduction (the
    method's failure) gives NaN with ``status`` ``"failed"``. Columns: method, case, seed, demo,
    metric, convention, value, status.
    """
    rows = []
    for rec in records:
        key = {k: rec.get(k, 0 if k == "seed" else None) for k in _KEYS}
        failed = rec.get("reproduction") is None
        for name in metric_names:
            fn, registry = METRIC_FUNCTIONS[name]
            for conv in (conventions or {}).get(name, list(registry)):
                value = float("nan")
                if not failed:
                    try:
                        value = fn(rec["reproduction"], rec["demo_pos"], convention=conv)
                    except ValueError as e:
                        if "2-D" not in str(e):
                            raise
                rows.append({**key, "metric": name, "convention": conv, "value": value,
                             "status": "failed" if failed else "ok"})
    return pd.DataFrame(rows, columns=[*_KEYS, "metric", "convention", "value", "status"])


def convention_tables(frame: pd.DataFrame, metric: str) -> dict[str, pd.DataFrame]:
    """Per convention, Table I's layout in tidy form: case, method, mean, std (ddof = 0, over the
    rows: demos and seeds), n."""
    sub = frame[frame["metric"] == metric]
    out = {}
    for conv, g in sub.groupby("convention", sort=False):
        agg = g.groupby(["case", "method"], sort=True)["value"]
        out[str(conv)] = pd.DataFrame({
            "mean": agg.mean(), "std": agg.std(ddof=0), "n": agg.count(),
        }).reset_index()
    return out


def format_table(table: pd.DataFrame, digits: int = 1) -> pd.DataFrame:
    """Cases x methods of ``mean ± std`` strings, as Table I prints them."""
    cell = table.apply(lambda r: f"{r['mean']:.{digits}f} ± {r['std']:.{digits}f}"
                       if np.isfinite(r["mean"]) else "-", axis=1)
    return table.assign(cell=cell).pivot(index="case", columns="method", values="cell")


@dataclass
class ConventionSensitivity:
    """The outcome of :func:`convention_sensitivity` for one metric.

    ``tables``: convention -> tidy Table-I table (:func:`convention_tables`);
    ``rankings``: convention -> :class:`dsbench.report.ranking.Ranking` (only where 3+ methods and 2+
    complete cases); ``orderings``: one row per scope (a case, or ``"mean rank"``) and pair of
    methods: ``a``, ``b``, the better of the two under each convention (a column per convention,
    ``"tie"`` if equal), ``survives`` (one winner under every convention) and, for the mean-rank
    rows, ``significant_everywhere`` (the post-hoc test separates the pair under every convention).
    """

    metric: str
    conventions: list[str]
    tables: dict[str, pd.DataFrame]
    rankings: dict[str, Ranking] = field(default_factory=dict)
    orderings: pd.DataFrame = field(default_factory=pd.DataFrame)

    def surviving(self, scope: str | None = None) -> pd.DataFrame:
        """The orderings that hold under every convention (of one scope if given)."""
        o = self.orderings[self.orderings["survives"]]
        return o if scope is None else o[o["scope"] == scope]


def _winner(a: str, b: str, va: float, vb: float, a_failed: bool = False, b_failed: bool = False) -> str:
    """The better of a and b by their means; one that failed on the case loses to one that did
    not; "tie" if equal or both failed; "n/a" if a mean is missing otherwise."""
    if a_failed or b_failed:
        return "tie" if a_failed and b_failed else b if a_failed else a
    if not (np.isfinite(va) and np.isfinite(vb)):
        return "n/a"
    return a if va < vb else b if vb < va else "tie"


def convention_sensitivity(frame: pd.DataFrame, metric: str, *, conventions: Sequence[str] | None = None,
                           posthoc: str = "nemenyi", alpha: float = 0.05) -> ConventionSensitivity:
    """Tables, rankings and the pairwise orderings that survive every convention of ``metric``.

    ``frame``: the long frame of :func:`convention_frame` (columns method, case, seed, demo,
    metric, convention, value); lower is better for every metric here.
    """
    sub = frame[frame["metric"] == metric]
    convs = list(conventions) if conventions is not None else list(dict.fromkeys(sub["convention"]))
    if not convs:
        raise ValueError(f"no rows for metric {metric!r}")
    tables = {c: t for c, t in convention_tables(sub, metric).items() if c in convs}
    rankings: dict[str, Ranking] = {}
    for c in convs:
        sub_c = sub[sub["convention"] == c]
        if "status" in sub_c:  # a failure counts (ranked last); an undefined convention does not
            sub_c = sub_c[(sub_c["status"] == "failed") | np.isfinite(sub_c["value"].astype(float))]
            scores = case_scores(sub_c, "value", ok_only=True)
        else:
            scores = case_scores(sub_c, "value", ok_only=False)
        if scores.shape[1] >= 3 and scores.shape[0] >= 2:
            rankings[c] = rank_scores(scores, metric=f"{metric} [{c}]", posthoc=posthoc, alpha=alpha)
    means = {c: tables[c].set_index(["case", "method"])["mean"] for c in convs}
    methods = sorted(map(str, sub["method"].unique()))
    failed = (set(map(tuple, sub.loc[sub["status"] == "failed", ["case", "method"]].astype(str).to_numpy()))
              if "status" in sub else set())
    rows = []
    for case in sorted(map(str, sub["case"].unique())):
        for a, b in combinations(methods, 2):
            win = {c: _winner(a, b, means[c].get((case, a), np.nan), means[c].get((case, b), np.nan),
                              (case, a) in failed, (case, b) in failed) for c in convs}
            rows.append({"scope": case, "a": a, "b": b, **win, "survives": _same_winner(win)})
    if len(rankings) == len(convs):
        for a, b in combinations(methods, 2):
            win, sig = {}, []
            for c, r in rankings.items():
                mr = r.table.set_index("method")["mean_rank"]
                win[c] = _winner(a, b, mr.get(a, np.nan), mr.get(b, np.nan))
                sig.append(a in mr and b in mr and r.different(a, b))
            rows.append({"scope": "mean rank", "a": a, "b": b, **win, "survives": _same_winner(win),
                         "significant_everywhere": _same_winner(win) and all(sig)})
    orderings = pd.DataFrame(rows)
    return ConventionSensitivity(metric, convs, tables, rankings, orderings)


def _same_winner(win: Mapping[str, str]) -> bool:
    w = set(win.values())
    return len(w) == 1 and not w & {"tie", "n/a"}
