"""The conformance suite, run over every registered plugin (scikit-learn's
``parametrize_with_checks`` pattern). A new plugin is tested without writing a test::

    from dsbench.testing import parametrize_with_checks

    @parametrize_with_checks(["my-method"])
    def test_conformance(method_cls, check):
        check(method_cls)

API checks apply to every plugin: hyperparameters stored as given and declared in
``_parameter_constraints`` (``fit`` refuses a value they exclude), batched shapes, pickling, seeds.
Behaviour checks follow what the fitted instance claims in ``guarantees`` (see
:data:`dsbench.api.base.GUARANTEES`; the claim may depend on hyperparameters); a learner's
``energy_`` is checked against its own claim too. Fits use small cases with a known true DS
(``conformance_cases``, default ``TinySpiral2D`` and ``TinyLinear3D``) and the plugin's
``conformance_params`` (small settings that keep the suite fast; nested ``energy__<name>`` keys
set a component's).
A check that does not apply to a plugin (a guarantee it does not claim, a learner without an
energy) is reported as skipped with the reason, never as passed.

Every check runs under a time limit, :data:`DEFAULT_TIMEOUT` seconds unless the plugin class
sets ``conformance_timeout`` (seconds; ``None`` for no limit); a check that runs past it fails
with a message naming the limit. The limit is a ``SIGALRM`` timer, so it applies in the main
thread of a POSIX process (where pytest runs tests) and nowhere else; it interrupts Python code
and ``time.sleep``, but one long call into C (a single large LAPACK or torch operation) finishes
before the failure is raised.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import json
import math
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from dsbench.api.base import GUARANTEES, Method, NotFittedError
from dsbench.api.params import InvalidParameterError
from dsbench.api.registry import method_info, methods
from dsbench.data.catalogue import load_case
from dsbench.scoring.energy import energy_of, local_minimisation_ends
from dsbench.scoring.rollout import rollout

__all__ = ["all_checks", "check_method", "parametrize_with_checks", "fitted", "rollout_counts",
           "ring_starts", "builtin_plugins", "SkipCheck", "DEFAULT_TIMEOUT", "STABILITY_RADII"]

DEFAULT_CASES = ("TinySpiral2D", "TinyLinear3D")
PROTOCOL = "all-demos"
#: Seconds each check may take unless the plugin class sets ``conformance_timeout``.
DEFAULT_TIMEOUT = 60.0
#: Radii (in units of the demos' largest distance to the goal, x_max) of the spheres the
#: ``globally_stable`` rollouts start from.
STABILITY_RADII = (1.0, 3.0, 10.0)


class SkipCheck(Exception):
    """A check that does not apply to the plugin; the message says why."""


class _CheckTimeout(BaseException):
    """Raised by the time limit's alarm. A BaseException, so a plugin's ``except Exception``
    cannot swallow it; the check wrapper turns it into an AssertionError."""


@contextlib.contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`_CheckTimeout` in the block once ``seconds`` have passed (module doc: main
    thread only, one C call finishes first). An outer ``ITIMER_REAL`` timer (pytest-timeout's
    signal method, the runner's job limit) is suspended meanwhile and re-armed with the time it
    had left."""
    if not seconds or threading.current_thread() is not threading.main_thread() \
            or not hasattr(signal, "SIGALRM"):
        yield
        return
    armed = [True]

    def on_alarm(signum, frame):
        if armed[0]:
            raise _CheckTimeout

    old_handler = signal.signal(signal.SIGALRM, on_alarm)
    old_delay, old_interval = signal.setitimer(signal.ITIMER_REAL, seconds)
    t0 = time.monotonic()
    try:
        yield
    finally:
        armed[0] = False
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old_handler if old_handler is not None else signal.SIG_DFL)
        if old_delay > 0:
            left = old_delay - (time.monotonic() - t0)
            signal.setitimer(signal.ITIMER_REAL, max(left, 1e-6), old_interval)


def _timeout_of(cls) -> float | None:
    t = getattr(cls, "conformance_timeout", DEFAULT_TIMEOUT)
    if t is None:
        return None
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and t > 0):
        raise ValueError(f"{cls.__name__}.conformance_timeout must be a number of seconds > 0 "
                         f"or None, got {t!r}")
    return float(t)


def _resolve(m) -> type[Method]:
    if isinstance(m, str):
        return method_info(m).cls
    return m if isinstance(m, type) else type(m)


def _cases(cls) -> tuple[str, ...]:
    return tuple(getattr(cls, "conformance_cases", None) or DEFAULT_CASES)


def _new(cls, **extra) -> Method:
    params = dict(cls.conformance_params)
    params.update(extra)
    return cls().set_params(**params)


@functools.lru_cache(maxsize=64)
def _fitted_cached(cls, case: str, extra: str) -> Method:
    return _new(cls, **json.loads(extra)).fit(load_case(case, PROTOCOL))


_FITS_PAST_LIMIT: set[tuple] = set()


def fitted(cls, case: str, **extra) -> Method:
    """A fitted instance (cached per class, case and settings); checks must not modify it.

    A fit that ran past the time limit is remembered, so the later checks that need it fail at
    once instead of waiting for the limit again."""
    if "random_state" in inspect.signature(cls.__init__).parameters and "random_state" not in extra:
        extra["random_state"] = 0
    key = (cls, case, json.dumps(extra, sort_keys=True))
    if key in _FITS_PAST_LIMIT:
        raise AssertionError(f"fit on {case} ran past the time limit in an earlier check")
    try:
        return _fitted_cached(*key)
    except _CheckTimeout:
        _FITS_PAST_LIMIT.add(key)
        raise


def _probe(demos, n: int = 64, factor: float = 3.0, seed: int = 0) -> np.ndarray:
    lo, hi = demos.box(factor)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, demos.d))


def _outputs(m: Method, X: np.ndarray) -> list[np.ndarray]:
    if m.kind == "energy":
        return [np.asarray(m.energy(X)), np.asarray(m.grad(X))]
    return [np.asarray(m.velocity(X))]


# --- API checks --------------------------------------------------------------------------------
def check_init_stores_params(cls) -> None:
    """__init__ only stores hyperparameters: defaults exist, get_params round-trips, clone works."""
    from sklearn.base import clone

    m = cls()
    params = m.get_params(deep=False)
    sig = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    assert set(params) == set(sig), f"get_params {sorted(params)} != __init__ args {sorted(sig)}"
    fitted_attrs = [a for a in vars(m) if a.endswith("_") and not a.startswith("_")]
    assert not fitted_attrs, f"__init__ sets fitted attributes {fitted_attrs}"
    small = _new(cls)
    c = clone(small)
    assert c.get_params(deep=False).keys() == params.keys()
    deep_small, deep_c = small.get_params(deep=True), c.get_params(deep=True)
    assert deep_c.keys() == deep_small.keys(), "clone lost nested hyperparameters"
    for k, v in deep_small.items():
        if not hasattr(v, "get_params"):
            assert repr(deep_c[k]) == repr(v), f"clone changed {k}: {deep_c[k]!r} != {v!r}"


def check_parameter_constraints(cls) -> None:
    """Every ``__init__`` parameter has a declared constraint; the default instance and the
    conformance instance validate, and claim only known guarantees."""
    sig = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    missing = [p for p in sig if p not in cls._parameter_constraints]
    assert not missing, f"no entry in _parameter_constraints for {missing}"
    extra = sorted(set(cls._parameter_constraints) - set(sig))
    assert not extra, f"_parameter_constraints names no __init__ parameter: {extra}"
    for label, m in (("default", cls()), ("conformance", _new(cls))):
        try:
            m._validate_hyperparameters()
        except InvalidParameterError as e:
            raise AssertionError(f"the {label} instance fails its own constraints: {e}") from e
        unknown = set(m.guarantees) - set(GUARANTEES)
        assert not unknown, f"the {label} instance claims unknown guarantees {sorted(unknown)}"


class _NotAParameter:
    """A value of a type no hyperparameter accepts."""

    def __repr__(self) -> str:
        return "<not a parameter>"


def check_fit_rejects_invalid_params(cls) -> None:
    """``fit`` validates first: each parameter set to a value of a foreign type makes ``fit``
    raise ``InvalidParameterError`` (a ``ValueError``) naming that parameter, in one line."""
    demos = load_case(_cases(cls)[0], PROTOCOL)
    for name, constraints in cls._parameter_constraints.items():
        if constraints == "no_validation":
            continue
        m = _new(cls)
        setattr(m, name, _NotAParameter())
        try:
            m.fit(demos)
        except InvalidParameterError as e:
            msg = str(e)
            assert f"'{name}'" in msg, f"the error for a bad {name} does not name it: {msg}"
            assert "\n" not in msg, f"the error for a bad {name} spans several lines: {msg!r}"
            continue
        raise AssertionError(f"fit accepted {name}=<not a parameter>")


def check_unfitted_raises(cls) -> None:
    """Using the method before fit raises a clear error, not a silent value."""
    m = _new(cls)
    X = np.ones((2, 2))
    fn = m.energy if m.kind == "energy" else m.velocity
    try:
        fn(X)
    except (NotFittedError, AttributeError, ValueError, RuntimeError):
        return
    raise AssertionError("calling the method before fit() did not raise")


THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def thread_settings() -> dict[str, object]:
    """The process's thread limits: each loaded BLAS/OpenMP pool's thread count (threadpoolctl),
    torch's intra-op thread count when torch is loaded, and the thread environment variables."""
    import os
    import sys

    from threadpoolctl import threadpool_info

    out: dict[str, object] = {f"{i['internal_api']} {i['filepath']}": i["num_threads"]
                              for i in threadpool_info()}
    torch = sys.modules.get("torch")
    if torch is not None:
        out["torch.get_num_threads()"] = torch.get_num_threads()
    out.update({f"${v}": os.environ.get(v) for v in THREAD_ENV})
    return out


def check_fit_returns_self(cls, case: str) -> None:
    """fit(demos) returns self, stores attributes ending in '_', and leaves the caller's thread
    limits as it found them (a fit that limits threads restores them when it returns)."""
    m = _new(cls)
    if "random_state" in m.get_params():
        m.set_params(random_state=0)
    demos = load_case(case, PROTOCOL)
    before = thread_settings()
    out = m.fit(demos)
    after = thread_settings()
    changed = {k: (before[k], after[k]) for k in before.keys() & after.keys() if before[k] != after[k]}
    assert not changed, f"fit changed the caller's thread limits (before, after): {changed}"
    assert out is m, "fit(demos) must return self"
    assert any(a.endswith("_") and not a.startswith("_") for a in vars(m)), (
        "fit stored no fitted attribute ending in '_'"
    )


def check_batched_shapes(cls, case: str) -> None:
    """Outputs are batched over rows; a single point (d,) gives the same as a batch row."""
    demos = load_case(case, PROTOCOL)
    m = fitted(cls, case)
    X = _probe(demos, 17)
    d = demos.d
    if m.kind == "energy":
        V, G = np.asarray(m.energy(X)), np.asarray(m.grad(X))
        assert V.shape == (17,), f"energy(X) shape {V.shape}, expected (17,)"
        assert G.shape == (17, d), f"grad(X) shape {G.shape}, expected (17, {d})"
        v1 = np.asarray(m.energy(X[3]))
        assert v1.shape == (1,), f"energy(x) of one point (d,) has shape {v1.shape}, expected (1,)"
        np.testing.assert_allclose(v1[0], V[3], rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(np.asarray(m.grad(X[3]))[0], G[3], rtol=1e-7, atol=1e-12)
    else:
        F = np.asarray(m.velocity(X))
        assert F.shape == (17, d), f"velocity(X) shape {F.shape}, expected (17, {d})"
        f1 = np.asarray(m.velocity(X[3]))
        assert f1.shape == (1, d), f"velocity(x) of one point (d,) has shape {f1.shape}"
        np.testing.assert_allclose(f1[0], F[3], rtol=1e-6, atol=1e-9)


def check_finite_outputs(cls, case: str) -> None:
    """Finite outputs on random points over a box three times the demos' extent."""
    demos = load_case(case, PROTOCOL)
    m = fitted(cls, case)
    for out in _outputs(m, _probe(demos, 200)):
        assert np.all(np.isfinite(out)), "non-finite output on the 3x box"


def check_control_step_matches_velocity(cls, case: str) -> None:
    """A learner's one-point ``control_step(x)`` (d,) equals ``velocity(x[None])[0]`` to 1e-9
    relative (of the largest |velocity| over the probe points), also after a pickle round trip
    (the one-point step is rebuilt from the fitted attributes)."""
    import pickle

    _learners_only(cls)
    demos = load_case(case, PROTOCOL)
    m = fitted(cls, case)
    X = np.concatenate([_probe(demos, 16, factor=1.2), _probe(demos, 8, factor=3.0, seed=1)])
    ref = np.asarray(m.velocity(X))
    scale = max(float(np.max(np.abs(ref))), 1e-300)

    def agree(model, what: str) -> None:
        S = np.stack([np.asarray(model.control_step(x)) for x in X])
        assert S.shape == X.shape, f"control_step(x) of a (d,) point has shape {S.shape[1:]}"
        err = float(np.max(np.abs(S - ref))) / scale
        assert err <= 1e-9, f"control_step differs from velocity by {err:.2e} (relative) {what}"

    agree(m, "")
    m2 = pickle.loads(pickle.dumps(m))
    assert "_step" not in m2.__dict__, "the pickled state keeps the one-point step"
    agree(m2, "after a pickle round trip")
    agree(pickle.loads(pickle.dumps(m2)), "after a second pickle round trip")


def check_one_point_energy_matches_batched(cls, case: str) -> None:
    """An energy's one-point path (``one_point_energy_and_grad``, where it has one) gives V and
    grad V equal to ``energy`` and ``grad`` on (1, d) batches to 1e-9 relative (of the largest
    |V| and |grad V| over the probe points), also after a pickle round trip."""
    import pickle

    demos = load_case(case, PROTOCOL)
    m = fitted(cls, case)
    energy = energy_of(m)
    if energy is None:
        raise SkipCheck("a learner without an energy_ (no energy to check)")
    build = getattr(energy, "one_point_energy_and_grad", None)
    if build is None or build() is None:
        raise SkipCheck("no one-point energy path: the searches use the batched calls")
    X = np.concatenate([_probe(demos, 16, factor=1.2), _probe(demos, 8, factor=3.0, seed=1)])
    V, G = np.asarray(energy.energy(X), dtype=float), np.asarray(energy.grad(X), dtype=float)
    v_scale, g_scale = max(float(np.max(np.abs(V))), 1e-300), max(float(np.max(np.abs(G))), 1e-300)
    for e, what in ((energy, ""), (pickle.loads(pickle.dumps(energy)), " after a pickle round trip")):
        point = e.one_point_energy_and_grad()
        got = [point(x) for x in X]
        v_err = max(abs(float(v) - V[i]) for i, (v, _) in enumerate(got)) / v_scale
        g_err = max(float(np.max(np.abs(np.asarray(g) - G[i]))) for i, (_, g) in enumerate(got)) / g_scale
        assert v_err <= 1e-9, f"the one-point V differs from energy by {v_err:.2e} (relative){what}"
        assert g_err <= 1e-9, f"the one-point grad V differs from grad by {g_err:.2e} (relative){what}"


def check_pickle_roundtrip(cls, case: str) -> None:
    """A fitted model survives pickling with the same outputs (the cache stores fitted models so
    an audit reuses the scored fit, and joblib workers ship them)."""
    import pickle

    demos = load_case(case, PROTOCOL)
    m = fitted(cls, case)
    X = _probe(demos, 20)
    try:
        m2 = pickle.loads(pickle.dumps(m))
    except Exception as e:
        raise AssertionError(f"a fitted model does not pickle: {type(e).__name__}: {e}") from e
    for u, v in zip(_outputs(m, X), _outputs(m2, X)):
        np.testing.assert_allclose(u, v, rtol=1e-12, atol=0,
                                   err_msg="outputs changed after a pickle round trip")


def check_same_seed_same_result(cls, case: str) -> None:
    """Two fits with the same random_state give the same outputs."""
    if not cls.deterministic:
        raise SkipCheck("the plugin declares deterministic = False")
    demos = load_case(case, PROTOCOL)
    X = _probe(demos, 20)
    a = _new(cls)
    b = _new(cls)
    if "random_state" in a.get_params():
        a.set_params(random_state=3)
        b.set_params(random_state=3)
    oa, ob = _outputs(a.fit(demos), X), _outputs(b.fit(demos), X)
    for u, v in zip(oa, ob):
        np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-12, err_msg="same seed, other result")


def check_gradient_matches_energy(cls, case: str) -> None:
    """grad(X) agrees with central finite differences of energy(X)."""
    demos = load_case(case, PROTOCOL)
    m = fitted(cls, case)
    X = _probe(demos, 20, factor=1.5, seed=1)
    X = X[np.linalg.norm(X, axis=1) > 0.05 * demos.x_max]
    G = np.asarray(m.grad(X))
    h = 1e-5 * demos.x_max
    num = np.empty_like(G)
    for j in range(demos.d):
        e = np.zeros(demos.d)
        e[j] = h
        num[:, j] = (np.asarray(m.energy(X + e)) - np.asarray(m.energy(X - e))) / (2 * h)
    scale = np.max(np.abs(num)) + 1e-300
    err = np.max(np.abs(G - num)) / scale
    assert err < 1e-4, f"grad differs from finite differences of energy by {err:.2e} (relative)"


# --- behaviour checks (by declared guarantees) --------------------------------------------------
def _energy_under_test(cls, case: str):
    m = fitted(cls, case)
    e = energy_of(m)
    if e is None:
        return None, set()
    return e, set(getattr(e, "guarantees", ()))


def _radial_points(demos, n_dirs: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    U = rng.normal(size=(n_dirs, demos.d))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    r = demos.x_max * np.geomspace(1e-3, 3.0, 40)
    return U, r


def _check_no_local_minimum(e, demos, n_starts: int = 12) -> None:
    """Local minimisation (L-BFGS-B with the plugin's gradient, restarted from its end point:
    :func:`dsbench.scoring.energy.local_minimisation_ends`) from random starts in a 3x box
    must end at the origin: any other end point is a spurious minimum."""
    scale = demos.x_max
    X0 = _probe(demos, n_starts, seed=5)
    v0 = float(np.max(np.asarray(e.energy(X0)))) + 1e-300
    for x0, end in zip(X0, local_minimisation_ends(e, X0, scale, v0, stop_radius=0.05)):
        assert np.linalg.norm(end) <= 0.05 * scale, (
            f"local minimisation from {np.round(x0, 3)} stopped at {np.round(end, 4)} "
            f"(|x| = {np.linalg.norm(end):.3g}): a minimum away from the origin"
        )


def check_energy_guarantees(cls, case: str) -> None:
    """V(0) = 0, grad V(0) = 0; V > 0, grad V != 0 away from 0; V increasing along rays."""
    demos = load_case(case, PROTOCOL)
    e, g = _energy_under_test(cls, case)
    if e is None:
        raise SkipCheck("a learner without an energy_ (no energy to check)")
    if not g & ENERGY_GUARANTEES:
        raise SkipCheck(f"{type(e).__name__} declares no energy guarantee")
    U, r = _radial_points(demos)
    X = (r[None, :, None] * U[:, None, :]).reshape(-1, demos.d)
    V = np.asarray(e.energy(X)).reshape(len(U), len(r))
    G = np.asarray(e.grad(X))
    vscale = float(np.max(np.abs(V))) + 1e-300
    if "zero_at_goal" in g:
        z = np.zeros((1, demos.d))
        v0, g0 = float(np.asarray(e.energy(z))[0]), np.asarray(e.grad(z))[0]
        assert abs(v0) <= 1e-9 * vscale, f"V(0) = {v0:.3e}, expected 0"
        gs = float(np.max(np.linalg.norm(G, axis=1))) + 1e-300
        assert np.linalg.norm(g0) <= 1e-9 * gs, f"|grad V(0)| = {np.linalg.norm(g0):.3e}"
    if "positive_definite" in g:
        assert np.all(V > 0), f"V <= 0 at {int(np.sum(V <= 0))} of {V.size} points away from 0"
    if "no_spurious_minimum" in g:
        ng = np.linalg.norm(G, axis=1)
        assert np.all(ng > 0), f"grad V = 0 at {int(np.sum(ng == 0))} points away from 0"
        _check_no_local_minimum(e, demos)
        radial = np.sum(G * X, axis=1)
        if "radially_increasing" in g:
            assert np.all(radial > 0), (
                f"grad V . x <= 0 at {int(np.sum(radial <= 0))} of {len(X)} points"
            )
    if "radially_increasing" in g:
        dV = np.diff(V, axis=1)
        assert np.all(dV > 0), f"V not increasing along {int(np.sum(np.any(dV <= 0, 1)))} rays"


def _learners_only(cls) -> None:
    if cls.kind != "learner":
        raise SkipCheck("an energy function has no velocity field (a learner's check)")


def check_equilibrium_at_goal(cls, case: str) -> None:
    """f(0) = 0 for a learner that claims ``equilibrium_at_goal``."""
    _learners_only(cls)
    m = fitted(cls, case)
    if "equilibrium_at_goal" not in m.guarantees:
        raise SkipCheck("equilibrium_at_goal is not claimed")
    demos = load_case(case, PROTOCOL)
    f0 = np.asarray(m.velocity(np.zeros((1, demos.d))))[0]
    assert np.linalg.norm(f0) <= 1e-8 * demos.v_max, f"|f(0)| = {np.linalg.norm(f0):.3e}"


def check_energy_decreases(cls, case: str) -> None:
    """A stable learner with an energy: grad V(x) . f(x) < 0 at random points x != 0."""
    _learners_only(cls)
    m = fitted(cls, case)
    if "globally_stable" not in m.guarantees:
        raise SkipCheck("globally_stable is not claimed")
    demos = load_case(case, PROTOCOL)
    e = getattr(m, "energy_", None)
    if e is None or m.kind != "learner":
        raise SkipCheck("a stable learner without an energy_ (no dV/dt to check)")
    X = _probe(demos, 300, seed=2)
    X = X[np.linalg.norm(X, axis=1) > 1e-3 * demos.x_max]
    vdot = np.sum(np.asarray(e.grad(X)) * np.asarray(m.velocity(X)), axis=1)
    assert np.all(vdot < 0), f"dV/dt >= 0 at {int(np.sum(vdot >= 0))} of {len(X)} points"


def rollout_counts(learner, demos, factor: float = 3.0, n: int = 30, seed: int = 0,
                   tol_frac: float = 0.02, horizon_factor: float = 30) -> dict[str, int]:
    """Roll out from ``n`` seeded random starts in a box ``factor`` times the demos' extent, at
    the demos' smallest dt for ``horizon_factor`` demo lengths, stopping within
    ``tol_frac * x_max`` of the goal; return the status counts (reached, running, ...)."""
    lo, hi = demos.box(factor)
    X0 = np.random.default_rng(seed).uniform(lo, hi, size=(n, demos.d))
    dt = min(tr.dt for tr in demos)
    res = rollout(learner, X0, dt, int(horizon_factor * max(tr.T for tr in demos)),
                  tol=tol_frac * demos.x_max)
    return res.counts()


def ring_starts(demos, radii: Iterable[float] = STABILITY_RADII, per_ring: int = 8,
                seed: int = 0) -> np.ndarray:
    """Starts on the spheres |x| = r x_max about the goal, ``per_ring`` on each radius r: evenly
    spaced angles in 2-D (turned by a seeded offset per ring), seeded random directions in
    higher dimensions. Shape (len(radii) * per_ring, d)."""
    rng = np.random.default_rng(seed)
    out = []
    for r in radii:
        if demos.d == 2:
            a = 2 * np.pi * (np.arange(per_ring) + rng.uniform()) / per_ring
            U = np.stack([np.cos(a), np.sin(a)], axis=1)
        else:
            U = rng.normal(size=(per_ring, demos.d))
            U /= np.linalg.norm(U, axis=1, keepdims=True)
        out.append(r * demos.x_max * U)
    return np.concatenate(out)


def check_rollouts_reach_goal(cls, case: str) -> None:
    """A globally stable learner: rollouts from starts on rings at 1, 3 and 10 times the demos'
    extent (|x| = r x_max, :data:`STABILITY_RADII`, 8 starts each) reach the goal, within
    0.02 x_max, in 30 demo lengths at the demos' smallest dt (one batched rollout). A start that
    does not is integrated again at dt/10 over the same time, as the audit does: a field so fast
    far out that an explicit Euler step overshoots is the step's failure, not the claim's; only a
    start that fails at dt/10 too fails the check."""
    _learners_only(cls)
    m = fitted(cls, case)
    if "globally_stable" not in m.guarantees:
        raise SkipCheck("globally_stable is not claimed")
    demos = load_case(case, PROTOCOL)
    X0 = ring_starts(demos, seed=4)
    dt = min(tr.dt for tr in demos)
    n_steps = 30 * max(tr.T for tr in demos)
    status = rollout(m, X0, dt, n_steps, tol=0.02 * demos.x_max).status.copy()
    again = status != "reached"
    if again.any():
        status[again] = rollout(m, X0[again], dt / 10, 10 * n_steps, tol=0.02 * demos.x_max).status
    r = np.linalg.norm(X0, axis=1) / demos.x_max
    failed = {f"{s} from {ri:.0f} x_max": int(np.sum((status == s) & np.isclose(r, ri)))
              for s in ("running", "diverged", "nonfinite") for ri in STABILITY_RADII}
    failed = {k: v for k, v in failed.items() if v}
    assert not failed, (f"of {len(X0)} starts on rings at {STABILITY_RADII} x_max, not reached at dt "
                        f"nor at dt/10: {failed}")


ENERGY_GUARANTEES = frozenset({"zero_at_goal", "positive_definite", "no_spurious_minimum",
                               "radially_increasing"})

API_CHECKS: list[Callable] = [check_init_stores_params, check_parameter_constraints,
                              check_fit_rejects_invalid_params, check_unfitted_raises]
CASE_CHECKS: list[Callable] = [
    check_fit_returns_self,
    check_batched_shapes,
    check_control_step_matches_velocity,
    check_one_point_energy_matches_batched,
    check_finite_outputs,
    check_pickle_roundtrip,
    check_same_seed_same_result,
    check_energy_guarantees,
    check_equilibrium_at_goal,
    check_energy_decreases,
    check_rollouts_reach_goal,
]
ENERGY_CHECKS: list[Callable] = [check_gradient_matches_energy]


class Check:
    """One check bound to its case: ``check(cls)`` runs it under the time limit and calls
    ``pytest.skip`` when it does not apply; :meth:`run` returns the skip reason instead."""

    def __init__(self, func: Callable, case: str | None = None):
        self.func = func
        self.case = case
        self.__name__ = func.__name__ if case is None else f"{func.__name__}[{case}]"

    def __repr__(self) -> str:
        return f"<check {self.__name__}>"

    def run(self, cls) -> str | None:
        """Run on ``cls``; None when it passed, the reason when it does not apply; raise
        AssertionError when it failed or ran past the time limit."""
        seconds = _timeout_of(cls)
        kwargs = {} if self.case is None else {"case": self.case}
        try:
            with time_limit(seconds):
                self.func(cls, **kwargs)
        except SkipCheck as e:
            return str(e) or "does not apply"
        except _CheckTimeout:
            raise AssertionError(
                f"{self.__name__} did not finish within {seconds:g} s (the time limit; a slow "
                f"method raises it with the class attribute conformance_timeout)"
            ) from None
        return None

    def __call__(self, cls) -> None:
        reason = self.run(cls)
        if reason is not None:
            import pytest

            pytest.skip(reason)


def all_checks(cls) -> list[tuple[str, Check]]:
    """(id, check) pairs for one plugin class; each check takes the class."""
    cls = _resolve(cls)
    out = [(c.__name__, Check(c)) for c in API_CHECKS]
    for case in _cases(cls):
        cc = CASE_CHECKS + (ENERGY_CHECKS if cls.kind == "energy" else [])
        for c in cc:
            chk = Check(c, case)
            out.append((chk.__name__, chk))
    return out


def check_method(m) -> dict[str, str]:
    """Run every check on one plugin (name, class or instance); raise on the first failure.

    Returns ``{check id: reason}`` for the checks that did not apply (skipped)."""
    cls = _resolve(m)
    skipped = {}
    for name, check in all_checks(cls):
        try:
            reason = check.run(cls)
        except AssertionError as e:
            raise AssertionError(f"{cls.name or cls.__name__}: {name}: {e}") from e
        if reason is not None:
            skipped[name] = reason
    return skipped


def builtin_plugins() -> list[str]:
    """Names of the available plugins this project ships (classes defined under
    ``dsbench.plugins``), whatever else is installed or named in ``DSBENCH_PLUGINS``."""
    return [m.name for m in methods()
            if m.available and m.cls is not None and m.module.startswith("dsbench.plugins.")]


def parametrize_with_checks(plugins: Iterable | None = None):
    """A ``pytest.mark.parametrize`` over (plugin class, check) for the given plugins
    (names or classes; default every available registered plugin, whatever package it comes
    from: a package testing its own plugins names them)."""
    import pytest

    if plugins is None:
        plugins = [m.cls for m in methods() if m.available and m.cls is not None]
    params, ids = [], []
    for p in plugins:
        cls = _resolve(p)
        for name, check in all_checks(cls):
            params.append((cls, check))
            ids.append(f"{cls.name or cls.__name__}-{name}")
    return pytest.mark.parametrize("method_cls, check", params, ids=ids)
