"""A real dask cluster: a ``dask scheduler`` and a ``dask worker`` started in another folder. The
client keeps the cache (a rerun is fully cached), a ``DSBENCH_PLUGINS`` module reaches the worker,
the numbers equal the local backend's, and a blocking call is stopped at the time limit."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("dask.distributed")

DASK = Path(sys.executable).with_name("dask")
PLUGIN = '''
import time

from dsbench import DSLearner, as_points, register


@register("test-cluster-plugin")
class ClusterPlugin(DSLearner):
    """x' = -gain x; sleeps in fit for ``sleep`` seconds (one blocking call)."""

    def __init__(self, gain: float = 1.0, sleep: float = 0.0):
        self.gain = gain
        self.sleep = sleep

    def fit(self, demos):
        time.sleep(self.sleep)
        self.dim_ = demos.d
        return self

    def velocity(self, X):
        return -self.gain * as_points(X, self.dim_)
'''


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    base = tmp_path_factory.mktemp("cluster")
    sched_file = base / "scheduler.json"
    worker_dir = base / "worker-home"
    worker_dir.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("DSBENCH_PLUGINS", "PYTHONPATH")}
    procs = [subprocess.Popen([str(DASK), "scheduler", "--scheduler-file", str(sched_file), "--port", "0",
                               "--dashboard-address", ":0"], cwd=base, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    deadline = time.time() + 60
    while not sched_file.exists() and time.time() < deadline:
        time.sleep(0.2)
    procs.append(subprocess.Popen([str(DASK), "worker", "--scheduler-file", str(sched_file),
                                   "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                  cwd=worker_dir, env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    address = json.loads(sched_file.read_text())["address"]
    from dask.distributed import Client

    with Client(address, timeout=30) as c:
        c.wait_for_workers(1, timeout=60)
    yield address, worker_dir
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait(30)


def _client_run(args, cwd, plugin_dir):
    env = {**os.environ, "DSBENCH_PLUGINS": "cluster_plugin_mod",
           "PYTHONPATH": os.pathsep.join(filter(None, [str(plugin_dir), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, "-m", "dsbench", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


def _rows(path):
    df = pd.read_csv(path)
    varying = ("fit_time", "eval_time", "job_time", "job_cpu", "git_commit", "fit_info")
    keep = [c for c in df if c not in varying]
    return df[keep].sort_values(["spec", "case", "demo"]).reset_index(drop=True)


def test_a_dask_cluster_started_elsewhere_gives_local_numbers_and_a_shared_cache(cluster, tmp_path):
    address, worker_dir = cluster
    client_dir = tmp_path / "client"
    client_dir.mkdir()
    (client_dir / "cluster_plugin_mod.py").write_text(PLUGIN)
    methods = "linear,test-cluster-plugin[gain=2.0]"
    cases = "TinySpiral2D,TinyStraight2D"
    common = ["run", "--methods", methods, "--cases", cases]
    first = _client_run([*common, "--backend", "dask", "--scheduler", address, "--out", "dask.csv"],
                        client_dir, client_dir)
    assert first.returncode == 0, first.stderr
    assert "4 jobs: 0 cached, 4 to run (dask" in first.stderr
    assert len(list((client_dir / "results" / "cache").glob("*.pkl"))) == 4
    assert not (worker_dir / "results").exists()  # workers never write the cache
    again = _client_run([*common, "--backend", "dask", "--scheduler", address, "--out", "again.csv"],
                        client_dir, client_dir)
    assert again.returncode == 0 and "4 jobs: 4 cached, 0 to run" in again.stderr
    local = _client_run([*common, "--cache", "local-cache", "--out", "local.csv", "-j", "1"],
                        client_dir, client_dir)
    assert local.returncode == 0, local.stderr
    dask_rows, local_rows = _rows(client_dir / "dask.csv"), _rows(client_dir / "local.csv")
    pd.testing.assert_frame_equal(dask_rows, local_rows)
    assert set(dask_rows["status"]) == {"ok"}


def test_a_blocking_call_on_the_cluster_stops_at_the_time_limit(cluster, tmp_path):
    address, _ = cluster
    (tmp_path / "cluster_plugin_mod.py").write_text(PLUGIN)
    t0 = time.time()
    out = _client_run(["run", "--methods", "test-cluster-plugin[sleep=120]", "--cases", "TinySpiral2D",
                       "--backend", "dask", "--scheduler", address, "--timeout", "5"], tmp_path, tmp_path)
    assert out.returncode == 3, out.stderr
    assert "timeout" in out.stderr and time.time() - t0 < 90


MATRIX = ("name: tiny-matrix\nprotocols: [paper, lodo-1]\nseeds: [0]\n"
          "cases: [TinySpiral2D]\ntasks: [score, audit]\naudit_on: {protocol: paper, seeds: [0]}\n"
          "by_stage: true\ntask_params: {n_grid: 3, n_random: 2, horizon: 2.0, n_ivp: 1, "
          "n_energy_sample: 100, demo_reproduction: false}\nartefacts: [stage_times]\n"
          "rows:\n  - {method: linear}\n  - {method: test-cluster-plugin, params: {gain: 2.0}}\n")
TIMES = ("fit_time", "eval_time", "job_time", "job_cpu", "audit_time", "git_commit", "fit_info")


def _study_rows(path):
    df = pd.read_csv(path)
    df = df[[c for c in df if c not in TIMES]]
    return df.sort_values(["spec", "task", "protocol", "seed", "check", "factor", "demo"],
                          na_position="first").reset_index(drop=True)


def test_a_reduced_matrix_on_the_cluster_equals_the_local_run_and_fills_the_client_cache(cluster, tmp_path):
    """The matrix study's shape (scores in-sample and held out, one audit per learner and case,
    stage by stage) on the cluster: the same rows as the local backend, the audit reusing the fit
    that the cluster made (through the client's cache), and a rerun served from that cache."""
    address, worker_dir = cluster
    (tmp_path / "cluster_plugin_mod.py").write_text(PLUGIN)
    (tmp_path / "tiny-matrix.yaml").write_text(MATRIX)
    common = ["study", "tiny-matrix.yaml", "--tables", "t", "--figures", "f"]
    first = _client_run([*common, "--backend", "dask", "--scheduler", address], tmp_path, tmp_path)
    assert first.returncode == 0, first.stderr
    dask_rows = _study_rows(tmp_path / "results" / "tiny-matrix.csv")
    stages = pd.read_csv(tmp_path / "t" / "tiny-matrix_stages.csv")
    assert (stages["n_run"] == stages["n_jobs"]).all()
    assert stages.loc[stages["label"] == "all", "n_jobs"].tolist() == [2, 2, 2]  # per stage
    again = _client_run([*common, "--backend", "dask", "--scheduler", address], tmp_path, tmp_path)
    assert again.returncode == 0 and "to run" in again.stderr
    assert (pd.read_csv(tmp_path / "t" / "tiny-matrix_stages.csv")["n_run"] == 0).all()
    local = _client_run([*common, "--cache", "local-cache"], tmp_path, tmp_path)
    assert local.returncode == 0, local.stderr
    local_rows = _study_rows(tmp_path / "results" / "tiny-matrix.csv")
    pd.testing.assert_frame_equal(dask_rows, local_rows)
    audits = dask_rows[dask_rows["task"] == "audit"]
    assert set(audits["fit_source"]) == {"score job (cached fit)"} and len(set(audits["spec"])) == 2
    assert not (worker_dir / "results").exists()
