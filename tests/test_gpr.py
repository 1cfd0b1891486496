"""EquilibriumGPR: Proposition 6 (o(0) = 0, zero variance at 0) and brute-force cross-checks."""

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor

from dsbench.api.base import NotFittedError
from dsbench.data.catalogue import load_case
from dsbench.models.gpr import EquilibriumGPR, rms_noise


def _data(n=80, d=2, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-3, 3, size=(n, d))
    Y = np.column_stack([np.sin(X[:, 0]) + X[:, -1], np.cos(X[:, -1]) * X[:, 0]] + [X[:, 0]] * (d - 2))
    Y = Y + 0.05 * rng.normal(size=Y.shape) + 0.7  # an offset so the plain GP has o(0) != 0
    return X, Y


def _brute(gp, X, Y, i):
    """Posterior mean and variance of output i with (0, 0) appended, by a direct solve of eq. (40)."""
    k = gp.kernels_[i]
    Xa = np.vstack([gp.X_train_, np.zeros((1, gp.dim_))])
    Ka = k(Xa)
    Ka[np.arange(len(gp.X_train_)), np.arange(len(gp.X_train_))] += gp.noise_[i] ** 2  # none on (0,0)
    ya = np.concatenate([Y[:, i], [0.0]])
    kx = k(X, Xa)
    mean = kx @ np.linalg.solve(Ka, ya)
    var = np.diag(k(X)) - np.sum(kx * np.linalg.solve(Ka, kx.T).T, axis=1)
    return mean, var


@pytest.mark.parametrize("per_dimension,ard", [(True, True), (False, True), (True, False)])
def test_prop6_equilibrium_and_zero_variance(per_dimension, ard):
    X, Y = _data()
    gp = EquilibriumGPR(per_dimension=per_dimension, ard=ard, random_state=0).fit(X, Y)
    o0 = gp.predict(np.zeros((1, 2)))
    assert np.max(np.abs(o0)) <= 1e-10
    var0 = gp.predict_var(np.zeros((1, 2)))
    s2 = np.array([np.diag(k(np.zeros((1, 2))))[0] for k in gp.kernels_])
    assert np.all(var0 <= 1e-12 * s2)
    # and away from 0 the variance is positive and the mean is not pinned
    Xq = np.random.default_rng(1).uniform(-3, 3, size=(50, 2))
    assert np.all(gp.predict_var(Xq) > 0)
    assert np.max(np.abs(gp.predict(Xq))) > 0.1


def test_block_form_matches_direct_solve_of_augmented_system():
    X, Y = _data(60)
    gp = EquilibriumGPR(random_state=0).fit(X, Y)
    Xq = np.vstack([np.random.default_rng(2).uniform(-4, 4, size=(30, 2)), np.zeros((1, 2))])
    M, V = gp.predict(Xq), gp.predict_var(Xq)
    for i in range(2):
        m, v = _brute(gp, Xq, Y, i)
        np.testing.assert_allclose(M[:, i], m, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(V[:, i], np.maximum(v, 0), rtol=1e-6, atol=1e-8)


def test_equals_sklearn_posterior_with_noise_free_origin_appended():
    """eq. (38): the same as sklearn's GP on the data plus (0, 0) with zero noise on that point;
    the plain posterior (without the point) is not 0 at the origin here, so the pinning matters."""
    X, Y = _data(60)
    gp = EquilibriumGPR(random_state=0).fit(X, Y)
    Xa = np.vstack([X, np.zeros((1, 2))])
    Xq = np.random.default_rng(4).uniform(-4, 4, size=(20, 2))
    for i in range(2):
        alpha = np.r_[np.full(len(X), gp.noise_[i] ** 2), 0.0]
        ref = GaussianProcessRegressor(gp.kernels_[i], alpha=alpha, optimizer=None)
        ref.fit(Xa, np.r_[Y[:, i], 0.0])
        np.testing.assert_allclose(gp.predict(Xq)[:, i], ref.predict(Xq), rtol=1e-7, atol=1e-8)
        plain = GaussianProcessRegressor(gp.kernels_[i], alpha=gp.noise_[i] ** 2, optimizer=None)
        plain.fit(X, Y[:, i])
        assert abs(float(plain.predict(np.zeros((1, 2)))[0])) > 0.05


def test_lasa_paper_protocol_noise_and_subsampling():
    demos = load_case("Snake", "paper")
    X, Y = demos.ds_data()
    gp = EquilibriumGPR(max_points=250, random_state=3).fit(X, Y)
    assert gp.fit_info_["n_points"] == 250
    np.testing.assert_allclose(gp.noise_, 0.5 * np.sqrt(np.mean(Y**2, axis=0)))  # per output
    assert gp.noise_[1] == rms_noise(Y[:, 1], 0.5)
    shared = EquilibriumGPR(noise_per_output=False, optimize=False, max_points=50).fit(X, Y)
    np.testing.assert_allclose(shared.noise_, 0.5 * np.sqrt(np.mean(Y**2)))
    assert np.max(np.abs(gp.predict(np.zeros(2)))) <= 1e-10
    # reproduces the demo velocities far better than predicting 0
    err = np.sqrt(np.mean((gp.predict(X) - Y) ** 2))
    assert err < 0.5 * np.sqrt(np.mean(Y**2))
    again = EquilibriumGPR(max_points=250, random_state=3).fit(X, Y)
    np.testing.assert_array_equal(again.X_train_, gp.X_train_)


def test_bad_input_is_named():
    X, Y = _data(20)
    with pytest.raises(NotFittedError):
        EquilibriumGPR().predict(X)
    Xn = X.copy()
    Xn[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        EquilibriumGPR().fit(Xn, Y)
    with pytest.raises(ValueError, match="rows"):
        EquilibriumGPR().fit(X, Y[:-1])
    with pytest.raises(ValueError, match="noise"):
        EquilibriumGPR().fit(X, np.zeros_like(Y))
    gp = EquilibriumGPR(optimize=False).fit(X, Y)
    with pytest.raises(ValueError, match="columns"):
        gp.predict(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        gp.predict(np.array([[np.inf, 0.0]]))


@pytest.mark.parametrize("d,ard,n_out", [(2, True, 1), (3, False, 1), (7, True, 1), (3, True, 2)])
def test_direct_likelihood_is_sklearns_objective_and_gradient(d, ard, n_out):
    """The "direct" likelihood against scikit-learn's log_marginal_likelihood (value and
    analytic gradient) at random hyperparameters, with the noise-free origin's jitter."""
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    from dsbench.models.gpr import _DirectLikelihood

    rng = np.random.default_rng(d)
    X = rng.normal(size=(60, d)) + 3.0
    Y = rng.normal(size=(60, n_out))
    alpha = np.full(60, 0.1)
    alpha[-1] = 1e-10
    k = ConstantKernel(1.0) * RBF(np.ones(d) if ard else 1.0)
    gp = GaussianProcessRegressor(k, alpha=alpha, optimizer=None).fit(X, Y if n_out > 1 else Y[:, 0])
    direct = _DirectLikelihood(X, Y, alpha, ard)
    for _ in range(3):
        theta = 0.5 * rng.normal(size=k.theta.shape)
        lml, grad = gp.log_marginal_likelihood(theta, eval_gradient=True)
        value, g = direct(theta)
        assert -value == pytest.approx(lml, rel=1e-12)
        np.testing.assert_allclose(-g, grad, rtol=0, atol=1e-12 * np.max(np.abs(grad)))


def test_direct_likelihood_fits_the_same_gpr():
    """The default (direct) and the scikit-learn reference reach the same GPR."""
    X, Y = load_case("TinySpiral2D", protocol="paper").ds_data()
    ref = EquilibriumGPR(likelihood="sklearn").fit(X, Y)
    fast = EquilibriumGPR(likelihood="direct").fit(X, Y)
    np.testing.assert_allclose(fast.fit_info_["log_marginal_likelihood"],
                               ref.fit_info_["log_marginal_likelihood"], rtol=1e-10)
    np.testing.assert_allclose(fast.predict(X), ref.predict(X), rtol=0,
                               atol=1e-8 * np.max(np.abs(ref.predict(X))))
    with pytest.raises(ValueError, match="likelihood"):
        EquilibriumGPR(likelihood="exact").fit(X, Y)
