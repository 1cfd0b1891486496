"""Build hook: a built wheel records the commit it was built from.

An installed wheel has no git checkout around it, so ``dsbench.scoring.provenance.git_commit``
reads the file written here (``dsbench/BUILD_COMMIT``). Editable installs read git directly and
get no such file. Everything else about the build is in ``pyproject.toml``.
"""

import os
import subprocess

from setuptools import setup
from setuptools.command.build_py import build_py


def _git(*args: str) -> str:
    try:
        out = subprocess.run(["git", *args], capture_output=True, text=True, timeout=10, check=False,
                             cwd=os.path.dirname(os.path.abspath(__file__)))
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


class BuildPyRecordingCommit(build_py):
    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        commit = _git("rev-parse", "--short=12", "HEAD")
        if not commit:
            return
        if _git("status", "--porcelain", "--untracked-files=no"):
            commit += "+dirty"
        target = os.path.join(self.build_lib, "dsbench", "BUILD_COMMIT")
        os.makedirs(os.path.dirname(target), exist_ok=True)
        with open(target, "w") as f:
            f.write(commit + "\n")


setup(cmdclass={"build_py": BuildPyRecordingCommit})
