"""CLF-DM: control-Lyapunov-function-based dynamic movements (Khansari-Zadeh & Billard, RAS 2014).

An original DS o(x), a learned energy V (component ``energy``, default WSAQF of
``dsbench.plugins.wsaqf``) and the minimum-norm correction
of the shared :class:`dsbench.models.clf.CLFCorrectedDS`: x' = o(x) + u(x) with u the smallest change
making grad V^T x' <= -rho(x), where (CLF-DM's own rho)

    rho(x) = rho0 (1 - exp(-kappa0 |x|^2)) |grad V(x)|      (rho0 = 1, kappa0 = 0.1 by default).

Original DS (``original``):

- ``"gpr"`` (default): the shared :class:`dsbench.models.gpr.EquilibriumGPR` with o(0) = 0, the NEUM
  paper's Table I setting (its PA and CLF-DM stabilise the same GPR: identical SEA and DTWD on
  JShape_2 and Leaf_2 where no correction is needed). The GPR is fitted exactly as the PA's
  (``dsbench.plugins.neum``: same points, noise factor, no subset), so both share the original DS:
  it is fitted once and reused (:func:`dsbench.models.components.shared_fit`).
- ``"gmr"``: GMR (:mod:`dsbench.models.gmr`, ``n_components`` Gaussians by EM over [x; xdot]), CLF-DM's
  own paper's setting. GMR has o(0) != 0 in general, so the goal is not an exact equilibrium
  (the correction vanishes where grad V = 0): not certified (``fit_info_["certified"]``), and
  the instance claims no guarantee.

The energy is WSAQF with the NEUM paper's beta = 10 (Sec. V) on the fair objective by default
(``energy=WSAQF(beta=10.0)``); ``energy__objective="own"`` uses Khansari-Zadeh & Billard's own
cost, and any other energy plugin can take its place (``energy=neum-energy``; the ``composition``
study). Units: kappa0 multiplies |x|^2 in the data's units (mm for LASA), so kappa0 >= 0.01
saturates rho within a few mm.

``rho="authors-lasa"`` replaces CLF-DM's rho by the constant speed bound of the NEUM authors' LASA
script (:func:`dsbench.models.clf.rho_authors_lasa`, shared with the PA); with
``energy=WSAQF(**WSAQF_AUTHORS_PORT)`` (:data:`dsbench.plugins.wsaqf.WSAQF_AUTHORS_PORT`) it is
CLF-DM as the NEUM authors' code ran it (Table I's "CLF-DM (authors' port)" row, docs/learners.md).
"""

from __future__ import annotations

import functools
import warnings
from typing import Any

import numpy as np
from sklearn.utils import check_random_state

from dsbench.api.params import POSITIVE, POSITIVE_INT, HasMethods, StrOptions
from dsbench.api.registry import register
from dsbench.models.clf import CLFCorrectedDS, CorrectedLearner, rho_authors_lasa
from dsbench.models.components import shared_fit
from dsbench.models.gmr import fit_gmr
from dsbench.models.gpr import EquilibriumGPR
from dsbench.plugins.wsaqf import WSAQF

__all__ = ["CLFDM", "rho_clf_dm"]


class _RhoCLFDM:
    """Picklable rho(X, G) = rho0 (1 - exp(-kappa0 |x|^2)) |G| (so a fitted CLF-DM can be cached)."""

    def __init__(self, rho0: float, kappa0: float):
        self.rho0, self.kappa0 = float(rho0), float(kappa0)

    def __call__(self, X: np.ndarray, G: np.ndarray) -> np.ndarray:
        return self.rho0 * -np.expm1(-self.kappa0 * np.sum(X * X, axis=1)) * np.linalg.norm(G, axis=1)

    def __repr__(self) -> str:
        return f"rho_clf_dm(rho0={self.rho0:g}, kappa0={self.kappa0:g})"


def rho_clf_dm(rho0: float, kappa0: float) -> _RhoCLFDM:
    """rho(X, G) = rho0 (1 - exp(-kappa0 |x|^2)) |G| (Khansari-Zadeh & Billard 2014)."""
    if not (np.isfinite(rho0) and rho0 > 0 and np.isfinite(kappa0) and kappa0 > 0):
        raise ValueError(f"rho0 and kappa0 must be positive and finite, got {rho0}, {kappa0}")
    return _RhoCLFDM(rho0, kappa0)


@register("clf-dm")
class CLFDM(CorrectedLearner):
    """CLF-DM (Khansari-Zadeh & Billard 2014): original DS (GPR or GMR) + an energy + CLF correction.

    Hyperparameters: ``original`` ("gpr" | "gmr"), ``n_components`` (GMR only),
    ``gpr_noise_factor`` (0.5, the paper protocol), ``gpr_max_points`` (None: every DS point),
    ``gpr_likelihood`` ("direct", the default, or the reference "sklearn", as ``neum-ds``),
    ``energy`` (an energy plugin instance or name; default ``WSAQF(beta=10.0)``, WSAQF with the
    paper's fair slope; nested ``energy__<name>``; its ``random_state`` is drawn from this
    learner's), ``rho`` ("clf-dm": CLF-DM's own bound with ``rho0``, ``kappa0``, the default;
    "authors-lasa": the constant speed bound of the NEUM authors' LASA script,
    :func:`dsbench.models.clf.rho_authors_lasa`, rho0 and kappa0 unused), ``random_state``.
    Guarantees: none over GMR (o(0) != 0),
    else those of the correction for the chosen energy
    (:func:`dsbench.models.clf.corrected_guarantees`).
    """

    default_components = {"energy": functools.partial(WSAQF, beta=10.0)}
    # the tiny conformance cases have |x| <= 1: kappa0 = 50 saturates rho at about 0.15 (as 0.1 mm^-2 does
    # at 3 mm on LASA), so rollouts reach the goal within the suite's horizon
    conformance_params = {"gpr_max_points": 150, "kappa0": 50.0,
                          "energy__n_starts": 1, "energy__max_iter": 100}
    _parameter_constraints = {
        "original": [StrOptions({"gpr", "gmr"})],
        "n_components": [POSITIVE_INT],
        "gpr_noise_factor": [POSITIVE],
        "gpr_max_points": [POSITIVE_INT, None],
        "gpr_likelihood": [StrOptions({"sklearn", "direct"})],
        "energy": [HasMethods(["fit", "energy", "grad"]), str, None],
        "rho": [StrOptions({"clf-dm", "authors-lasa"})],
        "rho0": [POSITIVE],
        "kappa0": [POSITIVE],
        "random_state": ["random_state"],
    }

    def __init__(self, original: str = "gpr", n_components: int = 5, gpr_noise_factor: float = 0.5,
                 gpr_max_points: int | None = None, energy: Any = None, rho: str = "clf-dm",
                 rho0: float = 1.0, kappa0: float = 0.1, gpr_likelihood: str = "direct",
                 random_state=None):
        self.original = original
        self.n_components = n_components
        self.gpr_noise_factor = gpr_noise_factor
        self.gpr_max_points = gpr_max_points
        self.energy = energy
        self.rho = rho
        self.rho0 = rho0
        self.kappa0 = kappa0
        self.gpr_likelihood = gpr_likelihood
        self.random_state = random_state

    def _original_at_goal(self) -> bool:
        return self.original == "gpr"  # the GPR pins o(0) = 0 (eq. 39); GMR does not

    def _rho_zero_at_goal(self) -> bool:
        return self.rho == "clf-dm"  # the authors' LASA constant does not vanish at 0

    def fit(self, demos) -> CLFDM:
        self._validate_hyperparameters()
        rho = rho_clf_dm(self.rho0, self.kappa0) if self.rho == "clf-dm" else rho_authors_lasa(demos)
        rng = check_random_state(self.random_state)
        seed_e, seed_o = (int(s) for s in rng.randint(0, 2**31 - 1, size=2))
        self.energy_ = self._new_component("energy", seed_e).fit(demos)
        X, Y = demos.ds_data()
        if self.original == "gpr":
            self.original_ = shared_fit(EquilibriumGPR(noise_factor=self.gpr_noise_factor,
                                                       max_points=self.gpr_max_points,
                                                       likelihood=self.gpr_likelihood,
                                                       random_state=seed_o), X, Y)
            o_info = dict(self.original_.fit_info_)
        else:
            self.original_ = fit_gmr(X, Y, self.n_components, random_state=seed_o)
            o_info = {"n_components": self.n_components}
        self.dim_ = demos.d
        o0 = np.asarray(self.original_.predict(np.zeros((1, demos.d))))[0]
        certified = bool(np.linalg.norm(o0) <= 1e-8 * max(demos.v_max, 1e-300))
        if not certified:
            warnings.warn(f"CLF-DM over {self.original}: o(0) = {np.round(o0, 4)} != 0, so the goal "
                          "is not an exact equilibrium (not certified)", stacklevel=2)
        self.ds_ = CLFCorrectedDS(self.original_, self.energy_, rho)
        # how much of the demos needs correcting (0: the original DS is already consistent)
        u = self.ds_.correction(X)
        self.fit_info_ = {
            "original": self.original,
            "original_fit": o_info,
            "energy_fit": self.energy_.fit_info(),
            "objective": self.energy_.fit_info().get("objective"),
            "o_at_goal": float(np.linalg.norm(o0)),
            "certified": certified,
            "share_corrected_on_ds_points": float(np.mean(np.linalg.norm(u, axis=1) > 0)),
            "rho": repr(rho),
        }
        return self

    def _one_point_step(self):
        """o(x) + u(x) at one point with the shared GPR/GMR, WSAQF and correction (49) kernels
        (an energy other than WSAQF through its batched ``grad``)."""
        import math

        from dsbench.models.onepoint import corrected_step, original_step, wsaqf_step

        E, grad, rho = self.energy_, None, None
        if type(E) is WSAQF:
            vg = wsaqf_step(E.P0_, E.P_, E.mu_, E.scale_)
            grad = lambda x: vg(x)[1]  # noqa: E731
        if type(self.ds_.rho) is _RhoCLFDM:  # its formula in scalar arithmetic
            r0, k0 = self.ds_.rho.rho0, self.ds_.rho.kappa0
            rho = lambda x, G: r0 * -math.expm1(-k0 * float(x @ x)) * math.sqrt(float(G @ G))  # noqa: E731
        return corrected_step(self.ds_, original_step(self.original_), grad, self.dim_, rho)

