"""Rows-only archives: a study's stored results exported on one machine, imported on another,
rebuild the same row tables there; they never serve a study that needs reproductions, and an
entry of other code is never imported."""

import json
import os

import joblib
import pandas as pd
import pytest

from dsbench.cli import main
from dsbench.report import artefacts
from dsbench.run import machine
from dsbench.run.cache import ROWS_ONLY_FOLDER, Cache, import_rows, job_key
from dsbench.scoring.jobs import error_result
from dsbench.study.studies import load_study

ROWS = ("name: small\nprotocols: [paper, lodo]\nseeds: [0, 1]\nfold_seeds: first\n"
        "cases: [TinySpiral2D]\nartefacts: [summary, intervals, stage_times]\n"
        "rows:\n  - {method: linear}\n  - {method: test-memorise}\n")


def _dirs(tmp_path, name):
    return dict(cache_dir=str(tmp_path / name / "c"), tables=str(tmp_path / name / "t"),
                figures=str(tmp_path / name / "f"), results_dir=str(tmp_path / name / "r"))


@pytest.fixture
def exported(tmp_path, memorise):
    """The small study run into cache ``a`` and exported by the CLI; (spec, archive, outputs)."""
    spec = tmp_path / "small.yaml"
    spec.write_text(ROWS)
    a = _dirs(tmp_path, "a")
    res = artefacts.run_study(str(spec), n_jobs=2, **a)
    assert res.exit_status == 0
    archive = tmp_path / "small.rows.xz"
    assert main(["cache", "export", str(spec), "--out", str(archive), "--cache", a["cache_dir"]]) == 0
    return spec, archive, res


def test_an_imported_archive_rebuilds_the_row_tables_byte_for_byte(tmp_path, exported, capsys):
    spec, archive, res = exported
    b = _dirs(tmp_path, "b")
    assert main(["cache", "import", str(archive), "--cache", b["cache_dir"]]) == 0
    n_jobs = len(res.results)
    assert f"imported {n_jobs} rows-only results" in capsys.readouterr().out
    stored = os.listdir(os.path.join(b["cache_dir"], ROWS_ONLY_FOLDER))
    assert len(stored) == n_jobs and not [f for f in os.listdir(b["cache_dir"]) if f.endswith(".pkl")]
    rebuilt = artefacts.run_study(str(spec), n_jobs=2, refit=False, **b)  # `report`: no job runs
    assert rebuilt.exit_status == 0
    for name in ("small_summary.csv", "small_ci_paper.csv", "small_ci_lodo.csv"):
        assert (tmp_path / "b" / "t" / name).read_bytes() == (tmp_path / "a" / "t" / name).read_bytes()
    ta = pd.read_csv(tmp_path / "a" / "t" / "small_stages.csv")
    tb = pd.read_csv(tmp_path / "b" / "t" / "small_stages.csv")
    assert tb["job_seconds"].tolist() == ta["job_seconds"].tolist()  # each job's own time travels
    cached_rows = res.frame.drop(columns="label").sort_values(["spec", "protocol", "seed", "demo"])
    rows = rebuilt.frame.drop(columns="label").sort_values(["spec", "protocol", "seed", "demo"])
    pd.testing.assert_frame_equal(rows.reset_index(drop=True), cached_rows.reset_index(drop=True))
    here = machine.float_platform()
    assert set(rebuilt.frame["platform"]) == {here}  # every row says where it was computed
    prov = json.loads((tmp_path / "b" / "t" / "small.provenance.json").read_text())
    assert prov["platforms"] == {here: len(rebuilt.frame)}
    for job, r in rebuilt.results.items():  # slim: rows without reproductions or model
        assert r.paths == {} and r.artifacts == {} and r.model is None
        assert r.rows == res.results[job].rows and r.fit_time == res.results[job].fit_time
    # running the study there again runs nothing: rows-only results serve a study of row tables
    again = artefacts.run_study(str(spec), n_jobs=2, **b)
    t = pd.read_csv(tmp_path / "b" / "t" / "small_stages.csv")
    assert again.exit_status == 0 and (t["n_run"] == 0).all()
    # importing twice stores nothing new
    assert import_rows(str(archive), Cache(b["cache_dir"])) == (0, n_jobs, 0)


def test_rows_only_results_never_serve_a_study_that_needs_reproductions(tmp_path, exported):
    spec, archive, res = exported
    b = _dirs(tmp_path, "b")
    import_rows(str(archive), Cache(b["cache_dir"]))
    figures = tmp_path / "fig.yaml"  # the same jobs, with an artefact that draws reproductions
    figures.write_text(ROWS.replace("[summary, intervals, stage_times]", "[summary, reproductions]")
                       .replace("name: small", "name: fig"))
    assert not artefacts.reads_rows_only(load_study(str(figures)))
    assert artefacts.reads_rows_only(load_study(str(spec)))
    job = next(iter(res.results))
    assert Cache(b["cache_dir"]).get(job) is None and Cache(b["cache_dir"]).get(job, rows_ok=True) is not None
    missing = artefacts.run_study(str(figures), n_jobs=2, refit=False, **b)  # `report`: not stored
    assert missing.exit_status != 0 and missing.frame.empty
    ran = artefacts.run_study(str(figures), n_jobs=2, **b)  # `study`: every job runs again
    assert ran.exit_status == 0
    assert all(r.paths for j, r in ran.results.items() if j.method == "linear")
    assert all(os.path.exists(Cache(b["cache_dir"]).path(j)) for j in ran.results)


def test_entries_of_other_code_or_harness_failures_are_skipped(tmp_path, exported):
    _, archive, res = exported
    payload = joblib.load(archive)
    entries = payload["entries"]
    (key, kept), (other_key, other) = list(entries.items())[:2]
    entries = {key: kept, "0" * 24: other}  # `other` exported under another code's key
    job = other.job
    entries[job_key(job.__class__(**{**job.as_dict(), "seed": 7}))] = error_result(
        job.__class__(**{**job.as_dict(), "seed": 7}), "timeout", "killed")  # never a result
    payload["entries"] = entries
    tampered = tmp_path / "tampered.xz"
    joblib.dump(payload, tampered, compress=("xz", 6))
    cache = Cache(str(tmp_path / "c2"))
    assert import_rows(str(tampered), cache) == (1, 0, 2)
    assert cache.get(kept.job, rows_ok=True).rows == kept.rows
    assert cache.get(other.job, rows_ok=True) is None


def test_an_archive_of_another_platform_is_refused_unless_asked_for(tmp_path, exported, capsys):
    _, archive, res = exported
    payload = joblib.load(archive)
    assert payload["platform"] == machine.float_platform()
    payload["platform"] = "x86_64 AVX512_SKX openblas-SkylakeX glibc-2.36"
    other = tmp_path / "other.xz"
    joblib.dump(payload, other, compress=("xz", 6))
    cache = tmp_path / "c4"
    capsys.readouterr()
    assert _status(["cache", "import", str(other), "--cache", str(cache)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "AVX512_SKX" in err and "--any-platform" in err
    assert not (cache / ROWS_ONLY_FOLDER).exists()
    assert main(["cache", "import", str(other), "--any-platform", "--cache", str(cache)]) == 0
    assert len(os.listdir(cache / ROWS_ONLY_FOLDER)) == len(res.results)


def test_provenance_counts_rows_per_platform_and_skips_jobs_not_run():
    from dsbench.report.tables import platform_counts
    from dsbench.run.machine import UNRECORDED_PLATFORM

    df = pd.DataFrame({"status": ["ok", "ok", "error", "missing", "ok"],
                       "platform": ["A", "A", "B", None, None]})
    assert platform_counts(df) == {"A": 2, "B": 1, UNRECORDED_PLATFORM: 1}
    assert platform_counts(pd.DataFrame({"status": ["ok"]})) == {UNRECORDED_PLATFORM: 1}


def test_the_platform_names_architecture_simd_level_blas_kernels_and_libc(monkeypatch):
    import platform

    from numpy._core._multiarray_umath import __cpu_features__

    fields = machine.float_platform().split(" ")
    assert len(fields) == 4 and fields[0] == platform.machine()
    assert fields[1] == "baseline" or __cpu_features__[fields[1]]
    assert fields[3].startswith(platform.libc_ver()[0] or "libc")
    # two BLAS libraries with the same kernels (numpy's and scipy's OpenBLAS) are one entry
    libs = [{"user_api": "blas", "internal_api": "openblas", "architecture": "Haswell"},
            {"user_api": "blas", "internal_api": "openblas", "architecture": "Haswell"},
            {"user_api": "openmp", "internal_api": "openmp", "architecture": None}]
    monkeypatch.setattr("threadpoolctl.threadpool_info", lambda: libs)
    assert machine._blas_cores() == "openblas-Haswell"
    libs[1] = {"user_api": "blas", "internal_api": "mkl", "architecture": None}
    assert machine._blas_cores() == "mkl-?+openblas-Haswell"


def test_bad_cache_commands_are_one_line_and_write_nothing(tmp_path, exported, capsys):
    spec, archive, _ = exported
    before = archive.read_bytes()
    not_archive = tmp_path / "notes.txt"
    not_archive.write_text("hello")
    cache = tmp_path / "c3"
    for argv in (["cache", "export", str(spec), "--cache", str(cache)],  # no --out
                 ["cache", "export", str(spec), "--out", str(archive), "--cache", str(cache)],  # exists
                 ["cache", "export", "no-such-study", "--out", str(tmp_path / "x.xz")],
                 ["cache", "import", str(tmp_path / "absent.xz"), "--cache", str(cache)],
                 ["cache", "import", str(not_archive), "--cache", str(cache)],
                 ["cache", "import", str(archive), "--seeds", "1", "--cache", str(cache)],
                 ["cache", "export", str(spec), "--out", str(tmp_path / "y.xz"), "--any-platform"],
                 ["cache", "move", str(archive)]):
        capsys.readouterr()
        assert _status(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, (argv, err)
    assert archive.read_bytes() == before
    assert not (tmp_path / "x.xz").exists()
    assert not (cache / ROWS_ONLY_FOLDER).exists() or not os.listdir(cache / ROWS_ONLY_FOLDER)


def _status(argv) -> int:
    """The exit status of the CLI on ``argv`` (argparse's own errors exit)."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


def test_cache_status_counts_stored_rows_only_and_missing_jobs_and_sums_their_seconds(
        tmp_path, exported, capsys):
    """Per label: full entries in the run's cache, rows-only ones after an import, a deleted
    entry counted missing; the seconds are the stored rows' own job_time and job_cpu sums."""
    from dsbench.run.cache import stored_status

    spec, archive, res = exported
    a, b = Cache(_dirs(tmp_path, "a")["cache_dir"]), Cache(_dirs(tmp_path, "b")["cache_dir"])
    import_rows(str(archive), b)
    study = load_study(str(spec))
    labelled = [(row.label, job) for row, job in study.jobs()]
    per_label = {lab: [j for la, j in labelled if la == lab] for lab, _ in labelled}
    for cache, kind in ((a, "stored"), (b, "rows_only")):
        got = {r["label"]: r for r in stored_status(labelled, cache)}
        assert list(got) == list(per_label)
        for lab, jobs in per_label.items():
            assert got[lab]["jobs"] == got[lab][kind] == len(set(jobs)) and got[lab]["missing"] == 0
            assert got[lab]["statuses"] == {"ok": len(set(jobs))}
            assert got[lab]["job_seconds"] == pytest.approx(
                sum(res.results[j].rows[0]["job_time"] for j in set(jobs)), rel=1e-12)
            assert got[lab]["cpu_seconds"] == pytest.approx(
                sum(res.results[j].rows[0]["job_cpu"] for j in set(jobs)), rel=1e-12)
    gone = labelled[0][1]
    os.remove(a.path(gone))
    assert main(["cache", "status", str(spec), "--cache", a.root]) == 0
    out = capsys.readouterr().out
    n = len({j for _, j in labelled})
    assert f"study small: {n - 1} of {n} jobs stored" in out
    first = next(line for line in out.splitlines() if line.startswith(labelled[0][0] + " "))
    assert first.split()[1:5] == [str(len(set(per_label[labelled[0][0]]))),
                                  str(len(set(per_label[labelled[0][0]])) - 1), "0", "1"]
    assert main(["cache", "status", str(spec), "--out", "x.xz", "--cache", a.root]) == 2
    assert not os.path.exists("x.xz")


def test_a_report_from_the_archive_rebuilds_the_tables_after_the_code_changed(
        tmp_path, exported, capsys, monkeypatch):
    """Under other code every archive key differs: ``cache import`` skips every entry, and
    ``report --archive`` still rebuilds the row tables byte for byte, matching results by job,
    and says how many rows came from other code."""
    from dsbench.run import cache as cache_mod

    spec, archive, res = exported
    n_jobs = len(res.results)
    monkeypatch.chdir(tmp_path)  # the report writes results/<study>.csv here
    real = cache_mod.core_hash
    monkeypatch.setattr(cache_mod, "core_hash", lambda task: "other code than " + real(task))
    assert import_rows(str(archive), Cache(str(tmp_path / "c5"))) == (0, 0, n_jobs)
    capsys.readouterr()
    out = ["--tables", str(tmp_path / "z" / "t"), "--figures", str(tmp_path / "z" / "f")]
    assert main(["report", str(spec), "--archive", str(archive), *out]) == 0
    err = capsys.readouterr().err
    assert f"({n_jobs} finished jobs; {n_jobs} of them computed by other code" in err
    for name in ("small_summary.csv", "small_ci_paper.csv", "small_ci_lodo.csv",
                 "small.provenance.json"):
        assert (tmp_path / "z" / "t" / name).read_bytes() == (tmp_path / "a" / "t" / name).read_bytes()
    # under the code that exported it, no result is of other code
    monkeypatch.setattr(cache_mod, "core_hash", real)
    assert main(["report", str(spec), "--archive", str(archive), *out]) == 0
    assert f"({n_jobs} finished jobs; 0 of them" in capsys.readouterr().err


def test_a_report_from_an_archive_missing_jobs_or_no_archive_fails_in_one_line(
        tmp_path, exported, capsys, monkeypatch):
    spec, archive, res = exported
    monkeypatch.chdir(tmp_path)
    payload = joblib.load(archive)
    payload["entries"] = dict(list(payload["entries"].items())[1:])  # one job short
    short = tmp_path / "short.xz"
    joblib.dump(payload, short, compress=("xz", 6))
    out = ["--tables", str(tmp_path / "s" / "t"), "--figures", str(tmp_path / "s" / "f")]
    capsys.readouterr()
    assert main(["report", str(spec), "--archive", str(short), *out]) != 0
    err = capsys.readouterr().err
    assert "1 of" in err and "the archive holds none" in err
    assert not (tmp_path / "s" / "t").exists()
    # with --partial the job it lacks is a `missing` row
    assert main(["report", str(spec), "--archive", str(short), "--partial", *out]) == 0
    assert (pd.read_csv(tmp_path / "results" / "small.csv")["status"] == "missing").sum() >= 1
    not_archive = tmp_path / "notes.txt"
    not_archive.write_text("hello")
    figures = tmp_path / "fig.yaml"  # the same jobs, with an artefact that draws reproductions
    figures.write_text(ROWS.replace("[summary, intervals, stage_times]", "[summary, reproductions]")
                       .replace("name: small", "name: fig"))
    for argv in (["report", str(spec), "--archive", str(tmp_path / "absent.xz")],
                 ["report", str(figures), "--archive", str(archive)],
                 ["report", str(spec), "--archive", str(not_archive)],
                 ["report", "--html", "--archive", str(archive)]):
        capsys.readouterr()
        assert _status(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, (argv, err)


def test_a_report_from_two_archives_of_different_jobs_equals_one_from_both(
        tmp_path, exported, capsys, monkeypatch):
    """``--archive`` repeated: the tables built from two archives that split a study's jobs are
    those built from one archive of them all, byte for byte; a job in both archives is refused
    in one line."""
    spec, archive, res = exported
    monkeypatch.chdir(tmp_path)
    payload = joblib.load(archive)
    items = sorted(payload["entries"].items())
    halves = [tmp_path / "first.xz", tmp_path / "second.xz"]
    for path, part in zip(halves, (items[::2], items[1::2])):
        joblib.dump({**payload, "entries": dict(part)}, path, compress=("xz", 6))
    whole = ["--tables", str(tmp_path / "w" / "t"), "--figures", str(tmp_path / "w" / "f")]
    assert main(["report", str(spec), "--archive", str(archive), *whole]) == 0
    out = ["--tables", str(tmp_path / "h" / "t"), "--figures", str(tmp_path / "h" / "f")]
    assert main(["report", str(spec), "--archive", str(halves[0]), "--archive", str(halves[1]),
                 *out]) == 0
    written = sorted(os.listdir(tmp_path / "w" / "t"))
    assert "small_stages.csv" in written and sorted(os.listdir(tmp_path / "h" / "t")) == written
    for name in written:
        assert (tmp_path / "h" / "t" / name).read_bytes() == (tmp_path / "w" / "t" / name).read_bytes()
    for name in ("small_summary.csv", "small_ci_paper.csv", "small_ci_lodo.csv"):  # = the cache's
        assert (tmp_path / "h" / "t" / name).read_bytes() == (tmp_path / "a" / "t" / name).read_bytes()
    # one archive alone lacks half the jobs
    assert _status(["report", str(spec), "--archive", str(halves[0]), *out]) == 1
    capsys.readouterr()
    assert _status(["report", str(spec), "--archive", str(halves[0]), "--archive", str(archive),
                    *out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is in both" in err and "Traceback" not in err
