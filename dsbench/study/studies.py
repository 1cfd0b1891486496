"""Studies: named sets of jobs (rows × cases × seeds under one protocol), kept in ``studies/*.yaml``.

A row is ``{label, method, params}``; per-case hyperparameters come from ``configs/*.yaml``
(:mod:`dsbench.study.configs`) and a row's ``params`` override them. ``cases: all`` means every case;
``cases: lasa`` / ``synthetic`` every case of that family;
``rows: all-learners`` / ``all-energies`` mean every available plugin of that kind.
A protocol family (``protocols: [paper, lodo]``) stands for every fold of each case
(``lodo-1`` .. ``lodo-N``, N the case's demos); fold K runs under seed s + K - 1 for each study
seed s (``fold_seeds: all``, the default) or for the first study seed only (``fold_seeds: first``).
``audit_on: {protocol: paper, seeds: [0]}`` gives the audit task to those jobs only (the full
matrix audits one in-sample seed). A job's stage (:func:`stage_of`) is ``score in-sample``,
``score held-out`` (a fold) or ``audit``; ``by_stage: true`` runs the stages one after another,
each timed (:mod:`dsbench.report.artefacts`, artefact ``stage_times``). A score job whose fit
takes no seed (:func:`takes_a_seed`) runs under the first seed of its protocol only.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import yaml

from dsbench.api.registry import get_method, method_info, methods
from dsbench.data.catalogue import case_info, n_demos
from dsbench.data.catalogue import cases as all_cases
from dsbench.data.protocol import PROTOCOL_FAMILIES, is_protocol_name, needs_demo_count, protocol_seeds
from dsbench.resources import CONFIG_DIR, STUDY_DIR
from dsbench.scoring.jobs import TASKS, Job
from dsbench.scoring.selection import make_job
from dsbench.study.configs import case_params, merge_params

__all__ = ["Study", "StudyRow", "StudyError", "load_study", "STUDY_DIR", "STUDY_KEYS", "study_names",
           "STAGES", "stage_of"]

#: the stages of a study's jobs, in the order ``by_stage`` runs them
STAGES = ("score in-sample", "score held-out", "audit", "robot")


def takes_a_seed(method: str, params: dict) -> bool:
    """Whether a score job of ``method`` with ``params`` depends on its seed: the job's seed
    reaches a fit only as the estimator's ``random_state`` (:func:`dsbench.scoring.jobs.run_job`),
    and not when ``params`` pin it; a plugin declaring ``deterministic = False`` keeps every seed.
    A seed-free fit (``linear``, ``plyds``, ``fdm-ds``) gives the same rows under every seed; a
    study scores it under the first seed of each protocol only, since copies of one result would
    add jobs, and rows that narrow a bootstrap interval without adding information."""
    try:
        est = get_method(method, **params)
    except Exception:  # a spec the job itself will refuse: keep every seed, the job reports it
        return True
    if not getattr(est, "deterministic", True):  # varies from fit to fit: every seed shows it
        return True
    if "random_state" in params:  # pinned: run_job does not set it from the job's seed
        return False
    return "random_state" in est.get_params()


def stage_of(job: Job) -> str:
    """``audit`` or ``robot`` for an audit or closed-loop job (its task); for a score job
    ``score held-out`` when its protocol holds demos out (``lodo-K``), else ``score in-sample``."""
    if job.task in ("audit", "robot"):
        return job.task
    from dsbench.data.protocol import get_protocol

    return "score held-out" if get_protocol(job.protocol).holds_out else "score in-sample"


@dataclass(frozen=True)
class StudyRow:
    """``paper``: this row is the paper's own setting (marked in trade-off figures).
    ``variant``: what the row shows, in words (a table's ``variant`` column). ``paper_row``: the
    row of the paper's table its paper columns show (Table I: ``paper_table1.csv``'s method);
    "" (the default) for the row's own label, None for a row the paper does not have (no paper
    value, no ratio)."""

    label: str
    method: str
    params: dict = field(default_factory=dict, hash=False)
    paper: bool = field(default=False, compare=False)
    variant: str = field(default="", compare=False)
    paper_row: str | None = field(default="", compare=False)

    @property
    def paper_name(self) -> str | None:
        """The paper row this row is shown beside (its label unless ``paper_row`` names another),
        None for none."""
        return None if self.paper_row is None else (self.paper_row or self.label)

    @property
    def group(self) -> str:
        """``"paper"`` (the paper's own row), ``"variant"`` (shown beside another paper row) or
        ``"extended"`` (no paper row)."""
        if self.paper_name is None:
            return "extended"
        return "paper" if self.paper_name == self.label else "variant"


@dataclass
class Study:
    name: str
    protocol: str
    seeds: list[int]
    cases: list[str]
    rows: list[StudyRow]
    artefacts: list[str] = field(default_factory=lambda: ["summary"])
    protocols: list[str] = field(default_factory=list)  # more than one: every job under each
    tasks: list[str] = field(default_factory=lambda: ["score"])  # "score", "audit", "robot"
    #: options of the audit task (dsbench.scoring.audit.audit) and of the robot task
    #: (dsbench.scoring.closed_loop.Tolerances); each task gets its own
    task_params: dict = field(default_factory=dict)
    config_dir: str = CONFIG_DIR
    fold_seeds: str = "all"  # a family's folds under every study seed, or the first only
    audit_on: dict = field(default_factory=dict)  # {protocol, seeds}: the only jobs audited
    by_stage: bool = False  # run the stages one after another, each timed

    def audits(self, protocol: str, seed: int) -> bool:
        """Whether the job under (``protocol``, ``seed``) gets the audit task (``audit_on``)."""
        on = self.audit_on
        return (on.get("protocol", protocol) == protocol
                and seed in on.get("seeds", [seed]))

    def protocol_seeds(self, case: str) -> list[tuple[str, int]]:
        """(protocol, seed) of every job on ``case``: each protocol under each seed; a family
        (``lodo``) expanded to the case's folds, fold K under seed ``s + K - 1``
        (:func:`dsbench.data.protocol.fold_seed`) for each study seed s, or for the first
        only when ``fold_seeds`` is ``"first"``."""
        out = []
        for name in self.protocols or [self.protocol]:
            family = name in PROTOCOL_FAMILIES
            seeds = self.seeds[:1] if family and self.fold_seeds == "first" else self.seeds
            try:
                out += protocol_seeds(name, n_demos(case) if needs_demo_count(name) else None, seeds)
            except ValueError as e:
                raise StudyError(f"study {self.name}: case {case}: {e}") from None
        return out

    def task_options(self, task: str) -> dict:
        """The entries of ``task_params`` that are options of ``task``."""
        return {k: v for k, v in self.task_params.items() if k in _task_option_names(task)}

    def jobs(self) -> list[tuple[StudyRow, Job]]:
        """Every (row, job) of the study; unavailable methods are skipped by :meth:`skipped`.
        The ``robot`` task gives one job per closed-loop scenario on each robot case
        (:func:`dsbench.scoring.closed_loop.robot_jobs`) and none on the other cases."""
        out = []
        for row in self.rows:
            info = method_info(row.method)
            if not info.available:
                continue
            for case in self.cases:
                params = merge_params(case_params(row.method, case, self.config_dir), row.params)
                seeded = takes_a_seed(row.method, params)
                first_of = {}  # protocol -> its first seed (a seed-free fit is scored under it only)
                for protocol, seed in self.protocol_seeds(case):
                    first_of.setdefault(protocol, seed)
                    for task in self.tasks:
                        if task == "audit" and not self.audits(protocol, seed):
                            continue
                        if task == "score" and not seeded and seed != first_of[protocol]:
                            continue
                        if task == "robot":
                            from dsbench.scoring.closed_loop import robot_jobs

                            out += [(row, j) for j in robot_jobs(row.method, case, protocol, seed, params,
                                                                 self.task_options("robot"))]
                            continue
                        tp = self.task_options("audit") if task == "audit" else None
                        out.append((row, make_job(row.method, case, protocol, seed, params,
                                                  row.params, task=task, task_params=tp,
                                                  config_dir=self.config_dir)))
        return out

    def skipped(self) -> list[tuple[StudyRow, str]]:
        out = []
        for row in self.rows:
            try:
                info = method_info(row.method)
            except KeyError as e:
                out.append((row, str(e)))
                continue
            if not info.available:
                out.append((row, info.reason))
        return out


def study_names(directory: str = STUDY_DIR) -> list[str]:
    return sorted(f[:-5] for f in os.listdir(directory) if f.endswith(".yaml"))


#: the keys a study file may have, with what each holds
STUDY_KEYS = {
    "name": "the study's name (default: the file name)",
    "description": "free text",
    "protocol": "one protocol name",
    "protocols": "a list of protocol names: every job under each",
    "seeds": "a list of seeds (non-negative integers)",
    "cases": "all, a family (lasa / synthetic / robot), or a list of case and family names",
    "rows": "a list of {method, label, params, paper, variant, paper_row}, or all-learners / all-energies",
    "artefacts": "a list of artefact names",
    "tasks": "a list of score / audit / robot",
    "task_params": "a mapping of audit and robot options",
    "fold_seeds": "all (default: a protocol family's folds under every seed) or first",
    "audit_on": "a mapping {protocol, seeds}: the audit task for those jobs only (default: every job)",
    "by_stage": "true: run score in-sample, score held-out and audit one after another, each timed",
}
ROW_KEYS = ("method", "label", "params", "paper", "variant", "paper_row")


class StudyError(ValueError):
    """A study file or a study override that cannot be used; the message is one line."""


def _fail(path: str, what: str) -> StudyError:
    return StudyError(f"study {path}: {what}")


def _read_spec(path: str) -> dict:
    try:
        with open(path) as f:
            spec = yaml.safe_load(f)
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        line = f" (line {where.line + 1})" if where is not None else ""
        raise _fail(path, f"is not valid YAML{line}: {getattr(e, 'problem', None) or e}") from None
    except OSError as e:
        raise _fail(path, f"cannot be read: {e.strerror}") from None
    if not isinstance(spec, dict):
        raise _fail(path, f"must be a mapping with keys {', '.join(STUDY_KEYS)}; "
                          f"got {type(spec).__name__}")
    unknown = sorted(set(map(str, spec)) - set(STUDY_KEYS))
    if unknown:
        raise _fail(path, f"unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(STUDY_KEYS)}")
    return spec


def _str_list(path: str, key: str, value, allowed: tuple[str, ...] | None = None) -> list[str]:
    if isinstance(value, str) or not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _fail(path, f"{key} must be a list of names, got {value!r}")
    if allowed is not None:
        bad = [v for v in value if v not in allowed]
        if bad:
            raise _fail(path, f"unknown {key[:-1] if key.endswith('s') else key} {bad[0]!r}; "
                              f"valid: {', '.join(allowed)}")
    return list(value)


def _rows(path: str, rows_spec) -> list[StudyRow]:
    if rows_spec in ("all-learners", "all-energies"):
        kind = "learner" if rows_spec == "all-learners" else "energy"
        return [StudyRow(m.name, m.name) for m in methods(kind) if m.available
                and not m.name.startswith("test-")]
    if not isinstance(rows_spec, list) or not rows_spec:
        raise _fail(path, f"rows must be a non-empty list of {{method, label, params}} or "
                          f"all-learners / all-energies, got {rows_spec!r}")
    rows = []
    for i, r in enumerate(rows_spec):
        if not isinstance(r, dict):
            raise _fail(path, f"row {i + 1} must be a mapping with keys {', '.join(ROW_KEYS)}, got {r!r}")
        unknown = sorted(set(map(str, r)) - set(ROW_KEYS))
        if unknown:
            raise _fail(path, f"row {i + 1}: unknown key(s) {', '.join(unknown)}; "
                              f"valid: {', '.join(ROW_KEYS)}")
        if not isinstance(r.get("method"), str):
            raise _fail(path, f"row {i + 1} has no method (a registered method name)")
        method_info(r["method"])  # UnknownNameError lists the valid names
        params = r.get("params") or {}
        if not isinstance(params, dict):
            raise _fail(path, f"row {i + 1}: params must be a mapping, got {params!r}")
        label = str(r.get("label", r["method"]))
        variant = r.get("variant", "")
        if not isinstance(variant, str):
            raise _fail(path, f"row {i + 1}: variant must be text, got {variant!r}")
        paper_row = r.get("paper_row", "")
        if paper_row is not None and not isinstance(paper_row, str):
            raise _fail(path, f"row {i + 1}: paper_row must be a row name of the paper's table or "
                              f"null, got {paper_row!r}")
        rows.append(StudyRow(label, r["method"], dict(params), bool(r.get("paper", False)),
                             variant, paper_row))
    return rows


def _cases(path: str, case_list) -> list[str]:
    """``all``, a family name (``lasa``, ``synthetic``, ``robot``), or a list of case and family
    names (``[lasa, synthetic]``), each family expanded in catalogue order."""
    families = {info.family for info in map(case_info, all_cases())}
    if isinstance(case_list, str) and (case_list == "all" or case_list in families):
        return all_cases(None if case_list == "all" else case_list)
    out = []
    for c in _str_list(path, "cases", case_list):
        if c in families:
            out += all_cases(c)
        else:
            case_info(c)  # UnknownNameError lists the valid names
            out.append(c)
    if not out:
        raise _fail(path, "cases is empty")
    return list(dict.fromkeys(out))


def _seeds(path: str, seeds) -> list[int]:
    if not isinstance(seeds, list) or not seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**32 for s in seeds):
        raise _fail(path, f"seeds must be a non-empty list of integers in [0, 2**32), got {seeds!r}")
    return list(seeds)


#: what a study's protocol names may be, for messages
PROTOCOL_NAMES = ("paper, all-demos, one-shot, dense, demo-K, lodo-K, or the family lodo "
                  "(every fold)")
FOLD_SEEDS = ("all", "first")


def _protocols(path: str, value) -> list[str]:
    names = _str_list(path, "protocols", value)
    bad = [p for p in names if not is_protocol_name(p)]
    if bad:
        raise _fail(path, f"unknown protocol {bad[0]!r}; valid: {PROTOCOL_NAMES}")
    if not names:
        raise _fail(path, "protocols is empty")
    return names


def _task_option_names(task: str) -> tuple[str, ...]:
    if task == "audit":
        from dsbench.scoring.audit import audit_option_names

        return tuple(audit_option_names())
    if task == "robot":
        from dsbench.scoring.closed_loop import robot_option_names

        return robot_option_names()
    return ()


def _task_params(path: str, tp, tasks: list[str]) -> dict:
    """``task_params``: options of the study's tasks (audit, robot), each checked against its task's."""
    if not isinstance(tp, dict):
        raise _fail(path, f"task_params must be a mapping of audit or robot options, got {tp!r}")
    valid = [n for t in dict.fromkeys([*tasks, "audit"]) for n in _task_option_names(t)]
    bad = sorted(set(tp) - set(valid))
    if bad:
        kinds = " / ".join(t for t in ("audit", "robot") if t in tasks) or "audit"
        raise _fail(path, f"unknown {kinds} option(s) {', '.join(bad)}; valid: {', '.join(valid)}")
    return dict(tp)


def _flag(path: str, key: str, value) -> bool:
    if not isinstance(value, bool):
        raise _fail(path, f"{key} must be true or false, got {value!r}")
    return value


def _audit_on(path: str, spec) -> dict:
    if not isinstance(spec, dict) or set(map(str, spec)) - {"protocol", "seeds"}:
        raise _fail(path, f"audit_on must be a mapping with keys protocol and seeds, got {spec!r}")
    out = {}
    if "protocol" in spec:
        if not isinstance(spec["protocol"], str) or not is_protocol_name(spec["protocol"]):
            raise _fail(path, f"audit_on: unknown protocol {spec['protocol']!r}; valid: {PROTOCOL_NAMES}")
        out["protocol"] = spec["protocol"]
    if "seeds" in spec:
        out["seeds"] = _seeds(path, spec["seeds"])
    return out


def load_study(name_or_path: str, directory: str = STUDY_DIR, **overrides) -> Study:
    """Load a study file by name (``dsbench/resources/studies/<name>.yaml``) or path, checked
    against :data:`STUDY_KEYS` (a mistake is a :class:`StudyError` with one line);
    ``overrides`` replace protocol/seeds/cases."""
    path = (name_or_path if name_or_path.endswith((".yaml", ".yml"))
            else os.path.join(directory, name_or_path + ".yaml"))
    if not os.path.exists(path):
        valid = ", ".join(study_names(directory))
        raise StudyError(f"unknown study {name_or_path!r}; valid studies: {valid} (or a .yaml path)")
    spec = _read_spec(path)
    protocols = _protocols(path, spec["protocols"]) if "protocols" in spec else []
    protocol = spec.get("protocol", protocols[0] if protocols else "paper")
    if not isinstance(protocol, str) or not is_protocol_name(protocol):
        raise _fail(path, f"unknown protocol {protocol!r}; valid: {PROTOCOL_NAMES}")
    tasks = _str_list(path, "tasks", spec.get("tasks", ["score"]), TASKS)
    fold_seeds = spec.get("fold_seeds", "all")
    if fold_seeds not in FOLD_SEEDS:
        raise _fail(path, f"fold_seeds must be one of {', '.join(FOLD_SEEDS)}, got {fold_seeds!r}")
    study = Study(
        name=str(spec.get("name", os.path.basename(path).rsplit(".", 1)[0])),
        protocol=protocol,
        seeds=_seeds(path, spec.get("seeds", [0])),
        cases=_cases(path, spec.get("cases", [])),
        rows=_rows(path, spec.get("rows")),
        artefacts=_str_list(path, "artefacts", spec.get("artefacts", ["summary"])),
        protocols=protocols,
        tasks=tasks,
        task_params=_task_params(path, spec.get("task_params") or {}, tasks),
        fold_seeds=fold_seeds,
        audit_on=_audit_on(path, spec["audit_on"]) if "audit_on" in spec else {},
        by_stage=_flag(path, "by_stage", spec.get("by_stage", False)),
    )
    for k, v in overrides.items():
        if v is not None:
            setattr(study, k, v)
            if k == "protocol":
                study.protocols = []
    return study
