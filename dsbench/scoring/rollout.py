"""The one rollout of the harness: fixed-step explicit Euler, vectorised over many starts.

``x_{k+1} = x_k + dt * f(x_k)`` (the integrator of the paper's reproductions). Every method is
integrated by this function, never by itself, so every number uses the same integrator.

A start's state freezes (and its status is recorded) when it

- reaches the goal: ``|x| <= tol`` (only when ``tol`` is given; evaluation against a demo keeps
  integrating so the reproduction has the demo's number of samples);
- diverges: ``|x| > diverge_radius`` (default 100 x the largest start norm);
- meets a non-finite velocity: the state stays at its last finite value, status ``"nonfinite"``.

A frozen state is repeated to the end, so ``path`` always has ``n_steps + 1`` rows per start.

With ``point_steps_up_to=k`` (the audit's, default 0: never), a step at which at most ``k``
starts are still running evaluates each of them by the learner's own one-point path
(``control_step``, which the conformance suite holds equal to ``velocity`` to 1e-9 relative)
instead of one batched ``velocity`` call: for a learner whose batched call has a fixed cost of
up to 2 ms (a torch network), the last few starts of a batch then cost microseconds a step. A
learner whose ``control_step`` is ``velocity`` on a (1, d) batch is always stepped in batches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RolloutResult", "rollout"]

STATUSES = ("running", "reached", "diverged", "nonfinite")


@dataclass
class RolloutResult:
    """``path`` (n_steps + 1, n, d); per start: ``status``, ``steps`` until it froze or ended."""

    path: np.ndarray
    status: np.ndarray
    steps: np.ndarray
    dt: float
    tol: float | None

    @property
    def final(self) -> np.ndarray:
        return self.path[-1]

    def counts(self) -> dict[str, int]:
        return {s: int(np.sum(self.status == s)) for s in STATUSES}


def rollout(
    learner,
    x0,
    dt: float,
    n_steps: int,
    tol: float | None = None,
    diverge_radius: float | None = None,
    point_steps_up_to: int = 0,
) -> RolloutResult:
    """Integrate ``learner.velocity`` from each row of ``x0`` ((n, d) or (d,)) for ``n_steps``.

    ``x0`` must be finite, ``dt`` a finite number > 0 and ``n_steps`` an integer >= 0 (a Python
    or NumPy integer; a float, even an integral one such as ``3.0``, is refused rather than
    truncated, so a computed step count is rounded where it is computed). ``point_steps_up_to``:
    see the module docstring.
    """
    x = np.array(x0, dtype=float, copy=True)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"x0 must have shape (n, d) or (d,), got {np.shape(x0)}")
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise ValueError(f"x0 has a non-finite value (NaN or inf) at index {tuple(int(i) for i in bad)}")
    dt = _real(dt, "dt")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive and finite, got {dt}")
    if tol is not None and not (np.isfinite(_real(tol, "tol")) and tol >= 0):
        raise ValueError(f"tol must be a finite number >= 0, got {tol}")
    if diverge_radius is not None and not _real(diverge_radius, "diverge_radius") > 0:
        raise ValueError(f"diverge_radius must be positive, got {diverge_radius}")
    n_steps = _step_count(n_steps)
    point_steps_up_to = _step_count(point_steps_up_to, "point_steps_up_to")
    velocity = learner.velocity
    if point_steps_up_to and getattr(learner, "has_own_control_step", False):
        velocity = _stepped_or_batched(learner, point_steps_up_to)
    n, _ = x.shape
    if diverge_radius is None:
        diverge_radius = 100.0 * max(float(np.max(np.linalg.norm(x, axis=1))), 1e-12)
    path = np.empty((n_steps + 1, n, x.shape[1]))
    path[0] = x
    status = np.full(n, "running", dtype=object)
    steps = np.full(n, n_steps, dtype=int)
    active = np.ones(n, dtype=bool)
    if tol is not None:
        hit = np.linalg.norm(x, axis=1) <= tol
        status[hit], steps[hit], active[hit] = "reached", 0, False
    for k in range(1, n_steps + 1):
        if active.any():
            idx = np.flatnonzero(active)
            v = np.asarray(velocity(x[idx]), dtype=float)
            if v.size != len(idx) * x.shape[1]:  # a wrong shape must not broadcast silently
                raise ValueError(
                    f"velocity returned shape {v.shape} for {len(idx)} points in {x.shape[1]}-D"
                )
            v = v.reshape(len(idx), x.shape[1])
            bad = ~np.all(np.isfinite(v), axis=1)
            if bad.any():
                b = idx[bad]
                status[b], steps[b], active[b] = "nonfinite", k - 1, False
                idx, v = idx[~bad], v[~bad]
            x[idx] = x[idx] + dt * v
            r = np.linalg.norm(x[idx], axis=1)
            div = r > diverge_radius
            if div.any():
                status[idx[div]], steps[idx[div]], active[idx[div]] = "diverged", k, False
            if tol is not None:
                hit = (r <= tol) & ~div
                status[idx[hit]], steps[idx[hit]], active[idx[hit]] = "reached", k, False
        path[k] = x
    return RolloutResult(path=path, status=status.astype(str), steps=steps, dt=dt, tol=tol)


def _stepped_or_batched(learner, up_to: int):
    """``velocity``, but point by point through ``control_step`` for batches of at most ``up_to``."""
    def velocity(X: np.ndarray) -> np.ndarray:
        if len(X) > up_to:
            return learner.velocity(X)
        return np.stack([np.asarray(learner.control_step(x), dtype=float).reshape(-1) for x in X])
    return velocity


def _real(value, what: str) -> float:
    """A real scalar as a float (a clear error for arrays, strings, booleans, None)."""
    bad = isinstance(value, (str, bytes, bool, np.bool_)) or np.ndim(value) != 0
    try:
        out = float(value) if not bad else None
    except (TypeError, ValueError):
        out = None
    if out is None:
        raise ValueError(f"{what} must be a real number, got {value!r} ({type(value).__name__})")
    return out


def _step_count(n_steps, what: str = "n_steps") -> int:
    """``n_steps`` as an int: an integer (Python or NumPy) >= 0; floats are refused."""
    if isinstance(n_steps, (bool, np.bool_)) or not isinstance(n_steps, (int, np.integer)):
        raise ValueError(
            f"{what} must be an integer (int or numpy integer), got {n_steps!r} "
            f"({type(n_steps).__name__}); round a computed count explicitly, e.g. int(round(x))"
        )
    if n_steps < 0:
        raise ValueError(f"{what} must be >= 0, got {n_steps}")
    return int(n_steps)
