"""WSAQF: weighted sum of asymmetric quadratic functions (Khansari-Zadeh & Billard, RAS 2014).

    V(x) = x^T P_0 x + sum_{l=1..L} beta_l(x) s_l(x)^2,   s_l(x) = x^T P_l (x - mu_l),
    beta_l(x) = 1 if s_l(x) > 0 else 0,

with every P_l symmetric positive definite (P_l = C_l C_l^T + bias I, C_l lower triangular) and
mu_0 = 0. Properties by construction (so they are declared guarantees):

- V(0) = 0 and grad V(0) = 0 (each s_l^2 term is quartic-like through 0);
- grad V(x)^T x = 2 x^T P_0 x + sum_l 2 beta_l s_l (x^T P_l x + s_l) >= 2 bias |x|^2 > 0, so V
  increases strictly along every ray, is positive away from 0 and has no other critical point;
- V is C^1 (the gradient of s_l^2 vanishes where s_l changes sign).

The model works in coordinates scaled by the largest demo norm (x / s), so parameters are O(1)
and every parameter is bounded (L-BFGS-B box): an unbounded fit can overflow (docs/energies.md, WSAQF).

Objectives (hyperparameter ``objective``):

- ``"fair"``: the paper's tanh-of-cosine, eq. (30)-(31) (``dsbench.models.objectives.tanh_cosine``),
  summed over the energy training points, with slope ``beta`` (Remark 3; the paper's CLF-DM uses
  beta = 10).
- ``"own"``: Khansari-Zadeh & Billard's cost, psi_i = grad V^T xdot / (|grad V||xdot| + w),
  J = sum_{psi_i > 0} psi_i^2 - w sum_{psi_i <= 0} psi_i^2, w = 1e-4.

By default both are minimised by L-BFGS-B with the exact gradient, from ``n_starts`` starts (the
fit is start-sensitive): the first is V close to |x|^2 (C_0 = I, C_l = 0.1 I, random mu_l), the
others random; the best final objective wins.

The NEUM authors' port (labelled variant, :data:`WSAQF_AUTHORS_PORT`, docs/energies.md) differs in
five settings, each a hyperparameter here: ``solver="trust-constr"`` (scipy's, their xtol = 1e-50,
gtol = 1e-20, so it runs all ``max_iter`` iterations), ``scaling="none"`` (raw units, mm on LASA),
P_l = C_l C_l^T with diag(C_l) >= 1e-8 and no eigenvalue floor (``diag_floor=1e-8``, ``bias=0``)
and no other bound (``chol_bound=None``, ``mu_bound=None``), their L2 = 1e-6 |theta|^2
(``l2=2e-6``: here the decay is ``0.5 l2 |theta|^2``), and a single start with every parameter
drawn from U(-0.5, 0.5) (``n_starts=1``, ``init="uniform"``, ``init_scale=0.5``).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
from scipy.optimize import Bounds, minimize

from dsbench.api.base import EnergyFunction, as_points
from dsbench.api.params import (
    NON_NEGATIVE,
    NON_NEGATIVE_INT,
    POSITIVE,
    POSITIVE_INT,
    StrOptions,
    invalid_parameter,
)
from dsbench.api.registry import register
from dsbench.models.objectives import OBJECTIVES, tanh_cosine

__all__ = ["WSAQF", "WSAQF_AUTHORS_PORT", "khansari_cost"]

#: The settings of the NEUM authors' WSAQF port (their public Learn_WSAQF, read for docs/energies.md):
#: scipy trust-constr for 500 iterations on raw units, P = L L^T with diag(L) >= 1e-8 and no other
#: bound, L2 = 1e-6 |theta|^2 (0.5 l2 here), one start from U(-0.5, 0.5). ``beta`` is not part of
#: it: their CLF-DM uses 10 (the paper's Sec. V, as ``clf-dm``'s default energy), Fig. 10 the
#: study's value.
WSAQF_AUTHORS_PORT: dict[str, Any] = {
    "solver": "trust-constr",
    "scaling": "none",
    "n_starts": 1,
    "init": "uniform",
    "init_scale": 0.5,
    "bias": 0.0,
    "diag_floor": 1e-8,
    "chol_bound": None,
    "mu_bound": None,
    "l2": 2e-6,
    "max_iter": 500,
}


def khansari_cost(G: np.ndarray, V: np.ndarray, w: float = 1e-4) -> tuple[float, np.ndarray]:
    """Khansari-Zadeh & Billard's energy cost and its derivative dJ/dG (n, d).

    psi = G.V / (|G||V| + w); J = sum psi^2 over psi > 0 minus w sum psi^2 over psi <= 0.
    Rows with zero velocity are left out.
    """
    G = np.asarray(G, float)
    V = np.asarray(V, float)
    nv = np.linalg.norm(V, axis=1)
    keep = nv > 0
    ng = np.linalg.norm(G, axis=1)
    D = ng * nv + w
    dot = np.sum(G * V, axis=1)
    psi = dot / D
    wt = np.where(psi > 0, 1.0, -w) * keep
    J = float(np.sum(wt * psi**2))
    Gh = G / np.maximum(ng, 1e-300)[:, None]
    dpsi = V / D[:, None] - (dot * nv / D**2)[:, None] * Gh
    return J, (2.0 * wt * psi)[:, None] * dpsi


def _tril_index(d: int) -> tuple[np.ndarray, np.ndarray]:
    return np.tril_indices(d)


@register("wsaqf")
class WSAQF(EnergyFunction):
    """WSAQF Lyapunov candidate (Khansari-Zadeh & Billard 2014), L asymmetric terms.

    Hyperparameters: ``n_asym`` (L = 2), ``objective`` ("fair" | "own"), ``beta`` (fair slope,
    1.0), ``w`` (own cost's weight, 1e-4), ``bias`` (eigenvalue floor of every P_l in the model's
    units, 1e-3), ``chol_bound`` (|entries of C_l| <= 10; None: unbounded), ``mu_bound``
    (|mu_l| <= 2, i.e. 2 x_max when scaled; None: unbounded), ``diag_floor`` (lower bound on the
    diagonal of every C_l, None: only the box), ``n_starts`` (5), ``max_iter`` (500 iterations
    per start), ``l2`` (weight decay 0.5 l2 |theta|^2, 0), ``solver`` ("lbfgs": L-BFGS-B, the
    default; "trust-constr": scipy's, as the NEUM authors' port), ``scaling`` ("x_max": the model
    works in x / x_max, the default; "none": raw units), ``init`` ("near-quadratic": the first
    start is V close to |x|^2, the others random, the default; "uniform": every parameter of
    every start from U(-init_scale, init_scale)), ``init_scale`` (0.5), ``random_state``.
    Every P_l must be positive definite for the guarantees: ``bias > 0`` or ``diag_floor > 0``
    (checked). :data:`WSAQF_AUTHORS_PORT` holds the NEUM authors' port settings.
    """

    default_guarantees = frozenset(
        {"zero_at_goal", "positive_definite", "no_spurious_minimum", "radially_increasing"}
    )
    conformance_params = {"n_starts": 2, "max_iter": 100}
    _parameter_constraints = {
        "n_asym": [NON_NEGATIVE_INT],
        "objective": [StrOptions(set(OBJECTIVES))],
        "beta": [POSITIVE],
        "w": [NON_NEGATIVE],
        # the eigenvalue floor of every P_l; the guarantees need bias > 0 or diag_floor > 0 (_check_params)
        "bias": [NON_NEGATIVE],
        "chol_bound": [POSITIVE, None],
        "mu_bound": [POSITIVE, None],
        "diag_floor": [POSITIVE, None],
        "n_starts": [POSITIVE_INT],
        "max_iter": [POSITIVE_INT],
        "l2": [NON_NEGATIVE],
        "solver": [StrOptions({"lbfgs", "trust-constr"})],
        "scaling": [StrOptions({"x_max", "none"})],
        "init": [StrOptions({"near-quadratic", "uniform"})],
        "init_scale": [POSITIVE],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        n_asym: int = 2,
        objective: str = "fair",
        beta: float = 1.0,
        w: float = 1e-4,
        bias: float = 1e-3,
        chol_bound: float = 10.0,
        mu_bound: float = 2.0,
        n_starts: int = 5,
        max_iter: int = 500,
        l2: float = 0.0,
        diag_floor: float | None = None,
        solver: str = "lbfgs",
        scaling: str = "x_max",
        init: str = "near-quadratic",
        init_scale: float = 0.5,
        random_state: int | None = 0,
    ):
        self.n_asym = n_asym
        self.objective = objective
        self.beta = beta
        self.w = w
        self.bias = bias
        self.chol_bound = chol_bound
        self.mu_bound = mu_bound
        self.n_starts = n_starts
        self.max_iter = max_iter
        self.l2 = l2
        self.diag_floor = diag_floor
        self.solver = solver
        self.scaling = scaling
        self.init = init
        self.init_scale = init_scale
        self.random_state = random_state

    def _check_params(self) -> None:
        """Every P_l positive definite needs an eigenvalue floor or a floor on diag(C_l); a floor
        on the diagonal must lie inside the box."""
        if not (self.bias > 0 or (self.diag_floor is not None and self.diag_floor > 0)):
            raise invalid_parameter("bias", "WSAQF", "> 0 unless diag_floor > 0 (every P_l must be "
                                    "positive definite for the guarantees)", self.bias)
        if self.diag_floor is not None and self.chol_bound is not None and self.diag_floor >= self.chol_bound:
            raise invalid_parameter("diag_floor", "WSAQF", f"below chol_bound ({self.chol_bound})",
                                    self.diag_floor)

    # --- parameters <-> vector -------------------------------------------------------------
    def _unpack(self, theta: np.ndarray, d: int, L: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta -> (C (L+1, d, d) lower triangular, P (L+1, d, d), mu (L, d))."""
        il = _tril_index(d)
        m = len(il[0])
        C = np.zeros((L + 1, d, d))
        for k in range(L + 1):
            C[k][il] = theta[k * m:(k + 1) * m]
        mu = theta[(L + 1) * m:].reshape(L, d)
        P = C @ np.transpose(C, (0, 2, 1)) + self.bias * np.eye(d)
        return C, P, mu

    @staticmethod
    def _terms(Xs: np.ndarray, P: np.ndarray, mu: np.ndarray):
        """s_l (n, L), active mask, and P_l (2x - mu_l) (n, L, d) in scaled coordinates."""
        PX = np.einsum("lij,nj->nli", P[1:], Xs)  # P_l x
        Pmu = np.einsum("lij,lj->li", P[1:], mu)  # P_l mu_l
        s = np.einsum("ni,nli->nl", Xs, PX) - Xs @ Pmu.T
        act = s > 0
        Pa = 2.0 * PX - Pmu[None]
        return s, act, PX, Pa

    @staticmethod
    def _energy_grad_scaled(Xs, P, mu):
        s, act, PX, Pa = WSAQF._terms(Xs, P, mu)
        sa = np.where(act, s, 0.0)
        V = np.einsum("ni,ij,nj->n", Xs, P[0], Xs) + np.sum(sa**2, axis=1)
        G = 2.0 * Xs @ P[0] + 2.0 * np.einsum("nl,nli->ni", sa, Pa)
        return V, G

    def _objective(self, theta, Xs, Vd, d, L):
        C, P, mu = self._unpack(theta, d, L)
        _, G = self._energy_grad_scaled(Xs, P, mu)
        n = max(len(Xs), 1)
        if self.objective == "fair":
            J, H = tanh_cosine(G, Vd, self.beta)
        else:
            J, H = khansari_cost(G, Vd, self.w)
        J, H = J / n, H / n
        # chain dJ/dG through G = 2 P0 x + sum_l 2 b_l s_l P_l (2x - mu_l)
        s, act, PX, Pa = self._terms(Xs, P, mu)
        sa = np.where(act, s, 0.0)
        M = np.empty((L + 1, d, d))
        M[0] = 2.0 * H.T @ Xs
        HPa = np.einsum("ni,nli->nl", H, Pa)  # H_i^T P_l a_il
        gmu = np.empty((L, d))
        for l in range(L):
            xm = Xs - mu[l]
            # dJ/dP_l (full-matrix convention): 2 sum_i b s [.] ...
            M[l + 1] = 2.0 * ((act[:, l] * HPa[:, l])[:, None] * Xs).T @ xm + 2.0 * (
                sa[:, l][:, None] * H
            ).T @ (2.0 * Xs - mu[l])
            gmu[l] = -2.0 * (
                (act[:, l] * HPa[:, l]) @ PX[:, l, :] + (sa[:, l] @ H) @ P[l + 1]
            )
        il = _tril_index(d)
        gC = np.einsum("kij,kjm->kim", M + np.transpose(M, (0, 2, 1)), C)
        grad = np.concatenate([gC[k][il] for k in range(L + 1)] + [gmu.ravel()])
        if self.l2 > 0:
            J += 0.5 * self.l2 * float(theta @ theta)
            grad = grad + self.l2 * theta
        return J, grad

    # --- fit ---------------------------------------------------------------------------------
    def fit(self, demos, y=None) -> WSAQF:
        """Fit on the protocol's energy training points ``demos.energy_data()``."""
        self._validate_hyperparameters()
        t0, cpu0 = time.perf_counter(), time.process_time()
        X, Vd = demos.energy_data()
        d = demos.d
        L = int(self.n_asym)
        x_max = float(demos.x_max)
        if not np.isfinite(x_max) or x_max <= 0:
            raise ValueError("the demos have no extent (x_max = 0): cannot fit WSAQF")
        scale = x_max if self.scaling == "x_max" else 1.0
        keep = (np.linalg.norm(Vd, axis=1) > 0) & (np.linalg.norm(X, axis=1) > 0)
        if not keep.any():
            raise ValueError("no energy training point has a non-zero velocity")
        Xs, Vd = X[keep] / scale, Vd[keep]
        rng = np.random.default_rng(self.random_state)
        lo, hi = self._bounds(d, L)
        runs = []
        for start in range(int(self.n_starts)):
            th0 = self._start(start, d, L, rng)
            if self.solver == "lbfgs":  # L-BFGS-B starts inside its box; trust-constr as drawn (the port)
                th0 = np.clip(th0, lo, hi)
            runs.append(self._solve(th0, (Xs, Vd, d, L), lo, hi))
        best = min(runs, key=lambda r: r.fun)
        self._set(best.x, d, L, scale)
        finite = np.isfinite(lo) | np.isfinite(hi)
        at_bound = int(np.sum(finite & (np.isclose(best.x, lo) | np.isclose(best.x, hi))))
        self.fit_info_ = {
            "objective": float(best.fun),
            "objective_name": self.objective,
            "solver": self.solver,
            "scaling": self.scaling,
            "start_objectives": [float(r.fun) for r in runs],
            "iterations": int(best.nit),
            "status": str(best.message),
            "n_points": int(len(Xs)),
            "params_at_bound": at_bound,
            "time": time.perf_counter() - t0,
            "cpu_time": time.process_time() - cpu0,
        }
        return self

    def _bounds(self, d: int, L: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-parameter (low, high): the box |C| <= chol_bound, |mu| <= mu_bound (inf when None),
        diag(C_l) >= diag_floor."""
        il = _tril_index(d)
        m = len(il[0])
        cb = np.inf if self.chol_bound is None else float(self.chol_bound)
        mb = np.inf if self.mu_bound is None else float(self.mu_bound)
        c_lo = np.full(m, -cb)
        if self.diag_floor is not None:
            c_lo[il[0] == il[1]] = float(self.diag_floor)
        lo = np.concatenate([np.tile(c_lo, L + 1), np.full(L * d, -mb)])
        hi = np.concatenate([np.full((L + 1) * m, cb), np.full(L * d, mb)])
        return lo, hi

    def _start(self, start: int, d: int, L: int, rng) -> np.ndarray:
        """Initial parameters of one start (``init``)."""
        il = _tril_index(d)
        m = len(il[0])
        n = (L + 1) * m + L * d
        if self.init == "uniform":  # the authors' port: every parameter U(-c, c)
            return rng.uniform(-self.init_scale, self.init_scale, size=n)
        diag = il[0] == il[1]
        c0 = []
        for k in range(L + 1):
            if start == 0:  # first start: V close to |x|^2 (weak asymmetric terms)
                c = np.where(diag, 1.0 if k == 0 else 0.1, 0.0)
            else:
                c = rng.normal(0.0, 0.3, size=m)
                c[diag] = np.abs(c[diag]) + 0.5
            c0.append(c)
        mu0 = rng.uniform(-self.init_scale, self.init_scale, size=L * d) if L else np.zeros(0)
        return np.concatenate(c0 + [mu0])

    def _solve(self, th0: np.ndarray, args: tuple, lo: np.ndarray, hi: np.ndarray):
        """One start by ``solver``; the result is clipped to the bounds (trust-constr's iterates
        may sit slightly outside them), and its objective re-evaluated there."""
        if self.solver == "lbfgs":
            bounds = list(zip(np.where(np.isfinite(lo), lo, None), np.where(np.isfinite(hi), hi, None)))
            return minimize(self._objective, th0, args=args, jac=True, method="L-BFGS-B", bounds=bounds,
                            options={"maxiter": int(self.max_iter), "ftol": 1e-12, "gtol": 1e-10})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # trust-constr's "delta_grad == 0.0" on flat stretches
            res = minimize(self._objective, th0, args=args, jac=True, method="trust-constr",
                           bounds=Bounds(lo, hi),
                           options={"maxiter": int(self.max_iter), "xtol": 1e-50, "gtol": 1e-20})
        x = np.clip(res.x, lo, hi)
        res.x, res.fun = x, float(self._objective(x, *args)[0])
        return res

    def _set(self, theta, d, L, scale) -> None:
        _, P, mu = self._unpack(np.asarray(theta, float), d, L)
        self.theta_ = np.asarray(theta, float).copy()
        self.P0_ = P[0]
        self.P_ = P[1:]
        self.mu_ = mu
        self.scale_ = float(scale)
        self.dim_ = d

    @classmethod
    def from_parameters(cls, P0, P, mu, scale: float = 1.0, **params: Any) -> WSAQF:
        """A ready-to-use WSAQF with given P_0 (d, d), P (L, d, d), mu (L, d) in scaled units.

        Each matrix must be symmetric positive definite (used for tests and for building a
        candidate by hand).
        """
        self = cls(**params)
        P0 = np.asarray(P0, float)
        d = P0.shape[0]
        P = np.asarray(P, float).reshape(-1, d, d)
        mu = np.asarray(mu, float).reshape(len(P), d)
        for k, M in enumerate([P0, *P]):
            if not np.allclose(M, M.T) or np.linalg.eigvalsh(0.5 * (M + M.T)).min() <= 0:
                raise ValueError(f"P_{k} must be symmetric positive definite")
        self.P0_, self.P_, self.mu_ = 0.5 * (P0 + P0.T), P, mu
        self.scale_ = float(scale)
        self.dim_ = d
        self.fit_info_ = {"objective": None, "status": "from_parameters"}
        return self

    # --- evaluation ----------------------------------------------------------------------------
    def _P_all(self) -> np.ndarray:
        return np.concatenate([self.P0_[None], self.P_], axis=0)

    def energy(self, X) -> np.ndarray:
        """V(X), (n,) (Khansari-Zadeh & Billard 2014, eq. of the WSAQF)."""
        self._check_fitted()
        X = as_points(X, self.dim_)
        V, _ = self._energy_grad_scaled(X / self.scale_, self._P_all(), self.mu_)
        return V

    def grad(self, X) -> np.ndarray:
        """grad V(X), (n, d), exact."""
        self._check_fitted()
        X = as_points(X, self.dim_)
        _, G = self._energy_grad_scaled(X / self.scale_, self._P_all(), self.mu_)
        return G / self.scale_

    def energy_and_grad(self, X) -> tuple[np.ndarray, np.ndarray]:
        """(V, grad V) in one pass."""
        self._check_fitted()
        X = as_points(X, self.dim_)
        V, G = self._energy_grad_scaled(X / self.scale_, self._P_all(), self.mu_)
        return V, G / self.scale_
