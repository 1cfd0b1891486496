"""The on-disk cache of finished jobs.

A job's key hashes everything that decides its result: method name, hyperparameters, case,
protocol, seed, the source of the plugin's module (and of the ``methods`` modules it uses), the
source of the harness modules that compute results (data, protocols, metrics, rollout, shared
models), and the package version. A rerun recomputes nothing; a changed plugin or metric
recomputes exactly the jobs it affects. Entries are written atomically (temp file + rename),
so a killed run never leaves a half-written entry and loses no finished job.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import sys
import tempfile
from typing import Any

import joblib

from .jobs import Job, JobResult
from .registry import method_info

__all__ = ["job_key", "Cache", "DEFAULT_CACHE_DIR"]

DEFAULT_CACHE_DIR = os.path.join("results", "cache")

#: harness modules whose code is not part of any result (changing them must not refit)
_NOT_RESULT_CODE = {
    "cli", "runner", "cache", "reports", "plots", "study", "artefacts", "__main__", "testing",
    "spec", "config",
}


def _file_hash(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def core_hash() -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    for name in sorted(os.listdir(here)):
        if name.endswith(".py") and name[:-3] not in _NOT_RESULT_CODE:
            h.update(name.encode())
            h.update(_file_hash(os.path.join(here, name)).encode())
    return h.hexdigest()


def plugin_hash(method: str) -> str:
    """Hash of the plugin's module source and of every ``methods.*`` module it refers to."""
    cls = method_info(method).cls
    mod = sys.modules[cls.__module__]
    seen = {mod.__name__}
    for obj in vars(mod).values():
        m = obj if inspect.ismodule(obj) else sys.modules.get(getattr(obj, "__module__", "") or "")
        if m is not None and m.__name__.split(".")[0] == mod.__name__.split(".")[0]:
            seen.add(m.__name__)
    h = hashlib.sha256()
    for name in sorted(seen):
        f = getattr(sys.modules[name], "__file__", None)
        if f:
            h.update(name.encode())
            h.update(_file_hash(f).encode())
    return h.hexdigest()


def job_key(job: Job) -> str:
    from . import __version__

    spec = {
        "job": job.as_dict(),
        "plugin": plugin_hash(job.method),
        "core": core_hash(),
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
