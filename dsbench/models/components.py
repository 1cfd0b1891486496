"""Fitted components shared between learners: fit once, reuse wherever the same fit is asked for.

A learner that builds on a fitted model of its own (the PA and CLF-DM both stabilise the GPR
original DS of :mod:`dsbench.models.gpr`) asks for it through :func:`shared_fit` instead of
calling ``fit`` itself. The component's key hashes everything that decides the fit:

- the estimator's class (module and name) and its hyperparameters (``get_params``; an estimator
  may name, through ``decisive_params(n_rows)``, the ones that cannot change its fit, such as a
  seed that is never drawn from);
- the training arrays (shape, dtype and bytes);
- the source of the module that defines the estimator and of every ``dsbench`` module it uses,
  followed transitively (for :class:`~dsbench.models.gpr.EquilibriumGPR`: ``models/gpr.py``,
  ``api/base.py`` and ``api/params.py``), and the versions of Python and the numerical libraries
  (:data:`COMPONENT_PACKAGES`).

So a reused component is the object a fresh fit gives (bit for bit: the fit is deterministic
given all of these). Where components are kept is decided by the caller of the learner, never by
the learner: the active :class:`ComponentStore` (:func:`use_store`) gets the key and the fit
function. The default store keeps nothing (every call fits), so a learner used directly from
Python behaves as if this module did not exist; :class:`MemoryStore` keeps components for the
life of one process; the runner installs a store on disk inside its cache folder for each job
(``dsbench.run.components``), so that jobs of one run, of later runs and of other worker
processes share them. A fit that raises is never stored.

Every call is recorded (:func:`recording`): the component's name, key, whether it was
``"fitted"`` or ``"reused"`` and its own fit time, which the job rows carry (``component_source``,
``components``).
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import json
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from functools import cache
from importlib import metadata
from typing import Any

import numpy as np

__all__ = ["ComponentStore", "MemoryStore", "ComponentRecord", "shared_fit", "fitted_component",
           "component_key", "use_store", "current_store", "recording", "COMPONENT_PACKAGES"]

#: distributions whose version is part of every component key
COMPONENT_PACKAGES = ("numpy", "scipy", "scikit-learn", "torch", "cvxopt")


@dataclass(frozen=True)
class ComponentRecord:
    """One request for a component: its name, key, ``source`` ("fitted" or "reused") and the
    seconds its fit took when it was made (so a reused one still tells what it saved)."""

    name: str
    key: str
    source: str
    fit_time: float

    def as_dict(self) -> dict:
        return asdict(self)


class ComponentStore:
    """Where fitted components are kept. This base class keeps nothing: every request fits.

    A store implements :meth:`get_or_fit`: return ``(component, source, fit_time)`` for ``key``,
    calling ``fit_fn()`` only when it holds no component under that key, and storing what
    ``fit_fn`` returned only if it returned (an exception propagates and nothing is stored).
    """

    def get_or_fit(self, key: str, fit_fn: Callable[[], Any]) -> tuple[Any, str, float]:
        t0 = time.perf_counter()
        obj = fit_fn()
        return obj, "fitted", time.perf_counter() - t0


class MemoryStore(ComponentStore):
    """Components kept in this process (a dict); each request returns its own deep copy, so one
    learner can never change another's component."""

    def __init__(self):
        self.items: dict[str, tuple[bytes, float]] = {}
        self.n_fits = 0

    def get_or_fit(self, key: str, fit_fn: Callable[[], Any]) -> tuple[Any, str, float]:
        import pickle

        if key in self.items:
            blob, t = self.items[key]
            return pickle.loads(blob), "reused", t
        obj, source, t = super().get_or_fit(key, fit_fn)
        self.n_fits += 1
        self.items[key] = (pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL), t)
        return obj, source, t


_STORE: list[ComponentStore] = [ComponentStore()]
_LOGS: list[list[ComponentRecord]] = []


def current_store() -> ComponentStore:
    """The active store (the innermost :func:`use_store`)."""
    return _STORE[-1]


@contextlib.contextmanager
def use_store(store: ComponentStore | None) -> Iterator[ComponentStore]:
    """Make ``store`` the active store inside the ``with`` block (``None``: the keep-nothing one)."""
    _STORE.append(store if store is not None else ComponentStore())
    try:
        yield _STORE[-1]
    finally:
        _STORE.pop()


@contextlib.contextmanager
def recording() -> Iterator[list[ComponentRecord]]:
    """Collect a :class:`ComponentRecord` for every component requested inside the block."""
    log: list[ComponentRecord] = []
    _LOGS.append(log)
    try:
        yield log
    finally:
        _LOGS.remove(log)


# --- the key -------------------------------------------------------------------------------------
def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


@cache
def _source_closure(module_name: str) -> tuple[tuple[str, str], ...]:
    """(module name, sha256 of its source) for ``module_name`` and every ``dsbench`` module whose
    objects it uses, transitively (built-in plugins excluded: a component never depends on one)."""
    seen: dict[str, str] = {}
    todo = [module_name]
    while todo:
        name = todo.pop()
        mod = sys.modules.get(name)
        if name in seen or mod is None:
            continue
        path = getattr(mod, "__file__", None)
        if path:
            with open(path, "rb") as f:
                seen[name] = hashlib.sha256(f.read()).hexdigest()
        else:
            seen[name] = ""
        for obj in vars(mod).values():
            sub = obj.__name__ if inspect.ismodule(obj) else getattr(obj, "__module__", None)
            if (isinstance(sub, str) and sub.split(".")[0] == "dsbench"
                    and not sub.startswith("dsbench.plugins") and sub not in seen):
                todo.append(sub)
    return tuple(sorted(seen.items()))


def _array_digest(a: Any) -> dict:
    a = np.ascontiguousarray(a)
    return {"shape": list(a.shape), "dtype": str(a.dtype), "sha256": hashlib.sha256(a.tobytes()).hexdigest()}


def component_key(name: str, params: dict, arrays: tuple, module: str) -> str:
    """Hash of a component's name, decisive hyperparameters, training arrays, the source closure
    of ``module`` and the library versions (see the module docstring)."""
    spec = {
        "name": name,
        "params": params,
        "arrays": [_array_digest(a) for a in arrays],
        "code": _source_closure(module),
        "versions": {"python": sys.version.split()[0],
                     **{p: _version(p) for p in COMPONENT_PACKAGES}},
    }
    blob = json.dumps(spec, sort_keys=True, default=repr).encode()
    return hashlib.sha256(blob).hexdigest()[:24]


# --- requests ------------------------------------------------------------------------------------
def fitted_component(name: str, key: str, fit_fn: Callable[[], Any],
                     store: ComponentStore | None = None) -> Any:
    """The component under ``key`` from ``store`` (default: the active one), fitted by
    ``fit_fn()`` if it has none; the request is recorded for :func:`recording`."""
    obj, source, fit_time = (store or current_store()).get_or_fit(key, fit_fn)
    rec = ComponentRecord(name, key, source, float(fit_time))
    for log in _LOGS:
        log.append(rec)
    return obj


def _plain(v: Any) -> bool:
    """A value whose JSON form identifies it (a seed object such as a ``RandomState`` does not)."""
    if v is None or isinstance(v, (bool, int, float, str, np.integer, np.floating, np.bool_)):
        return True
    if isinstance(v, (list, tuple)):
        return all(_plain(x) for x in v)
    return isinstance(v, np.ndarray) and v.dtype.kind in "biuf"


def shared_fit(estimator: Any, *arrays: Any) -> Any:
    """``estimator.fit(*arrays)``, or the same fit made before under the same key (the returned
    object is then another instance, equal in every fitted attribute; use the return value).
    ``arrays`` are converted to float arrays first. An estimator with a hyperparameter that is
    not a plain value (a ``RandomState`` instance, an object) is fitted without the store."""
    arrays = tuple(np.asarray(a, dtype=float) for a in arrays)
    cls = type(estimator)
    decisive = getattr(estimator, "decisive_params", None)
    params = decisive(arrays[0].shape[0]) if decisive is not None else estimator.get_params(deep=False)
    params = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in params.items()}
    if not all(_plain(v) for v in params.values()):
        return fitted_component(cls.__name__, "", lambda: estimator.fit(*arrays), store=ComponentStore())
    key = component_key(f"{cls.__module__}.{cls.__qualname__}", params, arrays, cls.__module__)
    return fitted_component(cls.__name__, key, lambda: estimator.fit(*arrays))
