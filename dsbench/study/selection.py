"""The ``select`` command's work: choose one hyperparameter per case by a criterion of
:mod:`dsbench.scoring.selection`, every (candidate, fold, seed) fit a job of the runner (cached;
a failure is a row, never a cached result), and record the choice in ``configs/``.

:func:`plan_selection` builds and checks every job before any runs; :func:`summarise` turns the
finished results into one record per case (chosen value, score of every candidate, the demos
the selection fitted or scored); :func:`dsbench.api.configs.write_selection` writes them.
"""

from __future__ import annotations

import datetime
import glob
import math
import os
from dataclasses import dataclass, field
from typing import Any

import yaml

from dsbench.api.configs import CONFIG_DIR, case_params, merge_params
from dsbench.api.registry import canonical_name
from dsbench.data.catalogue import n_demos
from dsbench.data.protocol import PROTOCOL_FAMILIES, get_protocol
from dsbench.scoring.jobs import Job, JobResult
from dsbench.scoring.selection import candidate_score, choose, criterion_protocols, get_criterion

__all__ = ["SelectionPlan", "plan_selection", "summarise", "config_file_of", "yaml_block"]


@dataclass
class SelectionPlan:
    """Every job of one selection, and which (case, candidate) each belongs to."""

    method: str
    param: str
    candidates: list
    cases: list[str]
    criterion: str
    protocol: str
    seeds: list[int]
    jobs: list[Job] = field(default_factory=list)
    owner: dict[Job, tuple[str, int]] = field(default_factory=dict)  # job -> (case, candidate)


def plan_selection(method: str, given: dict, param: str, candidates: list, cases: list[str],
                   criterion: str, protocol: str, seeds: list[int], use_config: bool = True,
                   check=None, config_dir: str = CONFIG_DIR) -> SelectionPlan:
    """The jobs that score each candidate on each case: the case's config (unless
    ``use_config`` is False) under ``given``, with ``param`` set to the candidate, under each
    protocol of the criterion (the inner folds of ``protocol``) and each seed. ``check(name,
    params)`` validates every combination (raises ValueError) before anything runs."""
    get_criterion(criterion)
    if protocol in PROTOCOL_FAMILIES:
        raise ValueError(f"--protocol {protocol} is a protocol family; select for one protocol "
                         f"(paper, lodo-K, ...): a fold's job re-selects inside its fit anyway")
    protocol = get_protocol(protocol).name
    if param in given:
        raise ValueError(f"{param} is selected, so the method spec must not set it")
    if len(candidates) < 2 or len({repr(c) for c in candidates}) != len(candidates):
        raise ValueError(f"--param {param} needs at least 2 distinct candidates, got {candidates}")
    plan = SelectionPlan(method, param, list(candidates), list(cases), criterion, protocol,
                         list(seeds))
    for case in cases:
        try:
            protocols = criterion_protocols(criterion, protocol, n_demos(case))
        except ValueError as e:
            raise ValueError(f"--protocol {protocol} on case {case}: {e}") from None
        base = merge_params(case_params(method, case, config_dir) if use_config else {}, given)
        base.pop(param, None)
        for k, value in enumerate(candidates):
            params = {**base, param: value}
            if check is not None:
                check(method, params)
            for p in protocols:
                for s in seeds:
                    job = Job.make(method, case, p, s, params)
                    plan.jobs.append(job)
                    plan.owner[job] = (case, k)
    return plan


def _demos_used(res: JobResult) -> set[int]:
    """Every demo a job fitted on or scored (0-based, as in its rows)."""
    out = set()
    for r in res.rows:
        if "demo" in r and r["demo"] is not None and int(r["demo"]) >= 0:
            out.add(int(r["demo"]))
        if r.get("fit_demos"):
            out |= set(yaml.safe_load(r["fit_demos"]))
    return out


def _rounded(x: float) -> float | None:
    return float(f"{x:.6g}") if math.isfinite(x) else None


def summarise(plan: SelectionPlan, results: list[JobResult]) -> dict[str, dict[str, Any]]:
    """Per case: ``chosen`` (None when every candidate failed), ``scores`` (criterion per
    candidate, None for a failed one), ``demos`` (0-based: every demo any of its jobs fitted
    on or scored), ``failed`` (the first failure's reason per failed candidate)."""
    rows: dict[tuple[str, int], list[dict]] = {}
    demos: dict[str, set[int]] = {c: set() for c in plan.cases}
    reasons: dict[tuple[str, int], str] = {}
    for res in results:
        case, k = plan.owner[res.job]
        rows.setdefault((case, k), []).extend(res.rows)
        demos[case] |= _demos_used(res)
        if res.status != "ok":
            reasons.setdefault((case, k), f"{res.job.protocol}: {res.status}: {res.reason}")
    out = {}
    for case in plan.cases:
        scores = [candidate_score(rows.get((case, k), []), plan.criterion)
                  for k in range(len(plan.candidates))]
        best = choose(scores)
        out[case] = {"chosen": None if best is None else plan.candidates[best],
                     "scores": [_rounded(s) for s in scores], "demos": sorted(demos[case])}
        failed = {str(plan.candidates[k]): reasons[(case, k)] for k in range(len(plan.candidates))
                  if (case, k) in reasons}
        if failed:
            out[case]["failed"] = failed
    return out


def run_record(plan: SelectionPlan, command: str, commit: str) -> dict[str, Any]:
    """What one selection run was: criterion, protocol, candidates, seeds, command, commit, date."""
    return {"criterion": plan.criterion, "protocol": plan.protocol, "candidates": plan.candidates,
            "seeds": plan.seeds, "command": command, "commit": commit,
            "date": datetime.date.today().isoformat()}


def case_records(summary: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The per-case records to write: the cases with a chosen value, without failure texts."""
    return {c: {k: v for k, v in s.items() if k in ("chosen", "scores", "demos")}
            for c, s in summary.items() if s["chosen"] is not None}


def config_file_of(method: str, directory: str = CONFIG_DIR) -> str:
    """The config file that configures ``method`` (ValueError when none does)."""
    for path in sorted(glob.glob(os.path.join(directory, "*.yaml"))):
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        if any(canonical_name(k) == canonical_name(method) for k in data):
            return path
    raise ValueError(f"no file of {directory} configures {method!r}; give --write PATH")


def yaml_block(method: str, param: str, run: dict, cases: dict[str, dict]) -> str:
    """The records as the YAML that ``--write`` puts under the method's ``_selected`` key."""
    return yaml.safe_dump({method: {"_selected": {param: {"runs": [run], "cases": {
        c: {**r, "run": 0} for c, r in cases.items()}}}}}, sort_keys=False,
        default_flow_style=None, width=100)
