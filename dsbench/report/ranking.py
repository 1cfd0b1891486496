"""Rank statistics over cases: which methods are better than which, and how sure we are.

The design of Demšar (2006, "Statistical comparisons of classifiers over multiple data sets",
JMLR 7): each case is a block, each method is scored once per case (the mean over its demos and
seeds), methods are ranked within every case (1 = best, ties share the average rank) and the
ranks are averaged over cases. A Friedman test asks whether any method differs from another; a
post-hoc test says which pairs do:

- ``"nemenyi"``: all pairs by the mean ranks (Demšar Sec. 3.2.2), with the critical difference
  CD = q_alpha sqrt(k (k + 1) / (6 N)) between two mean ranks;
- ``"wilcoxon-holm"``: a Wilcoxon signed-rank test on each pair's per-case scores (zero
  differences split between the signs, Demšar Sec. 3.1.3), p-values adjusted by Holm's step-down
  method, as recommended by Benavoli, Corani & Mangili (2016, JMLR 17) instead of mean ranks.

Every statistic comes from a library: Friedman from ``scipy.stats.friedmanchisquare``; the
Nemenyi and Wilcoxon-Holm p-values and the critical-difference diagram from ``scikit-posthocs``;
the critical difference from ``autorank`` (which needs at least 5 cases; with fewer it is NaN).
The sets of methods not significantly different from each other (the diagram's bars and the
table's group letters) are the maximal cliques of the "p >= alpha" graph, enumerated here.

Also :func:`bootstrap_mean`: a bootstrap confidence interval of a metric's mean over the rows
(seeds x demos) of one method on one case (``scipy.stats.bootstrap``), with the seed spread
(the std of the per-seed means) reported beside it, not mixed into it.

A ranking study (docs/ranking.md) ranks per *setting*: the rows of one protocol, or of every
fold of a protocol family (``lodo``: held out), each setting ranked and bootstrapped on its own
(:func:`with_settings`, :func:`ranking_frame`, :func:`side_by_side`, :func:`interval_table`).
"""

from __future__ import annotations

import contextlib
import io
import string
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "POSTHOC_TESTS",
    "Ranking",
    "case_scores",
    "mean_ranks",
    "case_ranks",
    "oriented_scores",
    "failed_cells",
    "rank_scores",
    "rank_methods",
    "cd_diagram",
    "not_different_sets",
    "bootstrap_mean",
    "bootstrap_table",
    "RANKED_METRICS",
    "with_settings",
    "ranking_frame",
    "side_by_side",
    "interval_table",
]

POSTHOC_TESTS = ("nemenyi", "wilcoxon-holm")


# --- per-case scores and ranks ----------------------------------------------------------------
def case_scores(results: pd.DataFrame, metric: str, *, method_col: str = "method",
                case_col: str = "case", ok_only: bool = True) -> pd.DataFrame:
    """Cases x methods: each method's mean ``metric`` on each case over all its rows (demos, seeds).

    With ``ok_only`` (as the tables do), a method that failed on a case (a row whose status is
    its own outcome, not ``ok``: an error, a divergence, a non-finite number; or a non-finite
    value, so rank only by metrics every method defines) is not scored there from its other
    rows: the cell is NaN and listed in ``attrs["failed"]`` (sorted (case, method) pairs), and
    :func:`rank_scores` ranks it last on that case. A row the harness did not finish
    (:data:`dsbench.scoring.jobs.HARNESS_FAILURES`, or ``missing`` in a partial report) leaves
    the case incomplete. Only cases every method finished are kept (a complete block design);
    the others are listed in ``attrs["dropped_cases"]``. Without ``ok_only`` every finite value
    counts and nothing is marked failed.
    """
    from dsbench.scoring.jobs import HARNESS_FAILURES

    for col in (method_col, case_col, metric):
        if col not in results:
            raise ValueError(f"the results have no column {col!r} (columns: {list(results.columns)})")
    if not len(results):
        out = pd.DataFrame()
        out.attrs.update(dropped_cases=[], metric=metric, failed=[])
        return out
    values = pd.to_numeric(results[metric], errors="coerce")
    finite = pd.Series(np.isfinite(values.to_numpy(dtype=float)), index=results.index)
    status = results["status"] if ok_only and "status" in results else pd.Series("ok", index=results.index)
    unfinished = status.isin(HARNESS_FAILURES | {"missing"})
    failed_row = (~unfinished & ((status != "ok") | ~finite) if ok_only
                  else pd.Series(False, index=results.index))
    keys = [results[case_col], results[method_col]]
    cells = pd.DataFrame({"unfinished": unfinished, "failed": failed_row}).groupby(keys).any()
    good = results[~unfinished & ~failed_row & finite]
    scores = good.pivot_table(index=case_col, columns=method_col, values=metric, aggfunc="mean")
    shape = cells.unstack(method_col)
    unfinished_cell = shape["unfinished"].fillna(True).astype(bool)
    failed_cell = shape["failed"].fillna(False).astype(bool)
    scores = scores.reindex(index=shape.index, columns=unfinished_cell.columns).mask(failed_cell)
    complete = ~unfinished_cell.any(axis=1) & (scores.notna() | failed_cell).all(axis=1)
    out = scores[complete].copy()
    out.attrs["dropped_cases"] = sorted(map(str, scores.index[~complete]))
    out.attrs["metric"] = metric
    fc = failed_cell[complete]
    out.attrs["failed"] = sorted((str(c), str(m)) for c in fc.index for m in fc.columns if fc.loc[c, m])
    return out


def failed_cells(scores: pd.DataFrame) -> pd.DataFrame:
    """A bool frame of the cells of a score frame that are failures (the pairs in
    ``attrs["failed"]`` of :func:`case_scores`; none for a frame without them)."""
    pairs = set(scores.attrs.get("failed", ()))
    return pd.DataFrame([[(str(c), str(m)) in pairs for m in scores.columns] for c in scores.index],
                        index=scores.index, columns=scores.columns, dtype=bool)


def oriented_scores(scores: pd.DataFrame, lower_is_better: bool = True) -> pd.DataFrame:
    """The scores with lower = better and every failure (:func:`failed_cells`) at +inf, so any
    rank-based statistic places it last; without the frame's attrs (plain values)."""
    out = (scores if lower_is_better else -scores).mask(failed_cells(scores), np.inf)
    out.attrs = {}
    return out


def case_ranks(scores: pd.DataFrame, lower_is_better: bool = True) -> pd.DataFrame:
    """Within each case (row): 1 = best, ties share the average rank, a failure last."""
    return oriented_scores(scores, lower_is_better).rank(axis=1, method="average")


def mean_ranks(scores: pd.DataFrame, lower_is_better: bool = True) -> pd.Series:
    """Each method's rank averaged over the cases (rows): :func:`case_ranks`' mean."""
    return case_ranks(scores, lower_is_better).mean(axis=0)


# --- the tests --------------------------------------------------------------------------------
def _friedman(scores: pd.DataFrame) -> tuple[float, float]:
    """(chi^2, p) of the Friedman test; (0, 1) when every case ties all methods (no evidence of
    any difference; scipy's statistic is 0/0 there)."""
    from scipy.stats import friedmanchisquare

    if (scores.nunique(axis=1) == 1).all():
        return 0.0, 1.0
    res = friedmanchisquare(*scores.to_numpy().T)
    return float(res.statistic), float(res.pvalue)


def _nemenyi(scores: pd.DataFrame) -> pd.DataFrame:
    import scikit_posthocs as sp

    p = sp.posthoc_nemenyi_friedman(scores.to_numpy())  # rows = blocks (cases), columns = methods
    return pd.DataFrame(p.to_numpy(), index=scores.columns, columns=scores.columns)


def _wilcoxon_holm(scores: pd.DataFrame) -> pd.DataFrame:
    import scikit_posthocs as sp

    long = scores.reset_index(drop=True).melt(var_name="method", value_name="score", ignore_index=False)
    long = long.rename_axis("block").reset_index().sort_values(["method", "block"], kind="stable")
    with warnings.catch_warnings():  # a pair equal on every case: scipy warns, p = 1
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", UserWarning)
        p = sp.posthoc_wilcoxon(long, val_col="score", group_col="method", zero_method="zsplit",
                                p_adjust="holm")
    return p.reindex(index=scores.columns, columns=scores.columns)


def _critical_difference(scores: pd.DataFrame, alpha: float) -> float:
    """The Nemenyi critical difference from autorank (NaN with fewer than 5 cases: autorank
    refuses them)."""
    if scores.shape[0] < 5:
        return float("nan")
    from autorank import autorank

    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # autorank prints its table and notes on every call
        res = autorank(scores.reset_index(drop=True), alpha=alpha, verbose=False,
                       order="ascending", force_mode="nonparametric")
    return float(res.cd)


def not_different_sets(pvalues: pd.DataFrame, alpha: float) -> list[frozenset]:
    """The maximal sets of methods whose every pair has p >= alpha (maximal cliques).

    Bron-Kerbosch with pivoting over at most a few dozen methods: set enumeration, not a
    statistic, so it is done here (scikit-posthocs keeps its version private).
    """
    names = list(pvalues.index)
    P = pvalues.reindex(index=names, columns=names).to_numpy()
    adj = {a: {b for j, b in enumerate(names) if j != i and P[i, j] >= alpha}
           for i, a in enumerate(names)}
    out: list[frozenset] = []

    def expand(R: set, Pset: set, X: set) -> None:
        if not Pset and not X:
            out.append(frozenset(R))
            return
        pivot = max(Pset | X, key=lambda u: len(adj[u] & Pset))
        for v in list(Pset - adj[pivot]):
            expand(R | {v}, Pset & adj[v], X & adj[v])
            Pset = Pset - {v}
            X = X | {v}

    expand(set(), set(names), set())
    return out


def _letters(sets: list[frozenset], ranks: pd.Series) -> dict[str, str]:
    """Compact letter display: one letter per not-different set, 'a' for the set with the best
    mean rank; two methods share a letter exactly when their difference is not significant."""
    order = sorted(sets, key=lambda s: (min(ranks[m] for m in s), sorted(map(str, s))))
    letters = (string.ascii_lowercase + string.ascii_uppercase) * 4
    out: dict[str, str] = {m: "" for m in ranks.index}
    for letter, s in zip(letters, order):
        for m in s:
            out[m] += letter
    return out


@dataclass
class Ranking:
    """The outcome of :func:`rank_methods` for one metric.

    ``table``: one row per method, best first: ``method``, ``mean_rank``, ``mean`` (of the
    per-case scores), ``n_cases``, ``cd`` (Nemenyi critical difference, same on every row),
    ``group`` (letters: methods sharing one are not significantly different) and
    ``not_different_from`` (those methods, by name).
    """

    metric: str
    posthoc: str
    alpha: float
    scores: pd.DataFrame
    ranks: pd.DataFrame
    table: pd.DataFrame
    friedman_statistic: float
    friedman_pvalue: float
    pvalues: pd.DataFrame
    cd: float
    sets: list[frozenset] = field(default_factory=list)

    @property
    def rejects(self) -> bool:
        """The Friedman test rejects 'all methods are equivalent' at ``alpha``."""
        return bool(self.friedman_pvalue < self.alpha)

    def different(self, a: str, b: str) -> bool:
        """The post-hoc test separates ``a`` and ``b`` (and the Friedman test rejected)."""
        return self.rejects and bool(self.pvalues.loc[a, b] < self.alpha)


def rank_scores(scores: pd.DataFrame, *, metric: str = "", posthoc: str = "nemenyi",
                alpha: float = 0.05, lower_is_better: bool = True) -> Ranking:
    """Friedman test, post-hoc test and ranking table from a cases x methods score frame."""
    if posthoc not in POSTHOC_TESTS:
        raise ValueError(f"posthoc must be one of {POSTHOC_TESTS}, got {posthoc!r}")
    if scores.shape[1] < 3:
        raise ValueError(f"the Friedman test needs at least 3 methods, got {scores.shape[1]}")
    if scores.shape[0] < 2:
        raise ValueError(f"ranking needs at least 2 cases scored by every method, got {scores.shape[0]}")
    failed = failed_cells(scores)
    oriented = oriented_scores(scores, lower_is_better)  # a failure ranks last
    if oriented.isna().any().any():
        raise ValueError("the scores have a missing value that is not a marked failure")
    ranks = oriented.rank(axis=1, method="average")
    mr = ranks.mean(axis=0)
    stat, p = _friedman(oriented)
    # the Wilcoxon test needs the sizes of the differences, which a failure has not: it runs on
    # the cases without one; Friedman and Nemenyi use the ranks only
    pvals = _nemenyi(oriented) if posthoc == "nemenyi" else _wilcoxon_holm(oriented[~failed.any(axis=1)])
    cd = _critical_difference(ranks, alpha)  # it depends on the numbers of methods and cases only
    # without a rejection no pair is declared different: everything is one set
    sets = not_different_sets(pvals, alpha) if p < alpha else [frozenset(scores.columns)]
    letters = _letters(sets, mr)
    order = mr.sort_values(kind="stable").index
    table = pd.DataFrame({
        "method": order,
        "mean_rank": mr[order].to_numpy(),
        "mean": scores[order].mean(axis=0).to_numpy(),
        "n_cases": scores.shape[0],
        "n_failed": failed[order].sum(axis=0).astype(int).to_numpy(),
        "cd": cd,
        "group": [letters[m] for m in order],
        "not_different_from": [
            ", ".join(sorted({str(o) for s in sets if m in s for o in s if o != m})) for m in order
        ],
    })
    return Ranking(metric or str(scores.attrs.get("metric", "")), posthoc, alpha, scores, ranks,
                   table, stat, p, pvals, cd, sets)


def rank_methods(results: pd.DataFrame, metric: str, *, posthoc: str = "nemenyi",
                 alpha: float = 0.05, lower_is_better: bool = True, method_col: str = "method",
                 case_col: str = "case", ok_only: bool = True) -> Ranking:
    """Rank the methods of a long results frame (one row per method, case, seed, demo) by ``metric``.

    The per-case score is the mean over the rows (:func:`case_scores`); see the module docstring
    for the tests.
    """
    scores = case_scores(results, metric, method_col=method_col, case_col=case_col, ok_only=ok_only)
    return rank_scores(scores, metric=metric, posthoc=posthoc, alpha=alpha,
                       lower_is_better=lower_is_better)


def cd_diagram(ranking: Ranking, path: str | None = None, ax: Any = None):
    """Critical-difference diagram (scikit-posthocs): mean ranks on an axis, a bar joining each
    set of methods not significantly different; the title gives the Friedman p, the post-hoc
    test and the Nemenyi CD. Returns the matplotlib figure; writes it to ``path`` when given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import scikit_posthocs as sp

    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 0.5 + 0.3 * len(ranking.table)))
    else:
        fig = ax.figure
    ranks = pd.Series(ranking.table["mean_rank"].to_numpy(), index=ranking.table["method"].astype(str))
    sig = ranking.pvalues.copy()
    sig.index, sig.columns = sig.index.astype(str), sig.columns.astype(str)
    if not ranking.rejects:  # no post-hoc claims without a rejection: one bar over all
        sig.loc[:, :] = 1.0
    sp.critical_difference_diagram(ranks, sig, alpha=ranking.alpha, ax=ax)
    cd = f", CD = {ranking.cd:.2f}" if ranking.posthoc == "nemenyi" and np.isfinite(ranking.cd) else ""
    ax.set_title(f"{ranking.metric}: Friedman p = {ranking.friedman_pvalue:.3g}, {ranking.posthoc}"
                 f"{cd}, {ranking.scores.shape[0]} cases, alpha = {ranking.alpha:g}", fontsize=9, pad=18)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=150)
    return fig


# --- bootstrap --------------------------------------------------------------------------------
def bootstrap_mean(values, confidence: float = 0.95, n_resamples: int = 9999,
                   random_state: int | None = 0, method: str = "BCa") -> tuple[float, float, float]:
    """(mean, low, high): the mean of ``values`` and its bootstrap confidence interval
    (``scipy.stats.bootstrap``, BCa by default). Constant values give a zero-width interval.
    Values equal but for rounding make BCa's acceleration 0/0 (scipy warns and returns NaN
    bounds); the percentile interval of the same resamples is returned then."""
    from scipy.stats import bootstrap

    x = np.asarray(values, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (float("nan"),) * 3
    m = float(np.mean(x))
    if x.size == 1 or np.all(x == x[0]):
        return m, m, m
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.filterwarnings("ignore", message=".*BCa confidence interval cannot be calculated")
        res = bootstrap((x,), np.mean, confidence_level=confidence, n_resamples=n_resamples,
                        method=method, rng=np.random.default_rng(random_state))
    ci = res.confidence_interval
    if not (np.isfinite(ci.low) and np.isfinite(ci.high)) and method != "percentile":
        return bootstrap_mean(x, confidence, n_resamples, random_state, method="percentile")
    return m, float(ci.low), float(ci.high)


def bootstrap_table(results: pd.DataFrame, metric: str, *, by: tuple[str, ...] = ("method", "case"),
                    seed_col: str = "seed", confidence: float = 0.95, n_resamples: int = 9999,
                    random_state: int | None = 0, ok_only: bool = True) -> pd.DataFrame:
    """Per group of ``by``: ``n`` rows (seeds x demos), ``mean``, ``ci_low``/``ci_high`` (bootstrap
    over those rows), ``n_seeds`` and ``seed_std`` (std, ddof = 0 as the tables, of the per-seed
    means: how much the result moves with the seed, apart from the spread over demos)."""
    df = results
    if ok_only and "status" in df:
        df = df[df["status"] == "ok"]
    rows = []
    for key, g in df.groupby(list(by), sort=True):
        key = key if isinstance(key, tuple) else (key,)
        vals = pd.to_numeric(g[metric], errors="coerce")
        mean, lo, hi = bootstrap_mean(vals, confidence, n_resamples, random_state)
        seeds = g.assign(_v=vals).groupby(seed_col)["_v"].mean() if seed_col in g else pd.Series([mean])
        rows.append({**dict(zip(by, key)), "n": int(np.isfinite(vals).sum()), "mean": mean,
                     "ci_low": lo, "ci_high": hi, "confidence": confidence,
                     "n_seeds": int(seeds.size), "seed_std": float(np.std(seeds.to_numpy(), ddof=0))})
    return pd.DataFrame(rows)


# --- a study's rankings, per setting ----------------------------------------------------------
#: the metrics a ranking study ranks learners by (lower is better for each)
RANKED_METRICS = ("sea", "dtwd", "vel_rmse", "final_dist")


def with_settings(results: pd.DataFrame) -> pd.DataFrame:
    """The results with a ``setting`` column: the protocol family of each row (``lodo`` for
    the held-out folds ``lodo-K``), else its protocol (``paper``: in-sample)."""
    from dsbench.data.protocol import family_of

    names = {p: family_of(p) for p in results["protocol"].dropna().unique()}
    return results.assign(setting=results["protocol"].map(names))


def ranking_frame(r: Ranking) -> pd.DataFrame:
    """:attr:`Ranking.table` with the test's outcome on every row: ``metric``, ``posthoc``,
    ``alpha``, ``friedman_statistic``, ``friedman_p``, ``n_methods`` and the cases left out for
    want of a score by every method (``dropped_cases``)."""
    t = r.table.copy()
    t.insert(0, "metric", r.metric)
    t["posthoc"], t["alpha"] = r.posthoc, r.alpha
    t["friedman_statistic"], t["friedman_p"] = r.friedman_statistic, r.friedman_pvalue
    t["n_methods"] = len(t)
    t["dropped_cases"] = " ".join(r.scores.attrs.get("dropped_cases", []))
    return t


def side_by_side(rankings: dict[tuple[str, str], Ranking], settings: list[str]) -> pd.DataFrame:
    """One row per (metric, method), the settings' rankings beside each other: for each setting
    s, ``mean_rank_<s>``, ``group_<s>``, ``mean_<s>`` (of the per-case scores), ``n_cases_<s>``,
    ``n_failed_<s>`` (the cases it failed, ranked last), ``friedman_p_<s>`` and ``cd_<s>``.
    ``rankings`` maps (metric, setting) to its ranking."""
    metrics = list(dict.fromkeys(m for m, _ in rankings))
    out = []
    for metric in metrics:
        methods = list(dict.fromkeys(str(x) for s in settings if (metric, s) in rankings
                                     for x in rankings[metric, s].table["method"]))
        for method in methods:
            row: dict[str, Any] = {"metric": metric, "method": method}
            for s in settings:
                r = rankings.get((metric, s))
                hit = r.table[r.table["method"].astype(str) == method] if r is not None else None
                found = hit is not None and len(hit) > 0
                row[f"mean_rank_{s}"] = float(hit["mean_rank"].iloc[0]) if found else np.nan
                row[f"group_{s}"] = hit["group"].iloc[0] if found else ""
                row[f"mean_{s}"] = float(hit["mean"].iloc[0]) if found else np.nan
                row[f"n_cases_{s}"] = int(r.scores.shape[0]) if r is not None else 0
                row[f"n_failed_{s}"] = int(hit["n_failed"].iloc[0]) if found else 0
                row[f"friedman_p_{s}"] = r.friedman_pvalue if r is not None else np.nan
                row[f"cd_{s}"] = r.cd if r is not None else np.nan
            out.append(row)
    return pd.DataFrame(out)


def interval_table(results: pd.DataFrame, metric: str, *, by: tuple[str, ...] = ("label", "case"),
                   confidence: float = 0.95, n_resamples: int = 9999, random_state: int | None = 0,
                   ok_only: bool = True) -> pd.DataFrame:
    """:func:`bootstrap_table` of one setting's rows (seeds x demos in-sample, folds held out),
    with the seed spread taken within each protocol: ``n_seeds`` is the fewest seeds any of the
    group's protocols (folds) ran under and ``seed_std`` the mean over those protocols of the std
    (ddof = 0) of the per-seed means, NaN when every protocol ran under one seed (one seed per
    fold: the spread over seeds cannot be told apart from the spread over folds there). Under one
    protocol this is :func:`bootstrap_table`'s seed spread."""
    t = bootstrap_table(results, metric, by=by, confidence=confidence, n_resamples=n_resamples,
                        random_state=random_state, ok_only=ok_only)
    if t.empty:
        return t
    df = results[results["status"] == "ok"] if ok_only and "status" in results else results
    df = df.assign(_v=pd.to_numeric(df[metric], errors="coerce"))
    per_seed = df.groupby([*by, "protocol", "seed"])["_v"].mean()
    within = per_seed.groupby(level=[*range(len(by)), len(by)]).agg(
        n_seeds="size", seed_std=lambda v: float(np.std(v.dropna().to_numpy(), ddof=0)))
    spread = within.groupby(level=list(range(len(by)))).agg(n_seeds=("n_seeds", "min"),
                                                             seed_std=("seed_std", "mean"))
    spread.loc[spread["n_seeds"] < 2, "seed_std"] = np.nan
    t = t.drop(columns=["n_seeds", "seed_std"]).merge(spread.reset_index(), on=list(by), how="left")
    t.insert(len(by), "metric", metric)
    return t
