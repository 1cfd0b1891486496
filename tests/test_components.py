"""Shared fitted components: the GPR original DS fitted once per key and reused by the PA,
CLF-DM and the composition rows, in one run, across runs, across processes; never across keys."""

import json
import multiprocessing
import os
import pickle

import numpy as np
import pandas as pd
import pytest

from dsbench.data.catalogue import load_case
from dsbench.models.components import (
    ComponentStore,
    MemoryStore,
    recording,
    shared_fit,
    use_store,
)
from dsbench.models.gpr import EquilibriumGPR
from dsbench.run.components import DiskComponentStore
from dsbench.run.runner import results_frame, run_jobs
from dsbench.scoring.jobs import Job

CASE = "TinySpiral2D"
# small fits: the conformance settings of both learners, the full GPR (no subset)
NEUM = {"energy__d_H": 4, "energy__solver": "lbfgs", "energy__maxiter": 100}
CLF = {"kappa0": 50.0, "energy__n_starts": 1, "energy__max_iter": 50}
VARYING = ["fit_time", "eval_time", "job_time", "job_cpu", "git_commit", "component_source", "components"]


def _ds_data(case=CASE, protocol="paper"):
    return load_case(case, protocol=protocol).ds_data()


def _grid(X):
    lo, hi = X.min(0), X.max(0)
    return lo + (hi - lo) * np.random.default_rng(0).uniform(-0.2, 1.2, (50, X.shape[1]))


def test_a_reused_gpr_is_bit_identical_to_a_fresh_fit():
    X, Y = _ds_data()
    store = MemoryStore()
    with use_store(store), recording() as log:
        a = shared_fit(EquilibriumGPR(random_state=0), X, Y)
        b = shared_fit(EquilibriumGPR(random_state=0), X, Y)
    fresh = EquilibriumGPR(random_state=0).fit(X, Y)
    assert store.n_fits == 1 and [r.source for r in log] == ["fitted", "reused"]
    assert log[0].key == log[1].key and b is not a
    Q = _grid(X)
    assert np.array_equal(b.predict(Q), fresh.predict(Q))
    # the stored copy drops the Cholesky factors; predict_var rebuilds exactly the same ones
    assert "chol_" not in pickle.loads(pickle.dumps(fresh)).__dict__
    assert np.array_equal(b.predict_var(Q), fresh.predict_var(Q))


def test_the_seed_is_in_the_key_only_when_the_fit_draws_from_it():
    X, Y = _ds_data()
    n = X.shape[0]
    assert EquilibriumGPR(random_state=3).decisive_params(n)["random_state"] is None
    assert EquilibriumGPR(random_state=3, max_points=n).decisive_params(n)["random_state"] is None
    assert EquilibriumGPR(random_state=3, max_points=n - 1).decisive_params(n)["random_state"] == 3
    assert EquilibriumGPR(random_state=3, n_restarts=1).decisive_params(n)["random_state"] == 3
    # the claim behind it: without a subset or a restart two seeds give the same fit, bit for bit
    Q = _grid(X)
    p1 = EquilibriumGPR(random_state=1).fit(X, Y).predict(Q)
    assert np.array_equal(p1, EquilibriumGPR(random_state=2).fit(X, Y).predict(Q))
    with use_store(MemoryStore()) as store, recording() as log:
        for seed in (1, 2):
            shared_fit(EquilibriumGPR(random_state=seed, max_points=n - 5), X, Y)
        for seed in (1, 2):
            shared_fit(EquilibriumGPR(random_state=seed), X, Y)
    assert store.n_fits == 3 and [r.source for r in log] == ["fitted", "fitted", "fitted", "reused"]


def test_other_hyperparameters_data_or_fold_never_share():
    X, Y = _ds_data()
    X2, Y2 = _ds_data(protocol="lodo-2")
    X3, Y3 = _ds_data(protocol="lodo-3")
    with use_store(MemoryStore()) as store, recording() as log:
        shared_fit(EquilibriumGPR(), X, Y)
        shared_fit(EquilibriumGPR(noise_factor=0.4), X, Y)
        shared_fit(EquilibriumGPR(ard=False), X, Y)
        shared_fit(EquilibriumGPR(), X2, Y2)
        shared_fit(EquilibriumGPR(), X3, Y3)
        shared_fit(EquilibriumGPR(), X, Y + 1e-12)  # a change in the last digits of the data
        # the key is the data, not the protocol's name: fold 1 leaves out the demo that the
        # paper protocol does not use either, so it is the same fit
        shared_fit(EquilibriumGPR(), *_ds_data(protocol="lodo-1"))
    assert store.n_fits == 6 and len({r.key for r in log}) == 6
    assert log[-1].source == "reused" and log[-1].key == log[0].key


def test_a_seed_object_is_never_shared():
    X, Y = _ds_data()
    with use_store(MemoryStore()) as store, recording() as log:
        for _ in range(2):
            shared_fit(EquilibriumGPR(max_points=20, random_state=np.random.RandomState(0)), X, Y)
    assert store.n_fits == 0 and [r.source for r in log] == ["fitted", "fitted"]


def test_the_default_store_keeps_nothing_and_a_failed_fit_is_never_stored(tmp_path):
    calls = []

    def fit():
        calls.append(1)
        return np.arange(3.0)

    for _ in range(2):
        assert ComponentStore().get_or_fit("k", fit)[1] == "fitted"
    assert len(calls) == 2

    store = DiskComponentStore(str(tmp_path))

    def fails():
        raise RuntimeError("no fit")

    with pytest.raises(RuntimeError):
        store.get_or_fit("k", fails)
    assert not (tmp_path / "k.pkl").exists()
    assert store.get_or_fit("k", fit)[1] == "fitted" and store.get_or_fit("k", fit)[1] == "reused"
    assert len(calls) == 3


def test_a_corrupt_or_stale_entry_is_refitted(tmp_path, capsys):
    store = DiskComponentStore(str(tmp_path))
    store.get_or_fit("k", lambda: 1.0)
    (tmp_path / "k.pkl").write_bytes(b"not a pickle")
    obj, source, _ = store.get_or_fit("k", lambda: 2.0)
    assert (obj, source) == (2.0, "fitted") and "corrupt component" in capsys.readouterr().err
    later = DiskComponentStore(str(tmp_path), not_before=os.stat(tmp_path / "k.pkl").st_mtime + 1)
    assert later.get_or_fit("k", lambda: 3.0)[:2] == (3.0, "fitted")  # --force refits
    assert store.get_or_fit("k", lambda: 4.0)[:2] == (3.0, "reused")


def _race(root, counter, out):
    def fit():
        with open(counter, "a") as f:
            f.write("fit\n")
        import time

        time.sleep(0.5)  # long enough for the other process to ask meanwhile
        return np.linspace(0.0, 1.0, 7)

    obj, source, _ = DiskComponentStore(root).get_or_fit("race", fit)
    with open(out, "wb") as f:
        pickle.dump((obj, source), f)


def test_two_processes_racing_on_one_key_both_get_the_component_and_fit_it_once(tmp_path):
    ctx = multiprocessing.get_context("fork")
    counter = tmp_path / "fits.txt"
    procs = [ctx.Process(target=_race, args=(str(tmp_path / "c"), str(counter), str(tmp_path / f"{i}.pkl")))
             for i in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(30)
        assert p.exitcode == 0
    got = [pickle.loads((tmp_path / f"{i}.pkl").read_bytes()) for i in range(2)]
    assert counter.read_text().count("fit") == 1
    assert sorted(s for _, s in got) == ["fitted", "reused"]
    assert all(np.array_equal(o, np.linspace(0.0, 1.0, 7)) for o, _ in got)


def _records(res):
    comps = {r["components"] for r in res.rows}
    assert len(comps) == 1
    return json.loads(comps.pop())


def _no_times(v):
    if isinstance(v, dict):
        return {k: _no_times(x) for k, x in v.items() if k not in ("time", "cpu_time")}
    return v


def _untimed(results):
    df = results_frame(results)
    df["fit_info"] = [json.dumps(_no_times(json.loads(v)), sort_keys=True) for v in df["fit_info"]]
    return df.drop(columns=[c for c in VARYING if c in df]).reset_index(drop=True)


JOBS = [Job.make("neum-ds", CASE, params=NEUM), Job.make("clf-dm", CASE, params=CLF),
        Job.make("clf-dm", CASE, params={"kappa0": 50.0, "energy": "quadratic"})]  # a composition row


def _check_shared(results, first="fitted"):
    recs = [_records(r) for r in results]
    assert all(len(r) == 1 and r[0]["name"] == "EquilibriumGPR" for r in recs)
    assert len({r[0]["key"] for r in recs}) == 1  # one GPR for the three learners
    assert [r[0]["source"] for r in recs] == [first, "reused", "reused"]
    assert {row["component_source"] for row in results[1].rows} == {"reused"}


def test_learners_of_one_run_fit_the_gpr_once_and_score_as_fresh_fits(tmp_path):
    cache = tmp_path / "cache"
    shared = run_jobs(JOBS, n_jobs=1, cache_dir=str(cache), progress=False)
    assert all(r.status == "ok" for r in shared), [r.reason for r in shared]
    _check_shared(shared)
    assert len(list((cache / "components").glob("*.pkl"))) == 1
    # each learner alone, in a cache of its own: the same rows
    fresh = [run_jobs([j], n_jobs=1, cache_dir=str(tmp_path / f"own{i}"), progress=False)[0]
             for i, j in enumerate(JOBS)]
    assert all(_records(r)[0]["source"] == "fitted" for r in fresh)
    pd.testing.assert_frame_equal(_untimed(shared), _untimed(fresh))
    # a second run (a job not cached: another seed, which the GPR never draws from) reads the
    # GPR from disk; --force refits it once, and its other job shares the new fit
    (again,) = run_jobs([Job.make("clf-dm", CASE, seed=1, params=CLF)], n_jobs=1,
                        cache_dir=str(cache), progress=False)
    assert _records(again)[0]["source"] == "reused"
    assert _records(again)[0]["key"] == _records(shared[0])[0]["key"]
    forced = run_jobs(JOBS[:2], n_jobs=2, cache_dir=str(cache), force=True, progress=False)
    assert sorted(_records(r)[0]["source"] for r in forced) == ["fitted", "reused"]


QUICK = [Job.make("clf-dm", CASE, params={"kappa0": 50.0, "energy": "quadratic", "rho0": r})
         for r in (1.0, 0.5)]  # two jobs that differ after the GPR only


def test_job_subprocesses_share_components_through_the_cache_folder(tmp_path):
    """The dask backend's way (each job in ``python -m dsbench.run.child``, the task made by the
    same plan as the local backend's): the second process reads the GPR the first wrote; a
    process that cannot see the folder fits its own."""
    from dsbench.run.isolation import ChildTask, component_store, run_in_subprocess

    folder = tmp_path / "components"
    folder.mkdir()
    res = [run_in_subprocess(ChildTask(j, component_dir=str(folder)), 300) for j in QUICK]
    assert all(r.status == "ok" for r in res), [r.reason for r in res]
    assert [_records(r)[0]["source"] for r in res] == ["fitted", "reused"]
    assert component_store(ChildTask(QUICK[0], component_dir=str(tmp_path / "unseen"))) is None
