"""NEUM: a neural energy function with a unique minimum, and the PA stable-DS learner built on it.

Jin et al., "Learning a Flexible Neural Energy Function With a Unique Minimum for Globally Stable
and Accurate Demonstration Learning", IEEE T-RO 2023 (Sec. III-IV).

Energy (eq. 5)::

    V(x) = w^T tanh(A z(x) + b) - w^T tanh(A z(0) + b) + alpha |x|^2,
    z(x) = [|x|^(1+eps), |x|^eps x^T]^T / s,

with ``A`` (d_H, d+1) = rows a_k, ``b``, ``w`` (d_H). ``s`` scales z to O(1): by default
``s = (xbar/2)^(1+eps)``, ``xbar`` the largest norm of the energy training points (the authors'
code), so ``z_1 = 2^(1+eps)`` at the farthest training point. The minimum is unique (Prop. 3-4)
under (18): a_k1 > 0, a_k1^2 - |a_k,2:|^2 > 0, w_k > 0. Then every unit increases along every ray:
d/dr (a_k^T z) = (1+eps) r^eps (a_k1 + a_k,2:^T x/|x|) / s > 0, so V(r u) is strictly increasing
in r for every direction u (``radially_increasing``), V(0) = 0, V > 0 and grad V != 0 off 0.

Numerics: ``tanh(p) - tanh(b) = tanh(p - b) (1 - tanh p tanh b)`` (no cancellation for small x,
so V > 0 holds in floating point too); ``1 - tanh^2 = 1/cosh^2``; ``|x|^eps`` is 0 at x = 0, and
grad V(0) = 0 is set explicitly (Prop. 4). With the authors' eps = 1e-10, ``|x|^eps`` is within
1e-7 of 1 for every |x| above 1e-300, so grad V does not shrink as x -> 0 in floating point: the
continuity of grad V at 0 (Prop. 4) holds only in the limit, V is a cone at 0 in practice.

Learning approach 1 (eq. 26-28): ``A``, ``b`` fixed (drawn so that (18) holds), ``w`` learned with
the softplus objective, convex in ``w`` (Prop. 5); solvers L-BFGS-B, cvxopt ``cp`` or trust-constr.
Learning approach 2 (eq. 30-33): ``A``, ``b``, ``w`` learned with the tanh-of-cosine objective
(:func:`dsbench.models.objectives.tanh_cosine`, averaged over the points as in the authors' code) plus
``L2 |theta|^2``; solver ``trust-constr`` under (33) (bounds a_k1, w_k >= 1e-8 and
1e-8 <= a_k1^2 - |a_k,2:|^2 <= 1, the authors' settings) with exact gradients, exact constraint
Jacobian and Hessian, or ``lbfgs``: L-BFGS on a reparametrisation of the same feasible set under
which (18) holds by construction (a_k,2: = v_k free, a_k1 = sqrt(c_k + |v_k|^2) with
c_k = 1e-8 + (1 - 1e-8) sigmoid(s_k), so a_k1^2 - |a_k,2:|^2 = c_k; w_k = 1e-8 + softplus(u_k)),
with the same objective in the natural parameters, so both solvers' objectives compare directly.

Learner ``neum-ds`` (alias ``neum``; the PA, Sec. IV): GPR original DS with o(0) = 0
(:mod:`dsbench.models.gpr`) + an energy (``energy``, default NEUM) + the QP correction
(:mod:`dsbench.models.clf`), rho of eq. (57) or (59) (or the authors' LASA constant,
``rho="authors-lasa"``), optional position constraint.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.optimize import Bounds, NonlinearConstraint, minimize
from sklearn.utils import check_random_state

from dsbench.api.base import EnergyFunction, as_points
from dsbench.api.params import (
    NON_NEGATIVE,
    POSITIVE,
    POSITIVE_INT,
    HasMethods,
    Integral,
    Interval,
    Options,
    Real,
    StrOptions,
    invalid_parameter,
)
from dsbench.api.registry import register
from dsbench.models.clf import (
    CLFCorrectedDS,
    CorrectedLearner,
    PositionConstraint,
    rho_authors_lasa,
    rho_constant,
    rho_linear_decay,
    rho_paper,
)
from dsbench.models.components import shared_fit
from dsbench.models.gpr import EquilibriumGPR
from dsbench.models.objectives import OBJECTIVES, tanh_cosine

__all__ = ["NEUMEnergy", "NEUMLearner", "neum_energy", "neum_grad", "satisfies_18"]

_FLOOR = 1e-8  # the authors' lower bound on a_k1, w_k and a_k1^2 - |a_k,2:|^2


# --- the model, as pure functions of the parameters ----------------------------------------------
def _sech2(P: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        return 1.0 / np.cosh(P) ** 2


def _norm(X: np.ndarray) -> np.ndarray:
    """Row norms without underflow (a plain norm is 0 for |x| < 1e-154, which would make V = 0 there)."""
    mx = np.max(np.abs(X), axis=1)
    out = np.zeros_like(mx)
    pos = mx > 0
    out[pos] = mx[pos] * np.linalg.norm(X[pos] / mx[pos, None], axis=1)
    return out


def _geometry(X: np.ndarray, eps: float, scale: float):
    """r = |x|, xh = x/|x| (0 at 0), z(x) (eq. 5, divided by ``scale``) and m = |x|^eps / scale."""
    r = _norm(X)
    pos = r > 0
    xh = np.zeros_like(X)
    xh[pos] = X[pos] / r[pos, None]
    re = np.zeros_like(r)
    re[pos] = r[pos] ** eps
    Z = np.concatenate([(r * re)[:, None], re[:, None] * X], axis=1) / scale
    return r, pos, xh, Z, re / scale


def neum_energy(A, b, w, X, eps: float, alpha: float, scale: float) -> np.ndarray:
    """V(X) (n,) of eq. (5)."""
    r, _, _, Z, _ = _geometry(X, eps, scale)
    D = Z @ A.T  # p - b >= 0 under (18)
    diff = np.tanh(D) * (1.0 - np.tanh(D + b) * np.tanh(b))  # tanh(D + b) - tanh(b)
    return diff @ w + alpha * r**2


def neum_grad(A, b, w, X, eps: float, alpha: float, scale: float) -> np.ndarray:
    """grad V(X) (n, d) of eq. (23); exactly 0 at x = 0 (Prop. 4)."""
    _, pos, xh, Z, m = _geometry(X, eps, scale)
    C = (_sech2(Z @ A.T + b) * w) @ A  # dV1/dz, (n, d+1)
    c1, c2 = C[:, 0], C[:, 1:]
    G = m[:, None] * ((1 + eps) * c1[:, None] * xh + c2 + eps * xh * np.sum(xh * c2, 1, keepdims=True))
    G = G + 2.0 * alpha * X
    G[~pos] = 0.0
    return G


def _jz_T(v: np.ndarray, xh: np.ndarray, m: np.ndarray, eps: float) -> np.ndarray:
    """(dz/dx) v for rows v (n, d): the (n, d+1) pull-back used by both objectives."""
    xv = np.sum(xh * v, axis=1, keepdims=True)
    return m[:, None] * np.concatenate([(1 + eps) * xv, v + eps * xh * xv], axis=1)


def satisfies_18(A: np.ndarray, w: np.ndarray) -> bool:
    """Constraints (18): a_k1 > 0, a_k1^2 - |a_k,2:|^2 > 0, w_k > 0 for every unit."""
    return bool(np.all(A[:, 0] > 0) and np.all(A[:, 0] ** 2 - np.sum(A[:, 1:] ** 2, 1) > 0) and np.all(w > 0))


def _project_18(A: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Smallest fix of an (18)-violating iterate (trust-constr is an infeasible method)."""
    A, w = A.copy(), w.copy()
    bad = (A[:, 0] <= 0) | (A[:, 0] ** 2 - np.sum(A[:, 1:] ** 2, 1) <= 0) | (w <= 0)
    A[:, 0] = np.maximum(A[:, 0], _FLOOR)
    n2 = np.linalg.norm(A[:, 1:], axis=1)
    lim = A[:, 0] * (1.0 - 1e-6)
    shrink = n2 > lim
    A[shrink, 1:] *= (lim[shrink] / n2[shrink])[:, None]
    w = np.maximum(w, _FLOOR)
    return A, w, int(bad.sum())


# --- approach 2: J(theta) = mean_i tanh(beta cos(grad V(x_i), xdot_i)) + L2 |theta|^2 -----------
class _Approach2:
    def __init__(self, X, Xd, H, eps, alpha, scale, beta, L2, c_bounds=(_FLOOR, 1.0)):
        self.X, self.Xd, self.H, self.d = X, Xd, H, X.shape[1]
        self.c_lo, self.c_hi = map(float, c_bounds)
        self.eps, self.alpha, self.scale, self.beta, self.L2 = eps, alpha, scale, beta, L2
        self.N = X.shape[0]
        _, _, self.xh, self.Z, self.m = _geometry(X, eps, scale)
        self.nA = H * (self.d + 1)
        self.n = self.nA + 2 * H

    def unpack(self, th):
        H, d = self.H, self.d
        return th[: self.nA].reshape(H, d + 1), th[self.nA : self.nA + H], th[self.nA + H :]

    def natural(self, th):
        """J and dJ/d(A, b, w) in the natural parameters."""
        A, b, w = self.unpack(th)
        f = np.tanh(self.Z @ A.T + b)
        s2 = _sech2(self.Z @ A.T + b)
        C = (s2 * w) @ A
        c1, c2 = C[:, 0], C[:, 1:]
        xh, m, eps = self.xh, self.m, self.eps
        G = m[:, None] * ((1 + eps) * c1[:, None] * xh + c2 + eps * xh * np.sum(xh * c2, 1, keepdims=True))
        G = G + 2.0 * self.alpha * self.X
        J, dG = tanh_cosine(G, self.Xd, self.beta)
        lam = dG / self.N
        mu = _jz_T(lam, xh, m, eps)  # dJ/dC
        Pm = mu @ A.T  # (N, H)
        E = Pm * (-2.0 * f * w) * s2  # dJ/d(pre-activation)
        dA = (s2 * w).T @ mu + E.T @ self.Z
        db = E.sum(axis=0)
        dw = np.sum(Pm * s2, axis=0)
        grad = np.concatenate([dA.ravel(), db, dw]) + 2.0 * self.L2 * th
        return J / self.N + self.L2 * float(th @ th), grad

    # constraint (33) on the natural parameters, exact Jacobian and Hessian
    def cons(self, th):
        A = th[: self.nA].reshape(self.H, self.d + 1)
        return A[:, 0] ** 2 - np.sum(A[:, 1:] ** 2, axis=1)

    def cons_jac(self, th):
        A = th[: self.nA].reshape(self.H, self.d + 1)
        Jc = np.zeros((self.H, self.n))
        D = -2.0 * A
        D[:, 0] = 2.0 * A[:, 0]
        for k in range(self.H):
            Jc[k, k * (self.d + 1) : (k + 1) * (self.d + 1)] = D[k]
        return Jc

    def cons_hess(self, th, v):
        diag = np.zeros(self.n)
        sign = -2.0 * np.ones(self.d + 1)
        sign[0] = 2.0
        diag[: self.nA] = (v[:, None] * sign[None, :]).ravel()
        return np.diag(diag)

    # reparametrisation for L-BFGS: phi = [s (H), V (H, d), b (H), u (H)], the same feasible set as
    # trust-constr's: a_k,2: = v_k, a_k1 = sqrt(c_k + |v_k|^2), c_k = lo + (hi - lo) sigmoid(s_k)
    # (so a_k1^2 - |a_k,2:|^2 = c_k in (lo, hi)), w_k = 1e-8 + softplus(u_k)
    def from_free(self, phi):
        H, d = self.H, self.d
        s, V = phi[:H], phi[H : H + H * d].reshape(H, d)
        b, u = phi[H + H * d : 2 * H + H * d], phi[2 * H + H * d :]
        sg = 0.5 * (1.0 + np.tanh(0.5 * s))
        c = self.c_lo + (self.c_hi - self.c_lo) * sg
        a1 = np.sqrt(c + np.sum(V**2, axis=1))
        A = np.concatenate([a1[:, None], V], axis=1)
        w = _FLOOR + np.logaddexp(0.0, u)
        return np.concatenate([A.ravel(), b, w]), (sg, V, u, a1)

    def free_obj(self, phi):
        th, (sg, V, u, a1) = self.from_free(phi)
        J, g = self.natural(th)
        H, d = self.H, self.d
        dA = g[: self.nA].reshape(H, d + 1)
        db, dw = g[self.nA : self.nA + H], g[self.nA + H :]
        dV = dA[:, 1:] + (dA[:, 0] / a1)[:, None] * V
        ds = dA[:, 0] / (2.0 * a1) * (self.c_hi - self.c_lo) * sg * (1.0 - sg)
        su = 0.5 * (1.0 + np.tanh(0.5 * u))
        return J, np.concatenate([ds, dV.ravel(), db, dw * su])


# --- approach 1: J(w) = mean_i softplus(beta jbar_i), jbar_i = w^T F_i + 2 alpha x_i^T xdot_i ---
class _Approach1:
    def __init__(self, X, Xd, A, b, eps, alpha, scale, beta):
        _, _, xh, Z, m = _geometry(X, eps, scale)
        mu = _jz_T(Xd, xh, m, eps)  # (dz/dx) xdot
        self.F = _sech2(Z @ A.T + b) * (mu @ A.T)  # d f_k / dt along the data (N, H)
        self.c = 2.0 * alpha * np.sum(X * Xd, axis=1)
        self.beta, self.N = beta, X.shape[0]

    def obj(self, w):
        t = self.beta * (self.F @ w + self.c)
        J = float(np.sum(np.logaddexp(0.0, t))) / self.N
        sig = 0.5 * (1.0 + np.tanh(0.5 * t))
        return J, self.beta * (self.F.T @ sig) / self.N

    def hess(self, w):
        t = self.beta * (self.F @ w + self.c)
        sig = 0.5 * (1.0 + np.tanh(0.5 * t))
        return (self.beta**2 / self.N) * (self.F.T * (sig * (1 - sig))) @ self.F


def _solve_cvxopt_box(fun, hess, x0, lo, hi, maxiter):
    """min fun(x) s.t. lo <= x <= hi by cvxopt's convex solver ``cp`` (exact Hessian)."""
    from cvxopt import matrix, solvers

    n = len(x0)

    def F(x=None, z=None):
        if x is None:
            return 0, matrix(x0)
        xv = np.array(x).ravel()
        J, g = fun(xv)
        if z is None:
            return J, matrix(g[None, :])
        return J, matrix(g[None, :]), matrix(z[0] * hess(xv))

    Gm = matrix(np.vstack([-np.eye(n), np.eye(n)]))
    h = matrix(np.concatenate([-lo * np.ones(n), hi * np.ones(n)]))
    opts = {"show_progress": False, "maxiters": int(maxiter), "abstol": 1e-10, "reltol": 1e-10,
            "feastol": 1e-10}
    sol = solvers.cp(F, G=Gm, h=h, options=opts)
    x = np.clip(np.array(sol["x"]).ravel(), lo, hi)
    return x, sol["status"], int(sol.get("iterations", -1))


@register("neum-energy")
class NEUMEnergy(EnergyFunction):
    """NEUM energy (eq. 5) with the unique-minimum constraints (18); learning approach 1 or 2.

    Parameters: ``d_H`` hidden units; ``beta`` of zeta (eq. 26/31); ``L2`` (eq. 32, approach 2);
    ``eps``, ``alpha`` of eq. (5); ``approach`` 1 or 2; ``solver``: approach 2 "trust-constr" or
    "lbfgs", approach 1 "lbfgs" (L-BFGS-B), "cvxopt" or "trust-constr"; ``maxiter``;
    ``objective``: "fair" or "own" -- for NEUM approach 2 both are the tanh of cosine (eq. 30-32),
    approach 1 always uses its convex softplus objective (eq. 26-28); ``z_scale``: divisor of z,
    None = (xbar/2)^(1+eps); ``init_scale``: initial values U(-init_scale, init_scale);
    ``omega_bounds``: (eps1, eps2) of eq. (28); ``feature_scale``: spread of approach 1's fixed
    features; ``constraint_bounds``: trust-constr's bounds on a_k1^2 - |a_k,2:|^2; ``n_init``:
    approach 2 is solved from this many seeded starts and the lowest objective (eq. 33) is kept
    (the objective is not convex; 1 = the paper's single start).
    """

    default_guarantees = frozenset(
        {"zero_at_goal", "positive_definite", "no_spurious_minimum", "radially_increasing"}
    )
    conformance_params = {"d_H": 4, "maxiter": 150}
    # eq. (5) and (18) need beta, eps, alpha > 0; the bounds pairs are checked in _check_params
    _parameter_constraints = {
        "d_H": [POSITIVE_INT],
        "beta": [POSITIVE],
        "L2": [NON_NEGATIVE],
        "eps": [POSITIVE],
        "alpha": [POSITIVE],
        "approach": [Options(Integral, {1, 2})],
        "solver": [StrOptions({"trust-constr", "lbfgs", "cvxopt"})],
        "maxiter": [POSITIVE_INT],
        "objective": [StrOptions(set(OBJECTIVES))],
        "z_scale": [POSITIVE, None],
        "init_scale": [POSITIVE],
        "omega_bounds": ["array-like"],
        "feature_scale": [POSITIVE],
        "constraint_bounds": ["array-like"],
        "n_init": [POSITIVE_INT],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        d_H: int = 10,
        beta: float = 1.0,
        L2: float = 1e-6,
        eps: float = 1e-10,
        alpha: float = 1e-10,
        approach: int = 2,
        solver: str = "trust-constr",
        maxiter: int = 1000,
        objective: str = "fair",
        z_scale: float | None = None,
        init_scale: float = 0.5,
        omega_bounds: tuple[float, float] = (1e-8, 1.0),
        feature_scale: float = 2.0,
        constraint_bounds: tuple[float, float] = (1e-8, 1.0),
        n_init: int = 1,
        random_state: Any = None,
    ):
        self.d_H = d_H
        self.beta = beta
        self.L2 = L2
        self.eps = eps
        self.alpha = alpha
        self.approach = approach
        self.solver = solver
        self.maxiter = maxiter
        self.objective = objective
        self.z_scale = z_scale
        self.init_scale = init_scale
        self.omega_bounds = omega_bounds
        self.feature_scale = feature_scale
        self.constraint_bounds = constraint_bounds
        self.n_init = n_init
        self.random_state = random_state

    # --- validation ---------------------------------------------------------------------------
    def _check_params(self) -> None:
        """The solver must suit the approach; each bounds pair must satisfy 0 < low < high."""
        ok = ("trust-constr", "lbfgs") if self.approach == 2 else ("lbfgs", "cvxopt", "trust-constr")
        if self.solver not in ok:
            raise invalid_parameter("solver", "NEUMEnergy", f"one of {ok} for approach {self.approach}",
                                    self.solver)
        for name in ("omega_bounds", "constraint_bounds"):
            pair = getattr(self, name)
            try:
                lo, hi = (float(v) for v in pair)
                good = 0 < lo < hi < np.inf
            except (TypeError, ValueError):
                good = False
            if not good:
                raise invalid_parameter(name, "NEUMEnergy", "a pair (low, high) with 0 < low < high", pair)

    # --- fitting ------------------------------------------------------------------------------
    def fit(self, demos) -> NEUMEnergy:
        self._validate_hyperparameters()
        X, Xd = demos.energy_data()
        return self.fit_points(X, Xd)

    def fit_points(self, X, Xd) -> NEUMEnergy:
        """Fit on explicit training pairs (x_i, xdot_i); ``fit(demos)`` uses ``energy_data()``."""
        self._validate_hyperparameters()
        X = as_points(X, what="X")
        Xd = as_points(Xd, X.shape[1], what="Xdot")
        if X.shape != Xd.shape:
            raise ValueError(f"X {X.shape} and Xdot {Xd.shape} differ in shape")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Xd))):
            raise ValueError("NEUM training data has a non-finite value (NaN or inf)")
        keep = (_norm(X) > 0) & (_norm(Xd) > 0)
        X, Xd = X[keep], Xd[keep]
        if X.shape[0] == 0:
            raise ValueError("NEUM has no training pair with x != 0 and xdot != 0")
        t0 = time.perf_counter()
        rng = check_random_state(self.random_state)
        H, d = int(self.d_H), X.shape[1]
        xbar = float(np.max(np.linalg.norm(X, axis=1)))
        self.scale_ = float(self.z_scale) if self.z_scale is not None else (xbar / 2.0) ** (1.0 + self.eps)
        info: dict[str, Any] = {"approach": self.approach, "solver": self.solver, "n_points": int(X.shape[0])}
        if self.approach == 2:
            A, b, w, info2 = self._fit2(X, Xd, H, d, rng)
        else:
            A, b, w, info2 = self._fit1(X, Xd, H, d, rng)
        info.update(info2)
        A, w, n_proj = _project_18(A, w)
        info["n_projected_units"] = n_proj
        if not satisfies_18(A, w):  # cannot happen after the projection; never return a bad model
            raise RuntimeError("NEUM parameters violate constraints (18) after fitting")
        self.A_, self.b_, self.w_ = A, b, w
        self.dim_ = d
        if self.approach == 2:
            prob = _Approach2(X, Xd, H, self.eps, self.alpha, self.scale_, self.beta, self.L2)
            info["objective"] = prob.natural(np.concatenate([A.ravel(), b, w]))[0]
        else:
            prob1 = _Approach1(X, Xd, A, b, self.eps, self.alpha, self.scale_, self.beta)
            info["objective"] = prob1.obj(w)[0]
        info["time"] = time.perf_counter() - t0
        self.fit_info_ = info
        return self

    def _fit2(self, X, Xd, H, d, rng):
        prob = _Approach2(X, Xd, H, self.eps, self.alpha, self.scale_, self.beta, self.L2,
                          self.constraint_bounds)
        info: dict[str, Any] = {"objective_used": "tanh_cosine (eq. 30-32)", "objective_name": self.objective}
        best, objectives, nit = None, [], 0
        for _ in range(int(self.n_init)):
            th, run = self._solve2(prob, H, d, rng)
            J = float(prob.natural(th)[0])
            objectives.append(J)
            nit += run["iterations"]
            if best is None or J < best[0]:
                best = (J, th, run)
        J, th, run = best
        info.update(run)
        if int(self.n_init) > 1:
            info.update(n_init=int(self.n_init), start_objectives=objectives, iterations_total=nit)
        A, b, w = prob.unpack(th)
        return A.copy(), b.copy(), w.copy(), info

    def _solve2(self, prob, H, d, rng):
        """One seeded start of approach 2 by the chosen solver; returns (theta, solver info)."""
        c = self.init_scale
        if self.solver == "trust-constr":
            th0 = rng.uniform(-c, c, prob.n)
            lb = np.full(prob.n, -np.inf)
            lb[0 : prob.nA : d + 1] = _FLOOR  # a_k1
            lb[prob.nA + H :] = _FLOOR  # w
            lo, hi = self.constraint_bounds
            nlc = NonlinearConstraint(prob.cons, lo, hi, jac=prob.cons_jac, hess=prob.cons_hess)
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = minimize(
                    prob.natural, th0, jac=True, method="trust-constr",
                    bounds=Bounds(lb, np.full(prob.n, np.inf)), constraints=[nlc],
                    options={"maxiter": int(self.maxiter), "xtol": 1e-50, "gtol": 1e-20},
                )
            return res.x, dict(iterations=int(res.nit), status=int(res.status), message=str(res.message),
                               constr_violation=float(res.constr_violation))
        phi0 = rng.uniform(-c, c, prob.n)
        res = minimize(prob.free_obj, phi0, jac=True, method="L-BFGS-B",
                       options={"maxiter": int(self.maxiter), "maxfun": 4 * int(self.maxiter),
                                "ftol": 1e-15, "gtol": 1e-12})
        return prob.from_free(res.x)[0], dict(iterations=int(res.nit), status=int(res.status),
                                              message=str(res.message), constr_violation=0.0)

    def _draw_features(self, H, d, rng):
        """Fixed features for approach 1, drawn so that (18) holds: a_k1 ~ U(0.1, 1) x scale,
        a_k,2: = a_k1 rho u, u uniform on the sphere, rho ~ U(0, 0.95); b ~ U(-1, 1) x scale."""
        fs = self.feature_scale
        a1 = rng.uniform(0.1, 1.0, H) * fs
        U = rng.normal(size=(H, d))
        U /= np.linalg.norm(U, axis=1, keepdims=True)
        A = np.concatenate([a1[:, None], (a1 * rng.uniform(0.0, 0.95, H))[:, None] * U], axis=1)
        b = rng.uniform(-1.0, 1.0, H) * fs
        return A, b

    def _fit1(self, X, Xd, H, d, rng):
        A, b = self._draw_features(H, d, rng)
        prob = _Approach1(X, Xd, A, b, self.eps, self.alpha, self.scale_, self.beta)
        lo, hi = map(float, self.omega_bounds)
        w0 = rng.uniform(lo, hi, H)
        info: dict[str, Any] = {"objective_used": "softplus (eq. 26-28, convex)",
                                "objective_name": self.objective}
        if self.solver == "lbfgs":
            res = minimize(prob.obj, w0, jac=True, method="L-BFGS-B", bounds=[(lo, hi)] * H,
                           options={"maxiter": int(self.maxiter), "ftol": 1e-15, "gtol": 1e-12})
            w = res.x
            info.update(iterations=int(res.nit), status=int(res.status), message=str(res.message))
        elif self.solver == "cvxopt":
            w, status, nit = _solve_cvxopt_box(prob.obj, prob.hess, w0, lo, hi, self.maxiter)
            info.update(iterations=nit, status=status, message=status)
        else:
            res = minimize(prob.obj, w0, jac=True, hess=prob.hess, method="trust-constr",
                           bounds=Bounds(lo * np.ones(H), hi * np.ones(H)),
                           options={"maxiter": int(self.maxiter), "gtol": 1e-12, "xtol": 1e-14})
            w = res.x
            info.update(iterations=int(res.nit), status=int(res.status), message=str(res.message))
        return A, b, np.clip(w, lo, hi), info

    # --- evaluation ---------------------------------------------------------------------------
    def _pts(self, X) -> np.ndarray:
        self._check_fitted()
        X = as_points(X, self.dim_)
        if not np.all(np.isfinite(X)):
            raise ValueError("NEUM query points have a non-finite value (NaN or inf)")
        return X

    def energy(self, X) -> np.ndarray:
        """V(X) (n,) (eq. 5)."""
        return neum_energy(self.A_, self.b_, self.w_, self._pts(X), self.eps, self.alpha, self.scale_)

    def grad(self, X) -> np.ndarray:
        """grad V(X) (n, d) (eq. 23), 0 at the origin."""
        return neum_grad(self.A_, self.b_, self.w_, self._pts(X), self.eps, self.alpha, self.scale_)


@register("neum-ds", aliases=("neum",))
class NEUMLearner(CorrectedLearner):
    """The PA (Sec. IV): GPR original DS with o(0) = 0, an energy (NEUM), QP/closed-form correction.

    ``energy``: the Lyapunov candidate, an energy plugin instance or name (default
    ``NEUMEnergy()``, the paper's; its hyperparameters are nested: ``energy__d_H``), fitted on the
    energy points with its ``random_state`` drawn from this learner's. ``gpr_noise_factor`` (noise
    = factor x RMS velocity), ``gpr_max_points`` (subsample), ``gpr_ard``, ``gpr_likelihood``
    (``EquilibriumGPR(likelihood=...)``: the default "direct" or the reference "sklearn"); ``rho``:
    "paper" (eq. 57, with ``gamma``: this harness's reading of the paper, the default), "constant"
    (eq. 59, ``v_bar``), "linear" (eq. 57 decaying like |x| near the goal,
    :func:`dsbench.models.clf.rho_linear_decay`, with ``gamma``) or "authors-lasa" (the constant
    speed bound the authors' LASA script derives from the demo speeds,
    :func:`dsbench.models.clf.rho_authors_lasa`; ``gamma`` and ``v_bar`` unused); position
    constraint (47b) when ``r_thres > 0`` with matrix ``P`` (default I) and softening ``eta``
    (Remark 2). Guarantees: those of the correction (:func:`dsbench.models.clf.corrected_guarantees`)
    for the chosen energy and rho.
    """

    default_components = {"energy": NEUMEnergy}
    conformance_params = {"energy__d_H": 4, "energy__maxiter": 150, "gpr_max_points": 200}
    _parameter_constraints = {
        "energy": [HasMethods(["fit", "energy", "grad"]), str, None],
        "gpr_noise_factor": [POSITIVE],
        "gpr_max_points": [POSITIVE_INT, None],
        "gpr_ard": ["boolean"],
        "gpr_likelihood": [StrOptions({"sklearn", "direct"})],
        "rho": [StrOptions({"paper", "constant", "linear", "authors-lasa"})],
        "gamma": [POSITIVE],
        "v_bar": [POSITIVE],
        "P": ["array-like", None],
        "r_thres": [NON_NEGATIVE],
        "eta": [Interval(Real, 0, 1, closed="left")],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        energy: Any = None,
        gpr_noise_factor: float = 0.5,
        gpr_max_points: int | None = None,
        gpr_ard: bool = True,
        gpr_likelihood: str = "direct",
        rho: str = "paper",
        gamma: float = 10.0,
        v_bar: float = 5.0,
        P: Any = None,
        r_thres: float = 0.0,
        eta: float = 0.1,
        random_state: Any = None,
    ):
        self.energy = energy
        self.gpr_noise_factor = gpr_noise_factor
        self.gpr_max_points = gpr_max_points
        self.gpr_ard = gpr_ard
        self.gpr_likelihood = gpr_likelihood
        self.rho = rho
        self.gamma = gamma
        self.v_bar = v_bar
        self.P = P
        self.r_thres = r_thres
        self.eta = eta
        self.random_state = random_state

    def _rho_zero_at_goal(self) -> bool:
        # eq. (57) and the linear decay vanish at 0; eq. (59) and the authors' constant do not
        return self.rho not in ("constant", "authors-lasa")

    def fit(self, demos) -> NEUMLearner:
        self._validate_hyperparameters()
        rng = check_random_state(self.random_state)
        seed_e, seed_g = (int(s) for s in rng.randint(0, 2**31 - 1, size=2))
        self.energy_ = self._new_component("energy", seed_e).fit(demos)
        X, Y = demos.ds_data()
        self.original_ = shared_fit(EquilibriumGPR(  # one fit per key, shared with CLF-DM
            noise_factor=self.gpr_noise_factor, max_points=self.gpr_max_points, ard=self.gpr_ard,
            likelihood=self.gpr_likelihood, random_state=seed_g,
        ), X, Y)
        if self.rho == "paper":
            rho = rho_paper(demos.x_max, demos.v_max, self.gamma)
        elif self.rho == "linear":  # eq. 57's bound decaying linearly near the goal (docs/generalisation.md)
            rho = rho_linear_decay(demos.x_max, demos.v_max, self.gamma)
        elif self.rho == "authors-lasa":  # the authors' LASA script (docs/neum.md)
            rho = rho_authors_lasa(demos)
        else:
            rho = rho_constant(self.v_bar)
        pc = None
        if self.r_thres and self.r_thres > 0:
            P = np.eye(demos.d) if self.P is None else np.asarray(self.P, dtype=float)
            pc = PositionConstraint(P, float(self.r_thres), float(self.eta))
            pc.matrix(demos.d)  # validate now, not at the first query
        self.ds_ = CLFCorrectedDS(self.original_, self.energy_, rho, pc)
        self.dim_ = demos.d
        e_info = self.energy_.fit_info()
        self.fit_info_ = {
            "energy": e_info,
            "gpr": dict(self.original_.fit_info_),
            "time": e_info.get("time", float("nan")) + self.original_.fit_info_["time"],
            "objective": e_info.get("objective"),
            "rho": repr(rho),
        }
        return self

    def _one_point_step(self):
        """g(x) at ONE point for ``control_step``: eq. 39, 23, the speed bound and the closed form
        49 with the shared one-point kernels (:mod:`dsbench.models.onepoint`) and NEUM's gradient
        (23) in scalar arithmetic; equal to ``velocity`` to rounding (tested). Settings it does not
        cover (a position constraint, kernels other than s^2 * RBF) use ``velocity``; an energy
        other than NEUM its batched ``grad``."""
        from dsbench.models.onepoint import corrected_step, original_step

        E = self.energy_
        grad = _neum_grad_step(E) if type(E) is NEUMEnergy else None
        return corrected_step(self.ds_, original_step(self.original_), grad, self.dim_)


def _neum_grad_step(E: NEUMEnergy):
    """grad V(x) of a fitted NEUM energy at one point (eq. 23, as ``NEUMEnergy.grad``; 0 at 0)."""
    A1, A2, b, w = E.A_[:, 0].copy(), E.A_[:, 1:].copy(), E.b_, E.w_
    eps, al, sc = E.eps, E.alpha, E.scale_

    def grad(x: np.ndarray) -> np.ndarray:
        rr = float(x @ x)
        if rr == 0.0:
            return np.zeros_like(x)
        r = np.sqrt(rr)
        xh, re = x / r, r**eps
        cw = w / np.cosh((A1 * (r * re) + A2 @ (re * x)) / sc + b) ** 2
        c1, c2 = float(cw @ A1), cw @ A2
        return (re / sc) * ((1 + eps) * c1 * xh + c2 + eps * xh * float(xh @ c2)) + 2 * al * x

    return grad
