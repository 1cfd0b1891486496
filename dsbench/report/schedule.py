"""How long a set of jobs takes on N workers, simulated from measured per-job times.

List scheduling by longest processing time first (LPT; Graham 1969, "Bounds on multiprocessing
timing anomalies", SIAM J. Appl. Math. 17): the jobs sorted by decreasing duration, each given to
the worker that frees first. Its makespan is at most (4/3 - 1/(3N)) times the optimum, and never
below ``max(sum / N, longest job)``. The runner itself starts jobs in study order, which
:func:`list_makespan` simulates (the same rule without the sorting); a real run can take longer
than either, so the figures they give are labelled simulated.

Written here (a dozen lines with :mod:`heapq`) because no maintained scheduling library is a
dependency and the rule is the textbook one.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable

import numpy as np

__all__ = ["list_makespan", "lpt_makespan", "lower_bound"]


def list_makespan(durations: Iterable[float], n_workers: int) -> float:
    """Seconds until the last of ``durations`` ends when each, in the given order, goes to the
    worker that frees first (list scheduling: the runner's order)."""
    if int(n_workers) < 1:
        raise ValueError(f"n_workers must be at least 1, got {n_workers}")
    d = np.asarray(list(durations), dtype=float)
    if np.any(~np.isfinite(d)) or np.any(d < 0):
        raise ValueError("durations must be finite and non-negative")
    free = [0.0] * int(n_workers)
    for t in d:
        heapq.heappush(free, heapq.heappop(free) + float(t))
    return max(free)


def lpt_makespan(durations: Iterable[float], n_workers: int) -> float:
    """Seconds until the last of ``durations`` ends on ``n_workers`` workers under LPT: list
    scheduling of the durations sorted longest first."""
    return list_makespan(np.sort(np.asarray(list(durations), dtype=float))[::-1], n_workers)


def lower_bound(durations: Iterable[float], n_workers: int) -> float:
    """No schedule on ``n_workers`` ends before ``max(sum / n_workers, longest job)``."""
    d = np.asarray(list(durations), dtype=float)
    return float(max(d.sum() / int(n_workers), d.max(initial=0.0)))
