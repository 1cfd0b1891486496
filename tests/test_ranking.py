"""Rank statistics: hand-worked ranks and Friedman statistic, planted data, bootstrap intervals."""

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from dsbench.report import ranking
from dsbench.report.ranking import (
    bootstrap_mean,
    bootstrap_table,
    case_scores,
    mean_ranks,
    not_different_sets,
    rank_methods,
    rank_scores,
)


def _long(offsets, n_cases=10, n_seeds=2, n_demos=3, noise=5.0, seed=0):
    """A long results frame: method m on case c scores base_c + offsets[m] + noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for c in range(n_cases):
        base = rng.uniform(50, 150)
        for m, off in offsets.items():
            for s in range(n_seeds):
                for d in range(n_demos):
                    rows.append({"method": m, "case": f"case{c}", "seed": s, "demo": d,
                                 "sea": base + off + rng.normal(0, noise), "status": "ok"})
    return pd.DataFrame(rows)


# --- hand-worked ------------------------------------------------------------------------------
HAND = pd.DataFrame({"A": [1.0, 2.0, 1.0], "B": [2.0, 1.0, 3.0], "C": [3.0, 3.0, 3.0]},
                    index=["c1", "c2", "c3"])


def test_mean_ranks_on_a_3x3_example():
    # ranks per case: (1, 2, 3), (2, 1, 3), (1, 2.5, 2.5) -> means 4/3, 5.5/3, 8.5/3
    np.testing.assert_allclose(mean_ranks(HAND).to_numpy(), [4 / 3, 5.5 / 3, 8.5 / 3])
    # higher is better: every rank becomes k + 1 - rank
    np.testing.assert_allclose(mean_ranks(HAND, lower_is_better=False).to_numpy(),
                               [4 - 4 / 3, 4 - 5.5 / 3, 4 - 8.5 / 3])


def test_friedman_statistic_on_the_3x3_example():
    # rank sums R = 4, 5.5, 8.5; chi2 = 12 / (N k (k+1)) sum R^2 - 3 N (k+1) = 39.5 - 36 = 3.5;
    # one tie of 2 in case c3: divide by 1 - (2^3 - 2) / (N k (k^2 - 1)) = 11/12 -> 42/11
    r = rank_scores(HAND, metric="sea")
    assert r.friedman_statistic == pytest.approx(42 / 11)
    assert r.friedman_pvalue == pytest.approx(np.exp(-42 / 11 / 2))  # chi2 with 2 dof
    assert r.friedman_pvalue == pytest.approx(chi2.sf(42 / 11, 2))
    assert not r.rejects
    assert list(r.table["method"]) == ["A", "B", "C"]
    assert np.isnan(r.cd)  # autorank needs 5 cases
    assert set(r.table["group"]) == {"a"}  # no rejection: one set


def test_critical_difference_matches_demsar_table():
    # Demsar (2006) Table 5(a): q_0.05 = 2.569 for k = 4; CD = q sqrt(k (k+1) / (6 N)), N = 10
    r = rank_methods(_long({"A": 0, "B": 0, "C": 0, "D": 0}), "sea")
    assert r.cd == pytest.approx(2.569 * np.sqrt(4 * 5 / 60), rel=1e-3)
    assert (r.table["n_cases"] == 10).all()


def test_not_different_sets_and_letters_from_a_hand_made_matrix():
    # A-B and B-C not significant, A-C significant: sets {A, B} and {B, C}
    p = pd.DataFrame([[1, 0.3, 0.01], [0.3, 1, 0.2], [0.01, 0.2, 1]], index=list("ABC"),
                     columns=list("ABC"))
    assert set(not_different_sets(p, 0.05)) == {frozenset("AB"), frozenset("BC")}
    letters = ranking._letters(not_different_sets(p, 0.05), pd.Series({"A": 1.0, "B": 2.0, "C": 3.0}))
    assert letters == {"A": "a", "B": "ab", "C": "b"}
    # non-contiguous: A-C not significant but B differs from both
    p2 = pd.DataFrame([[1, 0.01, 0.5], [0.01, 1, 0.01], [0.5, 0.01, 1]], index=list("ABC"),
                      columns=list("ABC"))
    assert set(not_different_sets(p2, 0.05)) == {frozenset("AC"), frozenset("B")}


# --- planted data -----------------------------------------------------------------------------
@pytest.mark.parametrize("posthoc", ["nemenyi", "wilcoxon-holm"])
def test_a_clearly_best_method_is_separated(posthoc):
    df = _long({"best": 0.0, "B": 40.0, "C": 40.0, "D": 40.0})
    r = rank_methods(df, "sea", posthoc=posthoc)
    assert r.rejects and r.friedman_pvalue < 1e-3
    assert r.table["method"].iloc[0] == "best" and r.table["mean_rank"].iloc[0] == 1.0
    for m in ("B", "C", "D"):
        assert r.different("best", m)
        assert not r.different("B", m) or m == "B"
    assert r.table["group"].iloc[0] == "a"
    assert all("a" not in g for g in r.table["group"].iloc[1:])
    assert r.table["not_different_from"].iloc[0] == ""


def test_wilcoxon_holm_p_value_by_hand():
    # "best" wins on all 10 cases against each of the others: exact two-sided signed-rank
    # p = 2 / 2^10; the three smallest of the 6 raw p-values are those, and Holm multiplies the
    # smallest by 6 (then takes running maxima, which keeps 6 p for all three)
    r = rank_methods(_long({"best": 0.0, "B": 40.0, "C": 40.0, "D": 40.0}), "sea",
                     posthoc="wilcoxon-holm")
    for m in ("B", "C", "D"):
        assert r.pvalues.loc["best", m] == pytest.approx(6 * 2 / 2**10)


def test_higher_is_better_reverses_the_order():
    df = _long({"top": 40.0, "B": 0.0, "C": 0.0})
    r = rank_methods(df, "sea", lower_is_better=False)
    assert r.table["method"].iloc[0] == "top" and r.different("top", "B")


def test_identical_methods_are_not_separated():
    df = _long({"A": 0, "B": 0, "C": 0, "D": 0}, seed=1)
    for posthoc in ranking.POSTHOC_TESTS:
        r = rank_methods(df, "sea", posthoc=posthoc)
        assert not r.rejects, r.friedman_pvalue
        assert set(r.table["group"]) == {"a"}
        assert not any(r.different(a, b) for a in "ABCD" for b in "ABCD")


def test_friedman_rejection_rate_under_the_null_is_about_alpha():
    rng = np.random.default_rng(2)
    p = []
    for _ in range(200):
        scores = pd.DataFrame(rng.normal(size=(10, 4)) + rng.uniform(0, 100, (10, 1)), columns=list("ABCD"))
        p.append(ranking._friedman(scores)[1])
    assert np.mean(np.array(p) < 0.05) < 0.10


def test_exactly_equal_scores_give_p_one():
    scores = pd.DataFrame(np.tile(np.arange(6.0)[:, None], (1, 3)), columns=list("ABC"))
    r = rank_scores(scores)
    assert r.friedman_pvalue == 1.0 and (r.table["mean_rank"] == 2.0).all()
    assert (rank_scores(scores, posthoc="wilcoxon-holm").pvalues.to_numpy() == 1.0).all()


def test_nemenyi_p_values_agree_with_the_autorank_critical_difference():
    """Two libraries, one test: scikit-posthocs' p < alpha iff autorank's |rank gap| > CD."""
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(20):
        scores = pd.DataFrame(rng.normal(size=(12, 5)) + np.arange(5) * 0.6, columns=list("ABCDE"))
        r = rank_scores(scores)
        mr = r.table.set_index("method")["mean_rank"]
        for a in mr.index:
            for b in mr.index:
                gap = abs(mr[a] - mr[b])
                if a < b and abs(gap - r.cd) > 1e-6:
                    assert (r.pvalues.loc[a, b] < 0.05) == (gap > r.cd)
                    checked += 1
    assert checked > 100


def test_case_scores_average_rows_and_keep_complete_blocks():
    df = _long({"A": 0, "B": 10, "C": 20}, n_cases=6)
    manual = df[df.case == "case2"].groupby("method")["sea"].mean()
    cs = case_scores(df, "sea")
    np.testing.assert_allclose(cs.loc["case2"].to_numpy(), manual.to_numpy())
    # a method-case with no rows drops the case; one non-ok row fails the method there: it is
    # not scored from its other rows
    df2 = df[~((df.method == "B") & (df.case == "case0"))].copy()
    df2.loc[(df2.method == "C") & (df2.case == "case1") & (df2.demo == 0), "status"] = "diverged"
    cs2 = case_scores(df2, "sea")
    assert "case0" not in cs2.index and cs2.attrs["dropped_cases"] == ["case0"]
    assert np.isnan(cs2.loc["case1", "C"]) and cs2.attrs["failed"] == [("case1", "C")]
    assert cs2.drop(index="case1").notna().all().all()
    with pytest.raises(ValueError, match="no column"):
        case_scores(df, "dtwd")


def test_rank_scores_rejects_too_few_methods_or_cases():
    with pytest.raises(ValueError, match="3 methods"):
        rank_scores(HAND[["A", "B"]])
    with pytest.raises(ValueError, match="2 cases"):
        rank_scores(HAND.iloc[:1])
    with pytest.raises(ValueError, match="posthoc"):
        rank_scores(HAND, posthoc="tukey")


def test_cd_diagram_is_written(tmp_path):
    r = rank_methods(_long({"best": 0.0, "B": 40.0, "C": 40.0, "D": 40.0}), "sea")
    fig = ranking.cd_diagram(r, str(tmp_path / "cd.png"))
    assert (tmp_path / "cd.png").stat().st_size > 5000
    assert "CD = " in fig.axes[0].get_title()


# --- bootstrap --------------------------------------------------------------------------------
def test_bootstrap_ci_covers_the_mean_and_shrinks_with_n():
    rng = np.random.default_rng(4)
    widths = []
    for n in (20, 80, 320):
        x = rng.normal(10, 2, n)
        m, lo, hi = bootstrap_mean(x, n_resamples=2000)
        assert m == pytest.approx(np.mean(x)) and lo < m < hi
        widths.append(hi - lo)
    # the width goes like 1/sqrt(n): halves for every 4x
    assert widths[1] < 0.65 * widths[0] and widths[2] < 0.65 * widths[1]
    assert widths[2] == pytest.approx(2 * 1.96 * 2 / np.sqrt(320), rel=0.2)


def test_bootstrap_ci_coverage_of_the_true_mean():
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(150):
        m, lo, hi = bootstrap_mean(rng.exponential(3.0, 40), n_resamples=999, random_state=None)
        hits += lo <= 3.0 <= hi
    assert 0.85 <= hits / 150 <= 0.99


def test_bootstrap_constant_values_and_seed_spread_by_hand():
    assert bootstrap_mean([2.0, 2.0, 2.0]) == (2.0, 2.0, 2.0)
    df = pd.DataFrame({"method": "A", "case": "c", "seed": [0, 0, 1, 1], "sea": [1.0, 3.0, 5.0, 7.0]})
    t = bootstrap_table(df, "sea", n_resamples=999)
    row = t.iloc[0]
    assert row["n"] == 4 and row["mean"] == 4.0 and row["n_seeds"] == 2
    assert row["seed_std"] == pytest.approx(2.0)  # per-seed means 2 and 6
    assert row["ci_low"] < 4.0 < row["ci_high"]


def test_not_different_from_is_every_method_the_posthoc_test_does_not_separate_once():
    # a chain of overlapping groups: each method shares a set with its neighbours on both sides,
    # so a method lies in several maximal sets; its list must name each partner once, and exactly
    # the methods whose pairwise p-value is at least alpha
    rng = np.random.default_rng(0)  # sets {m0..m4}, {m1..m6}, {m1, m4..m7}: m1 and m4 share three
    scores = pd.DataFrame({f"m{i}": 0.2 * i + rng.normal(0, 1, 40) for i in range(8)})
    r = ranking.rank_scores(scores, metric="sea")
    assert r.rejects and max(len([s for s in r.sets if m in s]) for m in scores.columns) >= 2
    for row in r.table.itertuples():
        listed = row.not_different_from.split(", ") if row.not_different_from else []
        assert len(listed) == len(set(listed))
        assert set(listed) == {o for o in scores.columns
                               if o != row.method and r.pvalues.loc[row.method, o] >= r.alpha}


# --- failures ---------------------------------------------------------------------------------
def _with_status(df, method, case, seed, status):
    df = df.copy()
    hit = (df["method"] == method) & (df["case"] == case) & (df["seed"] == seed)
    df.loc[hit, "status"] = status
    df.loc[hit, "sea"] = np.nan
    return df


def test_a_method_that_fails_on_one_seed_of_a_case_ranks_last_there():
    """A is best on every case by far, but one of its two seeds diverged on case3: it is ranked
    last on case3 (not scored from its other seed), so its mean rank is (9 x 1 + 3) / 10 = 1.2;
    ``n_failed`` counts the case and ``mean`` is over the nine cases it did not fail."""
    df = _with_status(_long({"A": -60.0, "B": 0.0, "C": 30.0}), "A", "case3", 1, "diverged")
    scores = case_scores(df, "sea")
    assert scores.attrs["failed"] == [("case3", "A")] and np.isnan(scores.loc["case3", "A"])
    r = rank_methods(df, "sea")
    t = r.table.set_index("method")
    assert r.ranks.loc["case3"].tolist() == [3.0, 1.0, 2.0]  # columns A, B, C
    assert t.loc["A", "mean_rank"] == pytest.approx(1.2) and t.loc["A", "n_failed"] == 1
    assert t.loc["B", "n_failed"] == 0 and t.loc["A", "n_cases"] == 10
    assert t.loc["A", "mean"] == pytest.approx(scores["A"].drop("case3").mean())
    from scipy.stats import friedmanchisquare

    planted = scores.copy()
    planted.loc["case3", "A"] = np.inf
    assert r.friedman_pvalue == pytest.approx(friedmanchisquare(*planted.to_numpy().T).pvalue)


def test_a_failure_ranks_last_when_higher_is_better_too():
    df = _with_status(_long({"A": 60.0, "B": 0.0, "C": -30.0}), "A", "case0", 0, "error")
    r = rank_methods(df, "sea", lower_is_better=False)
    assert r.ranks.loc["case0", "A"] == 3.0 and r.ranks.loc["case1", "A"] == 1.0


def test_a_job_the_harness_did_not_finish_drops_the_case_for_everyone():
    df = _with_status(_long({"A": -60.0, "B": 0.0, "C": 30.0}), "B", "case5", 0, "timeout")
    scores = case_scores(df, "sea")
    assert "case5" not in scores.index and scores.attrs["dropped_cases"] == ["case5"]
    assert scores.attrs["failed"] == [] and rank_methods(df, "sea").table["n_cases"].iloc[0] == 9


def test_the_wilcoxon_test_leaves_out_the_cases_with_a_failure():
    """Its p-values are those of the cases without a failure (the sizes of the differences are
    what the test uses, and a failure has none); the ranks still count the failure."""
    base = _long({"A": -60.0, "B": 0.0, "C": 30.0})
    df = _with_status(base, "C", "case2", 0, "nonfinite")
    r = rank_methods(df, "sea", posthoc="wilcoxon-holm")
    clean = rank_methods(base[base["case"] != "case2"], "sea", posthoc="wilcoxon-holm")
    pd.testing.assert_frame_equal(r.pvalues, clean.pvalues)
    assert r.ranks.loc["case2", "C"] == 3.0 and r.scores.shape[0] == 10
