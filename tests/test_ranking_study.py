"""The ranking study's artefacts: rankings per metric and setting (in-sample, held out), CD
diagrams, the settings side by side, and bootstrap intervals with the seed spread apart."""


import numpy as np
import pandas as pd
import pytest
from scipy.stats import friedmanchisquare

from dsbench.api import registry
from dsbench.data.catalogue import cases, n_demos
from dsbench.report import artefacts
from dsbench.report.ranking import bootstrap_mean, interval_table, with_settings
from dsbench.scoring.jobs import Job, run_job
from dsbench.scoring.metrics import METRIC_COLUMNS
from dsbench.study.studies import load_study, takes_a_seed

LABELS = ("memo", "good", "fair", "poor")


def _planted(n_cases: int = 6, seeds=(0, 1), n_paper: int = 3, n_folds: int = 4,
             fold_seed_sets=((0,),)) -> pd.DataFrame:
    """Score rows: in-sample ('paper': seeds x demos 1..n_paper) 'memo' is best (0) and the others
    keep the order good < fair < poor; held out ('lodo-K', one demo each) 'memo' is the worst.
    Per-row values differ by demo and seed so nothing ties."""
    rng = np.random.default_rng(1)
    base = {"good": 10.0, "fair": 20.0, "poor": 30.0}
    rows = []
    for c in range(n_cases):
        case = f"case{c}"
        shift = rng.uniform(0, 100)
        for label in LABELS:
            for s in seeds:
                for d in range(1, n_paper + 1):
                    v = 0.0 if label == "memo" else shift + base[label] + d + 0.1 * s
                    rows.append({"label": label, "case": case, "protocol": "paper", "seed": s,
                                 "demo": d, "status": "ok", "sea": v, "dtwd": 2 * v})
            for k in range(1, n_folds + 1):
                for s in fold_seed_sets[0]:
                    v = (shift + 100.0 if label == "memo" else shift + base[label]) + k + 0.5 * s
                    rows.append({"label": label, "case": case, "protocol": f"lodo-{k}",
                                 "seed": s + k - 1, "demo": k - 1, "status": "ok", "sea": v,
                                 "dtwd": 2 * v})
    return pd.DataFrame(rows)


def _outputs(frame: pd.DataFrame, tmp_path) -> artefacts.StudyOutputs:
    study = load_study("ranking")
    (tmp_path / "t").mkdir(exist_ok=True)
    (tmp_path / "f").mkdir(exist_ok=True)
    return artefacts.StudyOutputs(study=study, name="ranking", frame=frame, scores=frame,
                                  audits=frame.iloc[:0], summary=pd.DataFrame(), by_label={},
                                  tables=str(tmp_path / "t"), figures=str(tmp_path / "f"))


def test_settings_are_the_protocol_or_the_fold_family():
    s = with_settings(pd.DataFrame({"protocol": ["paper", "lodo-1", "lodo-7", "demo-3"]}))
    assert list(s["setting"]) == ["paper", "lodo", "lodo", "demo-3"]


def test_rank_tests_rank_each_setting_on_its_own_rows(tmp_path):
    frame = _planted()
    o = _outputs(frame, tmp_path)
    written = artefacts.ARTEFACT_BUILDERS["rank_tests"](o)
    t = tmp_path / "t"
    for metric in ("sea", "dtwd"):
        for setting in ("paper", "lodo"):
            assert str(t / f"ranking_{metric}_{setting}.csv") in written
            png = tmp_path / "f" / f"ranking_{metric}_{setting}.png"
            assert png.stat().st_size > 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    paper = pd.read_csv(t / "ranking_sea_paper.csv")
    lodo = pd.read_csv(t / "ranking_sea_lodo.csv")
    # the planted orders: memo first in-sample, last held out; the rest in the same order
    assert list(paper["method"]) == ["memo", "good", "fair", "poor"]
    assert list(lodo["method"]) == ["good", "fair", "poor", "memo"]
    assert list(paper["mean_rank"]) == [1.0, 2.0, 3.0, 4.0] and list(lodo["mean_rank"]) == [1, 2, 3, 4]
    # Friedman p by hand: scipy on the per-case means of each setting's rows
    for table, rows in ((paper, frame[frame.protocol == "paper"]),
                        (lodo, frame[frame.protocol != "paper"])):
        piv = rows.pivot_table(index="case", columns="label", values="sea", aggfunc="mean")
        p = friedmanchisquare(*piv.to_numpy().T).pvalue
        assert table["friedman_p"].iloc[0] == pytest.approx(p, rel=1e-3)
        assert (table["n_cases"] == 6).all() and (table["n_methods"] == 4).all()
    # Nemenyi CD for k = 4, N = 6 (q_0.05 = 2.569): 2.569 sqrt(4 * 5 / 36) = 1.915
    assert paper["cd"].iloc[0] == pytest.approx(2.569 * np.sqrt(20 / 36), abs=2e-3)
    # a gap of 3 > CD separates memo from poor in-sample; a gap of 1 does not separate neighbours
    memo = paper[paper["method"] == "memo"].iloc[0]
    assert "poor" not in memo["not_different_from"] and "good" in memo["not_different_from"]
    over = pd.read_csv(t / "ranking_overview.csv")
    assert len(over) == 2 * 4  # sea and dtwd, four labels each
    m = over[(over.metric == "sea") & (over.method == "memo")].iloc[0]
    assert (m["mean_rank_paper"], m["mean_rank_lodo"]) == (1.0, 4.0)
    assert m["friedman_p_paper"] == pytest.approx(paper["friedman_p"].iloc[0])


def test_the_overview_counts_each_settings_failed_cases(tmp_path):
    frame = _planted()
    # 'good' diverges on one held-out fold of two cases: it fails those cases held out only
    hit = (frame.label == "good") & (frame.protocol == "lodo-2") & frame.case.isin(["case0", "case3"])
    frame.loc[hit, "status"] = "diverged"
    artefacts.ARTEFACT_BUILDERS["rank_tests"](_outputs(frame, tmp_path))
    over = pd.read_csv(tmp_path / "t" / "ranking_overview.csv")
    failed = over[over.metric == "sea"].set_index("method")[["n_failed_paper", "n_failed_lodo"]]
    assert failed.loc["good"].tolist() == [0, 2]
    assert (failed.drop(index="good") == 0).all().all()
    lodo = pd.read_csv(tmp_path / "t" / "ranking_sea_lodo.csv").set_index("method")
    assert lodo.loc["good", "n_failed"] == 2


def test_a_setting_that_cannot_be_ranked_is_skipped_not_fatal(tmp_path, capsys):
    frame = _planted()
    frame = frame[~((frame.protocol != "paper") & frame.label.isin(["fair", "poor"]))]
    written = artefacts.ARTEFACT_BUILDERS["rank_tests"](_outputs(frame, tmp_path))
    assert not any("_lodo" in w for w in written)
    out = capsys.readouterr().out
    assert "no ranking by sea under lodo: the Friedman test needs at least 3 methods" in out


def test_intervals_pool_seeds_and_demos_and_keep_the_seed_spread_apart(tmp_path):
    frame = _planted()
    artefacts.ARTEFACT_BUILDERS["intervals"](_outputs(frame, tmp_path))
    paper = pd.read_csv(tmp_path / "t" / "ranking_ci_paper.csv")
    lodo = pd.read_csv(tmp_path / "t" / "ranking_ci_lodo.csv")
    assert len(paper) == len(lodo) == 4 * 6 * 2  # labels x cases x (sea, dtwd)
    row = paper[(paper.label == "good") & (paper.case == "case0") & (paper.metric == "sea")].iloc[0]
    g = frame[(frame.label == "good") & (frame.case == "case0") & (frame.protocol == "paper")]
    assert row["n"] == 6 and row["mean"] == pytest.approx(g["sea"].mean(), abs=1e-4)
    assert row["ci_low"] < row["mean"] < row["ci_high"]
    # per-seed means differ by 0.1 (seed 1 adds 0.1 to every demo): population std 0.05
    assert row["n_seeds"] == 2 and row["seed_std"] == pytest.approx(0.05, abs=1e-6)
    # held out with one seed per fold: 4 folds pooled, the seed spread is not separable (NaN)
    h = lodo[(lodo.label == "good") & (lodo.case == "case0") & (lodo.metric == "sea")].iloc[0]
    assert h["n"] == 4 and h["n_seeds"] == 1 and np.isnan(h["seed_std"])


def test_held_out_seed_spread_is_taken_within_each_fold():
    frame = _planted(fold_seed_sets=((0, 2),))  # every fold under two seeds, 0.5 * 2 apart
    rows = frame[frame.protocol.str.startswith("lodo-")]
    t = interval_table(rows, "sea")
    r = t[(t.label == "fair") & (t.case == "case1")].iloc[0]
    assert r["n"] == 8 and r["n_seeds"] == 2 and r["seed_std"] == pytest.approx(0.5, abs=1e-9)


def test_bootstrap_of_values_equal_but_for_rounding_falls_back_to_percentile():
    # six SEAs of one learner on TinySpiral2D (two seeds x three rotated demos), as measured: the
    # jackknife values are equal to rounding and BCa's acceleration is 0/0 (scipy gives NaN)
    a, b = float.fromhex("0x1.2a8f1ebe05584p-4"), float.fromhex("0x1.2a8f1ebe0558ap-4")
    x = np.array([a, b, b, a, b, b])
    from scipy.stats import bootstrap

    with pytest.warns(Warning):
        bca = bootstrap((x,), np.mean, method="BCa", rng=np.random.default_rng(0)).confidence_interval
    assert np.isnan(bca.low)
    mean, lo, hi = bootstrap_mean(x)
    assert np.isfinite([lo, hi]).all() and lo <= mean <= hi and hi - lo < 1e-15


def test_the_ranking_study_covers_every_learner_case_seed_and_fold():
    study = load_study("ranking")
    learners = [m.name for m in registry.methods("learner") if m.available and not m.name.startswith("test-")]
    assert sorted(r.method for r in study.rows) == sorted(learners)
    assert study.cases == cases("lasa") + cases("synthetic") and len(study.cases) == 35
    assert study.seeds == [0, 1, 2, 3, 4]
    jobs = [j for _, j in study.jobs()]
    seed_free = {"linear", "plyds", "fdm-ds"} & set(learners)  # no random_state: one seed in-sample
    assert len(seed_free) == 3
    assert len(jobs) == sum((1 if m in seed_free else 5) + n_demos(c)
                            for m in learners for c in study.cases)
    folds = {(f"lodo-{k}", k - 1) for k in range(1, 8)}
    snake = {(j.protocol, j.seed) for j in jobs if j.case == "Snake" and j.method == "seds"}
    assert snake == {("paper", s) for s in range(5)} | folds
    snake = {(j.protocol, j.seed) for j in jobs if j.case == "Snake" and j.method == "linear"}
    assert snake == {("paper", 0)} | folds


@pytest.mark.parametrize("method", ["linear", "plyds", "fdm-ds"])
def test_a_learner_without_random_state_gives_the_same_rows_under_every_seed(method):
    # the premise of scoring a seed-free fit under one seed only (studies.takes_a_seed)
    assert not takes_a_seed(method, {})
    a, b = (run_job(Job.make(method, "TinySpiral2D", seed=s), fields=False) for s in (0, 3))
    assert a.status == b.status == "ok"
    cols = ["demo", *METRIC_COLUMNS]
    assert [{c: r[c] for c in cols if c in r} for r in a.rows] == \
           [{c: r[c] for c in cols if c in r} for r in b.rows]


def test_a_seeded_or_pinned_learner_is_told_apart():
    assert takes_a_seed("seds", {}) and takes_a_seed("neum-ds", {})
    assert not takes_a_seed("seds", {"random_state": 7})  # pinned: every seed fits the same
    # a spec the job will refuse keeps every seed, so each seed's job reports the error itself
    assert takes_a_seed("linear", {"no_such_parameter": 1})


def test_a_plugin_that_is_not_deterministic_keeps_every_seed(monkeypatch):
    cls = type(registry.get_method("linear"))
    monkeypatch.setattr(cls, "deterministic", False)  # a fit that varies even at a fixed seed
    assert takes_a_seed("linear", {}) and takes_a_seed("seds", {})


def test_reduced_study_end_to_end_the_memoriser_drops_from_first_to_last(tmp_path, memorise, run_spec):
    res = run_spec("name: small\nprotocols: [paper, lodo]\nseeds: [0, 1]\nfold_seeds: first\n"
                   "cases: [TinySpiral2D, TinyLinear3D]\nartefacts: [rank_tests, intervals]\n"
                   "rows:\n  - {label: memo, method: test-memorise}\n  - {label: linear, method: linear}\n"
                   "  - {label: plyds, method: plyds}\n", n_jobs=2)
    # the three fits take no seed: in-sample under seed 0 only (studies.takes_a_seed), every fold
    assert res.exit_status == 0 and len(res.results) == 3 * 2 * (1 + 4)
    t = tmp_path / "t"
    paper, lodo = pd.read_csv(t / "small_sea_paper.csv"), pd.read_csv(t / "small_sea_lodo.csv")
    assert paper["method"].iloc[0] == "memo" and paper["mean_rank"].iloc[0] == 1.0
    assert lodo["method"].iloc[-1] == "memo" and lodo["mean_rank"].iloc[-1] == 3.0
    ci = pd.read_csv(t / "small_ci_lodo.csv")
    assert len(ci) == 3 * 2 * 4 and set(ci["n"]) == {4}  # 4 folds of each tiny case
    assert (tmp_path / "f" / "small_dtwd_lodo.png").exists()
