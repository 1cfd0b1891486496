"""NILC: neurally imprinted Lyapunov candidates (Neumann, Lemme & Steil, IROS 2013).

Energy (registry ``nilc-energy``, alias ``nilc``): an extreme learning machine with a fixed random
hidden layer,

    L(x) = w^T sigma(A x + b),   sigma logistic, A, b random and fixed, x scaled by x_max,

learned in w under the linear conditions (docs/energies.md, NILC)

    (i) L(0) = 0,  (iii) grad L(0) = 0                      (1 + d equalities),
    (ii) L(u) >= m at u in U_1,  (iv) grad L(u)^T u >= m at u in U_2   (inequalities, m = 1e-8),

where U_1, U_2 grow by the iterative sampling of counterexamples: draw ``n_candidates`` points
uniformly in the box [-x_max, x_max]^d; while the share with L > 0 or the share with
cos(grad L(u), -u) < 0 is below ``p`` (at most ``max_rounds`` rounds), add the sample with the
smallest L to U_1 and/or the one with the largest cos(grad L, -u) to U_2, re-solve, redraw.
Positivity therefore holds only at the sampled points: NILC declares no guarantee, and every fit
stores an audit (``fit_info_["audit"]``): the share of a dense grid over the box where L <= 0 or
grad L^T x <= 0 (:func:`audit_energy`).

Objectives (``objective``):

- ``"own"``: (1/N) sum |grad L(x_i) + xdot_i|^2 + lam |w|^2 (velocities scaled by v_max), a
  convex QP in w, solved exactly by cvxopt;
- ``"fair"``: the paper's tanh-of-cosine (eq. 30-31, Remark 3) plus lam |w|^2, with the same
  linear constraints, by scipy ``trust-constr`` with exact gradients. Each solve starts from the
  previous round's w if it meets the new constraints, else from the own-objective QP solution
  under them (feasible by construction); a result that is infeasible (beyond 1e-9 |w|_1) or worse
  than its start is discarded. The first solve and a final polish get ``max_iter`` iterations,
  the re-solves in between max(20, max_iter / 5).

Learner (registry ``nilc-ds``, docs/energies.md, the methods' own DS learners; its candidate is
the component ``energy``):
f(x) = W h(x), h = sigma(W_in x + b_h) a second fixed random layer, W learned by the QP
min sum |W h(x_i) - xdot_i|^2 + eps |W|_F^2 with W h(0) = 0 and
grad L(u)^T W h(u) <= -delta |grad L(u)| at sampled u, again grown by counterexamples. Stable
only approximately, inside the sampled box: no guarantee declared.
"""

from __future__ import annotations

import functools
import time
import warnings
from numbers import Integral

import numpy as np
from scipy.linalg import null_space
from scipy.optimize import LinearConstraint, minimize
from scipy.special import expit

from dsbench.api.base import DSLearner, EnergyFunction, as_points
from dsbench.api.params import (
    NON_NEGATIVE,
    NON_NEGATIVE_INT,
    POSITIVE,
    POSITIVE_INT,
    Interval,
    Real,
    StrOptions,
    invalid_parameter,
)
from dsbench.api.registry import register
from dsbench.models.objectives import OBJECTIVES, tanh_cosine

__all__ = ["NILC", "NILCDS", "audit_energy", "grid_points", "FEAS_RTOL"]

#: A sampled inequality counts as met when it holds to FEAS_RTOL |w|_1 (solver accuracy).
FEAS_RTOL = 1e-8
#: Blocked products and the BLAS: OpenBLAS computes ``X @ A`` with a C-ordered (R, d) A by a
#: small-matrix kernel when X has few rows (below about 8,000 here) and by its general kernel
#: otherwise, with different rounding; with A in Fortran order it uses the general kernel at
#: every size. The blocks therefore multiply by ``np.asfortranarray(A)``, which gives, row for
#: row, the bits of the product over all 1e5 candidates at once (tests/test_fit_speed.py).
#:
#: Rows per block of the counterexample screening: a (block, R) float64 feature array of 4096 x
#: 100 is 3.3 MB, inside a core's L2, where 1e5 rows at once (80 MB) stream through memory.
SCREEN_BLOCK = 4096


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return expit(z)


def _fast_sigmoid(z: np.ndarray) -> np.ndarray:
    """The logistic function in place by torch's vectorised kernel, on one thread: within a few
    ulp of scipy's ``expit`` (max 2.2e-16 apart on N(0, 1) inputs) at about a quarter of its cost;
    used only to screen candidates, whose doubtful values are then recomputed with ``expit``."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.sigmoid_(torch.from_numpy(z))
    finally:
        torch.set_num_threads(n)
    return z


def _qp(P, q, G=None, h=None, A=None, b=None) -> tuple[np.ndarray, str]:
    """cvxopt QP: min 1/2 x^T P x + q^T x s.t. G x <= h, A x = b."""
    from cvxopt import matrix, solvers

    args = [matrix(np.asarray(P, float)), matrix(np.asarray(q, float).reshape(-1, 1))]
    kw = {}
    if G is not None and len(G):
        kw["G"] = matrix(np.asarray(G, float))
        kw["h"] = matrix(np.asarray(h, float).reshape(-1, 1))
    if A is not None and len(A):
        kw["A"] = matrix(np.asarray(A, float))
        kw["b"] = matrix(np.asarray(b, float).reshape(-1, 1))
    sol = solvers.qp(*args, **kw, options={"show_progress": False, "abstol": 1e-10, "reltol": 1e-10,
                                             "feastol": 1e-10, "maxiters": 200})
    x = np.array(sol["x"]).ravel()
    if not np.all(np.isfinite(x)):
        raise RuntimeError(f"the NILC QP returned a non-finite solution (status {sol['status']})")
    return x, str(sol["status"])


def grid_points(lo: np.ndarray, hi: np.ndarray, n_points: int) -> np.ndarray:
    """A regular grid over the box [lo, hi] with about ``n_points`` points (same count per axis)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    d = len(lo)
    k = max(2, int(round(n_points ** (1.0 / d))))
    axes = [np.linspace(lo[j], hi[j], k) for j in range(d)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d)


def audit_energy(energy, lo, hi, n_points: int = 40000) -> dict:
    """Share of a dense grid over [lo, hi] (the origin left out) where positivity (V <= 0) or the
    ray condition (grad V^T x <= 0) fails, for any energy."""
    X = grid_points(lo, hi, n_points)
    scale = float(np.max(np.abs(X))) or 1.0
    X = X[np.linalg.norm(X, axis=1) > 1e-12 * scale]
    V = np.asarray(energy.energy(X))
    G = np.asarray(energy.grad(X))
    ray = np.sum(G * X, axis=1)
    return {
        "grid_points": int(len(X)),
        "share_nonpositive": float(np.mean(V <= 0)),
        "share_ray_violation": float(np.mean(ray <= 0)),
        "share_any_violation": float(np.mean((V <= 0) | (ray <= 0))),
        "box": [np.asarray(lo, float).tolist(), np.asarray(hi, float).tolist()],
    }


class _ELM:
    """Shared random-feature pieces: features, their Jacobians, the input scaling."""

    def _features(self, Xs):
        """sigma(A x + b) (n, R) and sigma'(A x + b) (n, R)."""
        s = _sigmoid(Xs @ self.A_.T + self.b_)
        return s, s * (1.0 - s)

    def _grad_features(self, Xs):
        """d/dx of the features: (n, d, R) = A^T diag(sigma')."""
        _, ds = self._features(Xs)
        return self.A_.T[None, :, :] * ds[:, None, :]


@register("nilc-energy", aliases=("nilc",))
class NILC(_ELM, EnergyFunction):
    """NILC Lyapunov candidate L = w^T sigma(A x + b) (Neumann, Lemme & Steil 2013).

    Hyperparameters: ``n_hidden`` (R = 100), ``objective`` ("fair" | "own"), ``beta`` (fair slope,
    1.0), ``lam`` (1e-8), ``weight_std`` (std of A on inputs scaled by x_max: 3.0, the port's
    N(0, 0.1^2) on mm inputs for x_max of about 30 mm), ``bias_std`` (0.1), ``margin`` (m = 1e-8),
    ``p`` (0.95), ``n_candidates`` (1e5), ``max_rounds`` (50), ``max_iter`` (trust-constr
    iterations per solve for "fair", 300), ``audit_points`` (40000), ``random_state``.
    """

    default_guarantees = frozenset()
    conformance_params = {"n_hidden": 30, "n_candidates": 2000, "max_rounds": 5, "max_iter": 50,
                          "audit_points": 2000}
    _parameter_constraints = {
        "n_hidden": [POSITIVE_INT],
        "objective": [StrOptions(set(OBJECTIVES))],
        "beta": [POSITIVE],
        "lam": [NON_NEGATIVE],
        "weight_std": [POSITIVE],
        "bias_std": [NON_NEGATIVE],
        "margin": [NON_NEGATIVE],
        "p": [Interval(Real, 0, 1, closed="right")],
        "n_candidates": [POSITIVE_INT],
        "max_rounds": [NON_NEGATIVE_INT],
        "max_iter": [POSITIVE_INT],
        "audit_points": [POSITIVE_INT],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        n_hidden: int = 100,
        objective: str = "fair",
        beta: float = 1.0,
        lam: float = 1e-8,
        weight_std: float = 3.0,
        bias_std: float = 0.1,
        margin: float = 1e-8,
        p: float = 0.95,
        n_candidates: int = 100000,
        max_rounds: int = 50,
        max_iter: int = 300,
        audit_points: int = 40000,
        random_state: int | None = 0,
    ):
        self.n_hidden = n_hidden
        self.objective = objective
        self.beta = beta
        self.lam = lam
        self.weight_std = weight_std
        self.bias_std = bias_std
        self.margin = margin
        self.p = p
        self.n_candidates = n_candidates
        self.max_rounds = max_rounds
        self.max_iter = max_iter
        self.audit_points = audit_points
        self.random_state = random_state

    # --- the linear pieces in w --------------------------------------------------------------
    def _rows_value(self, U):
        return self._features(U)[0]  # L(u) = row . w

    def _rows_ray(self, U):
        return np.einsum("nd,ndr->nr", U, self._grad_features(U))  # grad L(u)^T u = row . w

    def _solve(self, Phi, Vd, U1, U2, w0, polish: bool = False):
        """One constrained fit of w; returns (w, status)."""
        R = self.A_.shape[0]
        N = len(Vd)
        zero = np.zeros((1, self.dim_))
        Aeq = np.vstack([self._rows_value(zero), self._grad_features(zero)[0]])
        Gin = np.vstack([self._rows_value(U1), self._rows_ray(U2)]) if len(U1) + len(U2) else np.zeros((0, R))
        # own QP: (1/N) sum |Phi_i w + v_i|^2 + lam |w|^2
        Pm = 2.0 * (np.einsum("ndr,nds->rs", Phi, Phi) / N + self.lam * np.eye(R))
        qv = 2.0 * np.einsum("ndr,nd->r", Phi, Vd) / N
        first = w0 is None
        w_qp, status = _qp(Pm, qv, -Gin, -self.margin * np.ones(len(Gin)), Aeq, np.zeros(len(Aeq)))
        if self.objective == "own":
            return w_qp, status

        def fun(w):
            G = np.einsum("ndr,r->nd", Phi, w)
            J, dG = tanh_cosine(G, Vd, self.beta)
            return J / N + self.lam * w @ w, np.einsum("ndr,nd->r", Phi, dG) / N + 2 * self.lam * w

        # the 1 + d equalities are eliminated exactly: w = B z with B an orthonormal basis of
        # null(Aeq); trust-constr handles only the inequalities
        B = null_space(Aeq)

        def fun_z(z):
            J, g = fun(B @ z)
            return J, B.T @ g

        def violation(w):
            return float(np.max(self.margin - Gin @ w, initial=0.0)) if len(Gin) else 0.0

        tol = FEAS_RTOL * max(1.0, float(np.abs(w_qp).sum()))
        # start from the previous w if it meets the new constraints, else from the QP solution
        # (feasible by construction); the first solve and the final polish get max_iter
        start = w0 if (w0 is not None and violation(w0) <= tol) else w_qp
        start = B @ (B.T @ start)
        iters = int(self.max_iter) if first or polish else max(20, int(self.max_iter) // 5)
        cons = [LinearConstraint(Gin @ B, self.margin, np.inf)] if len(Gin) else []
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="delta_grad == 0.0")
            res = minimize(fun_z, B.T @ start, jac=True, method="trust-constr", constraints=cons,
                           options={"maxiter": iters, "gtol": 1e-10, "xtol": 1e-12,
                                    # the start sits on active constraints: a small barrier keeps
                                    # the interior-point method near it (docs/energies.md)
                                    "initial_barrier_parameter": 1e-6, "initial_tr_radius": 0.1})
        w = B @ res.x
        if violation(w) <= tol and fun(w)[0] <= fun(start)[0]:
            return w, f"trust-constr: {res.message}"
        return start, (f"trust-constr result {'infeasible' if violation(w) > tol else 'worse'} "
                       "than its feasible start: kept the start")

    def fit(self, demos, y=None) -> NILC:
        """Fit w on ``demos.energy_data()`` with the iterative sampling of counterexamples."""
        self._validate_hyperparameters()
        t0, cpu0 = time.perf_counter(), time.process_time()
        X, Xdot = demos.energy_data()
        d = demos.d
        scale, vscale = float(demos.x_max), float(demos.v_max)
        if not (scale > 0 and vscale > 0):
            raise ValueError("the demos have no extent or no motion (x_max or v_max = 0)")
        keep = np.linalg.norm(Xdot, axis=1) > 0
        if not keep.any():
            raise ValueError("no energy training point has a non-zero velocity")
        Xs, Vd = X[keep] / scale, Xdot[keep] / vscale
        rng = np.random.default_rng(self.random_state)
        R = int(self.n_hidden)
        self.A_ = rng.normal(0.0, self.weight_std, size=(R, d))
        self.b_ = rng.normal(0.0, self.bias_std, size=R)
        self.scale_ = scale
        self.dim_ = d
        Phi = self._grad_features(Xs)
        U1, U2 = np.zeros((0, d)), np.zeros((0, d))
        w, status = self._solve(Phi, Vd, U1, U2, None)
        rounds, shares = 0, []
        for rounds in range(int(self.max_rounds) + 1):
            C = rng.uniform(-1.0, 1.0, size=(int(self.n_candidates), d))
            Lc, cos_neg = self._screen(C, w)
            sp, sr = float(np.mean(Lc > 0)), float(np.mean(cos_neg < 0))
            shares.append((sp, sr))
            if (sp >= self.p and sr >= self.p) or rounds == self.max_rounds:
                break
            if sp < self.p:
                U1 = np.vstack([U1, C[np.argmin(Lc)]])
            if sr < self.p:
                U2 = np.vstack([U2, C[np.argmax(cos_neg)]])
            w, status = self._solve(Phi, Vd, U1, U2, w)
        if self.objective == "fair" and rounds > 0:
            # polish on the final constraint set with the full iteration budget
            w, status = self._solve(Phi, Vd, U1, U2, w, polish=True)
        self.w_ = w
        self.U1_, self.U2_ = U1 * scale, U2 * scale
        self.fit_info_ = {
            "objective_name": self.objective,
            "status": status,
            "rounds": int(rounds),
            "n_constraint_points": [int(len(U1)), int(len(U2))],
            "sampled_shares": [list(s) for s in shares],  # (share L > 0, share ray OK) per round
            "n_points": int(len(Xs)),
        }
        self.fit_info_["audit"] = audit_energy(self, -scale * np.ones(d), scale * np.ones(d),
                                               int(self.audit_points))
        self.fit_info_["time"] = time.perf_counter() - t0
        self.fit_info_["cpu_time"] = time.process_time() - cpu0
        return self

    def _screen(self, C: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """L(c) and cos(grad L(c), -c) at the candidates C (scaled units) for weights w: the
        screening of a counterexample round (the shares and the most violating samples), where
        float32 is enough. Evaluated in blocks of :data:`SCREEN_BLOCK` rows, so the (n, R)
        features stay in cache; row for row the same operations as on all rows at once (equal to the
        bit, tests/test_fit_speed.py)."""
        A32, w32, b32 = self.A_.astype(np.float32), w.astype(np.float32), self.b_.astype(np.float32)
        A32f = np.asfortranarray(A32)  # see SCREEN_BLOCK (BLAS kernels)
        n = len(C)
        Lc, cos_neg = np.empty(n), np.empty(n)
        for i in range(0, n, SCREEN_BLOCK):
            Cb = C[i:i + SCREEN_BLOCK]
            sc = Cb.astype(np.float32) @ A32.T
            sc += b32
            expit(sc, out=sc)
            Lc[i:i + SCREEN_BLOCK] = sc @ w32
            ds = 1 - sc
            ds *= sc
            ds *= w32
            Gc = (ds @ A32f).astype(float)
            cos_neg[i:i + SCREEN_BLOCK] = -np.sum(Gc * Cb, axis=1) / np.maximum(
                np.linalg.norm(Gc, axis=1) * np.linalg.norm(Cb, axis=1), 1e-300)
        return Lc, cos_neg

    # --- evaluation ----------------------------------------------------------------------------
    def energy(self, X) -> np.ndarray:
        """L(X), (n,)."""
        self._check_fitted()
        Xs = as_points(X, self.dim_) / self.scale_
        return self._features(Xs)[0] @ self.w_

    def grad(self, X) -> np.ndarray:
        """grad L(X) = A^T (sigma' * w) / scale, (n, d)."""
        self._check_fitted()
        Xs = as_points(X, self.dim_) / self.scale_
        _, ds = self._features(Xs)
        return (ds * self.w_) @ self.A_ / self.scale_

    def audit(self, factor: float = 1.0, n_points: int | None = None) -> dict:
        """:func:`audit_energy` over the box [-factor x_max, factor x_max]^d."""
        self._check_fitted()
        s = factor * self.scale_ * np.ones(self.dim_)
        return audit_energy(self, -s, s, int(n_points or self.audit_points))


@register("nilc-ds")
class NILCDS(DSLearner):
    """NILC's constrained ELM dynamics f(x) = W sigma(W_in x + b_h) (docs/energies.md, the methods'
    own DS learners).

    The candidate L is the component ``energy``, a NILC energy fitted first (default
    ``NILC(objective="own")``, NILC's own QP candidate; nested ``energy__<name>``; its
    ``random_state`` is this learner's); then W (d x R) solves the QP
    min (1/N) sum |W h(x_i) - xdot_i|^2 + eps |W|_F^2 on the protocol's DS points, with
    W h(0) = 0 and grad L(u)^T W h(u) <= -delta |grad L(u)| at the sampled u (iterative
    counterexamples as for the candidate, from ``n_initial`` uniform points).
    Hyperparameters: ``n_hidden`` (100), ``weight_std`` (3.0), ``bias_std`` (1.0), ``eps``
    (1e-6), ``delta`` (1e-3), ``p`` (0.95), ``n_candidates`` (1e5), ``max_rounds`` (50),
    ``n_initial`` (100), ``energy``, ``random_state``.
    """

    default_guarantees = frozenset()
    default_components = {"energy": functools.partial(NILC, objective="own")}
    conformance_params = {"n_hidden": 30, "n_candidates": 2000, "max_rounds": 5, "n_initial": 20,
                          "energy__n_hidden": 30, "energy__n_candidates": 2000, "energy__max_rounds": 5,
                          "energy__audit_points": 2000}
    _parameter_constraints = {
        "n_hidden": [POSITIVE_INT],
        "weight_std": [POSITIVE],
        "bias_std": [NON_NEGATIVE],
        "eps": [POSITIVE],
        "delta": [NON_NEGATIVE],
        "p": [Interval(Real, 0, 1, closed="right")],
        "n_candidates": [POSITIVE_INT],
        "max_rounds": [NON_NEGATIVE_INT],
        "n_initial": [NON_NEGATIVE_INT],
        "energy": [NILC, str, None],
        "random_state": [Interval(Integral, 0, None, closed="left"), None],  # seeds: r and r + 1
    }

    def __init__(
        self,
        n_hidden: int = 100,
        weight_std: float = 3.0,
        bias_std: float = 1.0,
        eps: float = 1e-6,
        delta: float = 1e-3,
        p: float = 0.95,
        n_candidates: int = 100000,
        max_rounds: int = 50,
        n_initial: int = 100,
        energy: NILC | str | None = None,
        random_state: int | None = 0,
    ):
        self.n_hidden = n_hidden
        self.weight_std = weight_std
        self.bias_std = bias_std
        self.eps = eps
        self.delta = delta
        self.p = p
        self.n_candidates = n_candidates
        self.max_rounds = max_rounds
        self.n_initial = n_initial
        self.energy = energy
        self.random_state = random_state

    def _check_params(self) -> None:
        if not isinstance(self._component("energy"), NILC):
            raise invalid_parameter("energy", "NILCDS", "a NILC energy (nilc-energy): the QP's constraints "
                                    "are linear in W only for its candidate", self.energy)

    def _h(self, Xs):
        return _sigmoid(Xs @ self.Win_.T + self.bh_)

    def _constraint_rows(self, Us):
        """Rows of the linear map vec(W) -> grad L(u)^T W h(u) (W row-major, d x R), and |grad L|."""
        gL = self.energy_.grad(Us * self.scale_) * self.scale_  # scaled-coordinate gradient
        H = self._h(Us)
        return np.einsum("nd,nr->ndr", gL, H).reshape(len(Us), -1), np.linalg.norm(gL, axis=1)

    def fit(self, demos, y=None) -> NILCDS:
        self._validate_hyperparameters()
        t0, cpu0 = time.perf_counter(), time.process_time()
        self.energy_ = self._new_component("energy", self.random_state).fit(demos)
        X, Xdot = demos.ds_data()
        d = demos.d
        self.scale_, self.vscale_ = float(demos.x_max), float(demos.v_max)
        Xs, Vd = X / self.scale_, Xdot / self.vscale_
        rng = np.random.default_rng(None if self.random_state is None else self.random_state + 1)
        R = int(self.n_hidden)
        self.Win_ = rng.normal(0.0, self.weight_std, size=(R, d))
        self.bh_ = rng.normal(0.0, self.bias_std, size=R)
        self.dim_ = d
        H = self._h(Xs)
        N = len(Xs)
        # vec(W) row-major: (W h)_j = sum_r W[j, r] h_r
        HH = H.T @ H / N
        Pm = 2.0 * (np.kron(np.eye(d), HH) + self.eps * np.eye(d * R))
        qv = -2.0 * (Vd.T @ H / N).ravel()
        Aeq = np.kron(np.eye(d), self._h(np.zeros((1, d))))
        U = rng.uniform(-1.0, 1.0, size=(int(self.n_initial), d))
        rounds, shares, status = 0, [], ""
        for rounds in range(int(self.max_rounds) + 1):
            Gr, gn = self._constraint_rows(U)
            wv, status = _qp(Pm, qv, Gr, -self.delta * gn, Aeq, np.zeros(d))
            self.W_ = wv.reshape(d, R)
            C = rng.uniform(-1.0, 1.0, size=(int(self.n_candidates), d))
            share, worst = self._round_check(C)
            shares.append(share)
            if share >= self.p or rounds == self.max_rounds:
                break
            U = np.vstack([U, C[worst]])
        self.U_ = U * self.scale_
        self.fit_info_ = {
            "status": status,
            "rounds": int(rounds),
            "n_constraint_points": int(len(U)),
            "sampled_share_decreasing": shares,
            "energy": self.energy_.fit_info_,
            "time": time.perf_counter() - t0,
            "cpu_time": time.process_time() - cpu0,
        }
        return self

    def _decrease_cosines(self, C: np.ndarray, sigmoid=_sigmoid) -> tuple[np.ndarray, np.ndarray]:
        """cos(grad L(u), f(u)) at the candidates C (scaled units), the check of a counterexample
        round, and a bound on how far each value can move if ``sigmoid`` is off by a few ulp.

        Evaluated in blocks of :data:`SCREEN_BLOCK` rows (in cache). With the default sigmoid
        (scipy's ``expit``) the values are, row for row, those of ``energy_.grad`` and ``_h`` on
        all rows at once, to the bit (tests/test_fit_speed.py). The bound: an absolute error of
        at most 8 eps in every sigmoid value s (so at most 9 eps in s (1 - s), with its own
        rounding) and the rounding of the two products over the R units (at most R eps times
        the sum of the terms' magnitudes, for both evaluations together) move grad L by at most
        E_g = (9 + R) eps |sum_r |w_r| |A_r|| / x_max and f by E_f = (9 + R) eps |sum_r |W_r||,
        so the cosine of the two by at most 2 (E_g / |grad L| + E_f / |f|); twice that, plus
        1e-14 for the cosine's own arithmetic, is returned.
        """
        e, s = self.energy_, self.scale_
        n, R = len(C), len(e.w_)
        gam = 2.0 * (9.0 + R) * np.finfo(float).eps
        Eg = gam * np.linalg.norm(np.abs(e.w_) @ np.abs(e.A_)) / e.scale_
        Ef = gam * np.linalg.norm(np.abs(self.W_).sum(axis=1))
        Af = np.asfortranarray(e.A_)  # see SCREEN_BLOCK (BLAS kernels)
        cos, err = np.empty(n), np.empty(n)
        for i in range(0, n, SCREEN_BLOCK):
            Cb = C[i:i + SCREEN_BLOCK]
            z = ((Cb * s) / e.scale_) @ e.A_.T  # energy_.grad(Cb * s) = A^T (sigma' * w) / x_max
            z += e.b_
            z = sigmoid(z)
            ds = 1.0 - z
            ds *= z
            ds *= e.w_
            gL = ds @ Af
            gL /= e.scale_
            h = Cb @ self.Win_.T
            h += self.bh_
            F = sigmoid(h) @ self.W_.T
            ng, nf = np.linalg.norm(gL, axis=1), np.linalg.norm(F, axis=1)
            cos[i:i + SCREEN_BLOCK] = np.sum(gL * F, axis=1) / np.maximum(ng * nf, 1e-300)
            with np.errstate(divide="ignore"):
                err[i:i + SCREEN_BLOCK] = 2.0 * (Eg / ng + Ef / nf) + 1e-14
        return cos, err

    def _round_check(self, C: np.ndarray) -> tuple[float, int]:
        """(share of C with cos(grad L, f) < 0, index of the largest cosine) of one round, exactly
        as with scipy's sigmoid on every candidate, at a fraction of its cost: the cosines are
        screened with torch's vectorised sigmoid (within a few ulp of scipy's), then recomputed
        with scipy's wherever the bound of :meth:`_decrease_cosines` leaves the sign, or the
        place of the maximum, in doubt. Outside that set the screened values are decided: a
        sign with |cos| > bound is the exact one, and a value more than both bounds below the
        screened maximum cannot be the exact maximum."""
        cos, err = self._decrease_cosines(C, _fast_sigmoid)
        top = int(np.argmax(cos))
        doubt = (np.abs(cos) <= err) | (cos + err >= cos[top] - err[top])
        idx = np.flatnonzero(doubt)
        cos[idx] = self._decrease_cosines(C[idx])[0]
        return float(np.mean(cos < 0)), int(np.argmax(cos))

    def velocity(self, X) -> np.ndarray:
        """f(X) = W sigma(W_in x / x_max + b_h) * v_max, (n, d)."""
        self._check_fitted()
        Xs = as_points(X, self.dim_) / self.scale_
        return self._h(Xs) @ self.W_.T * self.vscale_
