"""Shared fixtures."""

import importlib
import os
import sys
from pathlib import Path

import pytest

from dsbench.api import registry

TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def planted_plugins():
    """The misbehaving plugins of ``tests/plugins/faulty.py``, registered here and in every
    worker process (through ``DSBENCH_PLUGINS``), removed afterwards."""
    old = {k: os.environ.get(k) for k in ("DSBENCH_PLUGINS", "PYTHONPATH")}
    os.environ["DSBENCH_PLUGINS"] = "plugins.faulty"
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(TESTS), old["PYTHONPATH"]]))
    sys.path.insert(0, str(TESTS))
    registry.discover(force=True)
    importlib.reload(importlib.import_module("plugins.faulty"))  # again, if a module unregistered them
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    sys.path.remove(str(TESTS))
    for name in [m.name for m in registry.methods() if m.name.startswith("test-")]:
        registry.unregister(name)


@pytest.fixture(scope="module")
def memorise():
    """``test-memorise`` (``tests/plugins/memorise.py``: retraces the demos it was fitted on)
    registered here and in forked workers, removed afterwards; yields its name."""
    sys.path.insert(0, str(TESTS))
    importlib.reload(importlib.import_module("plugins.memorise"))  # registers it (again)
    yield "test-memorise"
    registry.unregister("test-memorise")
    sys.path.remove(str(TESTS))


@pytest.fixture
def run_spec(tmp_path):
    """``run_spec(yaml_text, n_jobs=1)``: write the study spec and run it with its cache, tables,
    figures and results under ``tmp_path``; returns the ``StudyResult`` (tables in ``tmp_path / "t"``)."""
    from dsbench.report import artefacts

    def run(text: str, n_jobs: int = 1):
        spec = tmp_path / "spec.yaml"
        spec.write_text(text)
        return artefacts.run_study(str(spec), n_jobs=n_jobs, cache_dir=str(tmp_path / "c"),
                                   tables=str(tmp_path / "t"), figures=str(tmp_path / "f"),
                                   results_dir=str(tmp_path / "r"))

    return run
