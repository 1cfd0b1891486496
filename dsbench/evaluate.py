"""Scoring a fitted method on a case's demos: one row per demo, plus the rollouts kept.

A learner is rolled out (:func:`dsbench.rollout`) from each demo's first point with the demo's
``dt`` for the demo's number of samples, and scored with SEA, DTWD, velocity RMSE and final
distance; E1 and E2 of its energy when it exposes one. An energy alone gets E1 and E2.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from . import metrics
from .data import Demos
from .rollout import rollout

__all__ = ["evaluate", "METRIC_COLUMNS"]

METRIC_COLUMNS = ("sea", "dtwd", "vel_rmse", "final_dist", "e1", "e2")


def energy_of(method) -> Any | None:
    if getattr(method, "kind", "") == "energy":
        return method
    return getattr(method, "energy_", None)


def evaluate(method, demos: Demos) -> tuple[list[dict], dict[int, np.ndarray]]:
    """Score a fitted method on every demo of ``demos``.

    Returns the rows (one per demo: ``demo``, metrics, ``rollout_status``, ``status``,
    ``reason``, ``eval_time``) and the reproductions ``{demo index: (T, d) array}``.
    """
    rows, paths = [], {}
    energy = energy_of(method)
    is_learner = getattr(method, "kind", "") == "learner"
    for idx, tr in zip(demos.indices, demos.trajectories):
        t0 = time.perf_counter()
        row: dict[str, Any] = {"demo": idx, "status": "ok", "reason": ""}
        if is_learner:
            res = rollout(method, tr.pos[0], tr.dt, tr.T - 1)
            rep = res.path[:, 0, :]
            paths[idx] = rep
            row["rollout_status"] = str(res.status[0])
            if res.status[0] in ("diverged", "nonfinite"):
                row["status"] = res.status[0]
                row["reason"] = (
                    f"rollout {res.status[0]} at step {int(res.steps[0])} of {tr.T - 1}"
                )
            row["sea"] = metrics.sea(rep, tr.pos)
            row["dtwd"] = metrics.dtwd(rep, tr.pos)
            row["vel_rmse"] = metrics.velocity_rmse(method, tr.pos, tr.vel)
            row["final_dist"] = metrics.final_distance(rep)
        if energy is not None:
            row["e1"] = metrics.e1(energy, tr.pos, tr.vel)
            row["e2"] = metrics.e2(energy, tr.pos, tr.vel)
        row["eval_time"] = time.perf_counter() - t0
        rows.append(row)
    return rows, paths
