"""One job = (method, hyperparameters, case, protocol, seed, task): fit, evaluate, and record.

Tasks: ``score`` (reproduce each demo, score), ``audit`` (:mod:`dsbench.scoring.audit`),
``robot`` (one closed-loop scenario on the simulated arm, :mod:`dsbench.scoring.closed_loop`).

:func:`run_job` never raises for a method's failure: a method that raises in ``fit`` or in
evaluation becomes rows with ``status="error"`` and the reason; a non-finite metric becomes
``status="nan"``. Every row carries its provenance.
"""

from __future__ import annotations

import json
import math
import time
import traceback
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from dsbench.api.configs import selection_records
from dsbench.api.registry import get_method
from dsbench.api.specs import format_spec
from dsbench.data.catalogue import load_case
from dsbench.data.protocol import get_protocol
from dsbench.models.components import recording
from dsbench.scoring.evaluate import evaluate, field_on_grid
from dsbench.scoring.metrics import DTWD_DEFAULT, METRIC_COLUMNS
from dsbench.scoring.provenance import git_commit, versions
from dsbench.scoring.selection import SELECT_KEY, select_in_fit

__all__ = ["Job", "JobResult", "run_job", "score_job_of", "reuses_fit", "error_result", "HARNESS_FAILURES",
           "TASKS", "FIT_REUSING_TASKS", "component_source"]

#: statuses of a job the harness could not finish (a time limit, a dead worker, the harness's own
#: error): never cached, recomputed on the next run. A method's own outcome ("error", "nan",
#: a divergence) is a finished result of the code that produced it.
HARNESS_FAILURES = frozenset({"timeout", "crashed", "harness-error"})
#: the tasks a job may have
TASKS = ("score", "audit", "robot")
#: the tasks that study a fitted model: they reuse the fit of their score job (:func:`score_job_of`)
#: when it is in the same run or in the cache
FIT_REUSING_TASKS = frozenset({"audit", "robot"})


def _freeze(v: Any) -> Any:
    """Hashable form of a hyperparameter value (lists become tuples)."""
    if isinstance(v, (list, tuple)):
        return tuple(_freeze(x) for x in v)
    if isinstance(v, np.ndarray):
        return _freeze(v.tolist())
    if isinstance(v, dict):
        return tuple(sorted((k, _freeze(x)) for k, x in v.items()))
    return v


@dataclass(frozen=True)
class Job:
    """``task`` is ``"score"`` (fit, reproduce each demo, score), ``"audit"`` (fit, then the
    off-demo and stability audit of :mod:`dsbench.scoring.audit` with ``task_params``) or
    ``"robot"`` (fit, then the closed-loop scenario ``task_params["scenario"]`` of
    :mod:`dsbench.scoring.closed_loop`)."""

    method: str
    case: str
    protocol: str = "paper"
    seed: int = 0
    params: tuple = ()  # sorted (key, value) pairs, hashable
    task: str = "score"
    task_params: tuple = ()

    @classmethod
    def make(cls, method: str, case: str, protocol: str = "paper", seed: int = 0,
             params: dict | None = None, task: str = "score", task_params: dict | None = None) -> Job:
        return cls(method, case, protocol, int(seed),
                   tuple(sorted((k, _freeze(v)) for k, v in (params or {}).items())),
                   task, tuple(sorted((k, _freeze(v)) for k, v in (task_params or {}).items())))

    @property
    def param_dict(self) -> dict[str, Any]:
        return dict(self.params)

    @property
    def label(self) -> str:
        return format_spec(self.method, self.param_dict)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["params"] = self.param_dict
        return d


@dataclass
class JobResult:
    job: Job
    rows: list[dict]
    paths: dict[int, np.ndarray] = field(default_factory=dict)
    status: str = "ok"
    reason: str = ""
    fit_time: float = float("nan")
    fit_info: dict = field(default_factory=dict)
    hyperparameters: dict = field(default_factory=dict)
    artifacts: dict = field(default_factory=dict)
    model: object | None = None


def _jsonable(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def error_result(job: Job, status: str, reason: str) -> JobResult:
    """Rows for a job the harness could not finish or has not run (``status`` says which): one per
    demo for a score job, one for an audit or a closed-loop scenario (naming it)."""
    idx = [None]
    if job.task == "score":
        try:
            idx = load_case(job.case, job.protocol, split="score").indices
        except Exception:  # a case that cannot load still gets its row
            idx = [-1]
    rows = [{"method": job.method, "spec": job.label, "case": job.case, "protocol": job.protocol,
             "seed": job.seed, "task": job.task, "status": status, "reason": reason,
             **({} if i is None else {"demo": i}), **_scenario_of(job)} for i in idx]
    return JobResult(job, rows, status=status, reason=reason)


def _scenario_of(job: Job) -> dict:
    """``{"scenario": ..., "run": ""}`` for a closed-loop job's status row, else nothing."""
    return {"scenario": dict(job.task_params).get("scenario"), "run": ""} if job.task == "robot" else {}


def component_source(components: list[dict]) -> str:
    """``"fitted"`` or ``"reused"`` when every shared component of a fit
    (:mod:`dsbench.models.components`) was, ``"mixed"`` otherwise, ``""`` without any."""
    sources = {c["source"] for c in components}
    return "" if not sources else sources.pop() if len(sources) == 1 else "mixed"


def score_job_of(job: Job) -> Job:
    """The score job whose fit an audit or a closed-loop job can reuse: same method, parameters,
    case, protocol, seed and in-fit selection."""
    return replace(job, task="score", task_params=tuple(kv for kv in job.task_params
                                                        if kv[0] == SELECT_KEY))


def _config_selection(job: Job) -> list[dict]:
    """The config's selection records (``dsbench.api.configs``) of the values this job uses."""
    params = job.param_dict
    try:
        recs = selection_records(job.method, job.case)
    except Exception:  # a config that cannot be read does not void a result
        return []
    return [{k: r.get(k) for k in ("param", "chosen", "criterion", "protocol", "candidates", "scores",
                                   "seeds", "demos", "command", "commit")} | {"where": "configs"}
            for r in recs if r["param"] in params and params[r["param"]] == r["chosen"]]


def reuses_fit(job: Job) -> bool:
    """Whether ``job`` studies the fit of :func:`score_job_of` (:data:`FIT_REUSING_TASKS`)."""
    return job.task in FIT_REUSING_TASKS


def run_job(job: Job, keep_model: bool = False, fields: bool = True,
            fitted: JobResult | None = None) -> JobResult:
    """Fit ``job.method`` on ``job.case`` under ``job.protocol`` and score it on every demo the
    protocol scores (its held-out demos for ``lodo-K``, else the fitted ones). Rows name the
    fitted demos (``fit_demos``, 0-based like ``demo``), the fold (``fold``: K of ``lodo-K``)
    and whether the scored demo was left out of the fit (``held_out``), and how selected values
    were chosen (``selection``: the configs' records of the values used, or the selection made
    inside this fit).

    A job whose ``task_params`` hold ``select`` (:func:`dsbench.scoring.selection.select_in_fit`)
    first chooses those hyperparameters on its own fit demos' inner folds, then fits with them.

    ``fields``: also keep the 2-D energy/velocity field on a grid (for figures);
    ``keep_model``: keep the fitted model object in the result;
    ``fitted``: for an audit or a closed-loop job, the finished result (with its model) of
    ``score_job_of(job)``: the job then studies that very fit instead of fitting again (rows
    say so in ``fit_source``; ``fit_time`` is that fit's).

    Shared components the fit asked for (:func:`dsbench.models.components.shared_fit`, from the
    store the caller installed) are listed in ``components`` (name, key, ``fitted``/``reused``,
    the component's own fit time) and summarised in ``component_source``.
    """
    protocol = get_protocol(job.protocol)
    demos = load_case(job.case, protocol)  # what the method is fitted on
    scored = load_case(job.case, protocol, split="score") if protocol.holds_out else demos
    task_params = dict(job.task_params)
    select = [tuple(s) for s in task_params.pop(SELECT_KEY, ())]
    reuse = (fitted is not None and reuses_fit(job) and fitted.job == score_job_of(job)
             and fitted.status == "ok" and fitted.model is not None)
    fit = _Fit(selection=[] if select else _config_selection(job),
               source="score job (cached fit)" if reuse else "own fit")
    status, reason, rows, paths, art = "ok", "", [], {}, {}
    try:
        if reuse:
            fit.reuse(fitted)
        else:
            fit.run(job, demos, select)
        rows, paths, art = _run_task(job, fit.method, demos, scored, task_params, fields)
    except Exception as e:  # the failing method gets a row; the run goes on
        status = "error"
        tb = traceback.extract_tb(e.__traceback__)
        where = f" ({tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        reason = f"{type(e).__name__}: {e}{where}"
        rows = [{"demo": i, "status": "error", "reason": reason} for i in scored.indices]
        if job.task != "score":
            rows = [{"status": "error", "reason": reason, **_scenario_of(job)}]
    if job.task != "robot":  # a closed-loop run's NaN measure says "does not apply"
        _flag_non_finite(rows)
    if status == "ok" and any(r["status"] != "ok" for r in rows):
        status = next(r["status"] for r in rows if r["status"] != "ok")
        reason = next(r["reason"] for r in rows if r["status"] != "ok")
    prov = _provenance(job, protocol, demos, fit)
    fit_set = set(demos.indices)
    rows = [{**prov, **r, **({"held_out": r["demo"] not in fit_set} if "demo" in r else {})}
            for r in rows]
    return JobResult(job, rows, paths, status, reason, fit.time, fit.info, fit.hp, art,
                     fit.method if keep_model and status != "error" else None)


@dataclass
class _Fit:
    """The fitted method of a job and what its rows record about the fit."""

    selection: list[dict]
    source: str
    method: Any = None
    hp: dict = field(default_factory=dict)
    time: float = float("nan")
    info: dict = field(default_factory=dict)
    components: list[dict] = field(default_factory=list)

    def reuse(self, fitted: JobResult) -> None:
        """Take the fit of the finished score job ``fitted``."""
        self.method, self.hp, self.time, self.info = (fitted.model, dict(fitted.hyperparameters),
                                                      fitted.fit_time, dict(fitted.fit_info))
        self.components = json.loads((fitted.rows or [{}])[0].get("components") or "[]")

    def run(self, job: Job, demos, select: list[tuple]) -> None:
        """Choose the in-fit selected values (if any), build the method with the job's seed as its
        ``random_state`` unless given, and fit it on ``demos``, recording shared components."""
        params = job.param_dict
        if select:
            chosen, self.selection = select_in_fit(job, select)
            params = {**params, **chosen}
        self.method = get_method(job.method, **params)
        if "random_state" in self.method.get_params() and "random_state" not in params:
            self.method.set_params(random_state=job.seed)
        self.hp = {k: _jsonable(v) for k, v in self.method.get_params().items()}
        t0 = time.perf_counter()
        with recording() as log:
            try:
                self.method.fit(demos)
            finally:
                self.components = [r.as_dict() for r in log]
        self.time = time.perf_counter() - t0
        self.info = {k: _jsonable(v) for k, v in self.method.fit_info().items()}


def _run_task(job: Job, method, demos, scored, task_params: dict, fields: bool):
    """(rows, paths, artefacts) of ``job.task`` on the fitted ``method``."""
    paths, art = {}, {}
    if job.task == "audit":
        from dsbench.scoring.audit import audit

        rows, art = audit(method, demos, seed=job.seed, **task_params)
    elif job.task == "robot":
        from dsbench.scoring.closed_loop import close_loop

        rows, art = close_loop(method, demos, **task_params)
    elif job.task == "score":
        rows, paths = evaluate(method, scored)
    else:
        raise ValueError(f"unknown task {job.task!r}; valid tasks: {', '.join(TASKS)}")
    if fields and job.task == "score":
        try:
            art = field_on_grid(method, demos)
        except Exception as e:  # a field that cannot be drawn does not void the scores
            art = {"error": f"{type(e).__name__}: {e}"}
    return rows, paths, art


def _flag_non_finite(rows: list[dict]) -> None:
    """A row of status ``ok`` with a non-finite metric becomes status ``nan``, naming them."""
    for r in rows:
        bad = [c for c in METRIC_COLUMNS if c in r and not math.isfinite(r[c])]
        if bad and r["status"] == "ok":
            r["status"], r["reason"] = "nan", f"non-finite {', '.join(bad)}"


def _provenance(job: Job, protocol, demos, fit: _Fit) -> dict:
    """The columns every row of ``job`` carries: what was fitted, on what, how, with which code."""
    return {
        "method": job.method,
        "spec": job.label,
        "case": job.case,
        "protocol": protocol.name,
        "seed": job.seed,
        "task": job.task,
        "fold": protocol.fold,
        "fit_demos": json.dumps(demos.indices),
        "hyperparameters": json.dumps(fit.hp, sort_keys=True, default=str),
        "fit_time": fit.time,
        "fit_source": fit.source,
        "component_source": component_source(fit.components),
        "components": json.dumps(fit.components, sort_keys=True),
        "fit_info": json.dumps(fit.info, sort_keys=True, default=str),
        "selection": json.dumps(fit.selection, sort_keys=True, default=str) if fit.selection else "",
        "dtwd_convention": DTWD_DEFAULT,
        "git_commit": git_commit(),
        "versions": json.dumps(versions(), sort_keys=True),
    }
