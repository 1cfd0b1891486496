"""dsbench: a benchmark and comparison harness for learning globally stable dynamical systems.

Public API::

    dsbench.cases()                      # every case name
    dsbench.load_case(name, protocol="paper")
    dsbench.methods()                    # every plugin, with kind and availability
    dsbench.get_method(name, case=None, **hyperparameters)   # case: apply the per-case configs
    dsbench.validate_spec(name, hyperparameters)              # ValueError (one line) or None
    dsbench.rollout(learner, x0, dt, n_steps)
    dsbench.scoring.metrics.sea / dtwd / e1 / e2 / velocity_rmse / final_distance

The names are imported on first use (PEP 562), so ``import dsbench`` and the start of
``python -m dsbench`` load no numerical library: a Ctrl-C while the command line starts is then
caught by :mod:`dsbench.__main__`, and a program that needs one name pays for that one.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

#: public name -> the module that defines it
_PUBLIC = {
    **dict.fromkeys(["DSLearner", "EnergyFunction", "Method", "NotFittedError", "as_points"],
                    "dsbench.api.base"),
    **dict.fromkeys(["get_method", "method_info", "methods", "register", "validate_spec"],
                    "dsbench.api.registry"),
    **dict.fromkeys(["TABLE1_CASES", "UnknownNameError", "case_info", "cases", "load_case"],
                    "dsbench.data.catalogue"),
    **dict.fromkeys(["DataError", "Demos", "Trajectory"], "dsbench.data.demos"),
    **dict.fromkeys(["PROTOCOLS", "Protocol", "get_protocol"], "dsbench.data.protocol"),
    **dict.fromkeys(["RolloutResult", "rollout"], "dsbench.scoring.rollout"),
}


def __getattr__(name: str):
    if name == "metrics":
        return importlib.import_module("dsbench.scoring.metrics")
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module 'dsbench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_PUBLIC, "metrics"])


__all__ = ["metrics", *_PUBLIC, "__version__"]
