"""The runner: cache, resume after a kill, fault isolation, determinism, the Dask backend,
and reports rebuilt from stored results only."""

import importlib
import io
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dsbench.api import registry
from dsbench.run.runner import results_frame, run_jobs
from dsbench.scoring.jobs import Job

TESTS = Path(__file__).resolve().parent
TIMING = ["fit_time", "eval_time", "job_time", "job_cpu", "git_commit"]  # differ between runs by nature


pytestmark = pytest.mark.usefixtures("planted_plugins")


def _frame(results):
    df = results_frame(results)
    return df.drop(columns=[c for c in TIMING if c in df]).sort_values(["spec", "case", "seed", "demo"])


def _jobs(cases=("TinySpiral2D", "TinyStraight2D", "TinyLinear3D"), method="linear", **params):
    return [Job.make(method, c, "paper", 0, params) for c in cases]


def test_rerun_with_full_cache_recomputes_nothing_and_force_refits(tmp_path):
    jobs = _jobs()
    first = run_jobs(jobs, n_jobs=1, cache_dir=str(tmp_path), progress=False)
    mtimes = {p: p.stat().st_mtime_ns for p in tmp_path.glob("*.pkl")}
    assert len(mtimes) == 3
    log = io.StringIO()
    again = run_jobs(jobs, n_jobs=1, cache_dir=str(tmp_path), stream=log)
    assert "3 cached, 0 to run" in log.getvalue()
    assert {p: p.stat().st_mtime_ns for p in tmp_path.glob("*.pkl")} == mtimes
    pd.testing.assert_frame_equal(_frame(first), _frame(again))
    log = io.StringIO()
    run_jobs(jobs, n_jobs=1, cache_dir=str(tmp_path), force=True, stream=log)
    assert "0 cached, 3 to run" in log.getvalue()


def test_changed_hyperparameters_miss_the_cache(tmp_path):
    run_jobs(_jobs(), n_jobs=1, cache_dir=str(tmp_path), progress=False)
    log = io.StringIO()
    run_jobs(_jobs(margin=0.5), n_jobs=1, cache_dir=str(tmp_path), stream=log)
    assert "0 cached, 3 to run" in log.getvalue()


def test_faulty_jobs_become_rows_and_the_rest_finish(tmp_path):
    jobs = [
        Job.make("test-raises", "TinySpiral2D"),
        Job.make("test-hangs", "TinySpiral2D", params={"seconds": 60}),
        Job.make("test-nan", "TinySpiral2D"),
        *_jobs(),
    ]
    res = run_jobs(jobs, n_jobs=2, cache_dir=str(tmp_path), timeout=3, progress=False)
    by = {(r.job.method, r.job.case): r for r in res}
    raises = by[("test-raises", "TinySpiral2D")]
    assert raises.status == "error" and "deliberate failure" in raises.reason
    hangs = by[("test-hangs", "TinySpiral2D")]
    assert hangs.status == "timeout" and "time limit" in hangs.reason
    nan = by[("test-nan", "TinySpiral2D")]
    assert nan.status == "nonfinite" and all(r["status"] == "nonfinite" for r in nan.rows)
    for r in res[3:]:
        assert r.status == "ok" and len(r.rows) == 3
        assert all(np.isfinite(row["sea"]) for row in r.rows)
    df = results_frame(res)
    assert set(df["status"]) == {"ok", "error", "timeout", "nonfinite"}
    assert df.loc[df.status != "ok", "reason"].str.len().min() > 0



def test_a_job_row_has_its_wall_and_its_cpu_seconds_apart(tmp_path):
    """``job_time`` is the child's wall clock, ``job_cpu`` its CPU: a fit that sleeps 1 s shows
    the second in the first and not in the second (so CPU figures hold whatever the load)."""
    (res,) = run_jobs([Job.make("test-hangs", "TinySpiral2D", params={"seconds": 1.0})], n_jobs=1,
                      cache_dir=str(tmp_path), progress=False)
    assert res.status == "ok"
    for row in res.rows:
        assert row["job_time"] >= 1.0 and 0 < row["job_cpu"] < 0.5

def test_same_seed_and_settings_twice_give_identical_results(tmp_path):
    jobs = _jobs(cases=("Snake", "TinySpiral2D"))
    a = run_jobs(jobs, n_jobs=2, cache_dir=str(tmp_path / "a"), progress=False)
    b = run_jobs(jobs, n_jobs=2, cache_dir=str(tmp_path / "b"), progress=False)
    pd.testing.assert_frame_equal(_frame(a), _frame(b))
    for ra, rb in zip(a, b):
        for k in ra.paths:
            np.testing.assert_array_equal(ra.paths[k], rb.paths[k])


def test_a_killed_run_resumes_without_recomputing_finished_jobs(tmp_path):
    cases = ["TinySpiral2D", "TinyStraight2D", "TinyLinear3D", "Snake", "Leaf_1", "Leaf_2"]
    cache = tmp_path / "cache"
    cmd = [sys.executable, "-m", "dsbench", "run", "--methods", "test-slow[seconds=1.5]",
           "--cases", ",".join(cases), "-j", "1", "--cache", str(cache), "--out",
           str(tmp_path / "killed.csv")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    def entries():  # finished entries only: not the temporary file an entry is written to
        return [p for p in cache.glob("*.pkl") if not p.name.startswith(".")]

    deadline = time.time() + 120
    while time.time() < deadline and len(entries()) < 2:
        time.sleep(0.1)
    proc.kill()
    proc.wait()
    finished = {p: p.stat().st_mtime_ns for p in entries()}
    assert 2 <= len(finished) < len(cases), "the run was not interrupted half way"
    jobs = [Job.make("test-slow", c, params={"seconds": 1.5}) for c in cases]
    log = io.StringIO()
    resumed = run_jobs(jobs, n_jobs=1, cache_dir=str(cache), stream=log)
    assert f"{len(finished)} cached, {len(cases) - len(finished)} to run" in log.getvalue()
    for p, m in finished.items():
        assert p.stat().st_mtime_ns == m, "a finished job was recomputed"
    clean = run_jobs(jobs, n_jobs=1, cache_dir=str(tmp_path / "clean"), progress=False)
    pd.testing.assert_frame_equal(_frame(resumed), _frame(clean))
    assert not (tmp_path / "killed.csv").exists()


def test_dask_backend_gives_the_same_results(tmp_path):
    pytest.importorskip("dask.distributed")
    jobs = _jobs(cases=("TinySpiral2D", "Snake"))
    a = run_jobs(jobs, n_jobs=2, cache_dir=str(tmp_path / "local"), progress=False)
    b = run_jobs(jobs, n_jobs=2, backend="dask", cache_dir=str(tmp_path / "dask"), progress=False)
    pd.testing.assert_frame_equal(_frame(a), _frame(b))


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "dsbench", *args], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


def test_study_then_report_rebuilds_tables_without_refitting(tmp_path):
    args = ["--cache", str(tmp_path / "cache"), "--tables", str(tmp_path / "tables"),
            "--figures", str(tmp_path / "figs")]
    out = _cli("report", "smoke", *args, cwd=tmp_path)
    assert out.returncode == 1 and "no stored result" in out.stderr
    out = _cli("study", "smoke", "-j", "1", *args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    table = (tmp_path / "tables" / "smoke.csv").read_text()
    assert (tmp_path / "tables" / "smoke.tex").exists()
    assert (tmp_path / "figs" / "smoke_reproductions.png").exists()
    (tmp_path / "tables" / "smoke.csv").unlink()
    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.pkl")}
    out = _cli("report", "smoke", *args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "tables" / "smoke.csv").read_text() == table
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.pkl")} == mtimes
    df = pd.read_csv(tmp_path / "results" / "smoke.csv")
    assert {"protocol", "seed", "hyperparameters", "versions", "git_commit", "fit_time"} <= set(df)


def test_table1_puts_paper_values_and_ratios_beside_ours():
    from dsbench.report.tables import table1

    rows = [{"label": "PA", "case": "Snake", "seed": 0, "status": "ok", "reason": "",
             "sea": s, "dtwd": d} for s, d in [(90.0, 80.0), (100.0, 90.0)]]
    t = table1(pd.DataFrame(rows))
    r = t.iloc[0]
    assert r["sea_mean"] == 95.0 and r["sea_std"] == 5.0
    assert r["paper_sea_mean"] == 95.0 and r["sea_ratio"] == pytest.approx(1.0)
    assert r["paper_dtwd_mean"] == 85.2 and r["dtwd_ratio"] == pytest.approx(85.0 / 85.2)


def test_unknown_study_lists_valid_ones():
    from dsbench.study.studies import load_study

    with pytest.raises(ValueError, match="valid studies: .*table1"):
        load_study("nope")


def test_audit_jobs_run_through_the_runner_with_provenance(tmp_path):
    job = Job.make("linear", "TinySpiral2D", task="audit",
                   task_params={"factors": [1.0, 2.0], "n_random": 5, "n_grid": 3, "horizon": 5.0})
    (res,) = run_jobs([job], n_jobs=1, cache_dir=str(tmp_path), progress=False)
    assert res.status == "ok", res.reason
    checks = {r["check"] for r in res.rows}
    assert {"rollout", "energy_minima"} <= checks
    assert all(r["task"] == "audit" and r["protocol"] == "paper" for r in res.rows)
    assert res.artifacts and not res.paths
    rollouts = [r for r in res.rows if r["check"] == "rollout"]
    assert all(r["share_reached"] == 1.0 for r in rollouts)  # a contracting linear DS


def test_oneshot_table_pairs_each_demo_with_the_full_model():
    from dsbench.report.artefacts import oneshot_table

    rows = [{"label": "PA", "case": "Snake", "protocol": "paper", "demo": k, "status": "ok",
             "sea": 10.0 * k, "e2": 0.1} for k in range(1, 7)]
    rows += [{"label": "PA", "case": "Snake", "protocol": f"demo-{k + 1}", "demo": k, "status": "ok",
              "sea": 5.0 * k, "e2": 0.2} for k in (2, 5)]
    t = oneshot_table(pd.DataFrame(rows))
    assert list(t["demo"]) == [3, 6]
    assert list(t["sea_full"]) == [20.0, 50.0] and list(t["sea_oneshot"]) == [10.0, 25.0]


def test_study_with_score_and_audit_tasks_gives_offdemo_metrics(tmp_path):
    from dsbench.report.artefacts import offdemo_table
    from dsbench.study.studies import load_study

    spec = tmp_path / "s.yaml"
    spec.write_text("name: s\nprotocol: paper\nseeds: [0]\ncases: [TinySpiral2D]\n"
                    "tasks: [score, audit]\n"
                    "task_params: {n_grid: 3, n_random: 4, horizon: 5.0, factors: [1.0]}\n"
                    "rows:\n  - {label: Linear, method: linear}\n")
    study = load_study(str(spec))
    pairs = study.jobs()
    assert sorted(j.task for _, j in pairs) == ["audit", "score"]
    res = run_jobs([j for _, j in pairs], n_jobs=1, cache_dir=str(tmp_path / "c"), progress=False)
    df = results_frame(res, {j: row.label for row, j in pairs})
    t = offdemo_table(df[df["task"] == "audit"])
    assert len(t) == 1 and t["share_reached"].iloc[0] == 1.0 and t["factor"].iloc[0] == 1.0


def test_the_offdemo_tables_carry_the_audit_rows_provenance(tmp_path):
    """A study's provenance.json covers its score rows; the off-demo tables come from the audit
    rows, which can be computed at other commits, so they get a provenance of their own."""
    import json

    from dsbench.report.artefacts import run_study
    from dsbench.run import machine

    spec = tmp_path / "s.yaml"
    spec.write_text("name: s\nprotocol: paper\nseeds: [0]\ncases: [TinySpiral2D]\n"
                    "tasks: [score, audit]\nartefacts: [offdemo]\n"
                    "task_params: {n_grid: 3, n_random: 4, horizon: 5.0, factors: [1.0, 2.0]}\n"
                    "rows:\n  - {label: Linear, method: linear}\n")
    out = {k: str(tmp_path / k) for k in ("cache_dir", "tables", "figures", "results_dir")}
    res = run_study(str(spec), n_jobs=1, **out)
    assert res.exit_status == 0
    n_audit = int((res.frame["task"] == "audit").sum())
    n_score = int((res.frame["task"] == "score").sum())
    assert n_audit and n_score and n_audit != n_score
    here = machine.float_platform()
    prov = json.loads((tmp_path / "tables" / "s_offdemo.provenance.json").read_text())
    assert prov["platforms"] == {here: n_audit}
    assert json.loads((tmp_path / "tables" / "s.provenance.json").read_text())["platforms"] == {
        here: n_score}
    assert prov["git_commit"] == sorted(set(res.frame.loc[res.frame["task"] == "audit", "git_commit"]))
    assert str(tmp_path / "tables" / "s_offdemo.provenance.json") in res.written


_TIMING = {"fit_time", "job_time", "job_cpu", "audit_time", "fit_source", "git_commit"}


def _untimed(rows: list[dict]) -> pd.DataFrame:
    """Rows without wall-clock columns (and without fit_info's own "time"), NaN-comparable."""
    import json

    out = []
    for r in rows:
        r = {k: v for k, v in r.items() if k not in _TIMING}
        info = json.loads(r.get("fit_info", "{}"))
        info.pop("time", None)
        out.append({**r, "fit_info": json.dumps(info, sort_keys=True)})
    return pd.DataFrame(out)


def test_an_audit_reuses_the_fit_of_its_score_job(tmp_path):
    tp = {"n_grid": 3, "n_random": 4, "horizon": 5.0, "factors": [1.0]}
    score = Job.make("seds", "TinySpiral2D", params={"n_components": 2})
    aud = Job.make("seds", "TinySpiral2D", params={"n_components": 2}, task="audit", task_params=tp)
    # the audit listed first: the runner still runs the score job first and hands its fit over
    ra, rs = run_jobs([aud, score], n_jobs=1, cache_dir=str(tmp_path / "a"), progress=False)
    assert rs.status == "ok" and ra.status == "ok", (rs.reason, ra.reason)
    assert {r["fit_source"] for r in ra.rows} == {"score job (cached fit)"}
    assert {r["fit_source"] for r in rs.rows} == {"own fit"}
    assert {r["fit_time"] for r in ra.rows} == {rs.fit_time}
    assert rs.model is None  # cached for the audit, not sent back unasked
    # the same audit with its own fit (a fresh cache, no score job) gives the same rows
    (alone,) = run_jobs([aud], n_jobs=1, cache_dir=str(tmp_path / "b"), progress=False)
    assert {r["fit_source"] for r in alone.rows} == {"own fit"}
    pd.testing.assert_frame_equal(_untimed(ra.rows), _untimed(alone.rows))


def test_an_audit_studies_the_cached_model_itself(tmp_path):
    """Planted: the cache holds, under the score job's key, a model with another gain; the
    audit must integrate that model (not a refit), so its time to the goal changes."""
    from dsbench.run.cache import Cache
    from dsbench.scoring.jobs import run_job, score_job_of

    tp = {"n_grid": 3, "n_random": 0, "horizon": 5.0, "factors": [1.0], "dt_divisors": [1]}
    aud = Job.make("linear", "TinyStraight2D", task="audit", task_params=tp)
    (own,) = run_jobs([aud], n_jobs=1, cache_dir=str(tmp_path / "own"), progress=False)
    planted = run_job(score_job_of(aud), keep_model=True)
    planted.model.A_ = planted.model.A_ * 4.0  # four times faster toward the goal
    Cache(str(tmp_path / "p")).put(score_job_of(aud), planted)
    (reused,) = run_jobs([aud], n_jobs=1, cache_dir=str(tmp_path / "p"), progress=False)
    t_own = next(r["t_reach_median_rel"] for r in own.rows if r["check"] == "rollout")
    t_re = next(r["t_reach_median_rel"] for r in reused.rows if r["check"] == "rollout")
    assert t_re < 0.5 * t_own, (t_own, t_re)


def test_tradeoff_study_writes_the_table_and_stars_the_paper_setting(tmp_path):
    """Two settings of one learner (contraction margin 0.001 and 3 times the data's rate): the
    faster one reaches the goal sooner; only the row flagged ``paper: true`` is marked."""
    spec = tmp_path / "to.yaml"
    spec.write_text("name: to\nprotocol: paper\nseeds: [0]\ncases: [TinySpiral2D]\ntasks: [audit]\n"
                    "task_params: {factors: [2.0], n_grid: 3, n_random: 2, horizon: 5.0,"
                    " dt_divisors: [1], n_ivp: 0, n_energy_starts: 2, n_energy_sample: 50}\n"
                    "artefacts: [tradeoff]\nrows:\n"
                    "  - {label: slow, method: linear, params: {margin: 0.001}, paper: true}\n"
                    "  - {label: fast, method: linear, params: {margin: 3.0}}\n")
    args = ["--cache", str(tmp_path / "cache"), "--tables", str(tmp_path / "t"),
            "--figures", str(tmp_path / "f")]
    out = _cli("study", str(spec), "-j", "1", *args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    t = pd.read_csv(tmp_path / "t" / "to.csv").set_index("label")
    assert list(t["paper_setting"]) == [True, False]
    assert t.loc["fast", "t_reach"] < t.loc["slow", "t_reach"]
    assert (t["reached"] == 1.0).all() and (t["n_cases"] == 1).all()
    assert (tmp_path / "f" / "to.png").exists()


def test_a_blocking_job_past_its_limit_is_killed_under_dask_too(tmp_path):
    """A fit blocked in one C call (``time.sleep``) for 60 s under a 10 s limit: its process is
    killed at the limit on a dask worker as locally."""
    pytest.importorskip("dask.distributed")
    jobs = [Job.make("test-hangs", "TinySpiral2D", params={"seconds": 60}), *_jobs(cases=("TinySpiral2D",))]
    t0 = time.perf_counter()
    res = run_jobs(jobs, n_jobs=2, backend="dask", cache_dir=str(tmp_path), timeout=10, progress=False)
    assert time.perf_counter() - t0 < 55
    slow, ok = res
    assert slow.status == "timeout" and "time limit of 10 s" in slow.reason
    assert ok.status == "ok" and len(ok.rows) == 3  # one row per demo


def test_offdemo_summary_counts_over_cases_by_hand():
    from dsbench.report.artefacts import offdemo_summary

    def roll(label, case, reached, t, violated=False, k=2.0, unstable=False):
        return {"label": label, "case": case, "check": "rollout", "status": "ok", "factor": 2.0,
                "dt_divisor": k, "n_starts": 10, "share_reached": reached, "share_stalled": 1 - reached,
                "share_moving": 0.0, "share_diverged": 0.0, "t_reach_median_rel": t,
                "t_reach_p90_rel": t, "claim_violated": violated, "integration_unstable": unstable}

    rows = [roll("A", "c1", 1.0, 1.0), roll("A", "c2", 0.5, 3.0, unstable=True), roll("A", "c3", 0.9, 2.0),
            roll("A", "c1", 0.0, 9.0, k=1.0),  # the coarser step is not what is summarised
            roll("B", "c1", 0.2, 5.0, violated=True),
            {"label": "B", "case": "c2", "check": "none", "status": "timeout", "reason": "limit"},
            {"label": "B", "case": "c3", "status": "missing", "reason": "not run"}]
    t = offdemo_summary(pd.DataFrame(rows)).set_index("label")
    assert t.loc["A", "n_cases"] == 3 and t.loc["A", "share_reached_mean"] == pytest.approx(0.8)
    assert t.loc["A", "share_reached_min"] == 0.5 and t.loc["A", "t_reach_median_of_medians"] == 2.0
    assert t.loc["A", "cases_claim_violated"] == 0 and t.loc["A", "cases_audit_failed"] == 0
    assert t.loc["A", "cases_integration_unstable"] == 1 and t.loc["B", "cases_integration_unstable"] == 0
    assert t.loc["B", "n_cases"] == 1 and t.loc["B", "cases_claim_violated"] == 1
    assert t.loc["B", "cases_audit_failed"] == 1 and t.loc["B", "cases_audit_missing"] == 1


def test_report_partial_builds_from_what_is_stored_and_marks_the_rest(tmp_path):
    args = ["--cache", str(tmp_path / "cache"), "--tables", str(tmp_path / "tables"),
            "--figures", str(tmp_path / "figs")]
    from dsbench.study.studies import load_study

    (one,) = [j for _, j in load_study("smoke").jobs()
              if (j.method, j.case, j.seed) == ("linear", "TinySpiral2D", 0)]
    run_jobs([one], n_jobs=1, cache_dir=str(tmp_path / "cache"), progress=False)
    out = _cli("report", "smoke", *args, cwd=tmp_path)
    assert out.returncode == 1 and "--partial" in out.stderr
    out = _cli("report", "smoke", "--partial", *args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    df = pd.read_csv(tmp_path / "results" / "smoke.csv")
    done = df[(df["method"] == "linear") & (df["case"] == "TinySpiral2D") & (df["seed"] == 0)]
    assert len(done) == 3 and (done["status"] == "ok").all()
    rest = df.drop(done.index)
    assert len(rest) and (rest["status"] == "missing").all()


def test_the_cache_key_follows_what_a_plugin_uses_transitively_and_by_name():
    from dsbench.run.cache import job_key, plugin_modules

    registry.discover()
    assert "dsbench.plugins.seds" in plugin_modules("cdsp")  # cdsp -> seds
    assert "dsbench.plugins.wsaqf" in plugin_modules("clf-dm")  # its default energy, named by a parameter
    mods = plugin_modules("clf-dm", {"energy": "neum-energy"})
    # the named energy's module joins the key; the default's stays too (clf_dm imports WSAQF to
    # build its default component), a larger key than needed, never a smaller one
    assert {"dsbench.plugins.neum", "dsbench.plugins.wsaqf"} <= mods
    assert {"dsbench.plugins.wsaqf", "dsbench.plugins.seds"} <= plugin_modules("tau-seds")
    harness = {"dsbench.report.plots", "dsbench.report.artefacts", "dsbench.run.runner"}
    assert not harness & plugin_modules("neum")
    a = job_key(Job.make("clf-dm", "Snake"))
    assert a != job_key(Job.make("clf-dm", "Snake", params={"energy": "neum-energy"}))


def test_the_cache_key_covers_a_plugins_own_helper_module_and_every_result_layer_file(tmp_path, monkeypatch):

    from dsbench.run import cache as cache_mod

    (tmp_path / "keyhelper_mod.py").write_text("GAIN = 1.0\n")
    (tmp_path / "keyplugin_mod.py").write_text(
        "import keyhelper_mod\nfrom dsbench import DSLearner, as_points, register\n\n"
        "@register('test-keyplugin')\nclass KeyPlugin(DSLearner):\n"
        "    def fit(self, demos):\n        self.dim_ = demos.d\n        return self\n\n"
        "    def velocity(self, X):\n        return -keyhelper_mod.GAIN * as_points(X, self.dim_)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        importlib.import_module("keyplugin_mod")
        assert "keyhelper_mod" in cache_mod.plugin_modules("test-keyplugin")
        job = Job.make("test-keyplugin", "TinyStraight2D")
        before = cache_mod.job_key(job)
        (tmp_path / "keyhelper_mod.py").write_text("GAIN = 2.0\n")
        assert cache_mod.job_key(job) != before
    finally:
        registry.unregister("test-keyplugin")
        for m in ("keyplugin_mod", "keyhelper_mod"):
            sys.modules.pop(m, None)
    files = {rel for layer in cache_mod.RESULT_LAYERS for rel, _ in cache_mod._package_sources(layer)}
    assert {"dsbench.models/gmr.py", "dsbench.scoring/audit.py", "dsbench.data/lasa.py",
            "dsbench.api/registry.py"} <= files
    assert not any(f.startswith(("dsbench.run", "dsbench.report")) for f in files)


def _called_result_layer_files(job) -> set[str]:
    """The result-layer source files (named as the cache key names them) of every Python function
    ``run_job(job)`` calls, traced with ``sys.setprofile``."""
    import os

    from dsbench.run import cache as cache_mod
    from dsbench.scoring.jobs import run_job

    names = {os.path.realpath(p): rel for layer in cache_mod.RESULT_LAYERS
             for rel, p in cache_mod._package_sources(layer)}
    seen: set[str] = set()

    def tracer(frame, event, arg):
        if event == "call":
            rel = names.get(os.path.realpath(frame.f_code.co_filename))
            if rel is not None:
                seen.add(rel)

    sys.setprofile(tracer)
    try:
        res = run_job(job, fields=False)
    finally:
        sys.setprofile(None)
    assert res.status == "ok", res.rows[0].get("error")
    return seen


@pytest.mark.parametrize("task,own", [
    ("score", "dsbench.scoring/evaluate.py"),
    ("audit", "dsbench.scoring/audit.py"),
    ("robot", "dsbench.scoring/closed_loop.py"),
])
def test_a_jobs_key_leaves_out_only_modules_its_task_never_runs(task, own, monkeypatch):
    """A score job's key leaves out the audit and the closed loop (``TASK_MODULES``): safe only if
    no function of theirs runs in a score job. Traced here for a job of each task; then changing
    such a file moves the other tasks' keys and not this one's."""
    from dsbench.run import cache as cache_mod

    if task == "robot":
        pytest.importorskip("pybullet")
        job = Job.make("linear", "IiwaScan7D", task="robot",
                       task_params={"scenario": "reproduction", "horizon": 0.3})
    else:
        job = Job.make("linear", "TinyStraight2D", task=task,
                       task_params={"n_grid": 3, "n_random": 2, "horizon": 2.0, "n_ivp": 1}
                       if task == "audit" else None)
    called = _called_result_layer_files(job)
    skipped = cache_mod.task_excluded(task)
    assert own in called  # the tracer sees the task's own module
    assert own not in skipped
    assert not called & skipped, sorted(called & skipped)
    assert skipped == {f for t, mods in cache_mod.TASK_MODULES.items() if t != task
                       for f in map(cache_mod._module_file, mods)}

    paths = {rel: p for layer in cache_mod.RESULT_LAYERS for rel, p in cache_mod._package_sources(layer)}
    cache_mod.core_hash.cache_clear()  # the sources as they are now
    before = cache_mod.job_key(job)
    real = cache_mod._file_hash
    for rel in sorted(skipped) + [own, "dsbench.scoring/rollout.py"]:
        monkeypatch.setattr(cache_mod, "_file_hash",
                            lambda p, edited=paths[rel]: "edited" if p == edited else real(p))
        cache_mod.core_hash.cache_clear()
        try:
            moved = cache_mod.job_key(job) != before
        finally:
            monkeypatch.setattr(cache_mod, "_file_hash", real)
            cache_mod.core_hash.cache_clear()
        assert moved == (rel not in skipped), rel
    assert cache_mod.job_key(job) == before
