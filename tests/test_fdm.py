"""FDM (Perrin & Schlehuber-Caissier 2016): exact inverse, invertibility bound, Phi(0) = 0,
unique minimum of V = |Phi^-1|^2, exact gradients, and the pulled-back stable DS."""

import numpy as np
import pytest

from dsbench import metrics
from dsbench.data.catalogue import load_case
from dsbench.models.compiled import translations_inverse_rows
from dsbench.plugins.fdm import FDM, FDMDS, RHO_MAX_COEF
from dsbench.scoring.rollout import rollout


@pytest.fixture(scope="module")
def snake():
    demos = load_case("Snake", "paper")
    return demos, FDM(n_translations=60).fit(demos)


@pytest.fixture(scope="module")
def spiral():
    demos = load_case("TinySpiral2D", "all-demos")
    return demos, FDM(n_translations=40, multi_demo="all").fit(demos)


def _random_fdm(seed, d=2, K=25):
    """An FDM with random translations, each at a random fraction of its invertibility bound."""
    rng = np.random.default_rng(seed)
    e = FDM()
    v = rng.normal(size=(K, d))
    e.v_ = v
    e.c_ = rng.normal(size=(K, d))
    e.rho_ = rng.uniform(0.0, 0.99, size=K) * RHO_MAX_COEF / np.linalg.norm(v, axis=1)
    e.scale_, e.rate_, e.dim_ = 1.0, 1.0, d
    # end matching by hand: one more step centred at Phi(0) with v = -Phi(0)
    p = e.forward(np.zeros((1, d)))[0]
    e.v_ = np.vstack([v, -p])
    e.c_ = np.vstack([e.c_, p])
    e.rho_ = np.append(e.rho_, 0.5 * RHO_MAX_COEF / np.linalg.norm(p))
    return e


def test_one_translation_inverse_is_exact():
    rng = np.random.default_rng(0)
    c, v = rng.normal(size=2), rng.normal(size=2)
    rho = 0.999 * RHO_MAX_COEF / np.linalg.norm(v)  # close to the bound: the hard case
    X = rng.normal(size=(2000, 2)) * 2
    Y = X + np.exp(-(rho**2) * np.sum((X - c) ** 2, axis=1))[:, None] * v
    np.testing.assert_allclose(translations_inverse_rows(Y, np.array([rho]), c[None], v[None]), X, atol=1e-12)


def test_a_points_inverse_energy_and_velocity_do_not_depend_on_its_batch():
    # point by point in compiled code: a row's value is the same bits alone and in any batch
    e = _random_fdm(3, d=3)
    ds = FDMDS()
    ds.energy_, ds.rate_, ds.dim_ = e, 0.7, 3
    X = np.random.default_rng(4).normal(size=(50, 3)) * 2
    for f in (e.inverse, e.energy, e.grad, ds.velocity):
        whole = f(X)
        alone = np.concatenate([np.atleast_1d(f(X[i:i + 1])) for i in range(len(X))])
        assert np.array_equal(whole.ravel(), alone.ravel())
        assert np.array_equal(f(X[::-1]), whole[::-1])


def test_invertibility_bound_is_tight():
    # det D psi = 1 - 2 rho^2 k (x - c)^T v has minimum 1 - sqrt(2) e^{-1/2} rho |v| over x
    # (|v| = 1 along the first axis, x - c = s v)
    s = np.linspace(-5, 5, 200001)
    for frac, sign in [(0.99, 1), (1.01, -1)]:
        rho = frac * RHO_MAX_COEF
        det = 1 - 2 * rho**2 * np.exp(-(rho**2) * s**2) * s
        assert np.sign(det.min()) == sign


@pytest.mark.parametrize("seed", range(3))
def test_random_fdm_round_trip_and_unique_minimum(seed):
    e = _random_fdm(seed, d=2 + seed % 2)
    d = e.dim_
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(500, d)) * 3
    np.testing.assert_allclose(e.inverse(e.forward(X)), X, atol=1e-8)
    assert np.abs(e.forward(np.zeros((1, d)))).max() < 1e-14
    _unique_minimum(e, d, 1.0, rng)


def _unique_minimum(e, d, scale, rng):
    assert e.energy(np.zeros((1, d)))[0] < 1e-24 * scale**2
    assert np.linalg.norm(e.grad(np.zeros((1, d)))) < 1e-10
    X = rng.normal(size=(400, d)) * scale * rng.uniform(1e-3, 4, size=(400, 1))
    assert np.all(e.energy(X) > 0)
    assert np.all(np.linalg.norm(e.grad(X), axis=1) > 0)
    U = rng.normal(size=(30, d))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    r = scale * np.geomspace(1e-3, 4, 60)
    G = e.grad((r[None, :, None] * U[:, None, :]).reshape(-1, d))
    assert np.all(np.linalg.norm(G, axis=1) > 0)


def test_fitted_fdm_properties(snake):
    demos, e = snake
    rng = np.random.default_rng(1)
    X = rng.uniform(*demos.box(3), size=(1000, 2))
    np.testing.assert_allclose(e.inverse(e.forward(X)), X, atol=1e-8)
    assert np.abs(e.forward(np.zeros((1, 2)))).max() < 1e-9 * demos.x_max
    assert np.all(e.rho_ * np.linalg.norm(e.v_, axis=1) < RHO_MAX_COEF)
    assert np.all(e.rho_ * np.linalg.norm(e.v_, axis=1) <= e.margin * RHO_MAX_COEF * (1 + 1e-12))
    _unique_minimum(e, 2, demos.x_max, rng)


@pytest.mark.parametrize("which", ["random", "fitted"])
def test_gradient_matches_finite_differences(which, snake):
    demos, fitted = snake
    e = _random_fdm(4) if which == "random" else fitted
    scale = 1.0 if which == "random" else demos.x_max
    X = np.random.default_rng(2).normal(size=(30, 2)) * scale
    h = 1e-6 * scale
    num = np.stack([(e.energy(X + h * np.eye(2)[j]) - e.energy(X - h * np.eye(2)[j])) / (2 * h)
                    for j in range(2)], axis=1)
    np.testing.assert_allclose(e.grad(X), num, rtol=1e-5, atol=1e-7 * np.abs(num).max())


def test_jacobian_vector_matches_finite_differences(snake):
    demos, e = snake
    rng = np.random.default_rng(3)
    X, U = rng.normal(size=(20, 2)) * demos.x_max, rng.normal(size=(20, 2))
    h = 1e-6 * demos.x_max
    num = (e.forward(X + h * U) - e.forward(X - h * U)) / (2 * h)
    np.testing.assert_allclose(e.jacobian_vector(X, U), num, rtol=1e-5, atol=1e-8)


def test_matching_improves_on_the_straight_line(snake):
    demos, e = snake
    # the mean demo is matched much better by Phi(line) than by the line itself
    assert e.fit_info_["max_match_error"] < 0.2 * demos.x_max
    assert e.fit_info_["translations"] == 61  # K greedy steps + the end-matching step


def test_e1_close_to_zero_on_the_straight_case():
    demos = load_case("TinyStraight2D", "all-demos")
    e = FDM(n_translations=40, multi_demo="all").fit(demos)
    assert np.mean([metrics.e1(e, tr.pos, tr.vel) for tr in demos]) < 1e-3


def test_fdm_ds_decreases_energy_and_reaches_goal(spiral):
    demos, _ = spiral
    ds = FDMDS(energy=FDM(n_translations=40, multi_demo="all", source="exponential",
                          samples="ds")).fit(demos)
    X = np.random.default_rng(5).uniform(*demos.box(3), size=(300, 2))
    # dV/dt = grad V . J g = 2 x^T (-c x) < 0 exactly
    x = ds.energy_.inverse(X)
    vdot = np.sum(ds.energy_.grad(X) * ds.velocity(X), axis=1)
    np.testing.assert_allclose(vdot, -2 * ds.rate_ * np.sum(x**2, axis=1) / demos.x_max**2, rtol=1e-6)
    assert np.linalg.norm(ds.velocity(np.zeros((1, 2)))) < 1e-12 * demos.v_max  # Phi(0) = 0 to roundoff
    res = rollout(ds, X[:20], demos[0].dt, 4000, tol=0.01 * demos.x_max)
    assert res.counts()["reached"] == 20


def test_bad_settings_are_rejected(snake):
    demos, _ = snake
    with pytest.raises(ValueError, match="fair"):
        FDM(objective="fair").fit(demos)
    with pytest.raises(ValueError, match="multi_demo='all'"):
        FDM().fit(load_case("TinySpiral2D", "all-demos"))  # opposite demos cancel in the mean
    with pytest.raises(ValueError, match="margin"):
        FDM(margin=1.2).fit(demos)


def test_single_point_path_matches_the_batched_one(snake):
    # one point (a rollout step) goes through a plain-float path; it must agree with the batch
    demos, e = snake
    rng = np.random.default_rng(7)
    X = rng.uniform(*demos.box(3), size=(50, 2))
    U = rng.normal(size=(50, 2))
    np.testing.assert_allclose(np.vstack([e.inverse(x) for x in X]), e.inverse(X), rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.vstack([e.jacobian_vector(X[i], U[i]) for i in range(50)]),
                               e.jacobian_vector(X, U), rtol=1e-12, atol=1e-12)
