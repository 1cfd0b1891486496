"""Labelled variants of the NEUM authors' code: their LASA speed bound, their WSAQF and ICNN
settings, and Table I / Fig. 10 rows that say which variant they show (docs/table1.md)."""

import numpy as np
import pandas as pd
import pytest

from dsbench import get_method
from dsbench.data.catalogue import load_case
from dsbench.data.demos import Demos
from dsbench.models.clf import authors_lasa_speed, rho_authors_lasa
from dsbench.plugins.icnn import ICNN_AUTHORS_PORT
from dsbench.plugins.wsaqf import WSAQF_AUTHORS_PORT
from dsbench.report.tables import table1, table1_latex
from dsbench.study.studies import StudyRow, load_study


def _planted() -> Demos:
    """Two demos whose energy samples (protocol ``dense``: every sample but the last) have the
    velocities A: (3, 1), (4, 0) and B: (0, 1), (0, 2), (0, 2)."""
    pos = [np.array([[2.0, 1.0], [1.0, 0.0], [0.0, 0.0]]),
           np.array([[0.0, 3.0], [0.0, 2.0], [0.0, 1.0], [0.0, 0.0]])]
    vel = [np.array([[3.0, 1.0], [4.0, 0.0], [0.0, 0.0]]),
           np.array([[0.0, 1.0], [0.0, 2.0], [0.0, 2.0], [0.0, 0.0]])]
    return Demos.from_arrays(pos, vel, dt=0.1, protocol="dense")


def test_authors_speed_bound_by_hand():
    # per demo and coordinate, the root-sum-square over time: A (5, 1), B (0, 3); max 5, / 1000.
    # The other readings differ: the largest speed is 4, demo A's Frobenius norm sqrt(26).
    demos = _planted()
    rho = rho_authors_lasa(demos)
    assert rho.kind == "constant" and rho.v == pytest.approx(5.0 / 1000.0, rel=1e-15)
    vels = [tr.vel[:-1] for tr in demos.trajectories]
    assert authors_lasa_speed(vels) == pytest.approx(0.005, rel=1e-15)
    assert authors_lasa_speed(vels, divisor=1.0) == pytest.approx(5.0, rel=1e-15)
    # rho = v_bar |grad V|, the same at every x (eq. 59's form)
    X = np.array([[1.0, 2.0], [0.0, 0.0], [-3.0, 0.5]])
    G = np.array([[3.0, 4.0], [0.0, 0.0], [0.0, -2.0]])
    np.testing.assert_allclose(rho(X, G), [0.025, 0.0, 0.010], rtol=1e-14)
    with pytest.raises(ValueError, match="one non-empty"):
        authors_lasa_speed([np.zeros((0, 2))])
    with pytest.raises(ValueError, match="divisor"):
        authors_lasa_speed(vels, divisor=0.0)


def test_snake_constant_is_the_authors_0_101():
    # the constant the authors' script passes on Snake (paper protocol: demos 2..7, vel[1:-1:20])
    assert rho_authors_lasa(load_case("Snake", protocol="paper")).v == pytest.approx(0.101, abs=5e-4)


@pytest.mark.parametrize("method, params", [
    ("neum-ds", {"rho": "eq57"}),
    ("clf-dm", {"rho": "paper"}),
    ("wsaqf", {"solver": "bfgs"}),
    ("wsaqf", {"scaling": "mm"}),
    ("wsaqf", {"init": "gaussian"}),
    ("wsaqf", {"init_scale": 0.0}),
    ("wsaqf", {"bias": -1.0}),
    ("wsaqf", {"bias": 0.0}),  # no eigenvalue floor and no floor on diag(C): P_l may be singular
    ("wsaqf", {"diag_floor": 0.0, "bias": 0.0}),
    ("wsaqf", {"diag_floor": 20.0}),  # above chol_bound = 10
    ("icnn-energy", {"activation": "relu"}),
    ("icnn-energy", {"solver": "adam"}),
    ("icnn-energy", {"scaling": "unit"}),
    ("icnn-energy", {"skip": "no"}),
])
def test_variant_parameter_constraints_reject_bad_values(method, params):
    with pytest.raises(ValueError, match=next(iter(params))):
        get_method(method, **params).fit(_planted())


def test_authors_rho_keeps_the_guarantees():
    # rho(0) != 0, but grad V(0) = 0 for NEUM and WSAQF, so u(0) = 0 (eq. 49): still certified
    assert "globally_stable" in get_method("neum-ds", rho="authors-lasa").guarantees
    assert "globally_stable" in get_method("clf-dm", rho="authors-lasa").guarantees


def test_wsaqf_port_settings_fit_raw_units_with_positive_definite_P():
    case = load_case("TinySpiral2D")
    e = get_method("wsaqf", **{**WSAQF_AUTHORS_PORT, "max_iter": 40}).fit(case)
    assert e.scale_ == 1.0 and e.fit_info_["solver"] == "trust-constr"
    assert len(e.fit_info_["start_objectives"]) == 1
    C = e.theta_[:3 * (e.n_asym + 1)].reshape(e.n_asym + 1, 3)  # lower triangles (l11, l21, l22)
    assert np.all(C[:, [0, 2]] >= 1e-8)  # diag(L) >= 1e-8 after the fit
    for P in [e.P0_, *e.P_]:
        assert np.linalg.eigvalsh(P).min() > 0
    X = np.random.default_rng(0).normal(size=(200, 2)) * 3.0
    assert np.all(np.sum(e.grad(X) * X, axis=1) > 0)  # grad V^T x > 0: no other critical point


def test_icnn_port_settings_build_the_authors_network():
    demos = _planted()
    e = get_method("icnn-energy", **{**ICNN_AUTHORS_PORT, "hidden": (6, 5), "max_iter": 5}).fit(demos)
    assert e.scale_ == 1.0 and e.fit_info_["solver"] == "trust-constr"
    assert set(e.params_) == {"W0", "b0", "U1", "b1", "u"}  # no skip connections W_1, w
    # V stays convex with ReHU units and no skips: midpoint convexity on random chords
    rng = np.random.default_rng(1)
    A, B = rng.normal(size=(300, 2)) * 3, rng.normal(size=(300, 2)) * 3
    assert np.all(e.energy((A + B) / 2) <= (e.energy(A) + e.energy(B)) / 2 + 1e-12)
    assert e.energy(np.zeros((1, 2)))[0] == 0.0
    default = get_method("icnn-energy", hidden=(6, 5), max_iter=5).fit(demos)
    assert {"W1", "w"} <= set(default.params_) and default.scale_ == demos.x_max


def _score_rows(labels):
    return pd.DataFrame([{"label": lab, "case": "Snake", "seed": 0, "status": "ok", "reason": "",
                          "sea": 100.0, "dtwd": 80.0} for lab in labels])


def test_table1_rows_say_their_variant_and_paper_row():
    rows = [StudyRow("PA", "neum-ds", variant="reading"),
            StudyRow("PA (authors' rho)", "neum-ds", variant="authors", paper_row="PA"),
            StudyRow("bc", "bc", variant="extended", paper_row=None)]
    t = table1(_score_rows([r.label for r in rows]), rows=rows).set_index("method")
    assert list(t["group"]) == ["paper", "variant", "extended"]
    assert list(t["variant"]) == ["reading", "authors", "extended"]
    # the variant is shown beside the paper's PA (Snake 95.0 / 85.2), the extended row beside nothing
    assert t.loc["PA (authors' rho)", "paper_sea_mean"] == 95.0
    assert t.loc["PA (authors' rho)", "sea_ratio"] == pytest.approx(100.0 / 95.0)
    assert t.loc["PA (authors' rho)", "dtwd_ratio"] == pytest.approx(80.0 / 85.2)
    assert np.isnan(t.loc["bc", "paper_sea_mean"]) and np.isnan(t.loc["bc", "sea_ratio"])
    tex = table1_latex(t.reset_index(), "cap")
    assert tex.count(r"\begin{tabular}") == 3 and "extended rows" in tex and "labelled variants" in tex


def test_table1_study_labels_every_row():
    study = load_study("table1")
    by = {r.label: r for r in study.rows}
    assert [r.group for r in study.rows[:4]] == ["paper"] * 4
    assert by["PA (authors' rho)"].paper_name == "PA" and by["PA (authors' rho)"].params == {
        "rho": "authors-lasa"}
    port = by["CLF-DM (authors' port)"]
    assert port.paper_name == "CLF-DM" and port.params["rho"] == "authors-lasa"
    assert {k[len("energy__"):]: v for k, v in port.params.items() if k.startswith("energy__")} == \
        WSAQF_AUTHORS_PORT
    assert {r.label for r in study.rows if r.group == "extended"} == {"lpv-ds", "sds-ef", "snds", "plyds",
                                                                       "bc"}
    assert all(r.variant for r in study.rows)
    fig10 = load_study("fig10")
    assert all(r.variant for r in fig10.rows)
    first = {r.method: r for r in reversed(fig10.rows)}  # each energy's first row
    assert first["nilc-energy"].params["objective"] == "own"
    assert first["wsaqf"].params["solver"] == "trust-constr"


@pytest.mark.slow
def test_pa_with_the_authors_rho_matches_their_snake_sea():
    # the authors' code scores the PA on Snake at SEA 142.4 with its own speed bound (145.9 with
    # eq. 57, gamma = 10); the learner at Table I's setting (seed 0) gives 142.41 (docs/table1.md)
    from dsbench import metrics, rollout
    from dsbench.study.configs import case_params

    snake = load_case("Snake", protocol="paper")
    pa = get_method("neum-ds", **case_params("neum-ds", "Snake"), rho="authors-lasa", random_state=0)
    pa.fit(snake)
    assert pa.ds_.rho.v == pytest.approx(0.101, abs=5e-4)
    sea = [metrics.sea(rollout(pa, tr.pos[0], tr.dt, tr.T - 1).path[:, 0], tr.pos)
           for tr in snake.trajectories]
    assert len(sea) == 6
    assert np.mean(sea) == pytest.approx(142.4, rel=0.03)
