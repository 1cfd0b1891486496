"""One-point kernels: the models' formulas at a single point x (d,), for a control loop.

A learner's ``velocity`` is batched over rows (n, d); at n = 1 its cost is almost all per-call
overhead (input checks, many small numpy or torch calls), not arithmetic (docs/performance.md).
A learner's ``control_step(x)`` (:meth:`dsbench.api.base.DSLearner.control_step`) composes these
kernels instead: each is built once from fitted parameters (constants precomputed) and evaluates
the same formula at one point with a few array operations and no validation beyond a reshape.
Each equals its batched counterpart to rounding (only the order of floating-point operations
differs; tests/test_onepoint.py). Written here, not taken from a library, because the libraries'
own one-point calls (scikit-learn's kernels and mixtures, torch) are the overhead being removed.

- :class:`MixtureWeights`: Gaussian-mixture responsibilities h_k(x) (SEDS eq. 9; scikit-learn's
  ``GaussianMixture.predict_proba``);
- :func:`gmr_step`: GMR's conditional mean sum_k h_k(x) (A_k x + b_k) (SEDS eq. 7-9);
- :func:`gpr_mean_step`: the GPR mean with the pinned origin (NEUM eq. 39) for s^2 * RBF kernels;
- :func:`wsaqf_step`: the WSAQF value and gradient (Khansari-Zadeh & Billard 2014);
- :func:`speed_bound_step`: rho(x) of :class:`dsbench.models.clf.SpeedBound` (eq. 57, 59);
- :func:`corrected_step`: g = o + u with the closed-form correction (49) (the CLF correction);
- :func:`mlp_step`: an MLP of ``bc`` and ``sds-ef`` in numpy (weights copied out of the fitted
  tensors).

Compiled (numba) kernels, for the learners whose one-point cost numpy's per-call overhead cannot
bring under 50 us, are in :mod:`dsbench.models.compiled` (FDM's translations, SDS-EF's coupling
flow, and the ICNN-projected networks of ``icnn-ds`` and ``snds``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.linalg import solve_triangular

from dsbench.models.clf import CLFCorrectedDS, SpeedBound
from dsbench.models.gmr import GMR
from dsbench.models.gpr import EquilibriumGPR

__all__ = ["as_point", "MixtureWeights", "gmr_step", "gpr_mean_step", "original_step", "wsaqf_step",
           "speed_bound_step", "corrected_step", "batched_grad_step", "mlp_step"]

Step = Callable[[np.ndarray], np.ndarray]
_LOG_2PI = math.log(2.0 * math.pi)


def as_point(x: Any, d: int) -> np.ndarray:
    """``x`` as a float vector (d,); a ValueError if it has another size or a non-finite value
    (as the batched paths' input checks)."""
    x = np.asarray(x, dtype=float).reshape(d)
    if not np.isfinite(x).all():
        raise ValueError("the query point has a non-finite value (NaN or inf)")
    return x


class MixtureWeights:
    """h_k(x) = pi_k N(x; mu_k, S_k) / sum_j pi_j N(x; mu_j, S_j) at one point: (K,).

    ``means`` (K, d); ``whiten`` (K, d, d) with z_k = W_k (x - mu_k) standard normal (W_k = L_k^-1
    for S_k = L_k L_k^T); ``log_const`` (K,) = log pi_k + log |det W_k| - d/2 log 2 pi. The
    maximum log-density is subtracted before the exponential (a log-sum-exp), as the batched path.
    """

    def __init__(self, means: np.ndarray, whiten: np.ndarray, log_const: np.ndarray):
        self.means = np.ascontiguousarray(means, dtype=float)
        self.whiten = np.ascontiguousarray(whiten, dtype=float)
        self.log_const = np.asarray(log_const, dtype=float).copy()

    @classmethod
    def from_cholesky(cls, means: np.ndarray, chols: np.ndarray, log_priors: np.ndarray) -> MixtureWeights:
        """From lower Cholesky factors L_k of the covariances (as :class:`dsbench.models.gmr.GMR`)."""
        K, d = means.shape
        eye = np.eye(d)
        whiten = np.stack([solve_triangular(L, eye, lower=True) for L in chols])
        logdet = np.array([2.0 * np.sum(np.log(np.diag(L))) for L in chols])
        return cls(means, whiten, log_priors - 0.5 * (logdet + d * _LOG_2PI))

    @classmethod
    def from_gaussian_mixture(cls, gmm: Any) -> MixtureWeights:
        """From a fitted scikit-learn ``GaussianMixture`` with full covariances (its
        ``precisions_cholesky_`` U_k: z_k = U_k^T (x - mu_k), as its ``predict_proba``)."""
        if gmm.covariance_type != "full":
            raise ValueError("MixtureWeights needs covariance_type='full'")
        U = np.asarray(gmm.precisions_cholesky_, dtype=float)
        d = U.shape[1]
        logdet = np.array([np.sum(np.log(np.diag(u))) for u in U])
        with np.errstate(divide="ignore"):
            logw = np.log(gmm.weights_)
        return cls(gmm.means_, np.transpose(U, (0, 2, 1)), logw + logdet - 0.5 * d * _LOG_2PI)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        z = self.whiten @ (x - self.means)[:, :, None]
        lp = self.log_const - 0.5 * np.sum(z * z, axis=(1, 2))
        h = np.exp(lp - lp.max())
        return h / h.sum()


def gmr_step(gmr: GMR) -> Step:
    """E[y | x] = sum_k h_k(x) (A_k x + b_k) at one point (SEDS eq. 7-9), as ``GMR.predict``."""
    weights = MixtureWeights.from_cholesky(gmr.means[:, : gmr.n_in], gmr._chol_x, gmr._log_priors)
    A, b = gmr.A.copy(), gmr.b.copy()

    def step(x: np.ndarray) -> np.ndarray:
        return weights(x) @ (A @ x + b)

    return step


def gpr_mean_step(gp: EquilibriumGPR) -> Step | None:
    """o(x) of :class:`dsbench.models.gpr.EquilibriumGPR` at one point (eq. 39), or None unless
    every output's kernel is s^2 * RBF (``gp.rbf_``).

    mu'(x) = k(x)^T alpha - c(x) mu(0) / delta with c(x) = k(x, 0) - k(x)^T w0 and
    k(x)_j = s^2 exp(-|x/l - X_j/l|^2 / 2), the squared distance expanded as
    |x/l|^2 - 2 (x/l)^T (X_j/l) + |X_j/l|^2 (one matrix-vector product; clipped at 0, since a
    squared distance is >= 0); outputs that share one kernel share its evaluation.
    """
    parts = getattr(gp, "rbf_", None)
    if not parts or any(p is None for p in parts):
        return None
    groups: dict[int, list[int]] = {}
    for i, k in enumerate(gp.kernels_):
        groups.setdefault(id(k), []).append(i)
    pre = []
    for idx in groups.values():
        s2, ls, Xs, _ = parts[idx[0]]
        AW = np.ascontiguousarray(np.hstack([gp.alpha_[:, idx], gp.w0_[:, idx]]))
        c = gp.mu0_[idx] / gp.delta_[idx]
        pre.append((np.array(idx), len(idx), s2, np.asarray(ls, float), np.ascontiguousarray(Xs),
                    -0.5 * np.sum(Xs * Xs, axis=1), AW, c))
    d_out = gp.n_outputs_

    def step(x: np.ndarray) -> np.ndarray:
        o = np.empty(d_out)
        for idx, m, s2, ls, Xs, hn2, AW, c in pre:
            xs = x / ls
            q = -0.5 * float(xs @ xs)
            r = (s2 * np.exp(np.minimum(hn2 + Xs @ xs + q, 0.0))) @ AW
            o[idx] = r[:m] - (s2 * math.exp(q) - r[m:]) * c
        return o

    return step


def original_step(original: Any) -> Step | None:
    """The one-point kernel of an original DS: GPR (eq. 39) or GMR (SEDS eq. 7-9); None otherwise."""
    if isinstance(original, EquilibriumGPR):
        return gpr_mean_step(original)
    if isinstance(original, GMR):
        return gmr_step(original)
    return None


def wsaqf_step(P0: np.ndarray, P: np.ndarray, mu: np.ndarray, scale: float
               ) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """(V(x), grad V(x)) of the WSAQF at one point, x in the data's units:

    V = x^T P_0 x + sum_l beta_l s_l^2,   s_l = x^T P_l (x - mu_l),   beta_l = [s_l > 0],
    grad V = 2 P_0 x + 2 sum_l beta_l s_l (2 P_l x - P_l mu_l)

    in coordinates scaled by ``scale`` (the gradient divided by it), as ``WSAQF.energy_and_grad``
    (P_l symmetric).
    """
    P0 = np.array(P0, dtype=float)
    P = np.ascontiguousarray(P, dtype=float)
    Pmu = np.einsum("lij,lj->li", P, mu)
    sc = float(scale)

    def step(x: np.ndarray) -> tuple[float, np.ndarray]:
        xs = x / sc
        PX = P @ xs
        s = np.maximum(PX @ xs - Pmu @ xs, 0.0)
        P0x = P0 @ xs
        V = float(xs @ P0x) + float(s @ s)
        G = (2.0 * P0x + 2.0 * (s @ (2.0 * PX - Pmu))) / sc
        return V, G

    return step


def speed_bound_step(rho: Any) -> Callable[[np.ndarray, np.ndarray], float]:
    """rho(x, grad V) at one point: :class:`dsbench.models.clf.SpeedBound` in scalar arithmetic
    (eq. 57, 59 and the linear decay), any other rho through its batched call."""
    if isinstance(rho, SpeedBound):
        v, length = float(rho.v), float(rho.length)
        if rho.kind == "paper":
            two_l2 = 2.0 * length**2
            return lambda x, G: math.sqrt(float(G @ G)) * (v * -math.expm1(-float(x @ x) / two_l2))
        if rho.kind == "linear":
            return lambda x, G: math.sqrt(float(G @ G)) * (v * -math.expm1(-math.sqrt(float(x @ x)) / length))
        return lambda x, G: math.sqrt(float(G @ G)) * v
    return lambda x, G: float(rho(x[None], G[None])[0])


def batched_grad_step(energy: Any) -> Step:
    """grad V at one point through the energy's batched ``grad`` (an energy without a kernel)."""
    return lambda x: np.asarray(energy.grad(x[None]), dtype=float)[0]


def corrected_step(ds: CLFCorrectedDS, original: Step | None, grad: Step | None, d: int,
                   rho: Callable[[np.ndarray, np.ndarray], float] | None = None) -> Step | None:
    """g(x) = o(x) + u(x) of :class:`dsbench.models.clf.CLFCorrectedDS` at one point, with u the
    closed form (49), u = -ReLU(o^T G + rho) G / |G|^2 (0 where G = 0); None when the position
    constraint (47b) is set (the QP then needs cvxopt) or the original DS has no kernel.
    ``grad``: the energy's one-point gradient (None: its batched ``grad``); ``rho``: the speed
    bound at one point (None: :func:`speed_bound_step` of ``ds.rho``)."""
    if ds.position_constraint is not None or original is None:
        return None
    grad = grad or batched_grad_step(ds.energy)
    rho = rho or speed_bound_step(ds.rho)

    def step(x) -> np.ndarray:
        x = as_point(x, d)
        o = original(x)
        G = grad(x)
        gg = float(G @ G)
        s = float(o @ G) + rho(x, G)
        return o - (s / gg) * G if s > 0 and gg > 0 else o

    return step


# --- networks (weights as numpy arrays copied from the fitted torch tensors) ----------------------


def _activation(name: str) -> Callable[[np.ndarray], np.ndarray]:
    if name == "tanh":
        return np.tanh
    if name == "leaky_relu":  # torch's slope 0.01
        return lambda h: np.where(h > 0, h, 0.01 * h)
    raise ValueError(f"unknown activation {name!r}")


def mlp_step(weights: list[np.ndarray], biases: list[np.ndarray], activation: str = "tanh") -> Step:
    """N(x) = A_L s(... s(A_0 x + c_0) ...) + c_L at one point (no activation on the last layer)."""
    act = _activation(activation)
    layers = [(np.ascontiguousarray(A, dtype=float), np.asarray(c, dtype=float))
              for A, c in zip(weights, biases)]
    *hidden, (AL, cL) = layers

    def step(x: np.ndarray) -> np.ndarray:
        h = x
        for A, c in hidden:
            h = act(A @ h + c)
        return AL @ h + cL

    return step
