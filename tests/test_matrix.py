"""The full-matrix study: the ranking's score jobs plus one full-size audit per learner and case,
run stage by stage and timed; the LPT schedule that simulates more workers."""

import itertools

import numpy as np
import pandas as pd
import pytest

from dsbench.data.catalogue import n_demos
from dsbench.report import artefacts
from dsbench.report.schedule import list_makespan, lower_bound, lpt_makespan
from dsbench.run.cache import Cache
from dsbench.study.studies import StudyError, load_study, stage_of, takes_a_seed


def test_the_matrix_scores_the_ranking_jobs_and_audits_seed_0_in_sample_at_full_size():
    matrix, ranking = load_study("matrix"), load_study("ranking")
    jobs = [j for _, j in matrix.jobs()]
    scores = [j for j in jobs if j.task == "score"]
    audits = [j for j in jobs if j.task == "audit"]
    assert scores == [j for _, j in ranking.jobs()]  # same jobs, so the same cache entries
    assert [Cache("c").path(j) for j in scores[:3]] == [Cache("c").path(j) for _, j in ranking.jobs()[:3]]
    # full size (the defaults: 7 x 7 grid + 30 draws per box, horizon 20), without the demo
    # reproduction row that repeats the seed-0 score job
    assert {(j.protocol, j.seed, j.task_params) for j in audits} == {
        ("paper", 0, (("demo_reproduction", False),))}
    assert len(audits) == len(matrix.rows) * len(matrix.cases) == 14 * 35
    # in-sample 5 seeds, but 1 for the 3 learners whose fit takes no seed (studies.takes_a_seed)
    assert len(jobs) == sum((5 if takes_a_seed(r.method, {}) else 1) + n_demos(c) + 1
                            for r in matrix.rows for c in matrix.cases)
    stages = pd.Series([stage_of(j) for j in jobs]).value_counts().to_dict()
    assert stages == {"score in-sample": (11 * 5 + 3) * 35, "score held-out": 14 * 236,
                      "audit": 14 * 35}
    assert matrix.by_stage and not ranking.by_stage


def test_the_audit_stage_study_is_the_matrix_audit_stage_job_for_job():
    matrix, stage = load_study("matrix"), load_study("matrix_audit")
    audits = [j for _, j in matrix.jobs() if j.task == "audit"]
    jobs = [j for _, j in stage.jobs()]
    assert len(jobs) == len(set(jobs)) == len(audits) == 14 * 35 and set(jobs) == set(audits)
    assert {Cache("c").path(j) for _, j in stage.jobs()} == {Cache("c").path(j) for j in audits}


@pytest.mark.parametrize("bad", ["audit_on: paper", "audit_on: {protocol: nope}",
                                 "audit_on: {seeds: [-1]}", "audit_on: {seed: 0}", "by_stage: 1"])
def test_bad_audit_on_or_by_stage_is_one_line(tmp_path, bad):
    spec = tmp_path / "s.yaml"
    spec.write_text(f"cases: [TinySpiral2D]\nrows: [{{method: linear}}]\n{bad}\n")
    with pytest.raises(StudyError) as e:
        load_study(str(spec))
    assert "\n" not in str(e.value)


SMALL = ("name: small\nprotocols: [paper, lodo]\nseeds: [0, 1]\nfold_seeds: first\n"
         "cases: [TinySpiral2D]\ntasks: [score, audit]\n"
         "audit_on: {protocol: paper, seeds: [0]}\nby_stage: true\n"
         "task_params: {n_grid: 3, n_random: 2, horizon: 2.0, n_ivp: 1, n_energy_sample: 100}\n"
         "artefacts: [stage_times]\n"
         "rows:\n  - {method: linear}\n  - {method: test-memorise}\n")


def test_a_reduced_matrix_runs_by_stage_reuses_the_fits_and_resumes_from_the_cache(tmp_path, memorise):
    spec = tmp_path / "small.yaml"
    spec.write_text(SMALL)
    kw = dict(n_jobs=2, cache_dir=str(tmp_path / "c"), tables=str(tmp_path / "t"),
              figures=str(tmp_path / "f"), results_dir=str(tmp_path / "r"))
    res = artefacts.run_study(str(spec), **kw)
    assert res.exit_status == 0
    n_score = 2 * (1 + 4)  # 2 seed-free learners x (1 of the 2 seeds + 4 folds): takes_a_seed
    assert len(res.results) == n_score + 2
    audit_rows = res.frame[res.frame["task"] == "audit"]
    assert set(audit_rows["fit_source"]) == {"score job (cached fit)"}  # fitted once, in stage 1
    t = pd.read_csv(tmp_path / "t" / "small_stages.csv")
    total = t[t["label"] == "all"].set_index("stage")
    assert list(total.index) == ["score in-sample", "score held-out", "audit"]
    assert total["n_jobs"].tolist() == [2 * 1, 2 * 4, 2]
    assert (total["n_run"] == total["n_jobs"]).all() and (total["wall_seconds"] > 0).all()
    per_learner = t[t["label"] != "all"]
    for stage, g in per_learner.groupby("stage"):  # the learners' sums are the stage's
        assert g["job_seconds"].sum() == pytest.approx(total.loc[stage, "job_seconds"], abs=0.05)
        assert g["cpu_seconds"].sum() == pytest.approx(total.loc[stage, "cpu_seconds"], abs=0.05)
    cpu = res.frame.groupby(["task", "spec", "case", "protocol", "seed"])["job_cpu"].first()
    assert (cpu > 0).all() and total["cpu_seconds"].sum() == pytest.approx(cpu.sum(), abs=0.05)
    stage_of_row = np.where(res.frame["task"] == "audit", "audit",
                            np.where(res.frame["protocol"] == "paper", "score in-sample", "score held-out"))
    job_cpu = res.frame.assign(stage=stage_of_row).groupby(
        ["stage", "task", "spec", "case", "protocol", "seed"])["job_cpu"].first()
    for stage, row in total.iterrows():  # fewer jobs than workers: the longest job; one worker: the sum
        assert row["cpu_lpt_1"] == pytest.approx(row["cpu_seconds"], abs=0.05)
        assert row["cpu_lpt_32"] == pytest.approx(job_cpu[stage].max(), abs=0.05)
        assert row["cpu_lpt_2"] == pytest.approx(lpt_makespan(job_cpu[stage], 2), abs=0.05)
    audit_time = audit_rows.groupby(["spec", "case"])["audit_time"].first().sum()
    assert total.loc["audit", "audit_seconds"] == pytest.approx(audit_time, abs=0.05)
    again = artefacts.run_study(str(spec), **kw)
    t2 = pd.read_csv(tmp_path / "t" / "small_stages.csv")
    assert again.exit_status == 0 and (t2["n_run"] == 0).all() and t2["wall_seconds"].isna().all()
    assert t2["job_seconds"].tolist() == pytest.approx(t["job_seconds"].tolist(), abs=0.05)
    spec_rank = tmp_path / "rank.yaml"  # the same score jobs as another study: all cached
    spec_rank.write_text(SMALL.replace("tasks: [score, audit]\n", "").replace("by_stage: true\n", "")
                         .replace("name: small", "name: rank").replace("[stage_times]", "[summary]"))
    rank = artefacts.run_study(str(spec_rank), **kw)
    assert rank.exit_status == 0 and len(rank.results) == n_score


def _optimum(d, n):
    return min(max(sum(t for t, w in zip(d, a) if w == k) for k in range(n))
               for a in itertools.product(range(n), repeat=len(d)))


def test_lpt_hand_worked_and_within_grahams_bound_of_the_brute_force_optimum():
    assert lpt_makespan([3, 3, 2, 2, 2], 2) == 7.0  # LPT: 3+2+2 | 3+2; the optimum is 3+3 | 2+2+2
    assert _optimum([3, 3, 2, 2, 2], 2) == 6
    assert lpt_makespan([5.0], 32) == 5.0 and lpt_makespan([], 2) == 0.0
    rng = np.random.default_rng(0)
    for _ in range(30):
        n = int(rng.integers(1, 4))
        d = rng.uniform(0, 10, size=int(rng.integers(1, 8))).tolist()
        opt, lpt = _optimum(d, n), lpt_makespan(d, n)
        assert lower_bound(d, n) <= opt + 1e-12 <= lpt + 2e-12
        assert lpt <= (4 / 3 - 1 / (3 * n)) * opt + 1e-9
    with pytest.raises(ValueError):
        lpt_makespan([1.0], 0)


def test_list_scheduling_keeps_the_given_order():
    # in order: 2 | 2, then 3 and 3 go one to each worker (5 | 5); LPT: 3+2 | 3+2 as well
    assert list_makespan([2, 2, 3, 3], 2) == 5.0
    # in order: 1 | 1, then 4 to the first free worker (5); longest first: 4 | 1+1 (4)
    assert list_makespan([1, 1, 4], 2) == 5.0 and lpt_makespan([1, 1, 4], 2) == 4.0
    rng = np.random.default_rng(1)
    for _ in range(20):  # never below the bound, never above Graham's for any order
        n, d = int(rng.integers(1, 5)), rng.uniform(0, 10, size=int(rng.integers(1, 9))).tolist()
        assert list_makespan(d, n) >= lower_bound(d, n) - 1e-12
        assert list_makespan(d, n) <= sum(d) / n + (1 - 1 / n) * max(d) + 1e-9
    with pytest.raises(ValueError):
        list_makespan([1.0, float("nan")], 2)


def test_the_committed_matrix_tables_rebuild_from_the_committed_archives(tmp_path, monkeypatch):
    """Every committed ``tables/matrix_*`` file is what ``report matrix`` builds from the two
    committed rows-only archives (the ranking's score jobs and the audit stage), byte for byte,
    and the matrix's score tables are the ranking's: a change to the report that moves a
    committed number fails here until the tables are regenerated."""
    from pathlib import Path

    from dsbench.cli import main

    root = Path(__file__).resolve().parents[1]
    committed = sorted((root / "tables").glob("matrix_*.csv")) + [root / "tables" / "matrix.provenance.json"]
    assert len(committed) == 15  # 14 tables and the provenance
    monkeypatch.chdir(tmp_path)  # results/matrix.csv goes here
    out = ["--tables", str(tmp_path / "t"), "--figures", str(tmp_path / "f")]
    archives = ["--archive", str(root / "results" / "ranking.rows.xz"),
                "--archive", str(root / "results" / "matrix_audit.rows.xz")]
    assert main(["report", "matrix", *archives, *out]) == 1  # 25 rows are the methods' own failures
    for path in committed + [root / "tables" / "matrix_offdemo.provenance.json"]:
        assert (tmp_path / "t" / path.name).read_bytes() == path.read_bytes(), path.name
    score_tables = [p.name[len("matrix"):] for p in committed
                    if not p.name.startswith(("matrix_offdemo", "matrix_stages"))]
    assert len(score_tables) == 12  # 8 rank tests, the overview, 2 interval tables, the provenance
    for name in score_tables:
        assert (root / "tables" / f"matrix{name}").read_bytes() == (
            root / "tables" / f"ranking{name}").read_bytes(), name
    rows = pd.read_csv(tmp_path / "results" / "matrix.csv", low_memory=False)
    assert (rows["task"] == "audit").sum() and set(rows.loc[rows["task"] == "audit", "status"]) == {"ok"}
