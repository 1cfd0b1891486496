"""Gaussian-process regression of an original DS with the equilibrium pinned at the goal.

The NEUM paper's original ADS (Sec. IV-A, eq. 35-44): one zero-mean GP per output dimension with
the squared-exponential kernel of eq. (35), ``k_i(x, x') = s_i^2 exp(-1/2 (x-x')^T S_i^-1 (x-x'))``
(``S_i`` diagonal: one length scale per input axis, or one shared scalar), observation noise
``sigma_no``; then the noise-free pair (0, 0) is added to the data (eq. 38-40), which makes
``o(0) = 0`` and the posterior variance at 0 vanish (Proposition 6).

Hyperparameters ``s_i`` and ``S_i`` are fitted by maximum likelihood with scikit-learn's
``GaussianProcessRegressor`` (noise fixed, mean zero, no output normalisation, as eq. 35) on the
data with the pair (0, 0) appended at zero noise (a 1e-12 relative jitter; ``ml_with_origin``),
as the authors' code does; the noise is 0.5 x RMS velocity per output. The posterior with the
added point is built here in the block form of eq. (39) and (43), vectorised over query points:

    mu'(x)   = mu(x) - c(x) mu(0) / delta,        c(x) = k(x, 0) - k(x)^T (K + s_no^2 I)^-1 k(0)
    var'(x)  = var(x) - c(x)^2 / delta,           delta = c(0)

where ``mu``, ``var`` are the ordinary posterior of eq. (37). Since ``delta`` is computed by the
same code as ``c(0)``, ``mu'(0) = mu(0) (1 - c(0)/delta)`` is 0 to rounding of one product, and
``var'(0) = var(0) - delta = 0`` (``var(0)`` and ``delta`` are the same number).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial.distance import cdist
from sklearn.base import BaseEstimator
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Product
from sklearn.utils import check_random_state

from dsbench.api.base import NotFittedError, as_points

__all__ = ["EquilibriumGPR", "rms_noise"]


def _rbf_parts(k: Any, X: np.ndarray) -> tuple | None:
    """(s^2, length scales, X / l, 0 / l) when ``k`` is s^2 * RBF (eq. 35), else None.

    With them k(x, X) = s^2 exp(-1/2 cdist(x / l, X / l)) is evaluated with scikit-learn's own
    arithmetic (so bit for bit the same) without its per-call checks: the one-point control step
    spent most of its GPR time there (docs/performance.md).
    """
    if isinstance(k, Product) and isinstance(k.k1, ConstantKernel) and isinstance(k.k2, RBF):
        ls = np.squeeze(np.asarray(k.k2.length_scale, dtype=float))
        return float(k.k1.constant_value), ls, X / ls, np.zeros((1, X.shape[1])) / ls
    return None


class _DirectLikelihood:
    """Negative log marginal likelihood of eq. (36) and its gradient for k = s^2 RBF(l) with
    the noise ``alpha`` on the diagonal, in scikit-learn's parameters theta = log [s^2, l_1..l_p]
    (the same objective as ``GaussianProcessRegressor.log_marginal_likelihood``, tested).

    Written here because scikit-learn's gradient builds the (M, M, p) tensor dK/dtheta and
    K^-1 by a solve against the identity, which is most of a 7-D fit (docs/performance.md).
    Here, with W = a a^T - K^-1 (a = K^-1 y) and A = W o K_f (K_f the noise-free kernel):
    dL/dlog s^2 = 1/2 sum(A) and, with x~ = x / l,
    dL/dlog l_j = 1/2 sum_ik A_ik (x~_ij - x~_kj)^2 = sum_i x~_ij^2 (A 1)_i - x~_j^T A x~_j,
    so no (M, M, p) array: O(M^2 p) work after the Cholesky factor and LAPACK's inverse from it
    (``potri``). Inputs are centred first (the kernel depends on differences only)."""

    def __init__(self, X: np.ndarray, Y: np.ndarray, alpha: np.ndarray, ard: bool):
        self.Xc = X - X.mean(axis=0)
        self.Y = Y[:, None] if Y.ndim == 1 else Y
        self.alpha, self.ard = alpha, ard

    def __call__(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        from scipy.linalg import LinAlgError, cholesky
        from scipy.linalg.lapack import dpotri
        from scipy.spatial.distance import pdist, squareform

        s2, ls = np.exp(theta[0]), np.exp(theta[1:])
        Xs = self.Xc / ls
        Kf = s2 * squareform(np.exp(-0.5 * pdist(Xs, metric="sqeuclidean")))
        np.fill_diagonal(Kf, s2)
        K = Kf.copy()
        K[np.diag_indices_from(K)] += self.alpha
        try:
            L = cholesky(K, lower=True, check_finite=False)
        except LinAlgError:  # as scikit-learn: an infeasible theta has likelihood -inf
            return np.inf, np.zeros_like(theta)
        n, t = self.Y.shape
        a = cho_solve((L, True), self.Y, check_finite=False)
        lml = (-0.5 * float(np.sum(self.Y * a)) - t * float(np.sum(np.log(np.diag(L))))
               - 0.5 * t * n * np.log(2 * np.pi))
        Kinv, info = dpotri(L, lower=1)
        if info != 0:
            return np.inf, np.zeros_like(theta)
        Kinv = np.tril(Kinv) + np.tril(Kinv, -1).T
        A = (a @ a.T - t * Kinv) * Kf
        r = A.sum(axis=1)
        g_ls = np.sum(Xs**2 * r[:, None], axis=0) - np.sum(Xs * (A @ Xs), axis=0)
        if not self.ard:
            g_ls = np.array([g_ls.sum()])
        grad = np.concatenate([[0.5 * float(A.sum())], g_ls])
        return -lml, -grad

    def optimizer(self, obj_func, initial_theta, bounds):
        """scikit-learn's L-BFGS-B call (``GaussianProcessRegressor._constrained_optimization``)
        on this objective instead of ``obj_func``."""
        from scipy.optimize import minimize

        res = minimize(self, initial_theta, method="L-BFGS-B", jac=True, bounds=bounds)
        return res.x, res.fun


def rms_noise(Y: np.ndarray, factor: float = 0.5) -> float:
    """``factor`` x the RMS of the velocity components (the paper protocol's noise, docs/protocol.md)."""
    Y = np.asarray(Y, float)
    return float(factor * np.sqrt(np.mean(Y**2)))


class EquilibriumGPR(BaseEstimator):
    """GPR original DS ``o(x)`` with ``o(0) = 0`` (eq. 35-44); ``predict(X) -> (n, d)``.

    Parameters
    ----------
    noise : observation noise std ``sigma_no`` (absolute; scalar or one per output); ``None``
        uses ``noise_factor`` x RMS of the training velocities (all points, before any
        subsampling), per output if ``noise_per_output`` (the authors' code) else over all.
    noise_factor : see ``noise``; 0.5 in the paper protocol.
    noise_per_output : see ``noise``.
    ard : one length scale per input axis (``S_i`` diagonal) if True, else one scalar.
    per_dimension : one kernel (``s_i``, ``S_i``) per output dimension, as the paper's d_x GPRs;
        if False, one kernel fitted on all outputs jointly (sklearn's multi-output likelihood).
    ml_with_origin : the likelihood for the kernel hyperparameters includes the noise-free pair
        (0, 0) (the authors' code), else the data alone.
    optimize : fit kernel hyperparameters by maximum likelihood; otherwise keep the initial
        guess (length scales = per-axis std of X, s^2 = variance of the outputs).
    n_restarts : extra random restarts of the likelihood optimiser (sklearn's ``n_restarts_optimizer``).
    max_points : fit (and condition) on at most this many points, a seeded random subset.
    likelihood : how the likelihood and its gradient are evaluated for the optimiser:
        ``"direct"`` (the default: scikit-learn's objective, its gradient computed without
        scikit-learn's (M, M, p) tensor; 1.6-3x faster, equal to it to 1e-12) or ``"sklearn"``
        (scikit-learn's ``log_marginal_likelihood`` itself, the reference it is tested against; the
        optima agree to the optimiser's tolerance, not bit for bit).
    random_state : seed for the subset and the restarts.
    """

    def __init__(
        self,
        noise: Any = None,
        noise_factor: float = 0.5,
        noise_per_output: bool = True,
        ard: bool = True,
        per_dimension: bool = True,
        ml_with_origin: bool = True,
        optimize: bool = True,
        n_restarts: int = 0,
        max_points: int | None = None,
        likelihood: str = "direct",
        random_state: Any = None,
    ):
        self.noise = noise
        self.noise_factor = noise_factor
        self.noise_per_output = noise_per_output
        self.ard = ard
        self.per_dimension = per_dimension
        self.ml_with_origin = ml_with_origin
        self.optimize = optimize
        self.n_restarts = n_restarts
        self.max_points = max_points
        self.likelihood = likelihood
        self.random_state = random_state

    def decisive_params(self, n_rows: int) -> dict[str, Any]:
        """The hyperparameters that decide a fit on ``n_rows`` training points (the key of a
        shared fit, :func:`dsbench.models.components.shared_fit`): all of them, except that
        ``random_state`` is None when the fit never draws from it, i.e. when no subset is drawn
        (``max_points`` None or >= ``n_rows``) and the likelihood has no random restart
        (``n_restarts == 0`` or ``optimize=False``). Learners with different seeds then share
        one GPR, which a fresh fit gives bit for bit (``tests/test_components.py``)."""
        params = self.get_params(deep=False)
        subsets = self.max_points is not None and n_rows > int(self.max_points)
        restarts = bool(self.optimize) and int(self.n_restarts) > 0
        if not (subsets or restarts):
            params["random_state"] = None
        return params

    # --- fitting --------------------------------------------------------------------------------
    def _noise(self, Y: np.ndarray) -> np.ndarray:
        d_out = Y.shape[1]
        if self.noise is not None:
            sigma = np.broadcast_to(np.asarray(self.noise, dtype=float), (d_out,)).copy()
        elif self.noise_per_output:
            sigma = np.array([rms_noise(Y[:, i], self.noise_factor) for i in range(d_out)])
        else:
            sigma = np.full(d_out, rms_noise(Y, self.noise_factor))
        if not np.all(np.isfinite(sigma) & (sigma > 0)):
            raise ValueError(
                f"GPR noise must be positive (got {sigma}); with noise=None an output whose "
                "velocities are all zero has no noise scale: pass noise explicitly"
            )
        return sigma

    def fit(self, X, Y) -> EquilibriumGPR:
        """Fit on inputs X (M, d) and outputs Y (M, d); the pair (0, 0) is added (eq. 38)."""
        t0 = time.perf_counter()
        X = as_points(X, what="X")
        Y = np.asarray(Y, dtype=float)
        if Y.ndim == 1:
            Y = Y[:, None]
        if Y.shape[0] != X.shape[0]:
            raise ValueError(f"X has {X.shape[0]} rows but Y has {Y.shape[0]}")
        if X.shape[0] < 2:
            raise ValueError(f"GPR needs at least 2 training points, got {X.shape[0]}")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            raise ValueError("GPR training data has a non-finite value (NaN or inf)")
        if self.likelihood not in ("sklearn", "direct"):
            raise ValueError(f"likelihood must be 'sklearn' or 'direct', got {self.likelihood!r}")
        rng = check_random_state(self.random_state)
        # the noise comes from all the data, so subsampling does not change it
        sigma = self._noise(Y)
        if self.max_points is not None:
            if int(self.max_points) < 2:
                raise ValueError(f"max_points must be >= 2, got {self.max_points}")
            if X.shape[0] > self.max_points:
                idx = np.sort(rng.choice(X.shape[0], int(self.max_points), replace=False))
                X, Y = X[idx], Y[idx]
        d_in, d_out = X.shape[1], Y.shape[1]
        ls0 = np.maximum(X.std(axis=0), 1e-6 * max(float(np.abs(X).max()), 1e-12))
        if not self.ard:
            ls0 = float(np.mean(ls0))
        groups = [[i] for i in range(d_out)] if self.per_dimension else [list(range(d_out))]
        if self.ml_with_origin:  # the likelihood includes the noise-free pair (0, 0), as eq. (38)
            Xml, Yml = np.vstack([X, np.zeros((1, d_in))]), np.vstack([Y, np.zeros((1, d_out))])
        else:
            Xml, Yml = X, Y
        kernels, lml = [None] * d_out, []
        for g in groups:
            var0 = max(float(np.mean(Y[:, g] ** 2)), 1e-12)
            s2 = float(np.mean(sigma[g] ** 2))  # one noise per likelihood (shared kernel: mean)
            alpha = np.full(Xml.shape[0], s2)
            if self.ml_with_origin:
                alpha[-1] = 1e-12 * var0  # noise-free up to a jitter that keeps Cholesky stable
            k0 = ConstantKernel(var0, (1e-6 * var0, 1e6 * var0)) * RBF(
                ls0, (1e-4 * np.max(ls0), 1e3 * np.max(ls0))
            )
            optimizer = "fmin_l_bfgs_b" if self.optimize else None
            if self.optimize and self.likelihood == "direct":
                optimizer = _DirectLikelihood(Xml, Yml[:, g], alpha, bool(self.ard)).optimizer
            gp = GaussianProcessRegressor(
                kernel=k0,
                alpha=alpha,
                optimizer=optimizer,
                n_restarts_optimizer=int(self.n_restarts),
                normalize_y=False,
                random_state=rng.randint(2**31 - 1),
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                gp.fit(Xml, Yml[:, g] if len(g) > 1 else Yml[:, g[0]])
            lml.append(float(gp.log_marginal_likelihood_value_))
            for i in g:
                kernels[i] = gp.kernel_
        self.X_train_, self.noise_ = X, sigma
        self.kernels_ = kernels
        self.rbf_ = [_rbf_parts(k, X) for k in kernels]
        self.dim_, self.n_outputs_ = d_in, d_out
        # posterior pieces, per output: alpha = (K + s^2 I)^-1 y, w0 = (K + s^2 I)^-1 k(0)
        z = np.zeros((1, d_in))
        self.alpha_ = np.empty((X.shape[0], d_out))
        self.w0_ = np.empty((X.shape[0], d_out))
        self.chol_ = []
        self.mu0_ = np.empty(d_out)
        self.delta_ = np.empty(d_out)
        cache: dict[tuple, tuple] = {}
        for i, k in enumerate(kernels):
            key = (id(k), float(sigma[i]))
            if key not in cache:
                K = k(X)
                K[np.diag_indices_from(K)] += sigma[i] ** 2
                L = cho_factor(K, lower=True, check_finite=False)
                k0v = k(X, z)[:, 0]
                w0 = cho_solve(L, k0v, check_finite=False)
                cache[key] = (L, k0v, w0)
            L, k0v, w0 = cache[key]
            self.chol_.append(L)
            self.alpha_[:, i] = cho_solve(L, Y[:, i], check_finite=False)
            self.w0_[:, i] = w0
            self.mu0_[i] = k0v @ self.alpha_[:, i]
            self.delta_[i] = self._c(z, i, k0v[None, :])[0]
            if not self.delta_[i] > 0:
                raise RuntimeError(f"GPR output {i}: delta = {self.delta_[i]:.3e} <= 0 (eq. 42)")
        self.fit_info_ = {
            "time": time.perf_counter() - t0,
            "n_points": int(X.shape[0]),
            "noise": [float(s) for s in sigma],
            "log_marginal_likelihood": lml,
            "kernels": [str(k) for k in kernels],
        }
        return self

    # --- prediction -----------------------------------------------------------------------------
    def _check(self, X) -> np.ndarray:
        if not getattr(self, "dim_", None):
            raise NotFittedError("EquilibriumGPR is not fitted: call fit(X, Y) first")
        X = as_points(X, self.dim_)
        if not np.all(np.isfinite(X)):
            raise ValueError("GPR query points have a non-finite value")
        return X

    def _kx(self, X: np.ndarray, i: int, origin: bool = False) -> np.ndarray:
        """k_i(X, X_train) (or k_i(X, 0)), directly when the kernel is s^2 * RBF (``rbf_``)."""
        p = getattr(self, "rbf_", None)
        p = p[i] if p else None
        if p is None:
            return self.kernels_[i](X, np.zeros((1, self.dim_)) if origin else self.X_train_)
        s2, ls, Xs, zs = p
        return s2 * np.exp(-0.5 * cdist(X / ls, zs if origin else Xs, metric="sqeuclidean"))

    def _c(self, X: np.ndarray, i: int, Kx: np.ndarray) -> np.ndarray:
        """c(x) = k(x, 0) - k(x)^T (K + s^2 I)^-1 k(0)  (eq. 39, the correction's coefficient)."""
        kx0 = self._kx(X, i, origin=True)[:, 0]
        return kx0 - Kx @ self.w0_[:, i]

    def predict(self, X) -> np.ndarray:
        """Posterior mean with the pinned point, ``o(X)`` (n, d) (eq. 39)."""
        X = self._check(X)
        out = np.empty((X.shape[0], self.n_outputs_))
        Kx_prev, k_prev = None, None
        for i in range(self.n_outputs_):
            Kx = Kx_prev if self.kernels_[i] is k_prev else self._kx(X, i)
            mu = Kx @ self.alpha_[:, i]
            out[:, i] = mu - self._c(X, i, Kx) * (self.mu0_[i] / self.delta_[i])
            Kx_prev, k_prev = Kx, self.kernels_[i]
        return out

    __call__ = predict

    def _cholesky(self) -> list:
        """Cholesky factors of K_i + s_i^2 I, per output: those of ``fit``, or (after unpickling,
        which drops them) recomputed by the same operations, so the same numbers."""
        chol = self.__dict__.get("chol_")
        if chol is None:
            chol, done = [], {}
            for i, k in enumerate(self.kernels_):
                key = (id(k), float(self.noise_[i]))
                if key not in done:
                    K = k(self.X_train_)
                    K[np.diag_indices_from(K)] += self.noise_[i] ** 2
                    done[key] = cho_factor(K, lower=True, check_finite=False)
                chol.append(done[key])
            self.chol_ = chol
        return chol

    def __getstate__(self):
        """The pickled state without the M x M Cholesky factors (only ``predict_var`` needs them,
        :meth:`_cholesky` rebuilds them): a stored 7-D GPR is then ~0.2 MB instead of ~75 MB."""
        state = super().__getstate__()
        state.pop("chol_", None)
        return state

    def predict_var(self, X) -> np.ndarray:
        """Posterior variance with the pinned point (n, d); 0 at the origin (Prop. 6)."""
        X = self._check(X)
        out = np.empty((X.shape[0], self.n_outputs_))
        chol = self._cholesky()
        for i in range(self.n_outputs_):
            Kx = self._kx(X, i)
            kxx = np.diag(self.kernels_[i](X[:1]))[0]  # stationary kernel: k(x, x) = s^2
            v = cho_solve(chol[i], Kx.T, check_finite=False)
            var = kxx - np.sum(Kx * v.T, axis=1)
            c = self._c(X, i, Kx)
            out[:, i] = np.maximum(var - c**2 / self.delta_[i], 0.0)
        return out
