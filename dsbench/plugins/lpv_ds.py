"""LPV-DS: GMM-based linear parameter varying DS (Figueroa & Billard, CoRL 2018).

The DS is a mixture of linear systems around the goal x* (the origin in dsbench),

    f(x) = sum_k gamma_k(x) A_k (x - x*),                                         (eq. 6)

where gamma_k(x) = pi_k N(x; mu_k, Sigma_k) / sum_j pi_j N(x; mu_j, Sigma_j) are the posterior
responsibilities of a Gaussian mixture over positions. Learning is decoupled: first the mixture,
then the A_k by a semidefinite program that minimises the velocity error on the training points
subject to one of the paper's two Lyapunov conditions (eq. 10-11):

- ``constraint="qlf"``: A_k + A_k^T <= -2 delta I for every k, so V(x) = |x|^2 decreases along
  f: dV/dt = x^T (J(x) + J(x)^T) x <= -2 delta |x|^2 with J(x) = sum_k gamma_k(x) A_k
  (global asymptotic stability, Theorem 1 of the paper).
- ``constraint="pqlf"``: A_k^T P + P A_k <= -2 delta I with P > 0 fixed beforehand, so
  V(x) = x^T P x certifies the same. P is estimated from the data first, as in the authors'
  ds-opt code: the single-quadratic case of Khansari-Zadeh's energy learning (minimise the
  squared cosine between grad V and the demonstrated velocity where they point the same way,
  w = 1e-4 where they do not; lambda_min(P) >= 0.1 and |P|_F^2 = 2), solved with SLSQP.

Solver: cvxpy with Clarabel (interior point; SCS selectable). After the solve every A_k is
checked; a residual violation of the condition (numerical) is removed by shifting A_k by a
multiple of I, recorded in ``fit_info_["feasibility_shift"]``, so the returned model satisfies
its condition exactly.

The number of components is chosen by a criterion over K = 1..max_components with scikit-learn's
``GaussianMixture`` (full covariances, k-means++ starts): ``k_selection="bic"`` (the minimum BIC)
or ``"bic-knee"`` (the knee of the BIC curve, the point farthest below the chord from K = 1 to
K = max_components, as the authors' model selection reads the curve). The paper's
physically-consistent mixture (``gmm="pc-gmm"``: a distance-dependent Chinese restaurant process
prior with a position-and-direction similarity, sampled by collapsed Gibbs sampling) is not
implemented: only ``gmm="standard"`` is available, and asking for ``"pc-gmm"`` raises.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from scipy.optimize import minimize
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from dsbench.api.base import DSLearner, as_points
from dsbench.api.params import (
    NON_NEGATIVE,
    POSITIVE,
    POSITIVE_INT,
    StrOptions,
    invalid_parameter,
)
from dsbench.api.registry import register
from dsbench.plugins.quadratic import QuadraticEnergy
from dsbench.plugins.wsaqf import khansari_cost

__all__ = ["LPVDS", "estimate_lyapunov_matrix", "select_components", "solve_lpv_matrices"]

_GMMS = ("standard", "pc-gmm")
_SELECTIONS = ("bic", "bic-knee")
_CONSTRAINTS = ("qlf", "pqlf")
_OBJECTIVES = ("auto", "norm", "squared")
_SOLVERS = ("CLARABEL", "SCS")
_P_EIG_FLOOR = 0.1  # lambda_min(P) >= 0.1 with |P|_F^2 = 2 (authors' tol_mat_bias)


# --- mixture --------------------------------------------------------------------------------
def _knee(values: np.ndarray) -> int:
    """Index of the point farthest below the chord joining the first and last points (both axes
    scaled to [0, 1]); 0 when the curve has fewer than three points or no point lies below it."""
    n = len(values)
    if n < 3:
        return int(np.argmin(values))
    x = np.linspace(0.0, 1.0, n)
    span = float(np.ptp(values))
    if span <= 0:
        return 0
    y = (values - values.min()) / span
    chord = y[0] + (y[-1] - y[0]) * x
    below = chord - y
    return int(np.argmax(below)) if below.max() > 0 else int(np.argmin(values))


def select_components(Xs: np.ndarray, max_components: int, k_selection: str, n_init: int,
                      reg_covar: float, random_state) -> tuple[GaussianMixture, np.ndarray]:
    """Fit GaussianMixture for K = 1..max_components; return the selected model and the BIC curve."""
    K_max = int(min(max_components, len(Xs)))
    models, bic = [], []
    for K in range(1, K_max + 1):
        g = GaussianMixture(n_components=K, covariance_type="full", reg_covar=reg_covar,
                            n_init=n_init, init_params="k-means++", random_state=random_state)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            g.fit(Xs)
        models.append(g)
        bic.append(g.bic(Xs))
    bic = np.asarray(bic)
    i = int(np.argmin(bic)) if k_selection == "bic" else _knee(bic)
    return models[i], bic


# --- P for the P-QLF --------------------------------------------------------------------------
def estimate_lyapunov_matrix(Xs: np.ndarray, Vs: np.ndarray, w: float = 1e-4,
                             max_iter: int = 500) -> tuple[np.ndarray, dict]:
    """P > 0 that best aligns grad V = 2 P x with the demonstrated velocities.

    Minimises Khansari-Zadeh's cost J(P) = sum_{psi>0} psi^2 - w sum_{psi<=0} psi^2 with
    psi_i = cos(grad V(x_i), xdot_i), subject to lambda_i(P) >= 0.1 and |P|_F^2 = 2 (the authors'
    single-quadratic energy learning for the P-QLF; J is scale invariant in P, the equality fixes
    the scale and the eigenvalue floor bounds the condition number). SLSQP with exact gradients:
    dJ/dP from the chain rule through G = 2 X P, d lambda_i = v_i^T dP v_i. Returns P scaled to
    trace d (so delta means the same as for the QLF, where P = I) and diagnostics.
    """
    n, d = Xs.shape
    iu = np.triu_indices(d)
    off = (iu[0] != iu[1]).astype(float)

    def unpack(p):
        P = np.zeros((d, d))
        P[iu] = p
        return P + np.triu(P, 1).T

    def to_vec(M):  # gradient w.r.t. the free upper-triangle entries of a symmetric matrix
        return M[iu] + off * M.T[iu]

    def obj(p):
        P = unpack(p)
        J, H = khansari_cost(2.0 * Xs @ P, Vs, w)
        dP = 2.0 * Xs.T @ H  # dJ/dP for G = 2 X P (P symmetric)
        return J / n, to_vec(0.5 * (dP + dP.T)) / n

    def eig_con(p):
        return np.linalg.eigvalsh(unpack(p)) - _P_EIG_FLOOR

    def eig_jac(p):
        _, U = np.linalg.eigh(unpack(p))
        return np.stack([to_vec(np.outer(U[:, i], U[:, i])) for i in range(d)])

    def fro_con(p):
        P = unpack(p)
        return np.array([np.sum(P * P) - 2.0])

    def fro_jac(p):
        return to_vec(2.0 * unpack(p))[None, :]

    p0 = (np.sqrt(2.0 / d) * np.eye(d))[iu]
    res = minimize(obj, p0, jac=True, method="SLSQP",
                   constraints=[{"type": "ineq", "fun": eig_con, "jac": eig_jac},
                                {"type": "eq", "fun": fro_con, "jac": fro_jac}],
                   options={"maxiter": int(max_iter), "ftol": 1e-10})
    P = unpack(res.x)
    lam = np.linalg.eigvalsh(P)
    if not np.all(np.isfinite(P)) or lam.min() <= 0:
        raise RuntimeError(f"P estimation failed ({res.message}); eigenvalues {lam}")
    J0 = obj(p0)[0]
    info = {"P_objective": float(res.fun), "P_objective_identity": float(J0),
            "P_status": str(res.message), "P_iterations": int(res.nit),
            "P_condition": float(lam.max() / lam.min())}
    return P * (d / np.trace(P)), info


# --- the SDP ----------------------------------------------------------------------------------
def solve_lpv_matrices(Xs: np.ndarray, Vs: np.ndarray, H: np.ndarray, P: np.ndarray,
                       delta: float, objective: str, solver: str) -> tuple[np.ndarray, dict]:
    """A_k (K, d, d) minimising the velocity error subject to A_k^T P + P A_k <= -2 delta I.

    The prediction is linear in the stacked unknowns: f(x_i) = Phi_i W with
    Phi_i = [gamma_1(x_i) x_i^T, ..., gamma_K(x_i) x_i^T] and W = [A_1^T; ...; A_K^T].
    ``objective="norm"``: sum_i |f(x_i) - xdot_i| (second-order cone per point);
    ``"squared"``: sum_i |f(x_i) - xdot_i|^2, reduced by a thin QR of Phi to K d rows (the
    same minimiser, a much smaller problem).
    """
    import cvxpy as cp

    n, d = Xs.shape
    K = H.shape[1]
    Phi = (H[:, :, None] * Xs[:, None, :]).reshape(n, K * d)
    W = cp.Variable((K * d, d))
    if objective == "norm":
        cost = cp.sum(cp.norm(Phi @ W - Vs, 2, axis=1)) / n
    else:
        Qm, R = np.linalg.qr(Phi)
        cost = cp.sum_squares(R @ W - Qm.T @ Vs) / n
    cons = []
    eye = np.eye(d)
    for k in range(K):
        Ak = W[k * d:(k + 1) * d, :].T
        M = Ak.T @ P + P @ Ak
        cons.append(0.5 * (M + M.T) + 2.0 * delta * eye << 0)
    prob = cp.Problem(cp.Minimize(cost), cons)
    t0 = time.perf_counter()
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError as e:
        raise RuntimeError(f"the LPV-DS SDP failed in {solver}: {e}") from e
    if prob.status not in ("optimal", "optimal_inaccurate") or W.value is None:
        raise RuntimeError(f"the LPV-DS SDP ended with status {prob.status!r} ({solver})")
    Wv = np.asarray(W.value)
    A = np.stack([Wv[k * d:(k + 1) * d, :].T for k in range(K)])
    return A, {"sdp_status": prob.status, "sdp_objective": float(prob.value),
               "sdp_time": time.perf_counter() - t0, "solver": solver}


def _condition_values(A: np.ndarray, P: np.ndarray) -> np.ndarray:
    """lambda_max(A_k^T P + P A_k) per component."""
    M = np.einsum("kji,jl->kil", A, P) + np.einsum("ij,kjl->kil", P, A)
    return np.linalg.eigvalsh(0.5 * (M + np.transpose(M, (0, 2, 1))))[:, -1]


def _make_feasible(A: np.ndarray, P: np.ndarray, delta: float) -> tuple[np.ndarray, float]:
    """Shift violating A_k by -s I: (A - sI)^T P + P (A - sI) = A^T P + P A - 2 s P, so
    s = (lambda_max + 2 delta) / (2 lambda_min(P)) restores lambda_max <= -2 delta."""
    lam = _condition_values(A, P)
    pmin = float(np.linalg.eigvalsh(P)[0])
    shifts = np.maximum(0.0, (lam + 2.0 * delta) / (2.0 * pmin))
    shifts = np.where(shifts > 0, shifts * (1 + 1e-9) + 1e-15, 0.0)
    return A - shifts[:, None, None] * np.eye(A.shape[1]), float(shifts.max())


@register("lpv-ds")
class LPVDS(DSLearner):
    """LPV-DS (Figueroa & Billard 2018): f(x) = sum_k gamma_k(x) A_k x, A_k from an SDP.

    Hyperparameters: ``gmm`` ("standard"; "pc-gmm" is not implemented and raises),
    ``max_components`` (10, the authors' maxK), ``k_selection`` ("bic-knee" | "bic"),
    ``n_components`` (None: chosen by ``k_selection``; an int fixes K, for tests and studies),
    ``constraint`` ("qlf" | "pqlf"), ``objective`` ("auto": sum of error norms for the QLF and
    sum of squared errors for the P-QLF, as in the authors' code; or "norm" | "squared"),
    ``margin`` (1e-3: delta = margin x the median |xdot|/|x| of the training points),
    ``n_init`` (EM restarts per K, 3), ``reg_covar`` (1e-6), ``solver`` ("CLARABEL" | "SCS"),
    ``random_state``.
    """

    guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})
    requires = ("cvxpy",)
    conformance_params = {"max_components": 3, "n_init": 1}

    _parameter_constraints = {
        "gmm": [StrOptions(set(_GMMS))],
        "max_components": [POSITIVE_INT],
        "k_selection": [StrOptions(set(_SELECTIONS))],
        "n_components": [POSITIVE_INT, None],
        "constraint": [StrOptions(set(_CONSTRAINTS))],
        "objective": [StrOptions(set(_OBJECTIVES))],
        "margin": [POSITIVE],
        "n_init": [POSITIVE_INT],
        "reg_covar": [NON_NEGATIVE],
        "solver": [StrOptions(set(_SOLVERS))],
        "random_state": ["random_state"],
    }

    def __init__(self, gmm: str = "standard", max_components: int = 10, k_selection: str = "bic-knee",
                 n_components: int | None = None, constraint: str = "pqlf", objective: str = "auto",
                 margin: float = 1e-3, n_init: int = 3, reg_covar: float = 1e-6,
                 solver: str = "CLARABEL", random_state: int | None = 0):
        self.gmm = gmm
        self.max_components = max_components
        self.k_selection = k_selection
        self.n_components = n_components
        self.constraint = constraint
        self.objective = objective
        self.margin = margin
        self.n_init = n_init
        self.reg_covar = reg_covar
        self.solver = solver
        self.random_state = random_state

    def _check_params(self) -> None:
        if self.gmm == "pc-gmm":
            raise invalid_parameter("gmm", type(self).__name__, "'standard' (the physically-consistent "
                                    "mixture, 'pc-gmm', is not implemented)", self.gmm)

    def fit(self, demos) -> LPVDS:
        """Fit on the protocol's DS training points ``demos.ds_data()``."""
        self._validate_hyperparameters()
        t0, cpu0 = time.perf_counter(), time.process_time()
        X, V = demos.ds_data()
        d = demos.d
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(V))):
            raise ValueError("the DS training points have a non-finite entry")
        keep = np.linalg.norm(X, axis=1) > 0
        X, V = X[keep], V[keep]
        sx = float(np.max(np.linalg.norm(X, axis=1)))
        sv = float(np.max(np.linalg.norm(V, axis=1)))
        if sx <= 0 or sv <= 0:
            raise ValueError("the DS training points have no extent or no motion")
        Xs, Vs = X / sx, V / sv  # O(1) coordinates for EM and the SDP; A_k scale by sv / sx
        if self.n_components is not None:
            if self.n_components > len(Xs):
                raise ValueError(f"n_components={self.n_components} exceeds the {len(Xs)} points")
            gm = GaussianMixture(n_components=int(self.n_components), covariance_type="full",
                                 reg_covar=self.reg_covar, n_init=int(self.n_init),
                                 init_params="k-means++", random_state=self.random_state)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                gm.fit(Xs)
            bic = np.array([gm.bic(Xs)])
        else:
            gm, bic = select_components(Xs, int(self.max_components), self.k_selection,
                                        int(self.n_init), self.reg_covar, self.random_state)
        t_gmm = time.perf_counter() - t0
        H = gm.predict_proba(Xs)
        rate = float(np.median(np.linalg.norm(Vs, axis=1) / np.linalg.norm(Xs, axis=1)))
        delta = self.margin * max(rate, 1e-12)
        info: dict = {}
        if self.constraint == "pqlf":
            P, info = estimate_lyapunov_matrix(Xs, Vs)
        else:
            P = np.eye(d)
        objective = self.objective
        if objective == "auto":
            objective = "norm" if self.constraint == "qlf" else "squared"
        A, sdp_info = solve_lpv_matrices(Xs, Vs, H, P, delta, objective, self.solver)
        A, shift = _make_feasible(A, P, delta)
        self.gmm_ = gm
        self.scale_ = sx
        self.A_ = A * (sv / sx)  # f(x) = sum_k gamma_k(x / sx) A_k x in original units
        self.P_ = P
        self.dim_ = d
        self.n_components_ = int(gm.n_components)
        self.energy_ = QuadraticEnergy(P=P).fit(demos)
        lam = _condition_values(A, P)
        F = np.einsum("nk,kij,nj->ni", H, A, Xs)
        rel_mse = float(np.sum((F - Vs) ** 2) / np.sum(Vs**2))
        self.fit_info_ = {
            **info, **sdp_info, "n_components": self.n_components_, "bic": bic.tolist(),
            "objective_name": objective, "delta": delta, "feasibility_shift": shift,
            "relative_mse": rel_mse,
            "max_condition_eig": float(lam.max()), "gmm_time": t_gmm,
            "n_points": int(len(Xs)), "time": time.perf_counter() - t0,
            "cpu_time": time.process_time() - cpu0,
        }
        return self

    def responsibilities(self, X) -> np.ndarray:
        """gamma_k(x) for every row: (n, K)."""
        self._check_fitted()
        return self.gmm_.predict_proba(as_points(X, self.dim_) / self.scale_)

    def velocity(self, X) -> np.ndarray:
        self._check_fitted()
        X = as_points(X, self.dim_)
        G = self.gmm_.predict_proba(X / self.scale_)
        return np.einsum("nk,kij,nj->ni", G, self.A_, X)

    def _one_point_step(self):
        """sum_k gamma_k(x / scale) A_k x at one point, by the shared mixture-weights kernel."""
        from dsbench.models.onepoint import MixtureWeights, as_point

        h, A, sc, d = MixtureWeights.from_gaussian_mixture(self.gmm_), self.A_, self.scale_, self.dim_

        def step(x) -> np.ndarray:
            x = as_point(x, d)
            return h(x / sc) @ (A @ x)

        return step
