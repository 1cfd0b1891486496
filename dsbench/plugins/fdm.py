"""FDM: fast diffeomorphic matching (Perrin & Schlehuber-Caissier, Syst. Control Lett. 2016).

A diffeomorphism Phi = psi_K o ... o psi_1 of K locally weighted translations

    psi_j(x) = x + k_j(x) v_j,   k_j(x) = exp(-rho_j^2 |x - c_j|^2),

each invertible because rho_j |v_j| < sqrt(e/2) (det D psi_j = 1 - 2 rho_j^2 k_j (x - c_j)^T v_j,
whose minimum over x is 1 - sqrt(2) e^{-1/2} rho_j |v_j|; docs/energies.md, FDM). Phi is fitted by
the greedy "iterative locally weighted matching" (Algorithm 1) so that it maps a straight line
(the source) onto the mean demonstration, then one more translation centred at Phi(0) with
v = -Phi(0) makes Phi(0) = 0 exactly (end matching, docs/energies.md, FDM).

- Energy (registry ``fdm-energy``, alias ``fdm``): V(y) = |Phi^-1(y)|^2 (in coordinates scaled
  by the largest demo norm); grad V(y) = J_Phi(x)^-T 2x with x = Phi^-1(y), applied factor by factor with
  Sherman-Morrison (each J_j = I - 2 rho_j^2 k_j v_j (z - c_j)^T is a rank-one update of I).
  The inverse is exact per translation: x = y - lambda v with lambda the unique root in [0, 1]
  of h(lambda) = lambda - exp(-rho^2 |y - c - lambda v|^2), found by safeguarded Newton point by
  point in compiled code (numba, :mod:`dsbench.models.compiled`: 150 translations of a few
  flops each are a chain numpy pays a microsecond per operation for; docs/energies.md, FDM).
- DS (registry ``fdm-ds``, its component ``energy`` an FDM energy): the pulled-back linear DS
  y' = J_Phi(x) g(x), x = Phi^-1(y), g(x) = -c x, globally asymptotically stable with V as its
  Lyapunov function.

Only FDM's own objective exists (the matching distance): the paper's FDM energy was "obtained by
the FDM" (Remark 3), so ``objective="fair"`` raises.
"""

from __future__ import annotations

import functools
import time

import numpy as np
from scipy.optimize import minimize_scalar

from dsbench.api.base import DSLearner, EnergyFunction, as_points
from dsbench.api.params import (
    NON_NEGATIVE,
    NON_NEGATIVE_INT,
    UNIT_OPEN,
    Interval,
    Real,
    StrOptions,
    invalid_parameter,
)
from dsbench.api.registry import register
from dsbench.models.onepoint import as_point

__all__ = ["FDM", "FDMDS", "RHO_MAX_COEF"]

#: psi_{rho, c, v} is a diffeomorphism iff rho |v| < RHO_MAX_COEF = sqrt(e / 2).
RHO_MAX_COEF = float(np.sqrt(np.e / 2.0))


def _kernels():
    """:mod:`dsbench.models.compiled`, imported on the first evaluation rather than with the plugin
    (numba's import is not free, and the registry imports every plugin)."""
    from dsbench.models import compiled

    return compiled


def _resample(p: np.ndarray, n: int) -> np.ndarray:
    """Linear resampling of the rows of p (T, k) to n rows (uniform in sample index)."""
    if len(p) == n:
        return p
    s_old, s_new = np.linspace(0, 1, len(p)), np.linspace(0, 1, n)
    return np.stack([np.interp(s_new, s_old, p[:, j]) for j in range(p.shape[1])], 1)


def _targets(demos, samples, multi_demo: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The target trajectories (each (N, d), the goal 0 appended) and their times (N,).

    ``multi_demo="mean"``: one target, the index-wise mean of the demos sliced by ``samples``
    (demos of other lengths resampled to the median length); ``"all"``: every sliced demo.
    """
    sl = slice(*samples)
    P = [tr.pos[sl] for tr in demos]
    T = [tr.t[sl] for tr in demos]
    if min(len(p) for p in P) < 1:
        raise ValueError("the protocol's sample slice leaves no point of a demo")
    goal_t = [float(tr.t[-1]) for tr in demos]
    if multi_demo == "mean":
        n = int(np.median([len(p) for p in P]))
        Y = np.mean([_resample(p, n) for p in P], axis=0)
        t = np.mean([_resample(ti[:, None], n)[:, 0] for ti in T], axis=0)
        first = np.mean([np.linalg.norm(p[0]) for p in P])
        if np.linalg.norm(Y[0]) < 1e-3 * first:
            raise ValueError(
                "the index-wise mean of the demos starts at the goal (demos from opposite "
                "directions cancel): FDM cannot match it; use multi_demo='all'"
            )
        pairs = [(Y, t, float(np.mean(goal_t)))]
    else:
        pairs = list(zip(P, T, goal_t))
    out = []
    for Y, t, tg in pairs:
        out.append((np.vstack([Y, np.zeros((1, Y.shape[1]))]), np.append(t, max(tg, t[-1] + 1e-12))))
    return out


@register("fdm-energy", aliases=("fdm",))
class FDM(EnergyFunction):
    """FDM energy V(y) = |Phi^-1(y)|^2 (Perrin & Schlehuber-Caissier 2016).

    Hyperparameters: ``n_translations`` (K = 150), ``step`` (beta = 0.5), ``margin``
    (mu = 0.9: rho_j <= mu rho_max(v_j)), ``source`` ("linear": straight line linear in time,
    the NEUM authors' port; "exponential": x_i = exp(-c (t_i - t_0)) y_0, consistent with the
    latent DS g = -c x), ``end_fraction`` (eps_T = 0.01, the share of |y_0| left at the last
    sample for the exponential source), ``samples`` ("energy" | "ds": which protocol slice of
    each demo is matched), ``multi_demo`` ("mean": match the index-wise mean demo, as both public
    codes do; "all": match every demo with its own straight line, for demos from different
    directions), ``tol`` (stop once max |z_i - y_i| < tol, scaled units), ``objective``
    ("own" only).
    """

    default_guarantees = frozenset({"zero_at_goal", "positive_definite", "no_spurious_minimum"})
    conformance_params = {"n_translations": 30, "multi_demo": "all"}
    _parameter_constraints = {
        "n_translations": [NON_NEGATIVE_INT],
        "step": [Interval(Real, 0, 1, closed="right")],  # beta in (0, 1]
        "margin": [UNIT_OPEN],  # mu in (0, 1): rho_j |v_j| < mu sqrt(e/2) keeps psi_j invertible
        "source": [StrOptions({"linear", "exponential"})],
        "end_fraction": [UNIT_OPEN],
        "samples": [StrOptions({"energy", "ds"})],
        "tol": [NON_NEGATIVE],
        "multi_demo": [StrOptions({"mean", "all"})],
        "objective": [StrOptions({"own"})],
    }

    def __init__(
        self,
        n_translations: int = 150,
        step: float = 0.5,
        margin: float = 0.9,
        source: str = "linear",
        end_fraction: float = 0.01,
        samples: str = "energy",
        tol: float = 1e-6,
        multi_demo: str = "mean",
        objective: str = "own",
    ):
        self.n_translations = n_translations
        self.step = step
        self.margin = margin
        self.source = source
        self.end_fraction = end_fraction
        self.samples = samples
        self.tol = tol
        self.multi_demo = multi_demo
        self.objective = objective

    # --- fit ---------------------------------------------------------------------------------
    def _validate_hyperparameters(self) -> None:
        if self.objective == "fair":  # say why, not only that it is refused
            raise invalid_parameter(
                "objective", "FDM", "'own' (FDM has no 'fair' setting: its energy is the by-product of "
                "the diffeomorphic matching, the paper's FDM energy was 'obtained by the FDM', Remark 3)",
                self.objective)
        super()._validate_hyperparameters()

    def _source(self, y0: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, float]:
        """The straight-line source (N, d) and the latent rate c."""
        span = float(t[-1] - t[0])
        c = np.log(1.0 / self.end_fraction) / span
        if self.source == "linear":
            w = (t[-1] - t) / span
        else:
            w = np.exp(-c * (t - t[0]))
            w[-1] = 0.0
        return w[:, None] * y0[None, :], c

    def fit(self, demos, y=None) -> FDM:
        """Greedy matching (Algorithm 1) of a straight line onto the mean demo, then end matching."""
        self._validate_hyperparameters()
        t0, cpu0 = time.perf_counter(), time.process_time()
        samples = demos.protocol.energy_samples if self.samples == "energy" else demos.protocol.ds_samples
        scale = float(demos.x_max)
        if not np.isfinite(scale) or scale <= 0:
            raise ValueError("the demos have no extent (x_max = 0): cannot fit FDM")
        Xs, Ys, rates = [], [], []
        for Yi, ti in _targets(demos, samples, self.multi_demo):
            Xi, ri = self._source(Yi[0] / scale, ti)
            Xs.append(Xi[:-1])
            Ys.append(Yi[:-1] / scale)
            rates.append(ri)
        # one shared goal pair (0 -> 0) last, so Z[-1] = Phi(0) throughout
        X = np.vstack(Xs + [np.zeros((1, demos.d))])
        Y = np.vstack(Ys + [np.zeros((1, demos.d))])
        rate = float(np.mean(rates))
        Z = X.copy()
        rhos, cs, vs, dists = [], [], [], []
        for _ in range(int(self.n_translations)):
            err = np.linalg.norm(Z - Y, axis=1)
            m = int(np.argmax(err))
            if err[m] < self.tol:
                break
            c, v = Z[m].copy(), self.step * (Y[m] - Z[m])
            rho = self._best_rho(Z, Y, c, v)
            Z = Z + np.exp(-(rho**2) * np.sum((Z - c) ** 2, axis=1))[:, None] * v
            rhos.append(rho)
            cs.append(c)
            vs.append(v)
            dists.append(float(np.mean(np.sum((Z - Y) ** 2, axis=1))))
        n_greedy = len(rhos)
        # end matching: Z[-1] = Phi(0) (the source ends at 0); translate it back onto 0
        p = Z[-1].copy()
        if np.linalg.norm(p) > 0:
            v = -p
            rho = self._best_rho(Z, Y, p, v)
            Z = Z + np.exp(-(rho**2) * np.sum((Z - p) ** 2, axis=1))[:, None] * v
            rhos.append(rho)
            cs.append(p)
            vs.append(v)
        d = demos.d
        self.rho_ = np.asarray(rhos, float)
        self.c_ = np.asarray(cs, float).reshape(-1, d)
        self.v_ = np.asarray(vs, float).reshape(-1, d)
        self.scale_ = scale
        self.rate_ = float(rate)
        self.dim_ = d
        self.fit_info_ = {
            "objective": float(np.mean(np.sum((Z - Y) ** 2, axis=1))),
            "objective_name": "own (mean squared matching distance, scaled units)",
            "iterations": n_greedy,
            "translations": len(rhos),
            "max_match_error": float(np.max(np.linalg.norm(Z - Y, axis=1)) * scale),
            "status": "tolerance reached" if n_greedy < self.n_translations else "K translations",
            "n_points": int(len(Y)),
            "time": time.perf_counter() - t0,
            "cpu_time": time.process_time() - cpu0,
        }
        return self

    def _best_rho(self, Z, Y, c, v) -> float:
        """Brent on rho in [0, mu rho_max(v)] of the mean squared distance psi(Z) to Y."""
        hi = self.margin * RHO_MAX_COEF / np.linalg.norm(v)
        D2 = np.sum((Z - c) ** 2, axis=1)

        def dist(rho):
            W = Z + np.exp(-(rho**2) * D2)[:, None] * v
            return float(np.mean(np.sum((W - Y) ** 2, axis=1)))

        res = minimize_scalar(dist, bounds=(0.0, hi), method="bounded", options={"xatol": 1e-6 * hi})
        return float(min(max(res.x, 0.0), hi))

    # --- the map and its inverse ---------------------------------------------------------------
    def forward(self, X) -> np.ndarray:
        """Phi(X) in the demos' units."""
        self._check_fitted()
        Z = as_points(X, self.dim_) / self.scale_
        for rho, c, v in zip(self.rho_, self.c_, self.v_):
            Z = Z + np.exp(-(rho**2) * np.sum((Z - c) ** 2, axis=1))[:, None] * v
        return Z * self.scale_

    def _kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """rho_, c_, v_ as the contiguous float arrays the compiled kernels take."""
        return tuple(np.ascontiguousarray(a, dtype=float) for a in (self.rho_, self.c_, self.v_))

    def inverse(self, Y) -> np.ndarray:
        """Phi^-1(Y) in the demos' units, exact per translation (safeguarded Newton, point by
        point in :func:`dsbench.models.compiled.translations_inverse_rows`)."""
        self._check_fitted()
        Ys = np.ascontiguousarray(as_points(Y, self.dim_) / self.scale_)
        return _kernels().translations_inverse_rows(Ys, *self._kernel_args()) * self.scale_

    def jacobian_vector(self, X, U) -> np.ndarray:
        """J_Phi(X) U row-wise (both (n, d), X in the demos' units); J_Phi is unitless."""
        self._check_fitted()
        Z = np.ascontiguousarray(as_points(X, self.dim_) / self.scale_)
        U = np.ascontiguousarray(as_points(U, self.dim_, "U"), dtype=float)
        if len(U) != len(Z):
            raise ValueError(f"X and U must have as many rows, got {len(Z)} and {len(U)}")
        return _kernels().translations_pushforward_rows(Z, U, *self._kernel_args())

    # --- energy ----------------------------------------------------------------------------
    def _energy_grad(self, Y, want_grad: bool):
        """V = |Phi^-1(y)|^2 and, with ``want_grad``, grad V (the demos' units): the
        Sherman-Morrison chain of :func:`dsbench.models.compiled.translations_energy_grad_rows`."""
        Ys = np.ascontiguousarray(as_points(Y, self.dim_) / self.scale_)
        V, G = _kernels().translations_energy_grad_rows(Ys, *self._kernel_args(), want_grad)
        return V, (G / self.scale_ if want_grad else None)

    def energy(self, X) -> np.ndarray:
        """V(y) = |Phi^-1(y)|^2 (scaled units), (n,)."""
        self._check_fitted()
        return self._energy_grad(X, False)[0]

    def grad(self, X) -> np.ndarray:
        """grad V(y) = J_Phi(x)^-T 2x / scale, x = Phi^-1(y), (n, d)."""
        self._check_fitted()
        return self._energy_grad(X, True)[1]

    def energy_and_grad(self, X) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        return self._energy_grad(X, True)


@register("fdm-ds")
class FDMDS(DSLearner):
    """FDM's DS: y' = J_Phi(x) (-c x), x = Phi^-1(y) (Perrin & Schlehuber-Caissier 2016).

    ``energy``: the FDM energy whose diffeomorphism Phi the DS is pulled back by (an
    :class:`FDM` instance or ``"fdm-energy"``; nested ``energy__<name>``). Its default here is
    ``FDM(source="exponential", samples="ds")``: with the exponential source the latent DS passes
    through the source points at the demo times, so the reproduction's timing follows the mean
    demo, and the diffeomorphism is fitted on the protocol's DS samples. The latent rate is
    c = ln(1 / end_fraction) / (t_N - t_0) of the mean demo. ``energy_`` is the fitted FDM energy
    (a strict Lyapunov function: dV/dt = -2c |x|^2 < 0).
    """

    default_guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})
    default_components = {"energy": functools.partial(FDM, source="exponential", samples="ds")}
    conformance_params = {"energy__n_translations": 30, "energy__multi_demo": "all"}
    _parameter_constraints = {"energy": [FDM, str, None]}

    def __init__(self, energy: FDM | str | None = None):
        self.energy = energy

    def _check_params(self) -> None:
        if not isinstance(self._component("energy"), FDM):
            raise invalid_parameter("energy", "FDMDS", "an FDM energy (fdm-energy): the DS is pulled back "
                                    "by its diffeomorphism", self.energy)

    def fit(self, demos, y=None) -> FDMDS:
        self._validate_hyperparameters()
        e = self._new_component("energy", None).fit(demos)
        self.energy_ = e
        self.rate_ = e.rate_
        self.dim_ = demos.d
        self.fit_info_ = dict(e.fit_info_)
        return self

    def velocity(self, X) -> np.ndarray:
        """y' = J_Phi(x) g(x), g(x) = -c x, x = Phi^-1(y), (n, d)."""
        self._check_fitted()
        X = as_points(X, self.dim_)
        x = self.energy_.inverse(X)
        return self.energy_.jacobian_vector(x, -self.rate_ * x)

    def _one_point_step(self):
        """y' = J_Phi(x) (-c x), x = Phi^-1(y), at one point by the numba kernels of
        :mod:`dsbench.models.compiled` (the same Newton inversion and translation chain)."""
        e, d, rate = self.energy_, self.dim_, float(self.rate_)
        (rho, C, V), sc, k = e._kernel_args(), float(e.scale_), _kernels()

        def step(y) -> np.ndarray:
            x = k.translations_inverse(as_point(y, d) / sc, rho, C, V) * sc
            return k.translations_pushforward(x / sc, -rate * x, rho, C, V)

        return step
