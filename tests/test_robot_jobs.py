"""Closed-loop scenarios as jobs of the runner (task ``robot``): cached, fit reused, failures as
status rows (docs/robot.md). Tiny horizons keep every simulation short."""

import io

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("pybullet")

from dsbench.data.catalogue import load_case  # noqa: E402
from dsbench.run.runner import run_jobs  # noqa: E402
from dsbench.scoring.closed_loop import CYLINDER, ROBOT_TASK, robot_jobs, scenarios_for  # noqa: E402
from dsbench.scoring.jobs import Job  # noqa: E402

pytestmark = pytest.mark.usefixtures("planted_plugins")

SCAN = "IiwaScan7D"
SIM_STATUSES = {"overspeed", "joint_limit", "blowup"}


@pytest.fixture(scope="module", autouse=True)
def scan_set():
    """The scan set, recorded once in this process (forked job processes inherit it)."""
    return load_case(SCAN)


def _robot(method: str, scenario: str, horizon: float = 0.3, **params) -> Job:
    return Job.make(method, SCAN, params=params, task=ROBOT_TASK,
                    task_params={"scenario": scenario, "horizon": horizon})


def _run(jobs, cache, n_jobs=2):
    out = io.StringIO()
    res = run_jobs(jobs, n_jobs=n_jobs, cache_dir=str(cache), stream=out)
    return res, out.getvalue().splitlines()[0]


def test_a_closed_loop_study_reuses_the_score_fit_is_cached_and_writes_its_tables(tmp_path):
    from dsbench.report.artefacts import run_study

    spec = tmp_path / "rb.yaml"
    spec.write_text(f"name: rb\ncases: [{SCAN}]\ntasks: [score, robot]\ntask_params: {{horizon: 1.4}}\n"
                    "artefacts: [robot]\nrows: [{label: L, method: linear}]\n")
    kw = dict(n_jobs=2, cache_dir=str(tmp_path / "c"), tables=str(tmp_path / "t"),
              figures=str(tmp_path / "f"), results_dir=str(tmp_path / "r"))
    first = run_study(str(spec), **kw)
    assert first.exit_status == 0
    score = next(r for j, r in first.results.items() if j.task == "score")
    robot = {dict(j.task_params)["scenario"]: r for j, r in first.results.items() if j.task == ROBOT_TASK}
    assert sorted(robot) == ["moved_goal", "new_starts", "push", "reproduction"]  # joint space: no cylinder
    for r in robot.values():
        assert r.status == "ok", r.reason
        assert {row["fit_source"] for row in r.rows} == {"score job (cached fit)"}
        assert {row["fit_time"] for row in r.rows} == {score.fit_time}
    assert [row["run"] for row in robot["reproduction"].rows] == [f"demo{i}" for i in range(2, 8)]
    push = robot["push"].rows
    assert len(push) == 2 and all(np.isfinite(row["push_deviation"]) and row["push_deviation"] > 0
                                  for row in push)
    runs = pd.read_csv(tmp_path / "t" / "rb_runs.csv")
    table = pd.read_csv(tmp_path / "t" / "rb.csv")
    assert list(table["scenario"]) == ["reproduction"] + ["reproduction", "new_starts", "moved_goal", "push"]
    assert list(table["n_runs"]) == [6, 6, 4, 3, 2] and len(runs) == 6 + 15
    assert (tmp_path / "f" / "rb_scan.png").exists()
    # the second run loads every job from the cache: nothing is fitted or simulated again
    second = run_study(str(spec), **kw)
    for job, res in first.results.items():
        again = second.results[job]
        assert [r["job_time"] for r in again.rows] == [r["job_time"] for r in res.rows]
    assert pd.read_csv(tmp_path / "t" / "rb_runs.csv").equals(runs)


def test_a_failing_learner_is_a_status_row_and_the_run_goes_on(tmp_path):
    jobs = [_robot("test-raises", "reproduction"), _robot("test-crashes", "new_starts"),
            _robot("linear", "reproduction")]
    (raised, crashed, ok), head = _run(jobs, tmp_path)
    assert head.startswith("3 jobs: 0 cached, 3 to run")
    assert raised.status == "error" and "deliberate failure in fit" in raised.reason
    assert [(r["scenario"], r["status"]) for r in raised.rows] == [("reproduction", "error")]
    assert crashed.status == "crashed" and crashed.rows[0]["scenario"] == "new_starts"
    assert ok.status == "ok" and len(ok.rows) == 6
    # the crash is no result: run again; the method's own error is its (cached) outcome
    (raised2, crashed2, _), head = _run(jobs, tmp_path)
    assert head.startswith("3 jobs: 2 cached, 1 to run")
    assert crashed2.status == "crashed" and raised2.rows[0]["job_time"] == raised.rows[0]["job_time"]


def test_an_unstable_or_non_finite_ds_gives_the_simulations_status_rows(tmp_path):
    from dsbench.robot.tables import robot_runs, scenario_table
    from dsbench.study.studies import StudyRow

    jobs = [_robot("test-unstable", "reproduction", horizon=2.0), _robot("test-nan", "moved_goal")]
    (unstable, nan), _ = _run(jobs, tmp_path)
    assert unstable.status in SIM_STATUSES and len(unstable.rows) == 6
    for r in unstable.rows:  # each run stopped early by the simulation's own check
        assert r["status"] in SIM_STATUSES and r["reason"] and r["sim_time_s"] < 2.0 and not r["reached"]
    assert nan.status == "ds_error" and {r["status"] for r in nan.rows} == {"ds_error"}
    pairs = [(StudyRow("U", "test-unstable"), jobs[0]), (StudyRow("N", "test-nan"), jobs[1])]
    runs, _ = robot_runs(pairs, dict(zip(jobs, (unstable, nan))), [SCAN])
    t = scenario_table(runs).set_index(["label", "scenario"])
    assert t.loc[("U", "reproduction"), "success"] == 0.0
    assert t.loc[("N", "moved_goal"), "status"] == "ds_error: 3"


def test_the_robot_study_has_every_learner_and_a_cylinder_job_only_for_the_constraint():
    from dsbench.api.registry import method_info, methods
    from dsbench.study.studies import load_study

    study = load_study("robot")
    assert study.cases == ["IiwaAssembly3D", SCAN] and study.tasks == ["score", ROBOT_TASK]
    learners = {m.name for m in methods("learner") if m.available and not m.name.startswith("test-")}
    assert {method_info(r.method).name for r in study.rows} == learners
    assert [s for s, _ in scenarios_for("linear", {}, SCAN)] == ["reproduction", "new_starts",
                                                                  "moved_goal", "push"]
    assert "cylinder" not in [s for s, _ in scenarios_for("linear", {}, "IiwaAssembly3D")]
    (cyl,) = [j for j in robot_jobs("neum", "IiwaAssembly3D", "paper", 0, {"v_bar": 5.0})
              if dict(j.task_params)["scenario"] == "cylinder"]
    assert cyl.param_dict["r_thres"] == CYLINDER["r_thres"] and cyl.param_dict["v_bar"] == 5.0
    assert scenarios_for("linear", {}, "Snake") == []
