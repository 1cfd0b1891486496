"""The store of fitted components on disk, inside the cache folder (``<cache>/components/``).

Each job's process installs one (:func:`dsbench.models.components.use_store`), so a component a
learner asks for through :func:`dsbench.models.components.shared_fit` (the GPR original DS of the
PA and CLF-DM) is fitted by the first job that needs it and read by every later one: in the same
run, in a later run, in another worker process (local children and the subprocesses of dask
workers on this machine, or on any machine that sees the folder). A worker that does not see the
folder (a cluster without a shared file system) fits its own components; nothing else changes.

- **Atomic:** a component is written to a temporary file and renamed (:mod:`dsbench.run.files`),
  so a reader never sees half of one; a fit that raised is never written.
- **One fit per key, also under concurrency:** a job holds an exclusive ``flock`` on
  ``<key>.lock`` while it looks for the component and fits it; a second job asking for the same
  key meanwhile waits and then reads what the first one wrote (a lock dies with its process, so
  a killed job never blocks another).
- **Corrupt entries** (a truncated file, another key inside) are refitted with a one-line warning.
- **``--force``:** entries written before ``not_before`` (the run's start) are ignored and
  overwritten, so a forced run refits each component once and its jobs share the new fit.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

from dsbench.models.components import ComponentStore
from dsbench.run.files import atomic_write

__all__ = ["DiskComponentStore", "COMPONENTS_FOLDER"]

#: the store's folder inside the cache folder
COMPONENTS_FOLDER = "components"

try:  # POSIX; elsewhere two racing jobs may both fit (each still gets a correct component)
    import fcntl
except ImportError:  # pragma: no cover - not on Linux
    fcntl = None


@contextlib.contextmanager
def _exclusive(path: str) -> Iterator[None]:
    """An exclusive advisory lock on ``path`` for the block (released when the process dies)."""
    if fcntl is None:
        yield
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


class DiskComponentStore(ComponentStore):
    """``root/<key>.pkl`` per component: a pickled ``{"key", "fit_time", "component"}``."""

    def __init__(self, root: str, not_before: float | None = None):
        self.root = os.path.abspath(root)
        self.not_before = not_before

    def path(self, key: str) -> str:
        return os.path.join(self.root, key + ".pkl")

    def _load(self, key: str) -> tuple[Any, float] | None:
        p = self.path(key)
        try:
            if self.not_before is not None and os.stat(p).st_mtime < self.not_before:
                return None
            with open(p, "rb") as f:
                entry = pickle.load(f)
            if not isinstance(entry, dict) or entry.get("key") != key:
                raise ValueError("the entry holds another component")
        except FileNotFoundError:
            return None
        except Exception as e:  # a corrupt entry is refitted, never trusted
            print(f"dsbench: warning: corrupt component {p} ({type(e).__name__}); refitting",
                  file=sys.stderr)
            return None
        return entry["component"], float(entry["fit_time"])

    def _store(self, key: str, obj: Any, fit_time: float) -> None:
        blob = pickle.dumps({"key": key, "fit_time": fit_time, "component": obj},
                            protocol=pickle.HIGHEST_PROTOCOL)

        def write(tmp: str) -> None:
            with open(tmp, "wb") as f:
                f.write(blob)

        atomic_write(self.path(key), write)

    def get_or_fit(self, key: str, fit_fn: Callable[[], Any]) -> tuple[Any, str, float]:
        hit = self._load(key)
        if hit is not None:
            return hit[0], "reused", hit[1]
        os.makedirs(self.root, exist_ok=True)
        with _exclusive(os.path.join(self.root, key + ".lock")):
            hit = self._load(key)  # written while this job waited for the lock
            if hit is not None:
                return hit[0], "reused", hit[1]
            t0 = time.perf_counter()
            obj = fit_fn()  # raises: nothing is stored
            fit_time = time.perf_counter() - t0
            try:
                self._store(key, obj, fit_time)
            except Exception as e:  # an unpicklable or unwritable component is only not shared
                print(f"dsbench: warning: component {key} not stored ({type(e).__name__}: {e})",
                      file=sys.stderr)
        return obj, "fitted", fit_time
