"""The report layer: study artefacts built by name, outputs named after their overrides, exit
statuses, the trade-off table, and figures drawn without touching matplotlib's global state."""

import json
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dsbench.api import registry
from dsbench.api.registry import get_method
from dsbench.data.catalogue import load_case
from dsbench.report.artefacts import ARTEFACTS, output_name, run_study
from dsbench.report.tables import tradeoff_table
from dsbench.run.options import exit_status
from dsbench.scoring.audit import audit
from dsbench.scoring.jobs import Job, run_job
from dsbench.study.studies import load_study

FAST_AUDIT = {"n_energy_sample": 300, "n_energy_starts": 8, "n_ivp": 2, "field_n": 10}


TESTS = Path(__file__).resolve().parent


@pytest.fixture
def faulty_plugins(monkeypatch):
    """``test-raises`` (fit raises) and ``test-hangs`` (fit sleeps) from tests/plugins/faulty.py."""
    monkeypatch.syspath_prepend(str(TESTS))
    from plugins.faulty import Hangs, Raises

    known = {m.name for m in registry.methods()}
    added = [n for n in ("test-raises", "test-hangs") if n not in known]
    for name, cls in (("test-raises", Raises), ("test-hangs", Hangs)):
        if name in added:
            registry.register(name)(cls)
    yield
    for name in added:
        registry.unregister(name)


def _study(tmp_path, rows, cases=("TinySpiral2D",), artefacts=("summary",), seeds=(0,), name="s"):
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(f"name: {name}\nprotocol: paper\nseeds: {list(seeds)}\ncases: {list(cases)}\n"
                    f"artefacts: {list(artefacts)}\nrows:\n" + "".join(f"  - {r}\n" for r in rows))
    return str(spec)


def _run(tmp_path, spec, **kw):
    return run_study(spec, n_jobs=1, cache_dir=str(tmp_path / "cache"), tables=str(tmp_path / "t"),
                     figures=str(tmp_path / "f"), results_dir=str(tmp_path / "r"), **kw)


def test_two_study_rows_resolving_to_one_job_each_get_that_jobs_result(tmp_path):
    """A and B are the same job; C after them used to be looked up at its position in the list
    with the duplicate (past the end of the runner's de-duplicated results)."""
    spec = _study(tmp_path, ["{label: A, method: linear}", "{label: B, method: linear}",
                             "{label: C, method: quadratic}"])
    res = _run(tmp_path, spec)
    assert res.exit_status == 0 and len(res.results) == 2
    df = res.frame
    ref = {r["demo"]: r for r in run_job(Job.make("linear", "TinySpiral2D")).rows}
    for label in ("A", "B"):
        rows = df[df["label"] == label]
        assert sorted(rows["demo"]) == sorted(ref)
        for _, r in rows.iterrows():
            assert r["method"] == "linear" and r["sea"] == ref[r["demo"]]["sea"]
    c = df[df["label"] == "C"]
    assert set(c["method"]) == {"quadratic"} and c["sea"].isna().all() and c["e1"].notna().all()
    summary = pd.read_csv(tmp_path / "t" / "s_summary.csv").set_index("label")
    assert list(summary.index) == ["A", "B", "C"]
    assert summary.loc["A", "sea_mean"] == summary.loc["B", "sea_mean"]
    assert summary.loc["A", "sea_mean"] == pytest.approx(np.mean([r["sea"] for r in ref.values()]), abs=1e-5)


def test_a_run_with_overrides_never_writes_over_the_canonical_files(tmp_path):
    spec = _study(tmp_path, ["{label: A, method: linear}"], cases=("TinySpiral2D", "TinyStraight2D"),
                  artefacts=("summary", "reproductions"))
    over = _run(tmp_path, spec, cases=["TinySpiral2D"])
    assert over.name == "s@cases=TinySpiral2D"
    names = {os.path.basename(p) for p in over.written}
    assert names == {"s@cases=TinySpiral2D.csv", "s@cases=TinySpiral2D_summary.csv",
                     "s@cases=TinySpiral2D_reproductions.png", "s@cases=TinySpiral2D_reproductions.pdf",
                     "s@cases=TinySpiral2D.provenance.json"}
    assert all(os.path.exists(p) for p in over.written)
    assert not (tmp_path / "r" / "s.csv").exists() and not (tmp_path / "t" / "s_summary.csv").exists()
    same = _run(tmp_path, spec, seeds=[0])  # the study file's own seeds: a canonical run
    assert same.name == "s" and (tmp_path / "t" / "s_summary.csv").exists()
    assert (tmp_path / "f" / "s_reproductions.png").exists()
    assert len(pd.read_csv(tmp_path / "r" / "s.csv")) == 2 * len(pd.read_csv(over.written[0]))


def test_output_names_say_every_override():
    canonical = load_study("smoke")
    assert output_name(load_study("smoke"), canonical) == "smoke"
    assert output_name(load_study("smoke", seeds=[0, 1]), canonical) == "smoke"
    both = load_study("smoke", seeds=[3], protocol="all-demos", cases=["Snake"])
    assert output_name(both, canonical) == "smoke@seeds=3@cases=Snake@protocol=all-demos"
    many = load_study("smoke", cases=["Snake", "Leaf_1", "Leaf_2", "JShape_2", "BendedLine",
                                      "DoubleBendedLine", "TinySpiral2D"])
    label = output_name(many, canonical)
    assert label.startswith("smoke@cases=7-") and len(label) < 40


def test_exit_status_by_hand():
    def frame(*statuses):
        return pd.DataFrame({"status": list(statuses)})["status"]

    assert exit_status(frame("ok", "ok")) == 0 and exit_status(frame("ok", "missing")) == 0
    assert exit_status(frame("ok", "error")) == 1 and exit_status(frame("nan")) == 1
    assert exit_status(frame("ok", "diverged")) == 1
    for harness in ("timeout", "crashed", "harness-error"):
        assert exit_status(frame("ok", "error", harness)) == 3


def test_a_study_with_a_failing_method_writes_its_artefacts_and_exits_1(tmp_path, faulty_plugins):
    spec = _study(tmp_path, ["{label: A, method: linear}", "{label: F, method: test-raises}"])
    res = _run(tmp_path, spec)
    assert res.exit_status == 1
    summary = pd.read_csv(tmp_path / "t" / "s_summary.csv").set_index("label")
    assert summary.loc["A", "n_ok"] == summary.loc["A", "n"] > 0 and summary.loc["F", "n_ok"] == 0
    assert "deliberate failure" in summary.loc["F", "note"]


def test_a_study_with_an_unfinished_job_writes_its_artefacts_and_exits_3(tmp_path, faulty_plugins, capsys):
    spec = _study(tmp_path, ["{label: A, method: linear}", "{label: F, method: test-raises}",
                             "{label: S, method: test-hangs, params: {seconds: 30}}"])
    t0 = time.perf_counter()
    res = _run(tmp_path, spec, timeout=1.0)
    assert time.perf_counter() - t0 < 20
    assert res.exit_status == 3 and "1 of 3 jobs unfinished (timeout)" in capsys.readouterr().err
    summary = pd.read_csv(tmp_path / "t" / "s_summary.csv").set_index("label")
    assert summary.loc["A", "n_ok"] > 0 and "timeout" in summary.loc["S", "note"]


def test_an_unknown_artefact_is_refused_before_any_job_runs(tmp_path):
    spec = _study(tmp_path, ["{label: A, method: linear}"], artefacts=("summary", "no-such-table"))
    with pytest.raises(ValueError, match="no-such-table.*valid: summary, table1"):
        _run(tmp_path, spec)
    assert not (tmp_path / "cache").exists() and not (tmp_path / "r").exists()
    assert {"summary", "table1", "tradeoff", "offdemo", "joints"} <= set(ARTEFACTS)


def test_provenance_and_caption_state_the_one_dtwd_convention(tmp_path):
    from dsbench.scoring.metrics import DTWD_CONVENTION, DTWD_DEFAULT

    spec = _study(tmp_path, ["{label: PA, method: linear}"], artefacts=("table1",))
    res = _run(tmp_path, spec)
    assert set(res.frame["dtwd_convention"]) == {DTWD_DEFAULT}
    prov = json.loads((tmp_path / "t" / "s.provenance.json").read_text())
    assert prov["dtwd_convention"].startswith(DTWD_CONVENTION)
    assert f"DTWD = {DTWD_CONVENTION}" in (tmp_path / "t" / "s.tex").read_text()


def test_tradeoff_table_and_figures():
    rows = []
    for spec, g, sea, t in [("neum[gamma=1]", 1.0, 200.0, 2.0), ("neum[gamma=10]", 10.0, 100.0, 8.0)]:
        hp = f'{{"gamma": {g}}}'
        for case, s in [("A", sea), ("B", sea + 10)]:
            rows.append({"method": "neum", "spec": spec, "case": case, "check": "rollout", "factor": 2.0,
                         "dt_divisor": 1.0, "status": "ok", "t_reach_median_rel": t, "share_reached": 0.5,
                         "hyperparameters": hp})
            rows.append({"method": "neum", "spec": spec, "case": case, "check": "demo_reproduction",
                         "status": "ok", "demo_sea_mean": s, "hyperparameters": hp})
    df = pd.DataFrame(rows)
    tab = tradeoff_table(df).set_index("spec")
    assert tab.loc["neum[gamma=1]", "sea"] == 205.0 and tab.loc["neum[gamma=10]", "t_reach"] == 8.0
    from dsbench.report.plots import fig_tradeoff, plot_audit, plot_generalisation

    tab = tab.reset_index()
    tab["label"], tab["paper_setting"] = tab["spec"], [False, True]
    fig = fig_tradeoff(tab)
    assert len(fig.axes[0].lines) == 2  # the sweep line and the paper's star
    key = " ".join(t.get_text() for t in fig.axes[1].texts)
    assert "neum[gamma=10] *" in key and "neum[gamma=1]  (50 %)" in key
    demos = load_case("TinySpiral2D", "paper")
    m = get_method("linear").fit(demos)
    _, arr = audit(m, demos, factors=(1.0,), n_grid=3, n_random=3, horizon=1.0, **FAST_AUDIT)
    assert len(plot_generalisation({"linear": arr}, {"linear": demos}).axes) == 1
    ax = plot_audit(arr, demos).axes[0]
    n_reached = int(np.sum(arr["class_dt1"] == "reached"))
    assert f"reached ({n_reached})" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_figures_change_no_global_matplotlib_state(tmp_path, monkeypatch):
    """No backend switch and no pyplot figure: every figure function runs with matplotlib.use
    and pyplot's figure constructors made to fail, and saves PNG and PDF."""
    import matplotlib
    import matplotlib.pyplot as plt

    from dsbench.report import plots

    def refuse(*a, **k):
        raise AssertionError("global matplotlib state touched")

    backend = matplotlib.get_backend()
    open_figures = plt.get_fignums()
    for name in ("use", "rcdefaults"):
        monkeypatch.setattr(matplotlib, name, refuse)
    for name in ("figure", "subplots", "gcf", "close"):
        monkeypatch.setattr(plt, name, refuse)
    res = {c: run_job(Job.make("linear", c)) for c in ("TinySpiral2D", "TinyLinear3D")}
    e = run_job(Job.make("quadratic", "TinySpiral2D"))
    df = pd.DataFrame([dict(r, label=r["method"]) for x in (*res.values(), e) for r in x.rows])
    from dsbench.report.tables import summarise

    figs = [plots.fig_reproductions([[("linear", res["TinySpiral2D"])]], streamlines=True),
            plots.fig_energy_contours([[("quadratic", e)]]),
            plots.fig_energy_bars(summarise(df)),
            plots.fig_joints(res["TinyLinear3D"]),
            plots.fig_oneshot(pd.DataFrame({"case": ["A"], "demo": [1], "sea_full": [1.0],
                                            "sea_oneshot": [2.0], "e2_full": [0.1], "e2_oneshot": [0.2]}))]
    for k, fig in enumerate(figs):
        assert all(os.path.getsize(p) > 0 for p in plots.save(fig, str(tmp_path / f"fig{k}")))
    assert matplotlib.get_backend() == backend and plt.get_fignums() == open_figures


def test_printed_tables_blank_missing_cells_without_casting_a_string_into_a_float_column():
    """A missing float cell prints as the blank; int and bool columns keep their dtype (and so
    their printed width), and pandas is never asked to put a string into a float column."""
    import warnings

    from dsbench.report.artefacts import blank_missing

    t = pd.DataFrame({"a": [1.5, np.nan], "n": [1, 22], "ok": [True, False], "s": ["x", None]})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = blank_missing(t, "-")
    assert list(out["a"]) == [1.5, "-"] and list(out["s"]) == ["x", "-"]
    assert out["n"].dtype == t["n"].dtype and out["ok"].dtype == t["ok"].dtype
    assert t["a"].isna().sum() == 1  # the input is left as it was


def test_a_figure_saved_twice_is_the_same_bytes(tmp_path):
    """No creation date in the PDF: rebuilding a figure from the same results leaves the
    committed file unchanged."""
    from matplotlib.figure import Figure

    from dsbench.report import plots

    fig = Figure()
    fig.subplots().plot([0, 1], [1, 0])
    first = plots.save(fig, str(tmp_path / "a"))
    before = {p: Path(p).read_bytes() for p in first}
    time.sleep(1.1)  # a creation date would be a second later
    assert plots.save(fig, str(tmp_path / "a")) == first
    assert {p: Path(p).read_bytes() for p in first} == before
    assert b"CreationDate" not in before[str(tmp_path / "a.pdf")]
