"""The on-disk cache of finished jobs.

A job's key hashes everything that decides its result: method name, hyperparameters, case,
protocol, seed, task, the source of the plugin's module (and of the ``methods`` and ``dsbench``
modules whose objects it uses, such as the shared GPR or CLF correction), the source of the
harness modules that compute every result (data, protocols, metrics, rollout, evaluation), and
the package version. A rerun recomputes nothing; a changed plugin or metric
recomputes exactly the jobs it affects. Entries are written atomically (temp file + rename),
so a killed run never leaves a half-written entry and loses no finished job.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import json
import os
import sys
import tempfile
from typing import Any

import joblib

from .jobs import Job, JobResult
from .registry import method_info

__all__ = ["job_key", "plugin_modules", "Cache", "DEFAULT_CACHE_DIR"]

DEFAULT_CACHE_DIR = os.path.join("results", "cache")

#: harness modules whose code decides every result; shared model pieces (gpr, clf, gmr, ...) count
#: for the plugins that use them (see :func:`plugin_hash`), ``audit`` for audit jobs only
_RESULT_CORE = ("data", "lasa", "synthetic", "protocol", "cases", "metrics", "rollout", "evaluate",
                "jobs", "interfaces", "registry", "provenance", "objectives")


def _file_hash(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _modules_hash(names) -> str:
    h = hashlib.sha256()
    for name in sorted(set(names)):
        mod = sys.modules.get(name) or importlib.import_module(name)
        f = getattr(mod, "__file__", None)
        if f:
            h.update(name.encode())
            h.update(_file_hash(f).encode())
    return h.hexdigest()


def core_hash(task: str = "score") -> str:
    names = [f"dsbench.{m}" for m in _RESULT_CORE]
    if task == "audit":
        names.append("dsbench.audit")
    return _modules_hash(names)


#: harness modules that never decide a method's result (tables, figures, scheduling, the CLI)
_HARNESS_ONLY = {"dsbench", "methods", "dsbench.runner", "dsbench.artefacts", "dsbench.reports",
                 "dsbench.plots", "dsbench.cli", "dsbench.study", "dsbench.cache", "dsbench.testing",
                 "dsbench.__main__"}


def _module_closure(mod) -> set[str]:
    roots = {mod.__name__.split(".")[0], "dsbench", "methods"}
    seen: set[str] = set()
    todo = [mod]
    while todo:
        m = todo.pop()
        if m.__name__ in seen:
            continue
        seen.add(m.__name__)
        for obj in vars(m).values():
            sub = obj if inspect.ismodule(obj) else sys.modules.get(getattr(obj, "__module__", "") or "")
            if (sub is not None and sub.__name__.split(".")[0] in roots and sub.__name__ not in seen
                    and sub.__name__ not in _HARNESS_ONLY):
                todo.append(sub)
    return seen


def plugin_modules(method: str, params: dict | None = None, _seen: frozenset = frozenset()) -> set[str]:
    """The modules whose source decides ``method``'s result with hyperparameters ``params``: its
    module and every ``methods.*``, ``dsbench.*`` (or same-package) module whose objects it uses,
    followed transitively (``cdsp`` uses ``methods.seds``, which uses ``dsbench.gmr``), plus,
    for a hyperparameter that names another plugin (CLF-DM's ``energy``, tau-SEDS's
    ``candidate``), that plugin's modules. Package ``__init__`` modules and harness-only modules
    (tables, figures, runner, CLI) are not followed."""
    from . import registry

    info = method_info(method)
    out = _module_closure(sys.modules[info.cls.__module__])
    try:
        hp = {**info.cls().get_params(deep=False), **(params or {})}
    except Exception:  # a plugin whose defaults cannot be built: its own modules only
        hp = dict(params or {})
    names = {m.name for m in registry.methods()}
    for v in hp.values():
        if isinstance(v, str) and v in names and v != method and v not in _seen:
            out |= plugin_modules(v, None, _seen | {method})
    return out


def plugin_hash(method: str, params: dict | None = None) -> str:
    """Hash of the sources of :func:`plugin_modules`."""
    return _modules_hash(plugin_modules(method, params))


def job_key(job: Job) -> str:
    from . import __version__

    spec = {
        "job": job.as_dict(),
        "plugin": plugin_hash(job.method, job.param_dict),
        "core": core_hash(job.task),
        "version": __version__,
    }
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:24]


class Cache:
    """``root/<key>.pkl`` per finished job (a pickled :class:`JobResult`)."""

    def __init__(self, root: str = DEFAULT_CACHE_DIR):
        self.root = root

    def path(self, job: Job) -> str:
        return os.path.join(self.root, job_key(job) + ".pkl")

    def get(self, job: Job) -> JobResult | None:
        p = self.path(job)
        if not os.path.exists(p):
            return None
        try:
            return joblib.load(p)
        except Exception:  # a corrupt entry is recomputed, never trusted
            return None

    def put(self, job: Job, result: JobResult) -> str:
        os.makedirs(self.root, exist_ok=True)
        p = self.path(job)
        fd, tmp = tempfile.mkstemp(dir=self.root, suffix=".tmp")
        os.close(fd)
        try:
            joblib.dump(result, tmp)
            os.replace(tmp, p)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
        return p


def atomic_write_text(path: str, text: str) -> None:
    """Write a file atomically (temp file in the same folder + rename)."""
    d = os.path.dirname(path) or "."
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def atomic_write_csv(df: Any, path: str) -> None:
    atomic_write_text(path, df.to_csv(index=False))
