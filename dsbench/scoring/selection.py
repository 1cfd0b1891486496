"""Hyperparameter selection whose criterion never reads the reported metric on the reported demos.

A selection evaluates every candidate value of one hyperparameter on one case under one
(outer) protocol by a criterion (:data:`CRITERIA`, docs/selection.md):

- ``inner-lodo-sea``: for each demo the outer protocol fits on, fit on the others and take the
  SEA of the reproduction of the left-out demo (the inner folds ``inner-J-of-P`` of
  :func:`dsbench.data.protocol.inner_protocols`); the score is the mean over the folds (and seeds).
  The model scored on a demo never saw it, and nothing the outer protocol holds out is used.
- ``inner-lodo-dtwd``: the same with DTWD.
- ``velocity-rmse``: fit on the outer protocol's fit demos and take the RMSE of the fitted
  velocity field against the demo velocities at the demo positions (a fit criterion: no
  rollout, no shape metric).

The lowest score wins; ties go to the candidate listed first; a candidate whose job fails (an
error, a non-finite number, a diverged rollout on any fold) scores NaN and cannot win.

The same code runs in two places: the ``select`` command sends every (candidate, fold, seed) job
through the runner (cached) and writes the chosen values into ``configs/`` with a record; and a
job on a held-out protocol whose configured value was selected on demos it holds out re-selects
inside its own fit (:func:`select_in_fit`, scikit-learn's ``*CV`` pattern), on its own fit demos.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsbench.api.configs import selection_records
from dsbench.data.protocol import get_protocol, inner_protocols

__all__ = ["Criterion", "CRITERIA", "criterion_protocols", "candidate_score", "choose",
           "leaking_records", "make_job", "select_in_fit", "selection_task_params", "SELECT_KEY"]

#: the task parameter of a job that selects a hyperparameter inside its fit
SELECT_KEY = "select"


@dataclass(frozen=True)
class Criterion:
    """``metric``: the row column averaged (lower is better); ``inner``: scored on inner folds."""

    name: str
    metric: str
    inner: bool
    description: str


CRITERIA: dict[str, Criterion] = {c.name: c for c in [
    Criterion("inner-lodo-sea", "sea", True,
              "mean SEA over the inner leave-one-demo-out folds of the fit demos (fit on all but "
              "one, score the left-out one)"),
    Criterion("inner-lodo-dtwd", "dtwd", True,
              "mean DTWD over the inner leave-one-demo-out folds of the fit demos"),
    Criterion("velocity-rmse", "vel_rmse", False,
              "velocity RMSE of the DS fitted on the fit demos, at those demos' positions (a fit "
              "criterion: no rollout)"),
]}


def get_criterion(name: str) -> Criterion:
    try:
        return CRITERIA[name]
    except KeyError:
        raise ValueError(f"unknown criterion {name!r}; valid criteria: {', '.join(CRITERIA)}") from None


def criterion_protocols(criterion: str, protocol: str, n_demos: int) -> list[str]:
    """The protocols a criterion's jobs run under for the outer ``protocol``: its inner folds,
    or the protocol itself for a fit criterion."""
    c = get_criterion(criterion)
    return inner_protocols(protocol, n_demos) if c.inner else [get_protocol(protocol).name]


def candidate_score(rows: list[dict], criterion: str) -> float:
    """Mean of the criterion's metric over ``rows`` (every scored demo of every fold and seed of
    one candidate); NaN when there are none or any row is not ok."""
    metric = get_criterion(criterion).metric
    if not rows or any(r.get("status") != "ok" for r in rows):
        return float("nan")
    vals = [float(r[metric]) for r in rows]
    return float(np.mean(vals)) if all(math.isfinite(v) for v in vals) else float("nan")


def choose(scores: list[float]) -> int | None:
    """Index of the lowest finite score (the first of equal ones); None when none is finite."""
    finite = [(s, i) for i, s in enumerate(scores) if math.isfinite(s)]
    return min(finite)[1] if finite else None


def leaking_records(method: str, case: str, protocol: str, given: dict | None = None,
                    config_dir: str | None = None) -> list[dict]:
    """The selection records of ``method`` on ``case`` whose values were chosen on a demo that
    ``protocol`` holds out (so using the value would leak that demo into the fold), less those
    of hyperparameters given explicitly (``given`` wins over configs)."""
    proto = get_protocol(protocol)
    if not proto.holds_out:
        return []
    kw = {} if config_dir is None else {"directory": config_dir}
    records = [r for r in selection_records(method, case, **kw) if r["param"] not in (given or {})]
    if not records:
        return []
    from dsbench.data.catalogue import n_demos

    n = n_demos(case)
    scored = set(proto.scored_demos(n))
    return [r for r in records if scored & set(r.get("demos") or range(n))]  # none recorded: all


def make_job(method: str, case: str, protocol: str, seed: int, params: dict, given: dict | None = None,
             task: str = "score", task_params: dict | None = None, config_dir: str | None = None):
    """The job of ``method`` on ``case`` under ``protocol`` with the merged ``params``; on a
    held-out protocol, a configured value whose selection saw a held-out demo is dropped and
    selected again inside the job's fit on its own fit demos (:func:`select_in_fit`)."""
    from dsbench.scoring.jobs import Job

    records = leaking_records(method, case, protocol, given, config_dir)
    if records:
        drop = {r["param"] for r in records}
        params = {k: v for k, v in params.items() if k not in drop}
        task_params = {**(task_params or {}), **selection_task_params(records)}
    return Job.make(method, case, protocol, seed, params, task=task, task_params=task_params)


def selection_task_params(records: list[dict]) -> dict:
    """Task parameters that make a job select each recorded hyperparameter inside its fit, with
    the record's candidates and criterion."""
    if not records:
        return {}
    return {SELECT_KEY: [(r["param"], tuple(r["candidates"]), r["criterion"]) for r in records]}


def select_in_fit(job, select: list[tuple[str, tuple, str]]) -> tuple[dict[str, Any], list[dict]]:
    """Choose each ``(param, candidates, criterion)`` in turn for ``job`` on its own fit demos
    (the inner folds of ``job.protocol``), in this process; later ones see earlier choices.
    Returns the chosen values and a record per parameter (criterion, candidates, scores, the
    demos the selection fitted or scored)."""
    from dsbench.data.catalogue import n_demos
    from dsbench.scoring.jobs import Job, run_job

    params = dict(job.param_dict)
    chosen, records = {}, []
    n = n_demos(job.case)
    for param, candidates, criterion in select:
        protocols = criterion_protocols(criterion, job.protocol, n)
        scores, seen = [], set()
        for value in candidates:
            rows = []
            for p in protocols:
                res = run_job(Job.make(job.method, job.case, p, job.seed, {**params, param: value}),
                              fields=False)
                rows += res.rows
                seen |= {int(r["demo"]) for r in res.rows if "demo" in r}
                seen |= set(get_protocol(p).select_demos(n))
            scores.append(candidate_score(rows, criterion))
        k = choose(scores)
        if k is None:
            raise RuntimeError(f"selection of {param} failed: every candidate of {list(candidates)} "
                               f"failed under {criterion}")
        params[param] = chosen[param] = candidates[k]
        records.append({"param": param, "criterion": criterion, "candidates": list(candidates),
                        "scores": [None if not math.isfinite(s) else float(f"{s:.6g}") for s in scores],
                        "chosen": candidates[k], "protocols": protocols, "demos": sorted(seen),
                        "where": "inside the job's fit"})
    return chosen, records
