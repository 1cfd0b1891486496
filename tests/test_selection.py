"""Selection without leakage (docs/selection.md): inner folds, the ``select`` command, its
records in configs, and the re-selection inside a held-out job's fit."""

import importlib
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from dsbench.api import configs, registry
from dsbench.cli import main
from dsbench.data.protocol import get_protocol, inner_protocols
from dsbench.scoring.jobs import Job, run_job
from dsbench.scoring.selection import (
    SELECT_KEY,
    candidate_score,
    choose,
    leaking_records,
    make_job,
)

TESTS = Path(__file__).resolve().parent
CASE = "TinySpiral2D"  # 4 demos: paper fits demos 2..4, so 3 inner folds


@pytest.fixture(scope="module")
def planted():
    """``test-select-planted`` (tests/plugins/select_planted.py) registered here and in forked
    workers; yields its module (``FITS`` lists the demos of every fit)."""
    sys.path.insert(0, str(TESTS))
    mod = importlib.reload(importlib.import_module("plugins.select_planted"))
    yield mod
    registry.unregister("test-select-planted")
    sys.path.remove(str(TESTS))


# ------------------------------------------------------------------ inner folds


def test_inner_folds_fit_the_outer_fit_demos_but_one_and_score_that_one():
    assert inner_protocols("paper", 7) == [f"inner-{k}-of-paper" for k in range(2, 8)]
    p = get_protocol("inner-3-of-paper")
    assert p.select_demos(7) == [1, 3, 4, 5, 6] and p.scored_demos(7) == [2]
    q = get_protocol("inner-3-of-lodo-2")  # demo 2 is lodo-2's held-out demo: on neither side
    assert q.select_demos(7) == [0, 3, 4, 5, 6] and q.scored_demos(7) == [2]
    assert inner_protocols("lodo-2", 7) == [f"inner-{k}-of-lodo-2" for k in (1, 3, 4, 5, 6, 7)]
    for name in inner_protocols("lodo-5", 7):
        pr = get_protocol(name)
        assert 4 not in pr.select_demos(7) + pr.scored_demos(7)


@pytest.mark.parametrize("name", ["inner-1-of-paper", "inner-2-of-lodo-2", "inner-8-of-paper"])
def test_an_inner_fold_outside_its_outer_fit_demos_is_refused(name):
    with pytest.raises(ValueError, match="not among|only"):
        get_protocol(name).select_demos(7)


def test_scores_and_choice():
    ok = [{"status": "ok", "sea": 1.0}, {"status": "ok", "sea": 3.0}]
    assert candidate_score(ok, "inner-lodo-sea") == 2.0
    assert np.isnan(candidate_score(ok + [{"status": "error", "sea": np.nan}], "inner-lodo-sea"))
    assert np.isnan(candidate_score([], "inner-lodo-sea"))
    assert choose([3.0, float("nan"), 1.0, 1.0]) == 2  # lowest finite, first of equal ones
    assert choose([float("nan")] * 2) is None


# ------------------------------------------------------------------ the select command


def _in_sample_sea(value):
    return np.mean([r["sea"] for r in run_job(
        Job.make("test-select-planted", CASE, "paper", 0, {"memorise": value}), fields=False).rows])


def test_select_picks_the_inner_fold_value_where_the_scored_metric_picks_another(planted, tmp_path):
    # the planted property: on the reported (fitted) demos the memorising value wins ...
    assert _in_sample_sea(1) < 1e-6 * _in_sample_sea(0)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("# a comment that stays\nother-ds:\n  default: {a: 1}\n")
    argv = ["select", "test-select-planted", "--param", "memorise=1,0", "--cases", CASE,
            "--cache", str(tmp_path / "cache"), "-j", "1", "--out", str(tmp_path / "rows.csv"),
            "--write", str(cfg)]
    assert main(argv) == 0
    # ... and the inner folds choose the other one
    recs = configs.selection_records("test-select-planted", CASE, str(tmp_path))
    assert len(recs) == 1
    rec = recs[0]
    assert rec["param"] == "memorise" and rec["chosen"] == 0
    assert rec["criterion"] == "inner-lodo-sea" and rec["protocol"] == "paper"
    assert rec["candidates"] == [1, 0] and rec["seeds"] == [0]
    assert rec["scores"][0] > rec["scores"][1]  # memorising scores worse on left-out demos
    assert rec["demos"] == [1, 2, 3]  # paper's fit demos of a 4-demo case: demo 1 never used
    assert rec["command"].startswith("python -m dsbench select test-select-planted")
    assert rec["commit"] and rec["date"]
    text = cfg.read_text()
    assert text.startswith("# a comment that stays\nother-ds:\n  default: {a: 1}\n")
    # the method has no default, so the case gets an entry; the loader reads the file
    assert configs.case_params("test-select-planted", CASE, str(tmp_path)) == {"memorise": 0}
    # a second run with the other criterion adds its run; the case's record is replaced
    assert main(argv[:-2] + ["--criterion", "velocity-rmse", "--write", str(cfg), "--overwrite"]) == 0
    data = yaml.safe_load(cfg.read_text())["test-select-planted"]["_selected"]["memorise"]
    assert [r["criterion"] for r in data["runs"]] == ["velocity-rmse"]  # the unused run is dropped
    assert data["cases"][CASE]["run"] == 0


def test_select_is_cached_and_a_rerun_fits_nothing(planted, tmp_path):
    argv = ["select", "test-select-planted", "--param", "memorise=0,1", "--cases", CASE,
            "--criterion", "velocity-rmse", "--cache", str(tmp_path / "c"), "-j", "1",
            "--out", str(tmp_path / "a.csv")]
    assert main(argv) == 0
    n = len(planted.FITS)
    assert main(argv[:-1] + [str(tmp_path / "b.csv")]) == 0
    assert len(planted.FITS) == n


BAD = [
    (["--param", "energy__l2=1e-3"], "at least 2 distinct"),
    (["--param", "energy__l2"], "NAME=V1,V2"),
    (["--param", "energy__l2=-1,1e-2"], "l2"),
    (["--param", "nope=1,2"], "no hyperparameter nope"),
    (["--param", "energy__l2=1e-3,1e-2", "--criterion", "sea"], "unknown criterion"),
    (["--param", "energy__l2=1e-3,1e-2", "--protocol", "one-shot"], "inner folds need 2"),
    (["--param", "energy__l2=1e-3,1e-2", "--protocol", "lodo"], "protocol family"),
    (["--param", "energy__l2=1e-3,1e-2", "--seeds", "x"], "--seeds"),
    (["--param", "energy__l2=1e-3,1e-2", "--write", "/no/such.yaml"], "not a writable config"),
    (["--param", "energy__l2=1e-3,1e-2", "-j", "0"], "--jobs"),
]


@pytest.mark.parametrize("extra,words", BAD)
def test_bad_input_is_one_line_and_exit_2_with_nothing_run(extra, words, tmp_path, capsys):
    out = tmp_path / "rows.csv"
    argv = ["select", "tau-seds", "--cases", "Snake", "--cache", str(tmp_path / "cache"),
            "--out", str(out)] + extra
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err
    assert not out.exists() and not (tmp_path / "cache").exists()


def test_the_spec_may_not_fix_the_selected_value(capsys, tmp_path):
    assert main(["select", "tau-seds[energy__l2=0.1]", "--param", "energy__l2=1e-3,1e-2",
                 "--cases", "Snake", "--out", str(tmp_path / "r.csv")]) == 2
    assert "must not set it" in capsys.readouterr().err


# ------------------------------------------------------------------ records in configs


def _config_dir_with_record(tmp_path, demos):
    d = tmp_path / "cfg"
    d.mkdir()
    run = {"criterion": "inner-lodo-sea", "protocol": "paper", "candidates": [0, 1], "seeds": [0],
           "command": "python -m dsbench select ...", "commit": "x", "date": "2026-01-01"}
    (d / "m.yaml").write_text("test-select-planted:\n  default: {memorise: 0}\n")
    configs.write_selection(str(d / "m.yaml"), "test-select-planted", "memorise", run,
                            {CASE: {"chosen": 1, "scores": [2.0, 1.0], "demos": demos}})
    return d


def test_a_leaking_value_is_reselected_only_where_a_held_out_demo_took_part(planted, tmp_path):
    d = str(_config_dir_with_record(tmp_path, [1, 2, 3]))
    assert configs.case_params("test-select-planted", CASE, d) == {"memorise": 1}
    assert leaking_records("test-select-planted", CASE, "paper", config_dir=d) == []
    assert leaking_records("test-select-planted", CASE, "lodo-1", config_dir=d) == []  # demo 1 unused
    assert [r["param"] for r in leaking_records("test-select-planted", CASE, "lodo-3",
                                                config_dir=d)] == ["memorise"]
    assert leaking_records("test-select-planted", CASE, "lodo-3", {"memorise": 1}, d) == []  # given
    job = make_job("test-select-planted", CASE, "lodo-3", 2, {"memorise": 1}, config_dir=d)
    assert "memorise" not in job.param_dict
    assert dict(job.task_params)[SELECT_KEY] == (("memorise", (0, 1), "inner-lodo-sea"),)
    kept = make_job("test-select-planted", CASE, "lodo-1", 0, {"memorise": 1}, config_dir=d)
    assert kept.param_dict == {"memorise": 1} and not kept.task_params


@pytest.mark.parametrize("fold", [2, 3, 4])
def test_a_fold_selection_never_fits_or_scores_its_held_out_demo(planted, fold, tmp_path):
    d = str(_config_dir_with_record(tmp_path, [1, 2, 3]))
    job = make_job("test-select-planted", CASE, f"lodo-{fold}", 0, {"memorise": 1}, config_dir=d)
    planted.FITS.clear()
    res = run_job(job, fields=False)
    assert res.status == "ok"
    held = fold - 1
    # 2 candidates x 3 inner folds, then the fold's own fit: none of them saw the held-out demo
    assert len(planted.FITS) == 2 * 3 + 1
    assert all(held not in fit for fit in planted.FITS)
    assert planted.FITS[-1] == [i for i in range(4) if i != held]
    import json

    rec = json.loads(res.rows[0]["selection"])[0]
    assert held not in rec["demos"] and rec["chosen"] == 0  # the inner folds' choice again
    assert res.hyperparameters["memorise"] == 0


def test_write_selection_rewrites_one_block_and_the_shipped_configs_still_load(tmp_path):
    src = Path(configs.CONFIG_DIR)
    d = tmp_path / "configs"
    shutil.copytree(src, d)
    before = {f.name: f.read_text() for f in d.glob("*.yaml")}
    old = {m: configs.case_params(m, "Snake", str(d)) for m in configs.load_configs(str(d))}
    run = {"criterion": "velocity-rmse", "protocol": "paper", "candidates": [1e-3, 0.5],
           "seeds": [0], "command": "c", "commit": "x", "date": "d"}
    configs.write_selection(str(d / "learners.yaml"), "tau-seds", "energy__l2", run,
                            {"Snake": {"chosen": 0.5, "scores": [2.0, 1.0], "demos": [1, 2]}})
    new = {m: configs.case_params(m, "Snake", str(d)) for m in configs.load_configs(str(d))}
    assert new["tau-seds"] == {**old["tau-seds"], "energy__l2": 0.5}
    assert {k: v for k, v in new.items() if k != "tau-seds"} == {
        k: v for k, v in old.items() if k != "tau-seds"}
    for name, text in before.items():
        if name != "learners.yaml":
            assert (d / name).read_text() == text
    after = (d / "learners.yaml").read_text()
    seds_block = before["learners.yaml"].split("\ncdsp:")[0]
    assert after.startswith(seds_block)  # blocks before tau-seds are untouched


def test_every_shipped_selection_record_describes_the_configured_value():
    for method, entry in configs.load_configs().items():
        for param, sel in (entry.get(configs.SELECTED_KEY) or {}).items():
            assert sel["runs"], method
            for case in sel["cases"]:
                rec = next(r for r in configs.selection_records(method, case) if r["param"] == param)
                assert configs.case_params(method, case)[param] == rec["chosen"], (method, case)
                assert rec["chosen"] in rec["candidates"]
                assert rec["command"].startswith(f"python -m dsbench select {method}")
                assert len(rec["scores"]) == len(rec["candidates"])
                k = rec["candidates"].index(rec["chosen"])
                assert rec["scores"][k] == min(s for s in rec["scores"] if s is not None)


def test_the_selection_table_is_current():
    from dsbench.report.selection import selection_table

    path = Path(__file__).resolve().parents[1] / "tables" / "selection.csv"
    import pandas as pd

    shipped = pd.read_csv(path, dtype=str, keep_default_na=False)
    now = selection_table().astype(str)
    assert shipped.to_dict("records") == now.to_dict("records"), "rerun python -m dsbench.report.selection"
