"""Provenance recorded with every result row: versions and the git commit."""

from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import subprocess

__all__ = ["versions", "git_commit"]

_PACKAGES = ("dsbench", "numpy", "scipy", "scikit-learn", "torch", "cvxopt", "dtaidistance")


@functools.lru_cache(maxsize=1)
def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for p in _PACKAGES:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            out[p] = "absent"
    return out


def _git(here: str, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", here, *args], capture_output=True, text=True, timeout=5,
                             check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def git_commit() -> str:
    """The commit this code is: from git when the package is a checkout's ``dsbench/`` folder
    (``+dirty`` with uncommitted changes to tracked files), else the ``BUILD_COMMIT`` a wheel
    carries (written at build time by ``setup.py``), else ``"unknown"``. A wheel installed into a
    venv inside some checkout must not report that checkout's commit, hence the top-level check."""
    here = os.path.dirname(os.path.abspath(__file__))
    package = os.path.dirname(here)
    top = _git(here, "rev-parse", "--show-toplevel")
    if top and os.path.realpath(os.path.join(top, "dsbench")) == os.path.realpath(package):
        commit = _git(here, "rev-parse", "--short=12", "HEAD")
        if commit:
            dirty = _git(here, "status", "--porcelain", "--untracked-files=no")
            return commit + ("+dirty" if dirty else "")
    try:
        with open(os.path.join(package, "BUILD_COMMIT")) as f:
            return f.read().strip() or "unknown"
    except OSError:
        return "unknown"
