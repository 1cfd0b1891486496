"""Held-out protocols: leave-one-demo-out folds fit on every demo but one and score that one only;
the ``lodo`` family expands to every fold of each case with a seed per fold."""

import json

import numpy as np
import pandas as pd
import pytest

from dsbench import get_protocol, load_case
from dsbench.data.catalogue import n_demos
from dsbench.data.protocol import PROTOCOLS, expand_protocol, fold_seed, protocol_seeds
from dsbench.scoring.jobs import Job, error_result, run_job
from dsbench.study.studies import StudyError, load_study, study_names


# --- the protocol objects --------------------------------------------------------------------------
def test_lodo_fits_every_demo_but_k_and_scores_k_only():
    for case, n in (("Snake", 7), ("TinySpiral2D", 4)):
        assert n_demos(case) == n
        for k in range(1, n + 1):
            fit = load_case(case, f"lodo-{k}")
            scored = load_case(case, f"lodo-{k}", split="score")
            assert fit.indices == [i for i in range(n) if i != k - 1]
            assert scored.indices == [k - 1]
            assert get_protocol(f"lodo-{k}").fold == k
    p, paper = get_protocol("lodo-2"), PROTOCOLS["paper"]
    assert (p.energy_samples, p.ds_samples) == (paper.energy_samples, paper.ds_samples)
    # the strides of 'paper' on the six fitted demos of a LASA shape: 50 energy points each
    assert load_case("Snake", "lodo-2").energy_data()[0].shape == (6 * len(range(1, 999, 20)), 2)


def test_protocols_that_hold_nothing_out_score_what_they_fit():
    for name in [*PROTOCOLS, "demo-3"]:
        fit, scored = load_case("Snake", name), load_case("Snake", name, split="score")
        assert fit.indices == scored.indices and not get_protocol(name).holds_out
    assert load_case("Snake", "paper").indices == [1, 2, 3, 4, 5, 6]  # unchanged default


def test_folds_beyond_the_case_and_bad_names_are_refused():
    with pytest.raises(ValueError, match="holds out demo 5 but the case has only 4"):
        load_case("TinySpiral2D", "lodo-5")
    with pytest.raises(ValueError, match="lodo-K"):
        get_protocol("lodo-0")
    with pytest.raises(ValueError, match="protocol family"):
        get_protocol("lodo")
    with pytest.raises(ValueError, match="split must be one of fit, score"):
        load_case("Snake", "lodo-1", split="test")


def test_family_expansion_and_fold_seeds():
    assert expand_protocol("lodo", 4) == ["lodo-1", "lodo-2", "lodo-3", "lodo-4"]
    assert expand_protocol("paper", 7) == ["paper"]
    assert [fold_seed(10, f"lodo-{k}") for k in (1, 2, 7)] == [10, 11, 16]
    assert fold_seed(10, "paper") == fold_seed(10, "demo-3") == 10
    assert protocol_seeds("lodo", 3, [0, 5]) == [("lodo-1", 0), ("lodo-1", 5), ("lodo-2", 1),
                                                 ("lodo-2", 6), ("lodo-3", 2), ("lodo-3", 7)]
    assert protocol_seeds("lodo-2", 3, [0, 5]) == [("lodo-2", 0), ("lodo-2", 5)]  # named: as given
    assert protocol_seeds("paper", None, [3]) == [("paper", 3)]  # no count needed
    with pytest.raises(ValueError, match="needs the case.s demo count"):
        protocol_seeds("lodo", None, [0])
    with pytest.raises(ValueError, match="holds out demo 9"):
        protocol_seeds("lodo-9", 7, [0])


# --- a fold never scores a demo it was fitted on --------------------------------------------------
@pytest.mark.parametrize("case", ["TinySpiral2D", "Snake"])
def test_memoriser_scores_zero_on_fitted_demos_and_above_zero_held_out(memorise, case):
    # in-sample, the memoriser retraces every fitted demo: SEA and DTWD at rounding level
    full = run_job(Job.make(memorise, case, "all-demos"), fields=False)
    assert full.status == "ok" and len(full.rows) == n_demos(case)
    scale = max(float(np.max(np.abs(tr.pos))) for tr in load_case(case, "all-demos"))
    assert max(r["sea"] for r in full.rows) < 1e-9 * scale**2
    assert max(r["dtwd"] for r in full.rows) < 1e-9 * scale
    # held out, it must follow other demos: clearly above zero on every fold
    for k in range(1, n_demos(case) + 1):
        res = run_job(Job.make(memorise, case, f"lodo-{k}"), fields=False, keep_model=True)
        (row,) = res.rows
        assert row["demo"] == k - 1 and row["held_out"] is True and row["fold"] == k
        assert k - 1 not in json.loads(row["fit_demos"])
        assert row["sea"] > 1e-3 * scale**2 and row["dtwd"] > 1e-3 * scale
        # the fitted model never saw the held-out demo's first point
        start = load_case(case, "all-demos")[k - 1].pos[0]
        assert np.min(np.linalg.norm(res.model.fitted_starts_ - start, axis=1)) > 0


def test_rows_name_the_fold_and_the_fitted_demos(memorise):
    res = run_job(Job.make(memorise, "TinyStraight2D", "lodo-3", seed=7), fields=False)
    (row,) = res.rows
    assert (row["protocol"], row["seed"], row["fold"], row["demo"]) == ("lodo-3", 7, 3, 2)
    assert json.loads(row["fit_demos"]) == [0, 1, 3] and row["held_out"] is True
    paper = run_job(Job.make(memorise, "TinyStraight2D", "paper"), fields=False)
    assert all(r["fold"] is None and r["held_out"] is False for r in paper.rows)
    assert all(json.loads(r["fit_demos"]) == [1, 2, 3] for r in paper.rows)
    # rows of a job the harness could not finish name the scored demo, not the fitted ones
    unfinished = error_result(Job.make("linear", "Snake", "lodo-4"), "timeout", "time limit")
    assert [r["demo"] for r in unfinished.rows] == [3]


def test_a_failing_fit_under_a_fold_gives_one_error_row_for_the_held_out_demo():
    res = run_job(Job.make("linear", "TinySpiral2D", "lodo-2", params={"margin": "x"}), fields=False)
    assert res.status == "error" and [r["demo"] for r in res.rows] == [1]


# --- studies ------------------------------------------------------------------------------------
def _study(tmp_path, body: str):
    # seds takes a seed (random_state): every study seed gives it jobs (studies.takes_a_seed)
    spec = tmp_path / "s.yaml"
    spec.write_text("name: s\ncases: [Snake, TinySpiral2D, Joint7D]\nseeds: [0, 1]\n"
                    "rows:\n  - {label: L, method: seds}\n  - {label: Q, method: seds}\n" + body)
    return load_study(str(spec))


def test_study_family_expands_to_every_fold_of_each_case(tmp_path):
    folds = {"Snake": 7, "TinySpiral2D": 4, "Joint7D": 7}
    every = _study(tmp_path, "protocols: [paper, lodo]\n").jobs()
    # per row and case: 2 seeds under paper, and each fold under both seeds (shifted by K - 1)
    assert len(every) == 2 * sum(2 + 2 * n for n in folds.values())
    first = _study(tmp_path, "protocols: [paper, lodo]\nfold_seeds: first\n").jobs()
    assert len(first) == 2 * sum(2 + n for n in folds.values())
    lodo = [j for row, j in first if row.label == "L" and j.protocol.startswith("lodo-")]
    for case, n in folds.items():
        got = sorted((j.protocol, j.seed) for j in lodo if j.case == case)
        assert got == sorted((f"lodo-{k}", k - 1) for k in range(1, n + 1))
    paper = {(j.case, j.seed) for _, j in first if j.protocol == "paper"}
    assert paper == {(c, s) for c in folds for s in (0, 1)}


def test_study_refuses_a_fold_a_case_does_not_have_and_bad_fold_seeds(tmp_path):
    with pytest.raises(StudyError, match="case TinySpiral2D: protocol 'lodo-5' holds out demo 5"):
        _study(tmp_path, "protocols: [lodo-5]\n").jobs()
    with pytest.raises(StudyError, match="fold_seeds must be one of all, first"):
        _study(tmp_path, "protocols: [lodo]\nfold_seeds: one\n")
    with pytest.raises(StudyError, match="unknown protocol 'lodo-x'"):
        _study(tmp_path, "protocols: [paper, lodo-x]\n")


def test_every_shipped_study_loads_and_lists_its_jobs():
    for name in study_names():
        study = load_study(name)
        assert study.jobs() or study.skipped(), name
    fig15 = load_study("fig15")  # numbered protocols in a protocols list
    assert {j.protocol for _, j in fig15.jobs()} == {"paper", *(f"demo-{k}" for k in range(2, 8))}


def test_protocol_override_with_a_family(tmp_path):
    study = load_study("table1", protocol="lodo", cases=["Snake"])
    jobs = [j for _, j in study.jobs()]
    assert sorted(j.protocol for j in jobs) == sorted([f"lodo-{k}" for k in range(1, 8)] * len(study.rows))
    assert {j.seed for j in jobs if j.protocol == "lodo-7"} == {6}


def test_run_command_takes_a_fold_and_the_family(tmp_path, capsys):
    from dsbench.cli import main

    out = tmp_path / "r.csv"
    args = ["run", "--methods", "linear", "--cases", "TinyStraight2D", "-j", "1",
            "--cache", str(tmp_path / "c"), "--out", str(out)]
    assert main([*args, "--protocol", "lodo-5"]) == 2
    assert "--protocol lodo-5 on case TinyStraight2D: protocol 'lodo-5' holds out demo 5" in \
        capsys.readouterr().err
    assert main([*args, "--protocol", "lodo"]) == 0
    df = pd.read_csv(out)
    assert list(df["protocol"]) == [f"lodo-{k}" for k in range(1, 5)]
    assert list(df["demo"]) == [0, 1, 2, 3] and list(df["seed"]) == [0, 1, 2, 3]
    assert df["held_out"].all() and list(df["fold"]) == [1, 2, 3, 4]
