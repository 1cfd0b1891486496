"""SEDS: stable estimator of dynamical systems (Khansari-Zadeh & Billard, IEEE T-RO 2011).

The DS is a GMR with zero offsets, f(x) = sum_k h_k(x) A_k x (b_k = 0 puts the equilibrium at
the goal, eq. 19), learned under A_k + A_k^T negative definite (eq. 19), so V = |x|^2 decreases
along every solution: f is globally asymptotically stable at 0 (Theorem 1).

Parametrisation (as in Khansari-Zadeh's library, docs/learners.md, SEDS): priors are logistic
functions of free p_k renormalised to sum 1, mu_x^k free, Sigma_x^k = L_k L_k^T + tol I with L_k
lower triangular, A_k free (then mu_xdot^k = A_k mu_x^k and Sigma_xdotx^k = A_k Sigma_x^k). The
likelihood objective adds the conditional covariance Sigma_c^k = C_k C_k^T + tol I, so that
p(x, xdot) = sum_k pi_k N(x; mu_x^k, Sigma_x^k) N(xdot; A_k x, Sigma_c^k) (eq. 6 with b_k = 0).

Objectives: ``"mse"`` J = (1/2N) sum_i |f(x_i) - xdot_i|^2 (eq. 21, divided by the mean squared
speed so it is unit-free) and ``"likelihood"`` J = -(1/N) sum_i log p(x_i, xdot_i) (eq. 20).
Solvers: ``"trust-constr"`` (scipy, the NEUM paper's choice) with exact gradients (torch
autograd) and the constraint lambda_max(A_k + A_k^T) <= -2 delta per component, whose gradient is
v v^T-based (d lambda = v^T dB v); or ``"lbfgs"``, an exact reparametrisation
A_k = -(B_k B_k^T + delta I) + (S_k - S_k^T) that satisfies the constraint by construction.
After either solver any residual violation is removed by shifting A_k by a multiple of I (recorded
in ``fit_info_``), so the guarantee holds exactly for the returned model.

The same core fits CDSP (``dsbench.plugins.cdsp``), which learns a metric M with A_k^T M + M A_k < 0,
and tau-SEDS (``dsbench.plugins.tau_seds``), which fits SEDS in a transformed space.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import BFGS, NonlinearConstraint, minimize

from dsbench.api.base import DSLearner, as_points
from dsbench.api.params import POSITIVE, POSITIVE_INT, StrOptions
from dsbench.api.registry import register
from dsbench.models.gmr import GMR
from dsbench.plugins.quadratic import QuadraticEnergy

__all__ = ["SEDS", "SEDSModel", "fit_seds_model"]

_TOL_COV = 1e-6  # tol I added to every Cholesky covariance (Khansari's tol_mat_bias)


@dataclass
class SEDSModel:
    """A fitted SEDS/CDSP core in scaled coordinates x_hat = x / scale (velocities likewise)."""

    priors: np.ndarray  # (K,)
    means: np.ndarray  # (K, d) in scaled coordinates
    covs: np.ndarray  # (K, d, d) in scaled coordinates
    A: np.ndarray  # (K, d, d)
    M: np.ndarray  # (d, d) metric (I for SEDS)
    scale: float
    info: dict

    def __post_init__(self) -> None:
        self.gmr = GMR.from_linear(self.priors, self.means, self.covs, self.A)

    def velocity(self, X: np.ndarray) -> np.ndarray:
        """f(x) = sum_k h_k(x / scale) A_k x, batched."""
        return self.gmr.predict(X / self.scale) * self.scale

    def mixed_jacobian(self, X: np.ndarray) -> np.ndarray:
        """J(x) = sum_k h_k(x) A_k (the virtual-system Jacobian of partial contraction): (n, d, d)."""
        H = self.gmr.responsibilities(X / self.scale)
        return np.einsum("nk,kij->nij", H, self.A)

    def constraint_values(self) -> np.ndarray:
        """lambda_max(A_k^T M + M A_k) for every component (must be < 0)."""
        B = np.einsum("kji,jl->kil", self.A, self.M) + np.einsum("ij,kjl->kil", self.M, self.A)
        return np.linalg.eigvalsh(B)[:, -1]


# --- parameter vector -------------------------------------------------------------------------
class _Layout:
    def __init__(self, K: int, d: int, likelihood: bool, metric: bool, reparam: bool):
        self.K, self.d, self.likelihood, self.metric, self.reparam = K, d, likelihood, metric, reparam
        self.tri = np.tril_indices(d)
        nt = len(self.tri[0])
        sizes = [("p", K), ("mu", K * d), ("L", K * nt)]
        if reparam:
            sizes += [("B", K * nt), ("S", K * d * d)]
        else:
            sizes += [("A", K * d * d)]
        if likelihood:
            sizes += [("C", K * nt)]
        if metric:
            sizes += [("LM", nt)]
        self.slices, i = {}, 0
        for name, n in sizes:
            self.slices[name] = slice(i, i + n)
            i += n
        self.size = i

    def tri_to_mat(self, v, n: int):
        d = self.d
        out = v.new_zeros((n, d, d))
        out[:, self.tri[0], self.tri[1]] = v.reshape(n, -1)
        return out

    def mat_to_tri(self, L: np.ndarray) -> np.ndarray:
        return L[..., self.tri[0], self.tri[1]].reshape(-1)

    def unpack(self, th, delta: float):
        K, d = self.K, self.d
        s = self.slices
        eye = torch.eye(d, dtype=th.dtype)
        p = th[s["p"]]
        pri = torch.sigmoid(p)
        pri = pri / pri.sum()
        mu = th[s["mu"]].reshape(K, d)
        L = self.tri_to_mat(th[s["L"]], K)
        Sig = L @ L.transpose(1, 2) + _TOL_COV * eye
        if self.metric:
            LM = self.tri_to_mat(th[s["LM"]], 1)[0]
            M = LM @ LM.T + 1e-3 * eye
            M = M * (d / torch.trace(M))  # tr M = d: the constraints are scale invariant in M
        else:
            M = eye
        if self.reparam:
            Bm = self.tri_to_mat(th[s["B"]], K)
            Sm = th[s["S"]].reshape(K, d, d)
            MA = -(Bm @ Bm.transpose(1, 2) + delta * eye) + (Sm - Sm.transpose(1, 2))
            A = torch.linalg.solve(M, MA) if self.metric else MA
        else:
            A = th[s["A"]].reshape(K, d, d)
        C = None
        if self.likelihood:
            Cl = self.tri_to_mat(th[s["C"]], K)
            C = Cl @ Cl.transpose(1, 2) + _TOL_COV * eye
        return pri, mu, Sig, A, M, C


def _log_gauss(X, mu, Sig):
    """log N(X_i; mu_k, Sig_k): (n, K), torch."""
    d = X.shape[1]
    Lc = torch.linalg.cholesky(Sig)
    diff = X[:, None, :] - mu[None]  # (n, K, d)
    z = torch.linalg.solve_triangular(Lc[None], diff[..., None], upper=False)[..., 0]
    logdet = 2.0 * torch.log(torch.diagonal(Lc, dim1=1, dim2=2)).sum(1)
    return -0.5 * ((z * z).sum(-1) + logdet[None] + d * np.log(2 * np.pi))


def _objective(lay: _Layout, th, X, V, vnorm2: float, objective: str, delta: float, W=None):
    pri, mu, Sig, A, M, C = lay.unpack(th, delta)
    lp = _log_gauss(X, mu, Sig) + torch.log(pri)[None]
    AX = torch.einsum("kij,nj->nki", A, X)  # (n, K, d)
    if objective == "mse":
        H = torch.softmax(lp, dim=1)
        F = torch.einsum("nk,nki->ni", H, AX)
        R = F - V if W is None else torch.einsum("nij,nj->ni", W, F - V)
        return 0.5 * (R**2).sum(1).mean() / vnorm2
    # likelihood: p(x, xdot) = sum_k pi_k N(x; mu_k, Sig_k) N(xdot; A_k x, C_k)
    d = X.shape[1]
    Lc = torch.linalg.cholesky(C)
    r = V[:, None, :] - AX
    z = torch.linalg.solve_triangular(Lc[None], r[..., None], upper=False)[..., 0]
    logdet = 2.0 * torch.log(torch.diagonal(Lc, dim1=1, dim2=2)).sum(1)
    lv = -0.5 * ((z * z).sum(-1) + logdet[None] + d * np.log(2 * np.pi))
    return -torch.logsumexp(lp + lv, dim=1).mean()


def _constraints(lay: _Layout, th, delta: float):
    """lambda_max(A_k^T M + M A_k) per component (must be <= -2 delta)."""
    _, _, _, A, M, _ = lay.unpack(th, delta)
    B = A.transpose(1, 2) @ M + M @ A
    return torch.linalg.eigvalsh(B)[:, -1]


def _initial(X, V, K, random_state, likelihood: bool):
    """EM on [x; xdot] for the input Gaussians; A_k by responsibility-weighted least squares."""
    from sklearn.mixture import GaussianMixture

    gmm = GaussianMixture(K, covariance_type="full", reg_covar=1e-6, random_state=random_state)
    gmm.fit(np.hstack([X, V]))
    d = X.shape[1]
    g = GMR.from_gmm(gmm, d)
    H = g.responsibilities(X)
    A = np.empty((K, d, d))
    C = np.empty((K, d, d))
    lam = 1e-6 * np.trace(X.T @ X) / len(X)
    for k in range(K):
        w = H[:, k]
        Sxx = (X * w[:, None]).T @ X + lam * np.eye(d)
        Svx = (V * w[:, None]).T @ X
        A[k] = np.linalg.solve(Sxx.T, Svx.T).T
        R = V - X @ A[k].T
        C[k] = (R * w[:, None]).T @ R / max(w.sum(), 1e-12) + 1e-4 * np.eye(d)
    return gmm.weights_, gmm.means_[:, :d], gmm.covariances_[:, :d, :d], A, C


def _make_feasible(A: np.ndarray, M: np.ndarray, delta: float) -> tuple[np.ndarray, float]:
    """Shift A_k <- A_k - c_k M^-1 so that lambda_max(A_k^T M + M A_k) <= -2 delta."""
    Minv = np.linalg.inv(M)
    A = A.copy()
    shift = 0.0
    for k in range(len(A)):
        lam = np.linalg.eigvalsh(A[k].T @ M + M @ A[k])[-1]
        if lam > -2 * delta:
            c = 0.5 * (lam + 2 * delta) * (1 + 1e-9) + 1e-15
            A[k] = A[k] - c * Minv
            shift = max(shift, c)
    return A, shift


def fit_seds_model(
    X: np.ndarray,
    V: np.ndarray,
    n_components: int = 5,
    objective: str = "mse",
    solver: str = "trust-constr",
    learn_metric: bool = False,
    margin: float = 1e-3,
    max_iter: int = 300,
    random_state=None,
    error_metric: np.ndarray | None = None,
) -> SEDSModel:
    """Fit the SEDS core (or, with ``learn_metric``, the CDSP core) on points (X, V), goal at 0.

    Positions and velocities are divided by one scale (the largest |x|), so A_k is unchanged;
    ``margin`` sets delta = margin * (median |xdot| / |x|) in the constraint.
    ``error_metric`` (n, d, d), MSE only: the error of point i is measured as |W_i (f(x_i) - v_i)|
    (tau-SEDS uses W_i = J_tau(x_i)^-1, the error in the original space).
    """
    t0 = time.perf_counter()
    X, V = _checked_points(X, V, n_components, objective, solver)
    K, d = int(n_components), X.shape[1]
    scale = float(np.max(np.linalg.norm(X, axis=1)))
    if scale <= 0:
        raise ValueError("every training point is at the goal")
    Xs, Vs = X / scale, V / scale
    nx = np.linalg.norm(Xs, axis=1)
    keep = nx > 1e-9
    rate = float(np.median(np.linalg.norm(Vs[keep], axis=1) / nx[keep]))
    delta = margin * max(rate, 1e-12)
    Wt, vnorm2 = _error_weights(error_metric, Vs, objective)
    lik = objective == "likelihood"
    lay = _Layout(K, d, lik, learn_metric, solver == "lbfgs")
    th0 = _initial_parameters(lay, *_initial(Xs, Vs, K, random_state, lik), delta)
    Xt, Vt = torch.from_numpy(Xs), torch.from_numpy(Vs)

    def fun(th):
        t = torch.tensor(th, dtype=torch.float64, requires_grad=True)
        J = _objective(lay, t, Xt, Vt, vnorm2, objective, delta, Wt)
        (g,) = torch.autograd.grad(J, t)
        val = float(J.detach())
        if not np.isfinite(val):
            return 1e10, np.zeros_like(th)
        return val, g.numpy().copy()

    J0 = fun(th0)[0]
    res = _minimise(fun, th0, lay, delta, max_iter)
    th = res.x if np.isfinite(fun(res.x)[0]) else th0
    with torch.no_grad():
        pri, mu, Sig, A, M, _ = (None if v is None else v.numpy().copy()
                                 for v in lay.unpack(torch.tensor(th), delta))
    A, shift = _make_feasible(A, M, delta)
    info = {
        "objective_name": objective,
        "solver": solver,
        "initial_objective": float(J0),
        "objective": float(fun(th)[0]),
        "iterations": int(res.nit),
        "solver_status": str(res.message),
        "delta": delta,
        "final_feasibility_shift": float(shift),
        "scale": scale,
        "time": time.perf_counter() - t0,
    }
    return SEDSModel(pri, mu, Sig, A, M, scale, info)


def _checked_points(X, V, n_components, objective: str, solver: str) -> tuple[np.ndarray, np.ndarray]:
    """(X, V) as float arrays, or a ValueError naming what :func:`fit_seds_model` cannot use."""
    X = np.asarray(X, dtype=float)
    V = np.asarray(V, dtype=float)
    if X.ndim != 2 or X.shape != V.shape:
        raise ValueError(f"X and V must both be (n, d), got {X.shape} and {V.shape}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(V))):
        raise ValueError("SEDS training data has a non-finite value")
    if objective not in ("mse", "likelihood"):
        raise ValueError(f"objective must be 'mse' or 'likelihood', got {objective!r}")
    if solver not in ("trust-constr", "lbfgs"):
        raise ValueError(f"solver must be 'trust-constr' or 'lbfgs', got {solver!r}")
    K = int(n_components)
    if K < 1 or len(X) < 2 * K:
        raise ValueError(f"n_components={n_components} needs at least {2 * max(K, 1)} points, "
                         f"got {len(X)}")
    return X, V


def _error_weights(error_metric, Vs: np.ndarray, objective: str):
    """(W as a tensor or None, the mean squared (weighted) velocity that normalises the MSE)."""
    if error_metric is None:
        return None, float(np.mean(np.sum(Vs**2, axis=1))) + 1e-300
    n, d = Vs.shape
    W = np.asarray(error_metric, dtype=float)
    if W.shape != (n, d, d) or not np.all(np.isfinite(W)):
        raise ValueError(f"error_metric must be a finite ({n}, {d}, {d}) array, got {W.shape}")
    if objective != "mse":
        raise ValueError("error_metric applies to the 'mse' objective only")
    return (torch.from_numpy(W),
            float(np.mean(np.sum(np.einsum("nij,nj->ni", W, Vs) ** 2, axis=1))) + 1e-300)


def _initial_parameters(lay: _Layout, pri0, mu0, S0, A0, C0, delta: float) -> np.ndarray:
    """The parameter vector of the initial mixture, its A_k made feasible first (metric I)."""
    K, d = lay.K, lay.d
    A0, _ = _make_feasible(A0, np.eye(d), delta)
    th0 = np.zeros(lay.size)
    s = lay.slices
    # logistic priors: p_k = logit(pi_k / max pi)
    q = np.clip(pri0 / pri0.max(), 1e-6, 1 - 1e-6)
    th0[s["p"]] = np.log(q / (1 - q))
    th0[s["mu"]] = mu0.reshape(-1)
    th0[s["L"]] = lay.mat_to_tri(np.linalg.cholesky(S0 - 0.999 * _TOL_COV * np.eye(d)))
    if lay.reparam:
        Bs = np.empty((K, d, d))
        for k in range(K):
            Sym = -0.5 * (A0[k] + A0[k].T) - delta * np.eye(d)
            w, U = np.linalg.eigh(Sym)
            Bs[k] = np.linalg.cholesky(U @ np.diag(np.maximum(w, 1e-10)) @ U.T + 1e-12 * np.eye(d))
        th0[s["B"]] = lay.mat_to_tri(Bs)
        th0[s["S"]] = (0.25 * (A0 - np.transpose(A0, (0, 2, 1)))).reshape(-1)
    else:
        th0[s["A"]] = A0.reshape(-1)
    if lay.likelihood:
        th0[s["C"]] = lay.mat_to_tri(np.linalg.cholesky(C0))
    if lay.metric:
        th0[s["LM"]] = lay.mat_to_tri(np.sqrt(1 - 1e-3) * np.eye(d))
    return th0


def _minimise(fun, th0: np.ndarray, lay: _Layout, delta: float, max_iter: int):
    """scipy's result: L-BFGS-B on the reparametrised (unconstrained) layout, else trust-constr
    under A_k^T M + M A_k <= -2 delta."""
    if lay.reparam:
        return minimize(fun, th0, jac=True, method="L-BFGS-B", options={"maxiter": max_iter})

    def cfun(th):
        return _constraints(lay, torch.tensor(th, dtype=torch.float64), delta).numpy()

    def cjac(th):
        t = torch.tensor(th, dtype=torch.float64)
        return torch.autograd.functional.jacobian(lambda u: _constraints(lay, u, delta), t).numpy()

    con = NonlinearConstraint(cfun, -np.inf, -2 * delta, jac=cjac, hess=BFGS())
    return minimize(fun, th0, jac=True, hess=BFGS(), method="trust-constr", constraints=[con],
                    options={"maxiter": max_iter, "gtol": 1e-8, "xtol": 1e-10})


@register("seds")
class SEDS(DSLearner):
    """SEDS: GMR with A_k + A_k^T negative definite (Khansari-Zadeh & Billard 2011), V = |x|^2.

    Trained on the protocol's DS points (``demos.ds_data()``).
    """

    default_guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})
    conformance_params = {"n_components": 2, "max_iter": 60}
    _parameter_constraints = {
        "n_components": [POSITIVE_INT],
        "objective": [StrOptions({"mse", "likelihood"})],
        "solver": [StrOptions({"trust-constr", "lbfgs"})],
        "margin": [POSITIVE],  # delta > 0: A_k + A_k^T strictly negative definite
        "max_iter": [POSITIVE_INT],
        "random_state": ["random_state"],
    }

    def __init__(self, n_components: int = 5, objective: str = "mse", solver: str = "trust-constr",
                 margin: float = 1e-3, max_iter: int = 300, random_state=None):
        self.n_components = n_components
        self.objective = objective
        self.solver = solver
        self.margin = margin
        self.max_iter = max_iter
        self.random_state = random_state

    #: learn a metric M with the mixture (CDSP) instead of M = I (SEDS)
    _learn_metric = False

    def fit(self, demos) -> SEDS:
        self._validate_hyperparameters()
        X, V = demos.ds_data()
        self.model_ = fit_seds_model(X, V, self.n_components, self.objective, self.solver,
                                     learn_metric=self._learn_metric, margin=self.margin,
                                     max_iter=self.max_iter, random_state=self.random_state)
        self.A_ = self.model_.A
        self.dim_ = demos.d
        if self._learn_metric:
            self.M_ = self.model_.M
        self.energy_ = QuadraticEnergy(P=getattr(self, "M_", None)).fit(demos)
        self.fit_info_ = dict(self.model_.info)
        return self

    def velocity(self, X) -> np.ndarray:
        self._check_fitted()
        return self.model_.velocity(as_points(X, self.dim_))

    def _one_point_step(self):
        """f(x) = scale * GMR(x / scale) at one point (eq. 7-9), by the shared GMR kernel."""
        from dsbench.models.onepoint import as_point, gmr_step

        f, sc, d = gmr_step(self.model_.gmr), self.model_.scale, self.dim_
        return lambda x: f(as_point(x, d) / sc) * sc
