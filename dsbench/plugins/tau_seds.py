"""tau-SEDS: SEDS under a diffeomorphic transformation built from a learned Lyapunov candidate
(Neumann & Steil, RAS 2015). No public code exists; docs/learners.md (tau-SEDS) lists every
reading taken.

With a learned candidate L (the component ``energy``: default WSAQF, any energy plugin):

    tau(x) = sqrt(L(x)) x / |x|   (tau(0) = 0),   so |tau(x)|^2 = L(x).

tau keeps every ray and reparametrises its radius; it is a bijection when L increases along
every ray (grad L^T x > 0, the "ray condition", which WSAQF satisfies by construction). With
u = x / |x|, a = sqrt(L) / |x| and g = grad L / (2 sqrt L):

    J_tau = a (I - u u^T) + u g^T,      det J_tau = a^(d-1) g^T u,
    J_tau^-1 = (1/a)(I - u g^T / (g^T u)) + u u^T / (g^T u)      (Sherman-Morrison).

SEDS (:mod:`dsbench.plugins.seds`) is fitted on the transformed DS points (tau(x_i), J_tau(x_i) xdot_i),
then the DS in the original space is xdot = J_tau(x)^-1 f~(tau(x)) (0 at the origin). Since
grad L = 2 J_tau^T tau, dL/dt = 2 tau^T f~(tau) < 0: L is the Lyapunov function (``energy_``).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from sklearn.utils import check_random_state

from dsbench.api.base import DSLearner, as_points
from dsbench.api.params import POSITIVE, HasMethods, StrOptions
from dsbench.api.registry import register
from dsbench.plugins.seds import SEDS, fit_seds_model
from dsbench.plugins.wsaqf import WSAQF

__all__ = ["TauSEDS", "TauTransform"]


class TauTransform:
    """tau(x) = sqrt(L(x)) x / |x| for an energy L (``energy``, ``grad``), batched.

    ``eps``: below this norm a point is treated as the origin (tau = 0, velocity 0).
    """

    def __init__(self, energy, eps: float, power: float = 1.0):
        self.energy = energy
        self.eps = float(eps)
        self.power = float(power)
        if not (np.isfinite(self.power) and self.power > 0):
            raise ValueError(f"power must be positive, got {power}")

    def _L(self, X) -> np.ndarray:
        """L(x)^power (the candidate actually transformed by tau)."""
        return np.asarray(self.energy.energy(X), dtype=float) ** self.power

    def _parts(self, X):
        X = np.asarray(X, dtype=float)
        r = np.linalg.norm(X, axis=1)
        nz = r > self.eps
        Xn = X[nz]
        rn = r[nz]
        u = Xn / rn[:, None]
        Lv = np.asarray(self.energy.energy(Xn), dtype=float)
        G = np.asarray(self.energy.grad(Xn), dtype=float)
        bad = ~(Lv > 0)
        if bad.any():  # only possible with a candidate that is not positive definite
            warnings.warn(f"the Lyapunov candidate is not positive at {int(bad.sum())} of {len(Lv)} "
                          "points away from 0: tau is not defined there (NaN rows)", RuntimeWarning,
                          stacklevel=3)
            Lv = np.where(bad, np.nan, Lv)
        if self.power != 1.0:  # L^p: same level sets, grad = p L^(p-1) grad L
            G = self.power * (Lv ** (self.power - 1.0))[:, None] * G
            Lv = Lv**self.power
        sL = np.sqrt(Lv)
        a = sL / rn
        g = G / (2.0 * sL[:, None])
        return nz, u, sL, a, g

    def __call__(self, X) -> np.ndarray:
        """tau(X): (n, d)."""
        X = as_points(X)
        out = np.zeros_like(X)
        nz, u, sL, _, _ = self._parts(X)
        out[nz] = sL[:, None] * u
        return out

    def jacobian(self, X) -> np.ndarray:
        """J_tau(X): (n, d, d) (zero rows at the origin, where tau is not differentiable)."""
        X = as_points(X)
        n, d = X.shape
        out = np.zeros((n, d, d))
        nz, u, _, a, g = self._parts(X)
        eye = np.eye(d)[None]
        out[nz] = a[:, None, None] * (eye - u[:, :, None] * u[:, None, :]) + u[:, :, None] * g[:, None, :]
        return out

    def ray_cosine(self, X) -> np.ndarray:
        """g^T u / |g| = cos angle(grad L, x): > 0 everywhere under the ray condition."""
        X = as_points(X)
        out = np.full(X.shape[0], np.nan)
        nz, u, _, _, g = self._parts(X)
        out[nz] = np.sum(g * u, axis=1) / np.maximum(np.linalg.norm(g, axis=1), 1e-300)
        return out

    def solve_jacobian(self, X, F) -> np.ndarray:
        """J_tau(X)^-1 F row by row, closed form (Sherman-Morrison); 0 at the origin."""
        X = as_points(X)
        F = np.asarray(F, dtype=float).reshape(X.shape)
        out = np.zeros_like(X)
        nz, u, _, a, g = self._parts(X)
        f = F[nz]
        c = np.sum(g * u, axis=1)
        bad = ~(c > 0)
        if bad.any():  # only possible with a candidate that does not guarantee the ray condition
            warnings.warn(f"J_tau is singular at {int(bad.sum())} of {len(c)} points: the candidate "
                          "violates the ray condition grad L(x)^T x > 0 there; the velocity is NaN at those "
                          "rows (a rollout marks them 'nonfinite')", RuntimeWarning, stacklevel=2)
            c = np.where(bad, np.nan, c)
        gf = np.sum(g * f, axis=1)
        uf = np.sum(u * f, axis=1)
        out[nz] = (f - u * (gf / c)[:, None]) / a[:, None] + u * (uf / c)[:, None]
        return out

    def jacobian_inv(self, X) -> np.ndarray:
        """J_tau(X)^-1 as matrices (n, d, d) (for checks; velocity uses :meth:`solve_jacobian`)."""
        X = as_points(X)
        n, d = X.shape
        out = np.zeros((n, d, d))
        nz, u, _, a, g = self._parts(X)
        c = np.sum(g * u, axis=1)
        eye = np.eye(d)[None]
        out[nz] = (eye - u[:, :, None] * g[:, None, :] / c[:, None, None]) / a[:, None, None] + (
            u[:, :, None] * u[:, None, :] / c[:, None, None])
        return out

    def inverse(self, Y, n_iter: int = 200) -> np.ndarray:
        """tau^-1(Y): on each ray u = y / |y| solve L(r u) = |y|^2 for r > 0 (monotone under the
        ray condition): bracket by doubling, then bisection, all rows at once."""
        Y = as_points(Y)
        out = np.zeros_like(Y)
        rho = np.linalg.norm(Y, axis=1)
        nz = rho > 0
        u, target = Y[nz] / rho[nz, None], rho[nz] ** 2
        lo = np.zeros(len(u))
        hi = np.ones(len(u)) * max(self.eps, 1e-12) * 1e3
        for _ in range(200):
            small = self._L(hi[:, None] * u) < target
            if not small.any():
                break
            lo = np.where(small, hi, lo)
            hi = np.where(small, 2.0 * hi, hi)
        else:
            raise RuntimeError("tau^-1: could not bracket the radius (is L radially unbounded?)")
        for _ in range(n_iter):
            mid = 0.5 * (lo + hi)
            small = self._L(mid[:, None] * u) < target
            lo = np.where(small, mid, lo)
            hi = np.where(small, hi, mid)
            if np.all(hi - lo <= 1e-15 * hi):
                break
        out[nz] = (0.5 * (lo + hi))[:, None] * u
        return out


#: what tau needs of the candidate: L(0) = 0, L > 0 (tau defined) and the ray condition (invertible)
CERTIFYING_CANDIDATE = frozenset({"zero_at_goal", "positive_definite", "radially_increasing"})


@register("tau-seds")
class TauSEDS(DSLearner):
    """tau-SEDS (Neumann & Steil 2015): SEDS in the space tau(x) = sqrt(L(x)) x/|x|; energy L.

    Hyperparameters: ``energy`` (the candidate L: an energy plugin instance or name, default
    ``WSAQF()``; nested ``energy__<name>``; its ``random_state`` is drawn from this learner's),
    and the SEDS settings of :class:`~dsbench.plugins.seds.SEDS` (``n_components``,
    ``objective``, ``solver``, ``margin``, ``max_iter``), ``error_space`` and ``power``. The
    candidate is fitted on the energy points, SEDS on the transformed DS points. Guarantees hold
    only for a candidate that guarantees :data:`CERTIFYING_CANDIDATE`.
    """

    default_guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})
    default_components = {"energy": WSAQF}
    conformance_params = {"n_components": 2, "max_iter": 60,
                          "energy__n_starts": 1, "energy__max_iter": 100}
    _parameter_constraints = {
        **SEDS._parameter_constraints,
        "energy": [HasMethods(["fit", "energy", "grad"]), str, None],
        "error_space": [StrOptions({"transformed", "original"})],
        "power": [POSITIVE],
    }

    def __init__(self, energy: Any = None, n_components: int = 5, objective: str = "mse",
                 solver: str = "trust-constr", margin: float = 1e-3, max_iter: int = 300,
                 error_space: str = "transformed", power: float = 1.0, random_state=None):
        self.energy = energy
        self.n_components = n_components
        self.objective = objective
        self.solver = solver
        self.margin = margin
        self.max_iter = max_iter
        self.error_space = error_space
        self.power = power
        self.random_state = random_state

    @property
    def guarantees(self) -> frozenset[str]:
        if CERTIFYING_CANDIDATE <= self._component_guarantees("energy"):
            return frozenset(self.default_guarantees)
        return frozenset()

    def fit(self, demos) -> TauSEDS:
        self._validate_hyperparameters()
        rng = check_random_state(self.random_state)
        seed_c, seed_s = (int(s) for s in rng.randint(0, 2**31 - 1, size=2))
        cand = self._new_component("energy", seed_c).fit(demos)
        certified = CERTIFYING_CANDIDATE <= frozenset(cand.guarantees)
        if not certified:
            warnings.warn(f"candidate {type(cand).__name__} does not guarantee "
                          f"{', '.join(sorted(CERTIFYING_CANDIDATE))}: tau may not be invertible and "
                          "the DS is not certified", stacklevel=2)
        self.energy_ = cand
        self.tau_ = TauTransform(cand, eps=1e-9 * demos.x_max, power=self.power)
        X, V = demos.ds_data()
        keep = np.linalg.norm(X, axis=1) > 1e-6 * demos.x_max
        X, V = X[keep], V[keep]
        Xt = self.tau_(X)
        Vt = np.einsum("nij,nj->ni", self.tau_.jacobian(X), V)
        defined = np.all(np.isfinite(Xt), axis=1) & np.all(np.isfinite(Vt), axis=1)
        if defined.sum() < 2 * self.n_components:
            raise ValueError(f"tau is defined at only {int(defined.sum())} of {len(X)} DS points: the "
                             f"candidate {type(cand).__name__} is not positive there")
        X, V, Xt, Vt = X[defined], V[defined], Xt[defined], Vt[defined]
        self.model_ = fit_seds_model(Xt, Vt, self.n_components, self.objective, self.solver,
                                     learn_metric=False, margin=self.margin, max_iter=self.max_iter,
                                     random_state=seed_s,
                                     error_metric=self.tau_.jacobian_inv(X) if self.error_space == "original"
                                     else None)
        self.A_ = self.model_.A
        self.dim_ = demos.d
        cosv = self.tau_.ray_cosine(X)
        self.fit_info_ = {
            **self.model_.info,
            "candidate": cand.name or type(cand).__name__,
            "candidate_fit": cand.fit_info(),
            "certified": bool(certified),
            "ds_points_where_tau_undefined": int(np.sum(~defined)),
            "min_ray_cosine_on_data": float(np.nanmin(cosv)),
            # share of DS points where L decreases along the demo (SEDS can follow only these)
            "share_L_decreasing": float(np.mean(np.sum(cand.grad(X) * V, axis=1) < 0)),
        }
        return self

    def velocity(self, X) -> np.ndarray:
        """xdot = J_tau(x)^-1 f~(tau(x)); 0 at the origin."""
        self._check_fitted()
        X = as_points(X, self.dim_)
        Y = self.tau_(X)
        ok = np.all(np.isfinite(Y), axis=1)
        F = np.full_like(X, np.nan)
        F[ok] = self.model_.velocity(Y[ok])
        return self.tau_.solve_jacobian(X, F)

    def _one_point_step(self):
        """J_tau(x)^-1 f~(tau(x)) at one point (Sherman-Morrison, as ``velocity``) with the shared
        WSAQF and GMR kernels; an energy other than WSAQF uses ``velocity``."""
        from dsbench.models.onepoint import as_point, gmr_step, wsaqf_step

        E = self.energy_
        if type(E) is not WSAQF:
            return None
        LG = wsaqf_step(E.P0_, E.P_, E.mu_, E.scale_)
        f, sc, d = gmr_step(self.model_.gmr), self.model_.scale, self.dim_
        eps, p = self.tau_.eps, self.tau_.power

        def step(x) -> np.ndarray:
            x = as_point(x, d)
            r = float(np.sqrt(x @ x))
            if not r > eps:
                return np.zeros(d)
            u = x / r
            L, G = LG(x)
            L = L if L > 0 else np.nan  # tau undefined: NaN, as velocity
            if p != 1.0:
                G = p * L ** (p - 1.0) * G
                L = L**p
            sL = np.sqrt(L)
            a, g = sL / r, G / (2.0 * sL)
            F = f((sL * u) / sc) * sc
            c = float(g @ u)
            c = c if c > 0 else np.nan
            return (F - u * (float(g @ F) / c)) / a + u * (float(u @ F) / c)

        return step
