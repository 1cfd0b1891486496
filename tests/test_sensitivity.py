"""Convention sensitivity: hand-built reproductions whose ordering flips between SEA conventions."""

import numpy as np
import pytest

from dsbench import metrics
from dsbench.report.sensitivity import (
    convention_frame,
    convention_sensitivity,
    convention_tables,
    format_table,
)

H_OFFSET, H_FAR, Z_ZIGZAG = 1.0, 3.0, 1.5


def _reproductions(T):
    """Against the demo d_t = (t, 0), per quad:

    - offset (r_t = (t, 1)) and far (r_t = (t, 3)): a rectangle of area h under true-area,
      shoelace and the hull; 0 under the order r_t, r_t+1, d_t, d_t+1 (a parallel offset);
    - zigzag (r_t = (t, +-1.5) alternately) crosses the demo at mid-step: two triangles of z/4
      (true area z/2 = 0.75), a plain shoelace of 0, a hull of z = 1.5, and 0 in the other order.
    """
    t = np.arange(T, dtype=float)
    demo = np.stack([t, np.zeros(T)], 1)
    sign = np.where(np.arange(T) % 2 == 0, 1.0, -1.0)
    return demo, {
        "offset": np.stack([t, np.full(T, H_OFFSET)], 1),
        "far": np.stack([t, np.full(T, H_FAR)], 1),
        "zigzag": np.stack([t, Z_ZIGZAG * sign], 1),
    }


def _records(n_cases=5, n_demos=2):
    for c in range(n_cases):
        demo, reps = _reproductions(11 + c)
        for m, rep in reps.items():
            for d in range(n_demos):
                yield {"method": m, "case": f"case{c}", "demo": d, "reproduction": rep, "demo_pos": demo}


@pytest.fixture(scope="module")
def frame():
    return convention_frame(list(_records()))


def test_frame_has_every_convention(frame):
    assert set(frame[frame.metric == "sea"].convention) == set(metrics.SEA_CONVENTIONS)
    assert set(frame[frame.metric == "dtwd"].convention) == set(metrics.DTWD_CONVENTIONS)
    assert len(frame) == 5 * 3 * 2 * (len(metrics.SEA_CONVENTIONS) + len(metrics.DTWD_CONVENTIONS))
    assert (frame.seed == 0).all()


def test_tables_hold_the_hand_worked_values(frame):
    tables = convention_tables(frame, "sea")
    per_quad = {"true-area": {"offset": 1.0, "far": 3.0, "zigzag": 0.75},
                "shoelace": {"offset": 1.0, "far": 3.0, "zigzag": 0.0},
                "hull-resampled": {"offset": 1.0, "far": 3.0, "zigzag": 1.5},
                "order-rrdd": {"offset": 0.0, "far": 0.0, "zigzag": 0.0}}
    for conv, expected in per_quad.items():
        t = tables[conv].set_index(["case", "method"])
        for c in range(5):
            for m, a in expected.items():
                assert t.loc[(f"case{c}", m), "mean"] == pytest.approx(a * (10 + c), abs=1e-9), (conv, m)
                assert t.loc[(f"case{c}", m), "std"] == pytest.approx(0.0, abs=1e-9)
                assert t.loc[(f"case{c}", m), "n"] == 2
    assert format_table(tables["true-area"]).loc["case0", "zigzag"] == "7.5 ± 0.0"


def test_orderings_that_survive_and_those_that_flip(frame):
    convs = ["true-area", "shoelace", "hull-resampled"]
    s = convention_sensitivity(frame, "sea", conventions=convs)
    o = s.orderings.set_index(["scope", "a", "b"])
    # offset vs zigzag: zigzag wins by true area and shoelace, offset by the hull
    row = o.loc[("case0", "offset", "zigzag")]
    assert [row[c] for c in convs] == ["zigzag", "zigzag", "offset"] and not row["survives"]
    # far loses to both under all three
    far_offset = o.loc[("case0", "far", "offset")]
    assert far_offset["survives"] and far_offset["true-area"] == "offset"
    assert o.loc[("case0", "far", "zigzag"), "survives"]
    surviving = set(s.surviving("case3")[["a", "b"]].itertuples(index=False))
    assert surviving == {("far", "offset"), ("far", "zigzag")}
    # over the 5 cases: ranks are the same in every case, so Friedman rejects (chi2 = N (k - 1) = 10);
    # the Nemenyi CD for k = 3, N = 5 is 2.343 sqrt(12 / 30) = 1.48: only a gap of 2 ranks separates
    for c in convs:
        assert s.rankings[c].friedman_statistic == pytest.approx(10.0)
        assert s.rankings[c].cd == pytest.approx(2.343 * np.sqrt(12 / 30), rel=1e-3)
    mr = o.loc["mean rank"]
    assert mr.loc[("far", "zigzag"), "survives"]
    # zigzag ranks 1st, far 3rd by true area (separated); by the hull zigzag is 2nd (not separated)
    assert not mr.loc[("far", "zigzag"), "significant_everywhere"]
    assert not mr.loc[("offset", "zigzag"), "survives"]


def test_the_rrdd_order_ties_every_parallel_offset(frame):
    s = convention_sensitivity(frame, "sea")
    assert s.conventions == list(metrics.SEA_CONVENTIONS)
    o = s.orderings
    assert (o[o.scope != "mean rank"]["order-rrdd"] == "tie").all()
    assert not o["survives"].any()  # a tie under one convention means no ordering holds everywhere


def test_2d_only_conventions_give_nan_on_a_3d_case():
    t = np.arange(6, dtype=float)
    demo = np.stack([t, 0 * t, 0 * t], 1)
    recs = [{"method": m, "case": "c3d", "demo": 0, "reproduction": demo + [0, h, 0], "demo_pos": demo}
            for m, h in (("a", 1.0), ("b", 2.0), ("c", 3.0))]
    f = convention_frame(recs, metric_names=("sea",))
    v = f.set_index(["method", "convention"])["value"]
    assert v[("a", "true-area")] == pytest.approx(5.0)
    assert np.isnan(v[("a", "shoelace")]) and np.isnan(v[("b", "hull-resampled")])
    s = convention_sensitivity(f, "sea")
    o = s.orderings.set_index(["scope", "a", "b"])
    assert o.loc[("c3d", "a", "b"), "true-area"] == "a" and o.loc[("c3d", "a", "b"), "shoelace"] == "n/a"


def test_records_from_runner_results_pair_each_reproduction_with_its_demo():
    from dsbench.report.sensitivity import records_from_results
    from dsbench.scoring.jobs import Job, run_job

    res = run_job(Job.make("linear", "TinyStraight2D", protocol="all-demos"), fields=False)
    recs = records_from_results([res])
    assert len(recs) == len(res.paths) > 0
    for rec, row in zip(recs, sorted(res.rows, key=lambda r: r["demo"])):
        assert rec["method"] == "linear" and rec["case"] == "TinyStraight2D"
        assert metrics.sea(rec["reproduction"], rec["demo_pos"]) == pytest.approx(row["sea"])


def test_a_diverged_demo_is_a_failure_under_every_convention_ranked_last():
    """A demo whose row is the method's failure gives a record without a reproduction: NaN with
    status "failed" under every convention, so the rankings rank the method last on the case,
    as the rank tests do, and a per-case ordering against it goes to the other method."""
    from dataclasses import replace

    from dsbench.report.sensitivity import records_from_results
    from dsbench.scoring.jobs import Job, run_job

    res = run_job(Job.make("linear", "TinyStraight2D"), fields=False)
    first = min(res.paths)
    rows = [r if r["demo"] != first else {**r, "status": "diverged"} for r in res.rows]
    recs = records_from_results([replace(res, rows=rows)], names={res.job: "L"})
    assert sorted(r["demo"] for r in recs) == sorted(res.paths)
    assert [r["demo"] for r in recs if r["reproduction"] is None] == [first]
    f = convention_frame(recs, metric_names=("sea",))
    failed = f[f["demo"] == first]
    assert set(failed["status"]) == {"failed"} and failed["value"].isna().all()
    t = np.arange(8, dtype=float)
    demo = np.stack([t, 0 * t], 1)
    good = [{"method": m, "case": c, "demo": 0, "reproduction": demo + [0, h], "demo_pos": demo}
            for c in ("c1", "c2", "c3") for m, h in (("a", 0.5), ("b", 1.0), ("c", 2.0))]
    good[0] = {**good[0], "reproduction": None}  # a fails on c1
    s = convention_sensitivity(convention_frame(good, metric_names=("sea",)), "sea")
    for r in s.rankings.values():
        assert r.ranks.loc["c1", "a"] == 3.0 and r.table.set_index("method").loc["a", "n_failed"] == 1
    o = s.orderings.set_index(["scope", "a", "b"])
    assert (o.loc[("c1", "a", "b"), list(s.conventions)] == "b").all() and o.loc[("c1", "a", "b"), "survives"]


def test_the_conventions_artefact_of_a_study(tmp_path, run_spec):
    import pandas as pd

    res = run_spec("name: conv\nprotocol: paper\nseeds: [0]\ncases: [TinySpiral2D, TinyStraight2D]\n"
                   "artefacts: [summary, conventions]\n"
                   "rows:\n  - {label: L, method: linear}\n  - {label: P, method: plyds}\n"
                   "  - {label: S, method: seds}\n")
    assert res.exit_status == 0
    t = tmp_path / "t"
    means = pd.read_csv(t / "conv_conventions.csv")
    summary = pd.read_csv(t / "conv_summary.csv").set_index(["label", "case"])
    # the default conventions reproduce the study's own SEA and DTWD means
    for metric, default in (("sea", "true-area"), ("dtwd", "euclidean-sum/step10")):
        d = means[(means["metric"] == metric) & (means["convention"] == default)]
        assert len(d) == 3 * 2
        for r in d.itertuples():
            # (the summary is written rounded to 5 decimals)
            assert r.mean == pytest.approx(summary.loc[(r.label, r.case), f"{metric}_mean"], abs=6e-6)
    assert set(means["convention"]) == set(metrics.SEA_CONVENTIONS) | set(metrics.DTWD_CONVENTIONS)
    # an ordering survives exactly when the same label has the lower mean under every convention
    orders = pd.read_csv(t / "conv_conventions_orderings.csv")
    sea = orders[(orders["metric"] == "sea") & (orders["scope"] != "mean rank")]
    assert len(sea) == 3 * 2  # 3 pairs x 2 cases
    m = means[means["metric"] == "sea"].set_index(["convention", "case", "label"])["mean"]
    for r in sea.itertuples():
        better = {m[(c, r.scope, r.a)] < m[(c, r.scope, r.b)] for c in metrics.SEA_CONVENTIONS}
        assert r.survives == (len(better) == 1)
    ranks = pd.read_csv(t / "conv_conventions_ranks.csv")
    assert set(ranks["convention"]) == set(metrics.SEA_CONVENTIONS) | set(metrics.DTWD_CONVENTIONS)
    assert (ranks.groupby(["metric", "convention"])["mean_rank"].sum() == 1 + 2 + 3).all()


def test_the_conventions_artefact_of_a_study_without_reproductions_writes_nothing(tmp_path, run_spec):
    # an energy is scored by E1 and E2: no reproduction to score again
    res = run_spec("name: e\nprotocol: paper\nseeds: [0]\ncases: [TinySpiral2D]\n"
                   "artefacts: [conventions]\nrows:\n  - {label: Q, method: quadratic}\n")
    assert res.exit_status == 0
    assert not list((tmp_path / "t").glob("e_conventions*"))
