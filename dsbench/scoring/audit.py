"""Off-demo and stability audit of a fitted method (docs/stability.md says what the rows claim,
docs/generalisation.md why each integration choice was made).

For a learner, starts from a grid and from seeded uniform draws over boxes of 1x, 2x and 3x the
demos' extent (:meth:`Demos.box`) are integrated with the harness's explicit Euler
(:func:`dsbench.scoring.rollout`, called in chunks so memory stays small) for ``horizon`` times the demos'
mean duration, at the demos' mean ``dt`` divided by each of ``dt_divisors`` (default 1 and 2: the
step-halving check). Each start ends in one class:

- ``reached``: ``|x| <= tol`` with ``tol = tol_frac * x_max`` (default 1 % of x_max);
- ``diverged``: for a learner with an energy (``energy_``), the start left its own sublevel set
  (V above V(x0) at one of about 50 states per chunk of its path) without reaching the goal, or
  blew up past ``blowup_factor`` (1000) times the largest start norm; for a learner without one,
  ``|x| > diverge_factor * (largest start norm)`` (default 10). A field whose sublevel sets
  reach far out may take a start far away with V falling all the way: that is no divergence;
- ``nonfinite``: the velocity became NaN or inf;
- ``stalled``: away from the goal with a speed at most ``stall_frac`` (1e-3) times the start's
  own initial speed — at the horizon, or, with ``freeze_stalled`` (default), at every chunk
  boundary over ``stall_window`` (2) demo durations, after which the start is frozen (this saves
  integrating near-equilibria to the horizon; a start that is only slow in passing is not
  frozen; ``freeze_stalled=False`` integrates every start to the horizon);
- ``moving``: not reached at the horizon and still moving faster than that.

The starts that diverge at the finest step are integrated once more at the mean dt divided by
``refine_divisor`` (10): what is left then is the learner's own.

A few failed starts (or, if none failed, a few reached ones as controls) are also integrated with
scipy's adaptive RK45 (``solve_ivp``), so a failure that is an artefact of the fixed step (it goes
away with an adaptive step) is told from a real spurious attractor.

For an energy (an energy plugin, or a learner's ``energy_``): a seeded sample over the 3x box for
the smallest ratio ``|grad V| / |x|`` (relative to its median on the demos' energy points), and
L-BFGS-B with the energy's gradient from many starts (restarted from its end point, as in the
conformance suite: :func:`dsbench.scoring.energy.local_minimisation_ends`) for minima away from
the origin. For a learner with an energy, the sign of ``grad V . f`` on the same sample and at
the states along the paths of every pass (at most ``n_path_states``, those of failing starts
first): the continuous-time claim where the paths went.

Rows carry ``check`` (what the row measures), ``status`` ("ok" unless the audit itself failed)
and ``reason``. ``claim_violated`` is True where a declared guarantee is contradicted by a
measurement: ``grad V . f >= 0``, a minimum away from the goal, a non-finite velocity or a
blow-up with V never above its start value that stays at dt / ``refine_divisor``, or, for a
learner without an energy, a divergence that stays. ``integration_unstable`` is True where a
learner with an energy has starts that leave their sublevel set at every step tried although
``grad V . f < 0`` at every sampled and visited state: the continuous-time claim stands, but
explicit Euler at these steps does not keep it (a field too stiff for them). Rollout rows carry
the audit's verdict. ``claim_unmet_in_horizon`` where a ``globally_stable`` learner has starts
that did not reach the goal within the horizon (slow convergence or a stall, not a proof of
instability). Every row carries ``audit_time``: the seconds the whole audit of this method on
this case took; :attr:`AuditResult.step_seconds` splits it by step.

The steps, one function each: the starts (:func:`start_set`), one Euler pass per step divisor
(:func:`euler_pass`: :func:`integrate` and :func:`classify`), the RK45 reference
(:func:`adaptive_reference`), the dt/10 pass (:func:`refined_pass`), the sign of
``grad V . f`` (:func:`path_check`), the verdict (:func:`stability_verdict`), the energy's
minima (:func:`energy_audit`), then the rows. :func:`audit` runs them in this order (the order
fixes which draws of the seeded generator each step gets).

Cost: what costs is the learner's velocity at the starts still running. All starts of every box
advance as one batch (one velocity call per Euler step), and a start stops costing as soon as
its class is settled: it reached the goal, blew up, met a non-finite velocity, or stalled for
the whole window. A start that left its sublevel set is not settled: reaching the goal later
takes precedence (docs/stability.md, "transient rises that still reach"), so it is integrated on.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsbench.data.demos import Demos
from dsbench.scoring.energy import energy_of, local_minimisation_ends
from dsbench.scoring.evaluate import reproduce, shape_errors
from dsbench.scoring.rollout import rollout

__all__ = [
    "audit",
    "AuditResult",
    "AuditSetting",
    "StartSet",
    "EulerPass",
    "AdaptiveReference",
    "PathCheck",
    "StabilityVerdict",
    "DEFAULTS",
    "start_points",
    "start_set",
    "integrate",
    "classify",
    "speed_of",
    "euler_pass",
    "adaptive_reference",
    "refined_pass",
    "path_check",
    "stability_verdict",
    "energy_audit",
]

DEFAULTS: dict[str, Any] = {
    "dt_divisors": (1, 2),
    "tol_frac": 0.01,
    "stall_frac": 1e-3,
    "diverge_factor": 10.0,
    "blowup_factor": 1000.0,
    "refine_divisor": 10.0,
    "n_path_states": 4000,
    "chunk": 500,
    "point_steps_up_to": 8,
    "freeze_stalled": True,
    "stall_window": 2.0,
    "n_ivp": 4,
    "ivp_rtol": 1e-6,
    "ivp_max_evals": 20000,
    "n_energy_sample": 2000,
    "n_energy_starts": 24,
    "min_tol_frac": 0.05,
    "field_n": 40,
    "field_factor": 3.0,
    "demo_reproduction": True,
}

#: the classes a start can end in (module doc)
CLASSES = ("reached", "stalled", "moving", "diverged", "nonfinite")


# --- what the steps share ----------------------------------------------------------------------
@dataclass(frozen=True)
class AuditSetting:
    """What every step of one audit shares, resolved from the arguments and the demos."""

    options: dict
    factors: tuple[float, ...]
    divisors: tuple[float, ...]
    n_grid: int
    n_random: int
    horizon: float
    seed: int
    tol: float  # |x| <= tol is the goal
    demo_duration: float  # mean (T - 1) dt of the demos
    mean_dt: float
    x_max: float
    claims: frozenset

    @property
    def claims_stability(self) -> bool:
        return "globally_stable" in self.claims

    def base_row(self) -> dict:
        return {"status": "ok", "reason": "", "tol": self.tol, "demo_duration": self.demo_duration,
                "horizon": self.horizon}

    def n_steps(self, dt: float) -> int:
        """Euler steps of length ``dt`` that cover the horizon."""
        return int(math.ceil(self.horizon * self.demo_duration / dt))


def audit_setting(method, demos, seed: int, factors, n_grid: int, n_random: int, horizon: float,
                  options: dict) -> AuditSetting:
    """Check the arguments and resolve them (defaults in :data:`DEFAULTS`)."""
    unknown = set(options) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown audit options {sorted(unknown)}; valid: {', '.join(DEFAULTS)}")
    if not isinstance(demos, Demos):
        raise TypeError(f"demos must be a dsbench Demos, got {type(demos).__name__}")
    opt = {**DEFAULTS, **options}
    factors = tuple(float(f) for f in np.atleast_1d(factors))
    if not factors or any(not (math.isfinite(f) and f > 0) for f in factors):
        raise ValueError(f"factors must be positive numbers, got {factors}")
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a positive multiple of the demo duration, got {horizon}")
    if int(n_grid) < 0 or int(n_random) < 0 or int(n_grid) + int(n_random) == 0:
        raise ValueError(f"need starts: n_grid={n_grid}, n_random={n_random}")
    divisors = tuple(float(k) for k in np.atleast_1d(opt["dt_divisors"]))
    if not divisors or any(k <= 0 for k in divisors):
        raise ValueError(f"dt_divisors must be positive, got {opt['dt_divisors']}")
    x_max = demos.x_max
    return AuditSetting(
        options=opt, factors=factors, divisors=divisors, n_grid=int(n_grid), n_random=int(n_random),
        horizon=horizon, seed=seed, tol=opt["tol_frac"] * x_max,
        demo_duration=float(np.mean([(tr.T - 1) * tr.dt for tr in demos])),
        mean_dt=float(np.mean([tr.dt for tr in demos])), x_max=x_max,
        claims=frozenset(getattr(method, "guarantees", frozenset())))


# --- starts ------------------------------------------------------------------------------------
def start_points(demos: Demos, factor: float, n_grid: int, n_random: int,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Grid and uniform random starts over ``demos.box(factor)``; returns (X0, kind) with kind
    "grid" or "random". The grid is the full n_grid^d lattice for d <= 2; for d >= 3 (where a
    lattice explodes) it is a seeded scrambled Sobol set of 2^ceil(log2(n_grid^2)) points."""
    lo, hi = demos.box(factor)
    d = demos.d
    if n_grid > 0:
        if d <= 2:
            axes = [np.linspace(lo[i], hi[i], n_grid) for i in range(d)]
            G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
        else:
            from scipy.stats import qmc

            m = int(math.ceil(math.log2(max(n_grid**2, 2))))
            u = qmc.Sobol(d, scramble=True, seed=rng).random_base2(m)
            G = lo + u * (hi - lo)
    else:
        G = np.zeros((0, d))
    R = rng.uniform(lo, hi, size=(max(int(n_random), 0), d))
    kind = np.array(["grid"] * len(G) + ["random"] * len(R))
    return np.concatenate([G, R]), kind


@dataclass
class StartSet:
    """The starts of every box, one array each, in box order."""

    points: np.ndarray  # (n, d)
    kind: np.ndarray  # "grid" or "random"
    factor: np.ndarray  # the box each start was drawn in
    speed: np.ndarray  # |f(x0)|, the scale of the stall test
    escape_radius: float  # past it a path has blown up (with an energy) or diverged (without)

    def in_box(self, factor: float) -> np.ndarray:
        return self.factor == factor


def start_set(method, demos: Demos, setting: AuditSetting, rng: np.random.Generator,
              has_energy: bool) -> StartSet:
    """The starts of every box of ``setting.factors``. With an energy, leaving the start's
    sublevel set is the divergence test and the radius only catches a blow-up (module doc)."""
    parts = [start_points(demos, f, setting.n_grid, setting.n_random, rng) for f in setting.factors]
    X0 = np.concatenate([p[0] for p in parts])
    r0 = max(float(np.max(np.linalg.norm(X0, axis=1))), setting.x_max)
    opt = setting.options
    return StartSet(
        points=X0, kind=np.concatenate([p[1] for p in parts]),
        factor=np.concatenate([np.full(len(p[0]), f) for p, f in zip(parts, setting.factors)]),
        speed=speed_of(method, X0),
        escape_radius=opt["blowup_factor" if has_energy else "diverge_factor"] * r0)


# --- integration -------------------------------------------------------------------------------
def integrate(learner, X0: np.ndarray, dt: float, n_steps: int, tol: float,
              diverge_radius: float, chunk: int = 500,
              stall_speed: np.ndarray | None = None,
              stall_steps: int = 0, energy=None,
              log: dict | None = None,
              point_steps_up_to: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Explicit Euler by :func:`dsbench.scoring.rollout`, in chunks of ``chunk`` steps (only the starts
    still running are carried on; at most ``point_steps_up_to`` of them are stepped one by one
    through the learner's own one-point path, as the rollout's option of that name says). With
    ``stall_speed`` (one threshold per start), a start whose speed has been at most its threshold
    at every chunk boundary for ``stall_steps`` steps is frozen as "stalled". Returns final
    states, statuses, and steps taken.

    With ``energy`` and a dict ``log``, V is evaluated on about 50 states per chunk and start:
    ``log`` gets ``V0`` (V at the starts), ``V_max`` (largest V seen per start),
    ``left_sublevel`` (V rose above ``V0 * (1 + 1e-6)``: the start left its own sublevel set),
    and ``states`` with ``state_start`` (those states and their start, for a sign check of
    grad V . f along the paths)."""
    x = np.array(X0, dtype=float, copy=True)
    n = len(x)
    status = np.full(n, "running", dtype=object)
    steps = np.full(n, int(n_steps), dtype=int)
    active = np.ones(n, dtype=bool)
    slow_since = np.full(n, -1, dtype=int)
    track = energy is not None and log is not None
    if track:
        V0 = np.asarray(energy.energy(x), dtype=float).reshape(n)
        v_max = V0.copy()
        states, owner = [x.copy()], [np.arange(n)]
    done = 0
    while done < n_steps and active.any():
        k = min(int(chunk), int(n_steps) - done)
        idx = np.flatnonzero(active)
        res = rollout(learner, x[idx], dt, k, tol=tol, diverge_radius=diverge_radius,
                      point_steps_up_to=point_steps_up_to)
        x[idx] = res.final
        fin = res.status != "running"
        status[idx[fin]] = res.status[fin]
        steps[idx[fin]] = done + res.steps[fin]
        active[idx[fin]] = False
        done += k
        if track:  # V on every ``stride``-th state of the chunk (about 50 per chunk), one call
            Pk = res.path[max(1, k // 50)::max(1, k // 50)]
            Pk = np.concatenate([Pk, res.path[-1:]]).reshape(-1, x.shape[1])
            v = np.asarray(energy.energy(Pk), dtype=float).reshape(-1, len(idx))
            v_max[idx] = np.fmax(v_max[idx], np.nanmax(np.where(np.isfinite(v), v, np.nan), axis=0))
            states.append(Pk)
            owner.append(np.tile(idx, len(Pk) // len(idx)))
        if stall_speed is not None and done < n_steps and active.any():
            idx = np.flatnonzero(active)
            slow = speed_of(learner, x[idx]) <= stall_speed[idx]
            slow_since[idx[~slow]] = -1
            new = slow & (slow_since[idx] < 0)
            slow_since[idx[new]] = done
            stuck = idx[slow & (done - slow_since[idx] >= stall_steps)]
            status[stuck], steps[stuck], active[stuck] = "stalled", done, False
    if n_steps == 0 and tol is not None:
        hit = np.linalg.norm(x, axis=1) <= tol
        status[hit], steps[hit] = "reached", 0
    if track:
        log.update(V0=V0, V_max=v_max, left_sublevel=v_max > V0 * (1 + 1e-6),
                   states=np.concatenate(states), state_start=np.concatenate(owner))
    return x, status.astype(str), steps


def speed_of(learner, X: np.ndarray) -> np.ndarray:
    """|f(x)| per row of ``X``; inf where the velocity is not finite."""
    if len(X) == 0:
        return np.zeros(0)
    v = np.asarray(learner.velocity(X), dtype=float).reshape(X.shape)
    s = np.linalg.norm(v, axis=1)
    return np.where(np.isfinite(s), s, np.inf)


def classify(status: np.ndarray, speed0: np.ndarray, speed_end: np.ndarray,
             stall_frac: float, left_sublevel: np.ndarray | None = None) -> np.ndarray:
    """Final class per start: reached / diverged / nonfinite / stalled / moving (module doc).
    With ``left_sublevel`` (for a learner with an energy), a start that has not reached the goal
    and left its start's sublevel set of V is "diverged". Returns an object array, so that a
    class written into it later is never cut to the length of the longest one present."""
    out = np.array(status, dtype=object)
    run = out == "running"
    if left_sublevel is not None:
        esc = run & np.asarray(left_sublevel, dtype=bool)
        out[esc] = "diverged"
        run = run & ~esc
    stalled = run & (speed_end <= stall_frac * speed0)  # <=: a start at rest stays stalled
    out[stalled] = "stalled"
    out[run & ~stalled] = "moving"
    return out


@dataclass
class EulerPass:
    """One explicit-Euler pass over every start at the mean dt / ``divisor`` (for the dt/10
    pass, the starts of ``integrated`` were integrated and the others carry the finest pass's
    values)."""

    divisor: float
    dt: float
    n_steps: int
    final: np.ndarray  # end states
    end_status: np.ndarray  # integrate's: reached / diverged (past the radius) / nonfinite / stalled /
    #                         running
    steps: np.ndarray  # steps taken until the start settled (n_steps if it never did)
    time_rel: np.ndarray  # steps * dt in demo durations
    classes: np.ndarray  # reached / stalled / moving / diverged / nonfinite
    left_sublevel: np.ndarray  # V rose above V(x0) (all False without an energy)
    integrated: np.ndarray  # indices of the starts this pass integrated
    path_states: np.ndarray | None = None  # the states V was evaluated at
    path_start: np.ndarray | None = None  # the start each of them belongs to

    @property
    def tag(self) -> str:
        return f"dt{self.divisor:g}"

    @property
    def blew_up(self) -> np.ndarray:
        return self.end_status == "diverged"

    @property
    def went_nonfinite(self) -> np.ndarray:
        return self.end_status == "nonfinite"

    @property
    def reached(self) -> np.ndarray:
        return self.classes == "reached"

    @property
    def diverged_or_nonfinite(self) -> np.ndarray:
        return (self.classes == "diverged") | (self.classes == "nonfinite")


def _euler(method, X0: np.ndarray, speed0: np.ndarray, setting: AuditSetting, dt: float,
           radius: float, energy, freeze_stalled: bool):
    """Integrate and classify the starts ``X0``; returns (final, status, steps, classes, log)."""
    opt = setting.options
    log: dict = {}
    final, status, steps = integrate(
        method, X0, dt, setting.n_steps(dt), setting.tol, radius, opt["chunk"],
        opt["stall_frac"] * speed0 if freeze_stalled else None,
        int(math.ceil(opt["stall_window"] * setting.demo_duration / dt)) if freeze_stalled else 0,
        energy=energy, log=log, point_steps_up_to=opt["point_steps_up_to"])
    classes = classify(status, speed0, speed_of(method, final), opt["stall_frac"],
                       log.get("left_sublevel"))
    return final, status, steps, classes, log


def euler_pass(method, starts: StartSet, setting: AuditSetting, divisor: float, energy) -> EulerPass:
    """Every start at the mean dt / ``divisor``, stalled starts frozen if ``freeze_stalled``."""
    dt = setting.mean_dt / divisor
    final, status, steps, classes, log = _euler(method, starts.points, starts.speed, setting, dt,
                                                starts.escape_radius, energy,
                                                bool(setting.options["freeze_stalled"]))
    n = len(starts.points)
    return EulerPass(divisor=divisor, dt=dt, n_steps=setting.n_steps(dt), final=final,
                     end_status=status.astype(object), steps=steps,
                     time_rel=steps * dt / setting.demo_duration, classes=classes,
                     left_sublevel=log.get("left_sublevel", np.zeros(n, dtype=bool)),
                     integrated=np.arange(n), path_states=log.get("states"),
                     path_start=log.get("state_start"))


def refined_pass(method, starts: StartSet, finest: EulerPass, setting: AuditSetting,
                 energy) -> EulerPass:
    """The starts that diverge or go non-finite at the finest step, once more at the mean dt /
    ``refine_divisor`` (stalled starts are not frozen here); the other starts keep the finest
    pass's values. Returns ``finest`` itself when that divisor is no finer or nothing failed."""
    divisor = float(setting.options["refine_divisor"])
    failing = finest.diverged_or_nonfinite
    if not (divisor > finest.divisor and failing.any()):
        return finest
    R = np.flatnonzero(failing)
    dt = setting.mean_dt / divisor
    final_R, status_R, steps_R, classes_R, log = _euler(
        method, starts.points[R], starts.speed[R], setting, dt, starts.escape_radius, energy, False)
    final, end_status, steps = finest.final.copy(), finest.end_status.copy(), finest.steps.copy()
    classes, left = finest.classes.copy(), finest.left_sublevel.copy()
    final[R], end_status[R], steps[R], classes[R] = final_R, status_R, steps_R, classes_R
    if energy is not None:
        left[R] = log["left_sublevel"]
    return EulerPass(divisor=divisor, dt=dt, n_steps=setting.n_steps(dt), final=final,
                     end_status=end_status, steps=steps,
                     time_rel=steps * dt / setting.demo_duration, classes=classes,
                     left_sublevel=left, integrated=R, path_states=log.get("states"),
                     path_start=R[log["state_start"]] if "state_start" in log else None)


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if len(a) else float("nan")


# --- the adaptive reference --------------------------------------------------------------------
def _ivp_reference(learner, X0: np.ndarray, t_end: float, tol: float, rtol: float, atol: float,
                   max_evals: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RK45 (scipy ``solve_ivp``) from each start, stopped when |x| <= tol; statuses reached /
    not_reached / budget (more than ``max_evals`` velocity evaluations) / failed. It evaluates one
    point at a time, through the learner's own one-point path where it has one (``control_step``,
    equal to ``velocity`` to 1e-9 relative)."""
    from scipy.integrate import solve_ivp

    if getattr(learner, "has_own_control_step", False):
        one_point = learner.control_step
    else:
        def one_point(x):
            return learner.velocity(x[None])[0]

    class _Budget(Exception):
        pass

    finals, status, times = [], [], []
    for x0 in X0:
        def f(t, x, count=[0]):  # noqa: B006 - a fresh counter per start (defined in the loop)
            count[0] += 1
            if count[0] > max_evals:
                raise _Budget
            v = np.asarray(one_point(x), dtype=float).reshape(-1)
            if not np.all(np.isfinite(v)):
                raise FloatingPointError("non-finite velocity")
            return v

        def hit(t, x):
            return float(np.linalg.norm(x)) - tol

        hit.terminal, hit.direction = True, -1
        try:
            sol = solve_ivp(f, (0.0, t_end), x0, method="RK45", rtol=rtol, atol=atol, events=hit)
            finals.append(sol.y[:, -1])
            reached = sol.status == 1 or np.linalg.norm(sol.y[:, -1]) <= tol
            status.append("reached" if reached else ("not_reached" if sol.status == 0 else "failed"))
            times.append(float(sol.t[-1]))
        except _Budget:
            finals.append(np.full(len(x0), np.nan))
            status.append("budget")
            times.append(float("nan"))
        except FloatingPointError:
            finals.append(np.full(len(x0), np.nan))
            status.append("nonfinite")
            times.append(float("nan"))
    return np.array(finals).reshape(len(X0), -1), np.array(status, dtype=str), np.array(times)


@dataclass
class AdaptiveReference:
    """RK45 from a few starts of the coarsest pass: failed ones if any, else reached ones."""

    picked: np.ndarray  # indices of the starts
    final: np.ndarray
    status: np.ndarray  # reached / not_reached / budget / nonfinite / failed
    t_end: np.ndarray  # time at the end of each solve
    euler_failed: bool  # the picks are failed Euler starts (not controls)

    def reached_where_euler_failed(self, coarse: EulerPass) -> np.ndarray:
        """Indices of picked starts that failed under Euler and that RK45 brings to the goal."""
        return self.picked[(self.status == "reached") & ~coarse.reached[self.picked]]


def adaptive_reference(method, starts: StartSet, coarse: EulerPass, setting: AuditSetting,
                       rng: np.random.Generator) -> AdaptiveReference:
    failed = np.flatnonzero(~coarse.reached)
    pool = failed if len(failed) else np.flatnonzero(coarse.reached)
    n = int(setting.options["n_ivp"])
    picked = rng.choice(pool, size=min(n, len(pool)), replace=False) if len(pool) else pool
    final, status, t_end = _ivp_reference(
        method, starts.points[picked], setting.horizon * setting.demo_duration, setting.tol,
        setting.options["ivp_rtol"], 1e-9 * setting.x_max, int(setting.options["ivp_max_evals"]))
    return AdaptiveReference(picked, final, status, t_end, bool(len(failed) > 0))


# --- grad V . f in the box and along the paths -------------------------------------------------
@dataclass
class PathCheck:
    """The sign of grad V . f at a seeded sample of the 3x box and at states along the paths."""

    box_points: np.ndarray
    vdot_box: np.ndarray
    path_points: np.ndarray
    vdot_paths: np.ndarray

    @property
    def violated(self) -> bool:
        return bool(np.any(self.vdot_box >= 0) or np.any(self.vdot_paths >= 0))

    @property
    def nonneg_points(self) -> np.ndarray:
        return np.concatenate([self.box_points[self.vdot_box >= 0],
                               self.path_points[self.vdot_paths >= 0]])


def _vdot(energy, method, X: np.ndarray) -> np.ndarray:
    return np.sum(np.asarray(energy.grad(X)) * np.asarray(method.velocity(X)), axis=1)


def _capped_path_states(states: np.ndarray, start_of: np.ndarray, coarse: EulerPass, cap: int,
                        seed: int) -> np.ndarray:
    """At most ``cap`` states: those of starts failing the coarsest pass first, then a seeded
    draw of the rest."""
    if len(states) <= cap:
        return states
    failing = np.flatnonzero(~coarse.reached[start_of])
    rest = np.setdiff1d(np.arange(len(states)), failing)
    draw = np.random.default_rng([int(seed), 7])
    failing = draw.choice(failing, size=min(cap, len(failing)), replace=False)
    rest = draw.choice(rest, size=min(cap - len(failing), len(rest)), replace=False)
    return states[np.concatenate([failing, rest]).astype(int)]


def path_check(method, energy, demos: Demos, passes: list[EulerPass], coarse: EulerPass,
               setting: AuditSetting, rng: np.random.Generator) -> PathCheck:
    """grad V . f at ``n_energy_sample`` seeded points of the 3x box and at the states the
    passes evaluated V at (away from the goal; at most ``n_path_states``)."""
    opt = setting.options
    lo, hi = demos.box(3.0)
    S = rng.uniform(lo, hi, size=(int(opt["n_energy_sample"]), demos.d))
    S = S[np.linalg.norm(S, axis=1) > opt["tol_frac"] * setting.x_max]
    vdot_box = _vdot(energy, method, S)
    P = np.concatenate([p.path_states for p in passes])
    start_of = np.concatenate([p.path_start for p in passes])
    away = np.linalg.norm(P, axis=1) > setting.tol
    P = _capped_path_states(P[away], start_of[away], coarse, int(opt["n_path_states"]), setting.seed)
    vdot_paths = _vdot(energy, method, P) if len(P) else np.zeros(0)
    return PathCheck(S, vdot_box, P, vdot_paths)


# --- the verdict -------------------------------------------------------------------------------
@dataclass
class StabilityVerdict:
    """Which failures stay at the finest and the refined step, and what they say of the claim."""

    failing_fine: np.ndarray  # diverged or non-finite at the finest step
    failing_refined: np.ndarray  # ... and still so at the refined step
    blowup_refined: np.ndarray  # blew up at the refined step with V never above its start value
    nonfinite_refined: np.ndarray  # non-finite at the refined step
    vdot_violated: bool
    claim_violated: bool
    integration_unstable: bool


def stability_verdict(setting: AuditSetting, finest: EulerPass, refined: EulerPass,
                      check: PathCheck | None) -> StabilityVerdict:
    """A NaN, or a blow-up with V never above its start value (V does not grow outwards, so it
    certifies nothing), contradicts the claim; leaving the sublevel set is the step's doing
    where grad V . f < 0 at every state checked. Without an energy every divergence that stays
    contradicts it."""
    failing_fine = finest.diverged_or_nonfinite
    failing_refined = failing_fine & refined.diverged_or_nonfinite
    blowup = refined.blew_up & failing_refined & ~refined.left_sublevel
    nonfinite = refined.went_nonfinite & failing_refined
    claimed = setting.claims_stability
    vdot_violated = check is not None and check.violated
    if check is not None:
        violated = claimed and (vdot_violated or blowup.any() or nonfinite.any())
        unstable = claimed and not violated and failing_refined.any()
    else:
        violated, unstable = claimed and failing_refined.any(), False
    return StabilityVerdict(failing_fine, failing_refined, blowup, nonfinite, bool(vdot_violated),
                            bool(violated), bool(unstable))


# --- rows --------------------------------------------------------------------------------------
def rollout_rows(setting: AuditSetting, starts: StartSet, p: EulerPass, vdot_end: np.ndarray,
                 has_energy: bool) -> list[dict]:
    """One ``rollout`` row per box for the pass ``p``."""
    rows = []
    for f in setting.factors:
        m = starts.in_box(f)
        c = p.classes[m]
        n = int(m.sum())
        t_reach = p.time_rel[m][c == "reached"]
        fail = c != "reached"
        dist_fail = np.linalg.norm(p.final[m][fail], axis=1)
        row = {
            **setting.base_row(), "check": "rollout", "factor": f, "integrator": "euler",
            "dt": p.dt, "dt_divisor": p.divisor, "n_steps": p.n_steps, "n_starts": n,
            **{f"n_{s}": int(np.sum(c == s)) for s in CLASSES},
            "share_reached": float(np.mean(c == "reached")),
            "share_stalled": float(np.mean(c == "stalled")),
            "share_moving": float(np.mean(c == "moving")),
            "share_diverged": float(np.mean((c == "diverged") | (c == "nonfinite"))),
            "t_reach_median_rel": _pct(t_reach, 50),
            "t_reach_p90_rel": _pct(t_reach, 90),
            "fail_dist_median": _pct(dist_fail, 50),
            "fail_dist_min": float(dist_fail.min()) if len(dist_fail) else float("nan"),
            "n_stalled_vdot_neg": int(np.sum((c == "stalled") & (vdot_end[m] < 0))),
            "n_blowup": int(np.sum(p.blew_up[m])),
            "n_left_sublevel": int(np.sum(p.left_sublevel[m])) if has_energy else float("nan"),
            "claims_globally_stable": setting.claims_stability,
            "claim_unmet_in_horizon": bool(setting.claims_stability and fail.any()),
        }
        if fail.any():
            row["reason"] = (f"{int(fail.sum())}/{n} starts did not reach |x| <= {setting.tol:.3g}"
                             f" in {setting.horizon:g} demo durations")
        rows.append(row)
    return rows


def step_refinement_rows(setting: AuditSetting, starts: StartSet, coarse: EulerPass,
                         finer: list[EulerPass]) -> list[dict]:
    """Per finer pass and box: what changed from the coarsest step."""
    rows = []
    c0, t0 = coarse.classes, coarse.time_rel
    for p in finer:
        c1, t1 = p.classes, p.time_rel
        for f in setting.factors:
            m = starts.in_box(f)
            both = m & (c0 == "reached") & (c1 == "reached")
            rows.append({
                **setting.base_row(), "check": "step_refinement", "factor": f, "integrator": "euler",
                "dt": p.dt, "dt_divisor": p.divisor, "dt_divisor_ref": coarse.divisor,
                "n_starts": int(m.sum()),
                "share_reached_change": float(np.mean(c1[m] == "reached") - np.mean(c0[m] == "reached")),
                "n_class_changed": int(np.sum(c0[m] != c1[m])),
                "n_fixed_by_finer_step": int(np.sum(m & (c0 != "reached") & (c1 == "reached"))),
                "t_reach_max_abs_change_rel": float(np.max(np.abs(t1[both] - t0[both])))
                if both.any() else float("nan"),
                "t_reach_median_change_rel": _pct(t1[m][c1[m] == "reached"], 50)
                - _pct(t0[m][c0[m] == "reached"], 50),
            })
    return rows


def rk45_row(setting: AuditSetting, ref: AdaptiveReference, coarse: EulerPass) -> dict:
    s = ref.status
    return {
        **setting.base_row(), "check": "rk45_reference", "integrator": "RK45",
        "rtol": setting.options["ivp_rtol"], "n_starts": int(len(ref.picked)),
        "euler_failed_starts": ref.euler_failed,
        "n_reached": int(np.sum(s == "reached")),
        "n_not_reached": int(np.sum(s == "not_reached")),
        "n_budget": int(np.sum(s == "budget")),
        "n_nonfinite": int(np.sum(s == "nonfinite")),
        "n_euler_failures_reached": int(len(ref.reached_where_euler_failed(coarse))),
        "t_reach_median_rel": _pct(ref.t_end[s == "reached"] / setting.demo_duration, 50),
    }


def summary_row(setting: AuditSetting, n_starts: int, coarse: EulerPass, finest: EulerPass,
                refined: EulerPass, ref: AdaptiveReference | None, verdict: StabilityVerdict,
                has_energy: bool) -> dict:
    """Failures at the coarsest step that a finer step (or RK45) removes are discretisation
    artefacts; what is left at the finest step is the learner's own."""
    c0, cf, cr = coarse.classes, finest.classes, refined.classes
    fixed = (c0 != "reached") & (cf == "reached")
    if ref is not None and len(ref.picked):
        fixed[ref.reached_where_euler_failed(coarse)] = True
    bad_f, bad_r = verdict.failing_fine, verdict.failing_refined
    n_bad_r = int(bad_r.sum())
    kf, kr = finest.divisor, refined.divisor
    row = {
        **setting.base_row(), "check": "stability_summary", "n_starts": int(n_starts),
        "dt_divisor_coarse": coarse.divisor, "dt_divisor_fine": kf, "dt_divisor_refine": kr,
        "n_failed_coarse": int(np.sum(c0 != "reached")), "n_failed_fine": int(np.sum(cf != "reached")),
        "n_stalled_fine": int(np.sum(cf == "stalled")), "n_moving_fine": int(np.sum(cf == "moving")),
        "n_diverged_fine": int(bad_f.sum()), "n_diverged_refined": n_bad_r,
        "n_blowup_refined": int(verdict.blowup_refined.sum()),
        "n_nonfinite_refined": int(verdict.nonfinite_refined.sum()),
        "n_fixed_by_refine": int(np.sum(bad_f & (cr == "reached"))),
        "n_discretisation_artefacts": int(fixed.sum()) + int(np.sum(bad_f & ~bad_r)),
        "energy_test": has_energy,
        "claims_globally_stable": setting.claims_stability,
        "claim_violated": verdict.claim_violated,
        "integration_unstable": verdict.integration_unstable,
        "claim_unmet_in_horizon": bool(setting.claims_stability and np.any(cf != "reached")),
    }
    if verdict.claim_violated:
        row["reason"] = (
            "claims globally_stable but grad V . f >= 0 at visited states"
            if verdict.vdot_violated and not n_bad_r
            else f"claims globally_stable but {n_bad_r} starts diverge or go non-finite at dt/{kf:g}"
                 f" and dt/{kr:g}")
    elif verdict.integration_unstable:
        row["reason"] = (
            f"{n_bad_r} starts leave their sublevel set of V under explicit Euler at dt/{kf:g} and "
            f"dt/{kr:g}, although grad V . f < 0 at every sampled and visited state: the field is "
            f"too stiff for these steps (the continuous-time claim is not contradicted)")
    elif np.any(cf != "reached"):
        row["reason"] = (f"{int(np.sum(cf != 'reached'))} starts not at the goal after "
                         f"{setting.horizon:g} demo durations at dt/{kf:g}")
    return row


def vdot_row(setting: AuditSetting, check: PathCheck) -> dict:
    vd, vp, S, P = check.vdot_box, check.vdot_paths, check.box_points, check.path_points
    row = {
        **setting.base_row(), "check": "vdot", "factor": 3.0, "n_sample": int(len(S)),
        "n_vdot_nonneg": int(np.sum(vd >= 0)),
        "share_vdot_nonneg": float(np.mean(vd >= 0)) if len(S) else float("nan"),
        "n_path_states": int(len(P)), "n_vdot_nonneg_paths": int(np.sum(vp >= 0)),
        "path_radius_max": float(np.max(np.linalg.norm(P, axis=1))) if len(P) else float("nan"),
        "claim_violated": bool(setting.claims_stability and check.violated),
    }
    if check.violated:
        row["reason"] = (f"grad V . f >= 0 at {int(np.sum(vd >= 0))} of {len(S)} box points "
                         f"and {int(np.sum(vp >= 0))} of {len(P)} path states")
    return row


def demo_reproduction_row(setting: AuditSetting, method, demos: Demos) -> dict:
    """SEA and DTWD of the demo reproductions, exactly as the score task computes them
    (:func:`dsbench.scoring.evaluate.reproduce`, :func:`~dsbench.scoring.evaluate.shape_errors`)."""
    errors = [shape_errors(reproduce(method, tr).path[:, 0, :], tr) for tr in demos]
    sea = [e["sea"] for e in errors]
    return {**setting.base_row(), "check": "demo_reproduction", "demo_sea_mean": float(np.mean(sea)),
            "demo_sea_std": float(np.std(sea)),
            "demo_dtwd_mean": float(np.mean([e["dtwd"] for e in errors]))}


def velocity_field(method, demos: Demos, n: int, factor: float) -> dict[str, np.ndarray]:
    """The 2-D velocity on an n x n grid over ``demos.box(factor)`` (for Fig. 14-style plots)."""
    lo, hi = demos.box(factor)
    gx, gy = np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n)
    G = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    return {"field_x": gx, "field_y": gy,
            "field_velocity": np.asarray(method.velocity(G), float).reshape(n, n, 2)}


# --- energy checks -----------------------------------------------------------------------------
def _gradient_ratio_reference(energy, demos: Demos) -> float:
    """Median of |grad V| / |x| over the demos' energy points (the scale of the box's ratio)."""
    Xe, _ = demos.energy_data()
    Xe = Xe[np.linalg.norm(Xe, axis=1) > 1e-9 * demos.x_max]
    if not len(Xe):
        return float("nan")
    return float(np.median(np.linalg.norm(np.asarray(energy.grad(Xe)), axis=1)
                           / np.linalg.norm(Xe, axis=1)))


def _unique(P: np.ndarray, radius: float) -> np.ndarray:
    out: list[np.ndarray] = []
    for p in P:
        if all(np.linalg.norm(p - o) > radius for o in out):
            out.append(p)
    return np.array(out).reshape(-1, P.shape[1] if P.ndim == 2 else 0)


def _minima_and_flat_stops(energy, ends: np.ndarray, d: int, x_max: float,
                           rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """An end point is a minimum when V does not decrease at any of 4d probes at 1e-4 x_max
    around it, else a stop on a flat region; each list without repeats within 2 % of x_max."""
    minima, stops = [], []
    probes = np.concatenate([np.eye(d), -np.eye(d), rng.normal(size=(2 * d, d))])
    probes = 1e-4 * x_max * probes / np.linalg.norm(probes, axis=1, keepdims=True)
    for e in ends:
        v0 = float(np.asarray(energy.energy(e[None]))[0])
        vp = np.asarray(energy.energy(e[None] + probes), dtype=float)
        (minima if np.all(vp >= v0) else stops).append(e)
    return (_unique(np.array(minima).reshape(-1, d), 0.02 * x_max),
            _unique(np.array(stops).reshape(-1, d), 0.02 * x_max))


def energy_audit(energy, demos: Demos, rng: np.random.Generator, n_sample: int = 2000,
                 n_starts: int = 24, min_tol_frac: float = 0.05, factor: float = 3.0,
                 claims: frozenset = frozenset()) -> tuple[dict, dict[str, np.ndarray]]:
    """Search an energy for minima or vanishing gradients away from the origin.

    Sample: ``n_sample`` uniform points in the ``factor`` box; ratio ``q = |grad V| / |x|``,
    reported as its minimum and relative to its median on the demos' energy points. Search:
    L-BFGS-B (:func:`dsbench.scoring.energy.local_minimisation_ends`, scaled by x_max and the
    largest sampled V) from ``n_starts`` starts (half the points of smallest q, half random).
    An end point farther than ``min_tol_frac * x_max`` from the origin is a *minimum* when V
    does not decrease at any of 4d probes at 1e-4 x_max around it, else a *stop* (flat region)."""
    d, xm = demos.d, demos.x_max
    lo, hi = demos.box(factor)
    S = rng.uniform(lo, hi, size=(int(n_sample), d))
    S = S[np.linalg.norm(S, axis=1) > min_tol_frac * xm]
    GS = np.asarray(energy.grad(S), dtype=float)
    VS = np.asarray(energy.energy(S), dtype=float)
    if not (np.all(np.isfinite(GS)) and np.all(np.isfinite(VS))):
        raise ValueError("the energy or its gradient is non-finite on the audit sample")
    q = np.linalg.norm(GS, axis=1) / np.linalg.norm(S, axis=1)
    q_ref = _gradient_ratio_reference(energy, demos)
    i_min = int(np.argmin(q))
    n_low = n_starts // 2
    starts = np.concatenate([S[np.argsort(q)[:n_low]],
                             S[rng.choice(len(S), size=min(n_starts - n_low, len(S)), replace=False)]])
    ends = local_minimisation_ends(energy, starts, xm, float(np.max(np.abs(VS))) + 1e-300,
                                   stop_radius=min_tol_frac)
    far = np.linalg.norm(ends, axis=1) > min_tol_frac * xm
    minima_u, stops_u = _minima_and_flat_stops(energy, ends[far], d, xm, rng)
    qe = (np.linalg.norm(np.asarray(energy.grad(ends[far])), axis=1) / np.linalg.norm(ends[far], axis=1)
          if far.any() else np.zeros(0))
    q_all_min = float(min(q.min(), qe.min() if len(qe) else np.inf))
    claims_min = "no_spurious_minimum" in claims
    row = {
        "check": "energy_minima",
        "n_sample": int(len(S)),
        "n_starts": int(len(starts)),
        "n_minima": int(len(minima_u)),
        "n_flat_stops": int(len(stops_u)),
        "grad_ratio_min": q_all_min,
        "grad_ratio_min_rel": q_all_min / q_ref if q_ref > 0 else float("nan"),
        "grad_ratio_demo_median": q_ref,
        "grad_ratio_min_at": np.array2string(S[i_min], precision=4),
        "min_tol": min_tol_frac * xm,
        "claims_no_spurious_minimum": claims_min,
        "claim_violated": bool(claims_min and len(minima_u) > 0),
    }
    return row, {"energy_minima": minima_u, "energy_flat_stops": stops_u, "energy_sample": S,
                 "energy_grad_ratio": q}


# --- the audit ---------------------------------------------------------------------------------
@dataclass
class AuditResult:
    """What :func:`audit` found. Unpacks as ``rows, arrays = audit(...)``.

    ``rows``: flat dicts of scalars and strings (module doc); ``arrays``: for plots (starts,
    classes and end states per pass, stalled/diverged/failed starts, RK45 ends, minima, the 2-D
    field); ``step_seconds``: seconds per step (``starts``, ``euler_dt1``, ``rk45``,
    ``euler_dt10``, ``path_check``, ``demo_reproduction``, ``field``, ``energy_minima``, ...);
    the steps' own results for a learner: ``passes`` (one per step divisor), ``refined``,
    ``reference``, ``path_check``, ``verdict``; ``seconds``: the whole audit (``audit_time``)."""

    rows: list[dict] = field(default_factory=list)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    step_seconds: dict[str, float] = field(default_factory=dict)
    passes: list[EulerPass] = field(default_factory=list)
    refined: EulerPass | None = None
    reference: AdaptiveReference | None = None
    path_check: PathCheck | None = None
    verdict: StabilityVerdict | None = None
    seconds: float = float("nan")

    def __iter__(self):
        return iter((self.rows, self.arrays))


@contextlib.contextmanager
def _timed(step_seconds: dict[str, float], step: str):
    t0 = time.perf_counter()
    try:
        yield
    finally:
        step_seconds[step] = step_seconds.get(step, 0.0) + time.perf_counter() - t0


def _audit_learner(method, demos: Demos, setting: AuditSetting, rng: np.random.Generator,
                   out: AuditResult) -> None:
    """The learner's steps, in the order that fixes their draws of ``rng``."""
    energy = energy_of(method)
    has_energy = energy is not None
    secs, arrays, rows = out.step_seconds, out.arrays, out.rows
    with _timed(secs, "starts"):
        starts = start_set(method, demos, setting, rng, has_energy)
    arrays.update(starts=starts.points, start_kind=starts.kind, start_factor=starts.factor)
    for k in setting.divisors:
        with _timed(secs, f"euler_dt{k:g}"):
            p = euler_pass(method, starts, setting, k, energy)
            vdot_end = (_vdot(energy, method, p.final) if has_energy
                        else np.full(len(p.final), np.nan))
        out.passes.append(p)
        arrays.update({f"final_{p.tag}": p.final, f"class_{p.tag}": p.classes.astype(str),
                       f"time_rel_{p.tag}": p.time_rel})
        rows += rollout_rows(setting, starts, p, vdot_end, has_energy)
    coarse = out.passes[0]
    finest = max(reversed(out.passes), key=lambda p: p.divisor)
    rows += step_refinement_rows(setting, starts, coarse, out.passes[1:])
    if int(setting.options["n_ivp"]) > 0:
        with _timed(secs, "rk45"):
            out.reference = adaptive_reference(method, starts, coarse, setting, rng)
        arrays.update(ivp_starts=starts.points[out.reference.picked], ivp_final=out.reference.final,
                      ivp_status=out.reference.status)
        rows.append(rk45_row(setting, out.reference, coarse))
    refine_step = f"euler_dt{float(setting.options['refine_divisor']):g}"
    with _timed(secs, refine_step):
        out.refined = refined_pass(method, starts, finest, setting, energy)
    if out.refined is finest:  # nothing was integrated again
        secs.pop(refine_step)
    if has_energy:
        passes_run = out.passes + ([out.refined] if out.refined is not finest else [])
        with _timed(secs, "path_check"):
            out.path_check = path_check(method, energy, demos, passes_run, coarse, setting, rng)
        arrays["vdot_nonneg_points"] = out.path_check.nonneg_points
    out.verdict = stability_verdict(setting, finest, out.refined, out.path_check)
    rows.append(summary_row(setting, len(starts.points), coarse, finest, out.refined, out.reference,
                            out.verdict, has_energy))
    for r in rows:  # every rollout row carries the audit's verdict (the summary's)
        if r["check"] == "rollout":
            r["claim_violated"] = out.verdict.claim_violated
            r["integration_unstable"] = out.verdict.integration_unstable
    arrays["stalled_starts"] = starts.points[coarse.classes == "stalled"]
    arrays["diverged_starts"] = starts.points[coarse.diverged_or_nonfinite]
    arrays["failed_starts"] = starts.points[~coarse.reached]
    if out.path_check is not None:
        rows.append(vdot_row(setting, out.path_check))
    if setting.options["demo_reproduction"]:
        with _timed(secs, "demo_reproduction"):
            rows.append(demo_reproduction_row(setting, method, demos))
    if demos.d == 2 and int(setting.options["field_n"]) > 0:
        with _timed(secs, "field"):
            arrays.update(velocity_field(method, demos, int(setting.options["field_n"]),
                                         setting.options["field_factor"]))


def audit_option_names() -> tuple[str, ...]:
    """Every option :func:`audit` accepts (a study's ``task_params`` keys)."""
    import inspect

    named = [n for n, p in inspect.signature(audit).parameters.items()
             if n not in ("method", "demos", "seed") and p.kind is not p.VAR_KEYWORD]
    return tuple(named) + tuple(DEFAULTS)


def audit(method, demos, seed: int = 0, factors=(1.0, 2.0, 3.0), n_grid: int = 7, n_random: int = 30,
          horizon: float = 20.0, **options) -> AuditResult:
    """Off-demo and stability audit of a FITTED method (learner or energy) on `demos`.

    Returns an :class:`AuditResult`, which unpacks as ``rows, arrays``: rows (flat dicts of
    scalars/strings, one per (factor, integrator step) for a learner, plus rows for the energy
    check; each row has a "status" key ("ok" unless the audit itself failed), a "reason" key, a
    "check" key naming what the row measures, and "audit_time", the seconds of the whole audit)
    and arrays (for plots: starts, final states, statuses as strings, stalled/diverged start
    points, found minima).

    Options (defaults in :data:`DEFAULTS`): ``dt_divisors`` (Euler at mean dt / k for each k),
    ``tol_frac``, ``stall_frac``, ``diverge_factor``, ``blowup_factor``, ``refine_divisor``,
    ``n_path_states``, ``chunk``, ``freeze_stalled``,
    ``stall_window``, ``n_ivp`` (RK45 reference starts), ``ivp_rtol``, ``ivp_max_evals``,
    ``n_energy_sample``, ``n_energy_starts``, ``min_tol_frac``, ``field_n`` and
    ``field_factor`` (2-D velocity field for Fig. 14-style plots), ``demo_reproduction``
    (SEA/DTWD of the demos in the same job, for trade-off figures).
    """
    t_start = time.perf_counter()
    out = AuditResult()
    setting = audit_setting(method, demos, seed, factors, n_grid, n_random, horizon, options)
    rng = np.random.default_rng(seed)
    if getattr(method, "kind", "") == "learner":
        _audit_learner(method, demos, setting, rng, out)
    energy = energy_of(method)
    if energy is not None:
        with _timed(out.step_seconds, "energy_minima"):
            opt = setting.options
            row, arr = energy_audit(energy, demos, rng, opt["n_energy_sample"], opt["n_energy_starts"],
                                    opt["min_tol_frac"], 3.0,
                                    frozenset(getattr(energy, "guarantees", frozenset())))
        row = {**setting.base_row(), **row, "energy": type(energy).__name__}
        if row["n_minima"]:
            row["reason"] = f"{row['n_minima']} minimum/minima away from the origin"
        out.rows.append(row)
        out.arrays.update(arr)
    if not out.rows:
        out.rows.append({**setting.base_row(), "check": "none", "status": "error",
                         "reason": f"{type(method).__name__} is neither a learner nor has an energy"})
    out.seconds = time.perf_counter() - t_start
    for r in out.rows:
        r["audit_time"] = out.seconds
    return out
