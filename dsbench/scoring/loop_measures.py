"""Measures of one closed-loop run, in the DS's goal-relative coordinates (m or rad).

Each is a small pure function of arrays, so the scenario table is reproducible from the stored
paths. Paths are sampled at the control instants (5 ms).
"""

from __future__ import annotations

import numpy as np

__all__ = ["time_to_goal", "vertical_share", "distance_to_path", "push_response",
           "cylinder_exit", "cylinder_band", "joint_limit_margin", "query_stats"]


def time_to_goal(t: np.ndarray, path: np.ndarray, tol: float) -> float:
    """First time (s) the state is within ``tol`` of the goal (the origin); NaN if never."""
    hit = np.flatnonzero(np.linalg.norm(path, axis=1) <= tol)
    return float(t[hit[0]]) if hit.size else float("nan")


def vertical_share(path: np.ndarray, radius: float = 0.03, tol: float = 0.005, axis: int = 2) -> float:
    """Share of the final approach travelled along x3: sum |dx3| / sum |dx| over the part of the
    path from the last time it was farther than ``radius`` from the goal up to its first arrival
    within ``tol`` after that (1 for a purely vertical insertion). NaN if the path never comes
    within ``radius`` or never travels inside it."""
    r = np.linalg.norm(path, axis=1)
    outside = np.flatnonzero(r > radius)
    if outside.size == len(r):
        return float("nan")
    start = int(outside[-1]) if outside.size else 0
    arrived = np.flatnonzero(r[start:] <= tol)
    stop = start + int(arrived[0]) if arrived.size else len(r) - 1
    seg = np.diff(path[start : stop + 1], axis=0)
    total = float(np.sum(np.linalg.norm(seg, axis=1)))
    if total <= 0:
        return float("nan")
    return float(np.sum(np.abs(seg[:, axis])) / total)


def distance_to_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """For each point, the distance to the nearest sample of ``path`` (a k-d tree query)."""
    from scipy.spatial import cKDTree

    return cKDTree(path).query(points)[0]


def push_response(t: np.ndarray, pushed: np.ndarray, reference: np.ndarray, push_start: float,
                  push_end: float, tol: float) -> tuple[float, float]:
    """(deviation, recovery time) of a pushed path against the same start's unpushed path.

    Deviation: the largest distance, from the push's start on, of the pushed state to the unpushed
    path (to its nearest sample, not the sample at the same time: a DS returns to its flow, not to
    a schedule). Recovery: the time from the push's end until the distance to that path or to the
    goal (the origin: reaching the goal counts even where the unpushed run stalled) is back below
    ``tol`` for good (NaN if it is not by the end of the run; 0 if the push never moved it past
    ``tol``).
    """
    after = t >= push_start
    d = distance_to_path(pushed[after], reference)
    d_home = np.minimum(d, np.linalg.norm(pushed[after], axis=1))
    deviation = float(np.max(d)) if d.size else float("nan")
    ta = t[after]
    above = np.flatnonzero(d_home > tol)
    if above.size == 0:
        return deviation, 0.0
    last = int(above[-1])
    if last == len(d_home) - 1:
        return deviation, float("nan")
    return deviation, float(max(ta[last + 1] - push_end, 0.0))


def cylinder_band(r: float, eta: float) -> float:
    """How far past r (m) the softened constraint of Remark 2 lets a path go: r (sqrt(1 + eta) - 1)."""
    return float(r * (np.sqrt(1.0 + eta) - 1.0))


def cylinder_exit(path: np.ndarray, P: np.ndarray, r: float) -> float:
    """Largest excursion sqrt(x^T P x) - r (m) after the path first enters {x^T P x <= r^2}
    (0 if it never leaves; NaN if it never enters). With P = diag(1, 1, 0): the cylinder about x3."""
    rad = np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", path, P, path), 0.0))
    inside = np.flatnonzero(rad <= r)
    if inside.size == 0:
        return float("nan")
    return float(max(np.max(rad[inside[0] :]) - r, 0.0))


def joint_limit_margin(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Smallest distance (rad) of any joint to its limits along the run (negative: past one)."""
    return float(np.min(np.minimum(q - lower, upper - q)))


def query_stats(seconds: np.ndarray, budget: float, prefix: str = "query") -> dict[str, float]:
    """Mean and 99th percentile (ms) of the DS query times, and the share over ``budget`` (s)."""
    s = np.asarray(seconds, dtype=float)
    keys = (f"{prefix}_mean_ms", f"{prefix}_p99_ms", f"{prefix}_over_budget")
    if s.size == 0:
        return dict.fromkeys(keys, float("nan"))
    return dict(zip(keys, (1e3 * float(np.mean(s)), 1e3 * float(np.percentile(s, 99)),
                           float(np.mean(s > budget)))))
