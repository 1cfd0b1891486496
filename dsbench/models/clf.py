"""The one CLF correction: a stable DS from an original DS and a Lyapunov candidate (Sec. IV-B).

``x' = g(x) = o(x) + u(x)`` with ``u`` the minimum-norm correction of the QP (46)-(47)::

    min_u u^T u   s.t.  (a) (o + u)^T grad V <= -rho(x)
                        (b) (o + u)^T P x <= 0        where (1 - eta) r^2 <= x^T P x <= (1 + eta) r^2

(47b) is the position constraint, softened to a band as in Remark 2. Where only (47a) can be
active (no position constraint, or x outside the band) the QP has the closed form (49),
``u = -ReLU(o^T G + rho) G / |G|^2``, evaluated for all such points at once; cvxopt solves the
QP only at the points inside the band (then polished on its active set, so closed form and QP
agree to rounding where (47b) is inactive).

Used by the PA (GPR + NEUM) and by CLF-DM (GMR/GPR + WSAQF, with its own ``rho``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsbench.api.base import DSLearner, as_points

__all__ = [
    "PositionConstraint",
    "CLFCorrectedDS",
    "CorrectedLearner",
    "rho_paper",
    "rho_constant",
    "rho_linear_decay",
    "rho_authors_lasa",
    "authors_lasa_speed",
    "AUTHORS_LASA_DIVISOR",
    "closed_form_correction",
    "solve_qp_correction",
    "corrected_guarantees",
    "STABILISING_ENERGY",
]

#: What the correction needs of V for global asymptotic stability: V(0) = 0, V > 0 and no other
#: critical point (where grad V = 0 the correction vanishes, eq. 49, so a spurious minimum of V
#: would be a spurious equilibrium of g).
STABILISING_ENERGY = frozenset({"zero_at_goal", "positive_definite", "no_spurious_minimum"})

Rho = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class PositionConstraint:
    """Constraint (47b): the set {x^T P x <= r^2} is invariant; active in the band of Remark 2."""

    P: Any
    r: float
    eta: float = 0.1

    def matrix(self, d: int) -> np.ndarray:
        P = np.asarray(self.P, dtype=float)
        if P.shape != (d, d):
            raise ValueError(f"position constraint P must be {d}x{d}, got shape {P.shape}")
        P = 0.5 * (P + P.T)
        if np.linalg.eigvalsh(P).min() < -1e-12 * max(1.0, float(np.abs(P).max())):
            raise ValueError("position constraint P must be positive semidefinite")
        if not (np.isfinite(self.r) and self.r >= 0):
            raise ValueError(f"position constraint r must be >= 0, got {self.r}")
        if not (0 <= self.eta < 1):
            raise ValueError(f"position constraint eta must be in [0, 1), got {self.eta}")
        return P

    def active(self, X: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Rows where (47b) is switched on: (1 - eta) r^2 <= x^T P x <= (1 + eta) r^2, r > 0."""
        if self.r <= 0:
            return np.zeros(X.shape[0], dtype=bool)
        q = np.einsum("ni,ij,nj->n", X, P, X)
        r2 = self.r**2
        return (q >= (1 - self.eta) * r2) & (q <= (1 + self.eta) * r2)


@dataclass(frozen=True)
class SpeedBound:
    """rho(x) = |grad V(x)| vbar(x), a picklable callable ``rho(X, G) -> (n,)``.

    ``kind``: ``"paper"``, vbar = v (1 - exp(-x^T x / (2 l^2))) (eq. 57, v = v_M / gamma, l = x_M);
    ``"constant"``, vbar = v (eq. 59); ``"linear"``, vbar = v (1 - exp(-|x| / l)).
    """

    kind: str
    v: float
    length: float = 1.0

    def vbar(self, X: np.ndarray) -> np.ndarray:
        if self.kind == "paper":
            return self.v * -np.expm1(-np.sum(X * X, axis=1) / (2.0 * self.length**2))
        if self.kind == "linear":
            return self.v * -np.expm1(-np.linalg.norm(X, axis=1) / self.length)
        return np.full(X.shape[0], float(self.v))

    def __call__(self, X: np.ndarray, G: np.ndarray) -> np.ndarray:
        return np.linalg.norm(G, axis=1) * self.vbar(X)


def rho_paper(x_max: float, v_max: float, gamma: float = 10.0) -> Rho:
    """rho(x) = |grad V| (v_M / gamma) (1 - exp(-x^T x / (2 x_M^2)))  (eq. 57)."""
    if not (x_max > 0 and v_max > 0 and gamma > 0):
        raise ValueError(f"rho_paper needs x_max, v_max, gamma > 0, got {x_max}, {v_max}, {gamma}")
    return SpeedBound("paper", v_max / gamma, x_max)


def rho_constant(v_bar: float = 5.0) -> Rho:
    """rho(x) = |grad V| v_bar, v_bar constant (eq. 59, the generalisation setting)."""
    if not v_bar > 0:
        raise ValueError(f"v_bar must be positive, got {v_bar}")
    return SpeedBound("constant", float(v_bar))


def rho_linear_decay(x_max: float, v_max: float, gamma: float = 10.0, length: float | None = None) -> Rho:
    """rho(x) = |grad V| (v_M / gamma) (1 - exp(-|x| / l)), l = x_M unless given.

    A remedy for eq. (57) near the goal (docs/generalisation.md): there eq. (57)'s speed bound
    decays like |x|^2 / (2 x_M^2), so |x| shrinks only algebraically and rollouts from off-demo
    starts stall short of the goal; this one decays like |x| / l (exponential approach, rate
    v_M / (gamma l)) and saturates at the same v_M / gamma far away.
    """
    length = x_max if length is None else length
    if not (x_max > 0 and v_max > 0 and gamma > 0 and length > 0):
        raise ValueError(
            f"rho_linear_decay needs x_max, v_max, gamma, length > 0, got {x_max}, {v_max}, {gamma}, {length}"
        )
    return SpeedBound("linear", v_max / gamma, length)


#: The divisor of the NEUM authors' LASA script's speed bound (their velocities are in mm/s).
AUTHORS_LASA_DIVISOR = 1e3


def authors_lasa_speed(velocities: Sequence[np.ndarray], divisor: float = AUTHORS_LASA_DIVISOR) -> float:
    """The constant speed bound the NEUM authors' LASA script passes as rho / |grad V|.

    ``velocities``: one (T_n, d) array per demo, the velocities of the energy training samples
    (the paper protocol's ``vel[1:-1:20]``). Their script computes, from the array of shape
    (demos, time, d), ``max sqrt(sum over axis 1 of v^2) / 1000``: axis 1 is the *time* axis, so
    the result is the largest per-demo, per-coordinate root-sum-square over time,

        v_bar = max_{n, j} sqrt(sum_t v_{n,t,j}^2) / 1000,

    where the comment beside it cites eq. (57) and a sum over the coordinates (the largest speed)
    was evidently meant. This function reproduces what the script computes, not what it meant
    (docs/neum.md, "The authors' speed bound"). Demos of unequal length are allowed (the sum runs
    over each demo's own samples).
    """
    arrs = [np.asarray(v, dtype=float) for v in velocities]
    if not arrs or any(a.ndim != 2 or a.shape[0] == 0 for a in arrs):
        raise ValueError("authors_lasa_speed needs one non-empty (T, d) velocity array per demo")
    if len({a.shape[1] for a in arrs}) != 1:
        raise ValueError("every demo's velocities must have the same dimension")
    if not divisor > 0:
        raise ValueError(f"divisor must be positive, got {divisor}")
    per_demo_coord = np.stack([np.sqrt(np.sum(a * a, axis=0)) for a in arrs])  # (demos, d)
    return float(np.max(per_demo_coord)) / float(divisor)


def rho_authors_lasa(demos: Any, divisor: float = AUTHORS_LASA_DIVISOR) -> Rho:
    """rho(x) = |grad V(x)| v_bar with v_bar = :func:`authors_lasa_speed` of the demos' energy
    training velocities (``demos.protocol.energy_samples`` of every selected demo): the NEUM
    authors' LASA script in place of eq. (57). A constant bound, so rho(0) != 0 (as eq. 59)."""
    samples = demos.protocol.energy_samples
    sl = slice(*samples) if samples is not None else slice(None)
    v = authors_lasa_speed([tr.vel[sl] for tr in demos.trajectories], divisor)
    if not v > 0:
        raise ValueError("the demos' energy samples carry no velocity: the authors' speed bound is 0")
    return SpeedBound("constant", v)


def closed_form_correction(O: np.ndarray, G: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """u = -ReLU(o^T G + rho) G / |G|^2 (eq. 49-50), batched; u = 0 where G = 0."""
    s = np.sum(O * G, axis=1) + rho
    g2 = np.sum(G * G, axis=1)
    ok = g2 > 0
    coef = np.zeros_like(s)
    coef[ok] = np.maximum(s[ok], 0.0) / g2[ok]
    return -coef[:, None] * G


def solve_qp_correction(
    O: np.ndarray, G: np.ndarray, rho: np.ndarray, PX: np.ndarray | None = None
) -> np.ndarray:
    """The QP (46)-(47) by cvxopt, one point at a time (rows of O, G, rho; PX = P x or None).

    Each constraint row is normalised (the feasible set is unchanged), the interior-point
    solution is then polished: the constraints with positive multipliers are solved as
    equalities, kept if the result is feasible (KKT), so the answer is exact to rounding.
    """
    from cvxopt import matrix, solvers

    O, G = np.atleast_2d(O), np.atleast_2d(G)
    n, d = O.shape
    rho = np.broadcast_to(np.asarray(rho, float), (n,))
    out = np.zeros((n, d))
    opts = {"show_progress": False, "abstol": 1e-12, "reltol": 1e-12, "feastol": 1e-12, "maxiters": 100}
    Pq = matrix(2.0 * np.eye(d))
    q = matrix(np.zeros(d))
    for i in range(n):
        rows, rhs = [], []
        for a, b in [(G[i], -rho[i] - O[i] @ G[i])] + (
            [(PX[i], -O[i] @ PX[i])] if PX is not None else []
        ):
            na = np.linalg.norm(a)
            if na > 0:
                rows.append(a / na)
                rhs.append(b / na)
            elif b < 0:
                raise ValueError(f"QP (46)-(47) infeasible at row {i}: 0 <= {b:.3e} required")
        if not rows:
            continue
        A, h = np.array(rows), np.array(rhs)
        if np.all(h >= 0):  # u = 0 is feasible, hence optimal
            continue
        sol = solvers.qp(Pq, q, matrix(A), matrix(h), options=opts)
        if sol["status"] != "optimal" and sol["x"] is None:
            raise RuntimeError(f"cvxopt QP failed at row {i}: {sol['status']}")
        u = np.array(sol["x"]).ravel()
        z = np.array(sol["z"]).ravel()
        act = z > 1e-9 * max(1.0, float(z.max()))
        if act.any():
            Aa = A[act]
            try:  # KKT on the active set: u = -Aa^T lam, Aa u = h_a, lam >= 0
                lam = np.linalg.solve(Aa @ Aa.T, -h[act])
            except np.linalg.LinAlgError:
                lam = None
            if lam is not None:
                up = -Aa.T @ lam
                if np.all(lam >= -1e-12) and np.all(A @ up <= h + 1e-10 * (1 + np.abs(h))):
                    u = up
        out[i] = u
    return out


class CLFCorrectedDS:
    """``g(x) = o(x) + u(x)``: the QP (46)-(47) correction of an original DS by an energy.

    ``original``: an object with ``predict(X)`` or a callable X -> (n, d); ``energy``: has
    ``grad(X)``; ``rho``: callable ``rho(X, G) -> (n,)`` with G = grad V(X) (positive definite,
    e.g. :func:`rho_paper`); ``position_constraint``: optional :class:`PositionConstraint`.
    """

    def __init__(
        self,
        original: Any,
        energy: Any,
        rho: Rho,
        position_constraint: PositionConstraint | None = None,
    ):
        self.original = original
        self.energy = energy
        self.rho = rho
        self.position_constraint = position_constraint

    def _o(self, X: np.ndarray) -> np.ndarray:
        f = getattr(self.original, "predict", None) or self.original
        return np.asarray(f(X), dtype=float).reshape(X.shape)

    def _parts(self, X) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        X = as_points(X)
        if not np.all(np.isfinite(X)):
            raise ValueError("query points have a non-finite value")
        O = self._o(X)
        G = np.asarray(self.energy.grad(X), dtype=float).reshape(X.shape)
        rho = np.asarray(self.rho(X, G), dtype=float).reshape(X.shape[0])
        return X, O, G, rho

    def _u(self, X, O, G, rho) -> np.ndarray:
        u = closed_form_correction(O, G, rho)
        pc = self.position_constraint
        if pc is not None:
            P = pc.matrix(X.shape[1])
            act = pc.active(X, P)
            if act.any():
                u[act] = solve_qp_correction(O[act], G[act], rho[act], X[act] @ P)
        return u

    def correction(self, X) -> np.ndarray:
        """u(X) (n, d): closed form (49) where only (47a) can be active, cvxopt QP in the band."""
        return self._u(*self._parts(X))

    def velocity(self, X) -> np.ndarray:
        """g(X) = o(X) + u(X) (n, d)  (eq. 45)."""
        X, O, G, rho = self._parts(X)
        return O + self._u(X, O, G, rho)

    def qp_correction(self, X) -> np.ndarray:
        """u(X) from the cvxopt QP at every row (for checks; slow: one QP per point)."""
        X, O, G, rho = self._parts(X)
        pc = self.position_constraint
        if pc is None:
            return solve_qp_correction(O, G, rho)
        P = pc.matrix(X.shape[1])
        act = pc.active(X, P)
        PX = np.where(act[:, None], X @ P, 0.0)  # a zero row: (47b) switched off
        return solve_qp_correction(O, G, rho, PX)


def corrected_guarantees(energy_guarantees: frozenset[str], original_at_goal: bool,
                         rho_zero_at_goal: bool = True) -> frozenset[str]:
    """What g = o + u certifies. f(0) = 0 needs o(0) = 0 and u(0) = 0; by (49) u(0) =
    -ReLU(rho(0)) grad V(0) / |grad V(0)|^2, which is 0 when grad V(0) = 0 (``zero_at_goal``) or
    rho(0) = 0. Global stability needs also V a strict Lyapunov function candidate
    (:data:`STABILISING_ENERGY`): then dV/dt <= -rho < 0 wherever x != 0 (47a)."""
    energy_guarantees = frozenset(energy_guarantees)
    if not original_at_goal or not (rho_zero_at_goal or "zero_at_goal" in energy_guarantees):
        return frozenset()
    out = {"equilibrium_at_goal"}
    if STABILISING_ENERGY <= frozenset(energy_guarantees):
        out.add("globally_stable")
    return frozenset(out)


class CorrectedLearner(DSLearner):
    """Base of learners that are an original DS stabilised by :class:`CLFCorrectedDS`: a
    subclass's ``fit`` sets ``original_`` (with ``predict``), ``energy_``, ``ds_`` and ``dim_``.
    Its energy is the component ``energy``; ``guarantees`` follow :func:`corrected_guarantees`
    (``_original_at_goal``: the subclass's original DS has o(0) = 0; ``_rho_zero_at_goal``: its
    speed bound vanishes at 0)."""

    default_guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})

    def _original_at_goal(self) -> bool:
        return True

    def _rho_zero_at_goal(self) -> bool:
        return True

    @property
    def guarantees(self) -> frozenset[str]:
        return corrected_guarantees(self._component_guarantees("energy"), self._original_at_goal(),
                                    self._rho_zero_at_goal())

    def velocity(self, X) -> np.ndarray:
        """g(X) = o(X) + u(X) (eq. 45), the corrected DS."""
        self._check_fitted()
        return self.ds_.velocity(as_points(X, self.dim_))

    def original_velocity(self, X) -> np.ndarray:
        """o(X), the uncorrected original DS."""
        self._check_fitted()
        return np.asarray(self.original_.predict(as_points(X, self.dim_)))
