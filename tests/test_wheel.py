"""A wheel installed into a fresh environment behaves as the checkout, from any directory:
package data (configs, studies, the paper's table) comes along, plugins install as
``dsbench.plugins`` (no top-level ``methods`` package), and a run gives the checkout's numbers."""

import json
import os
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel_python(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(base / "dist"), str(ROOT)], check=True, capture_output=True, timeout=600)
    (whl,) = (base / "dist").glob("dsbench-*.whl")
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    purelib = Path(subprocess.run([str(venv / "bin" / "python"), "-c",
                                   "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  check=True, capture_output=True, text=True).stdout.strip())
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(purelib),
                    str(whl)], check=True, capture_output=True, timeout=600)
    # the dependencies come from this environment's site-packages (a path entry, after the wheel)
    deps = [p for p in {sysconfig.get_paths()["purelib"], *site.getsitepackages()} if os.path.isdir(p)]
    (purelib / "zz_outer_deps.pth").write_text("\n".join(deps) + "\n")
    return venv / "bin" / "python", purelib


def _py(python, code, cwd):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "DSBENCH_PLUGINS")}
    return subprocess.run([str(python), "-c", code], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


def test_the_installed_wheel_carries_its_data_and_no_top_level_methods(wheel_python, tmp_path):
    python, purelib = wheel_python
    out = _py(python, "import dsbench, dsbench.resources as r, os\n"
                      "from dsbench.study.configs import case_params\n"
                      "from dsbench.study.studies import load_study, study_names\n"
                      "print(dsbench.__file__)\n"
                      "print(os.path.exists(r.PAPER_TABLE1), 'table1' in study_names())\n"
                      "print(len(load_study('table1').jobs()))\n"
                      "print(sorted(case_params('neum', 'Snake').items()))\n"
                      "print(sorted(m.name for m in dsbench.methods() if m.available))", tmp_path)
    assert out.returncode == 0, out.stderr
    where, data, n_jobs, neum_snake, names = out.stdout.strip().splitlines()
    assert where.startswith(str(purelib))
    assert data == "True True" and int(n_jobs) > 0
    from dsbench.study.configs import case_params

    assert neum_snake == str(sorted(case_params("neum", "Snake").items()))
    assert "neum" in names and "linear" in names
    assert not (purelib / "methods").exists() and (purelib / "dsbench" / "plugins").is_dir()


def test_the_installed_wheel_reproduces_the_checkouts_rows(wheel_python, tmp_path):
    python, _ = wheel_python
    args = ["-m", "dsbench", "run", "--methods", "linear,neum", "--cases", "TinySpiral2D", "-j", "1"]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "DSBENCH_PLUGINS")}
    for who, exe in (("wheel", str(python)), ("checkout", sys.executable)):
        d = tmp_path / who
        d.mkdir()
        out = subprocess.run([exe, *args, "--out", "rows.csv"], cwd=d, env=env, capture_output=True,
                             text=True, timeout=600)
        assert out.returncode == 0, (who, out.stderr)
    drop = ["fit_time", "eval_time", "job_time", "job_cpu", "git_commit", "fit_info", "versions"]
    a, b = (pd.read_csv(tmp_path / w / "rows.csv").drop(columns=drop, errors="ignore")
            for w in ("wheel", "checkout"))
    for f in (a, b):  # a shared component's record: its key and source must agree, its fit time not
        f["components"] = [json.dumps([{k: v for k, v in c.items() if k != "fit_time"}
                                       for c in json.loads(x)]) if isinstance(x, str) else x
                           for x in f["components"]]
    pd.testing.assert_frame_equal(a, b)


def test_the_installed_wheel_records_the_commit_it_was_built_from(wheel_python, tmp_path):
    """Rows from a wheel name the commit of the tree it was built from, not "unknown" (and not the
    commit of whatever checkout the venv happens to sit in)."""
    from dsbench.scoring.provenance import git_commit

    python, _ = wheel_python
    out = _py(python, "from dsbench.scoring.provenance import git_commit; print(git_commit())", tmp_path)
    assert out.returncode == 0, out.stderr
    assert git_commit() != "unknown"  # the tests run from a checkout
    assert out.stdout.strip() == git_commit()
