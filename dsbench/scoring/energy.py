"""The energy a method is judged by, and the local search for minima of V away from the goal.

An energy plugin is its own energy; a learner built on one exposes it as ``energy_``
(:class:`dsbench.api.base.DSLearner`). Scoring (E1, E2), the stability audit and the
conformance suite all ask :func:`energy_of`, and the audit and the suite search for spurious
minima with the same :func:`local_minimisation_ends`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["energy_of", "local_minimisation_ends"]


def energy_of(method) -> Any | None:
    """The energy of ``method``: itself for an energy plugin, its ``energy_`` for a learner that
    has one, else None."""
    if getattr(method, "kind", "") == "energy":
        return method
    return getattr(method, "energy_", None)


def local_minimisation_ends(energy, starts: np.ndarray, scale: float, value_scale: float,
                            stop_radius: float = 0.05, max_runs: int = 3) -> np.ndarray:
    """Where L-BFGS-B on V ends from each row of ``starts`` ((n, d) array; returns (n, d)).

    The search runs in scaled units, z = x / ``scale`` and V / ``value_scale``, so that its
    tolerances (gtol 1e-12, ftol 1e-15, at most 2000 iterations) mean the same on every case,
    with the energy's own gradient (both from its one-point path where it has one,
    ``one_point_energy_and_grad``, else from one ``energy_and_grad`` call where it has that).
    L-BFGS-B can stop short when it starts on a nearly flat region (its first curvature pair is
    then meaningless), so a run is restarted from its end point, at most ``max_runs`` runs in
    all, until it ends within ``stop_radius`` (scaled) of the origin or no longer moves: a true
    minimum stays put. scipy's optimiser is used as it is; this
    function only holds the scaling and the restart rule that the audit and the conformance
    suite share.
    """
    from scipy.optimize import minimize

    point = getattr(energy, "one_point_energy_and_grad", None)
    point = point() if point is not None else None
    both = getattr(energy, "energy_and_grad", None)

    def scaled_energy(z: np.ndarray) -> float:
        return float(np.asarray(energy.energy(z[None] * scale))[0]) / value_scale

    def scaled_grad(z: np.ndarray) -> np.ndarray:
        return np.asarray(energy.grad(z[None] * scale))[0] * scale / value_scale

    def scaled_energy_and_grad(z: np.ndarray) -> tuple[float, np.ndarray]:
        v, g = both(z[None] * scale)
        return float(np.asarray(v)[0]) / value_scale, np.asarray(g)[0] * scale / value_scale

    def scaled_point(z: np.ndarray) -> tuple[float, np.ndarray]:
        v, g = point(z * scale)
        return float(v) / value_scale, np.asarray(g, dtype=float) * scale / value_scale

    # V and grad V by the energy's one-point path where it has one, else from one batched call
    # where it computes them together, else from two
    if point is not None:
        fun, jac = scaled_point, True
    elif both is not None:
        fun, jac = scaled_energy_and_grad, True
    else:
        fun, jac = scaled_energy, scaled_grad
    starts = np.asarray(starts, dtype=float)
    ends = []
    for x0 in starts:
        z = x0 / scale
        for _ in range(int(max_runs)):
            res = minimize(fun, z, jac=jac, method="L-BFGS-B",
                           options={"maxiter": 2000, "gtol": 1e-12, "ftol": 1e-15})
            moved = np.linalg.norm(res.x - z) > 1e-9 * max(1.0, float(np.linalg.norm(z)))
            z = res.x
            if np.linalg.norm(z) <= stop_radius or not moved:
                break
        ends.append(z * scale)
    return np.array(ends).reshape(len(starts), starts.shape[1])
