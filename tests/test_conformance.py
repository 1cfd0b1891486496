"""The conformance suite over the built-in plugins (no per-plugin test needed), and the suite's
own behaviour: time limits, skips, the reach of the stability check, thread limits, and which
plugins the project tests."""

import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import dsbench
from dsbench import DSLearner, as_points
from dsbench.api.params import POSITIVE
from dsbench.testing import builtin_plugins, check_method, parametrize_with_checks, rollout_counts
from dsbench.testing.conformance import Check, check_batched_shapes, check_fit_returns_self

TESTS = Path(__file__).resolve().parent
BUILTINS = builtin_plugins()


@parametrize_with_checks(BUILTINS)
def test_conformance(method_cls, check):
    check(method_cls)


def test_every_plugin_is_available_or_says_why():
    for m in dsbench.methods():
        assert m.available or m.reason, f"{m.name} is unavailable without a reason"


# --- which plugins the project's suite covers --------------------------------------------------
def _faulty():
    if str(TESTS) not in sys.path:
        sys.path.insert(0, str(TESTS))
    from plugins import faulty

    return faulty


def test_builtin_plugins_are_the_modules_of_dsbench_plugins_only():
    _faulty()  # registers test-* plugins from outside dsbench.plugins
    names = set(builtin_plugins())
    assert {"linear", "quadratic", "neum-ds", "neum-energy"} <= names
    assert not {n for n in names if n.startswith("test-")}
    for name in names:
        assert dsbench.method_info(name).module.startswith("dsbench.plugins.")


def test_this_file_parametrizes_over_the_builtins_only_whatever_else_is_registered():
    """With the misbehaving test plugins registered, this module, imported again, still
    parametrizes the suite over the built-ins and none of them."""
    import importlib.util

    _faulty()
    assert "test-hangs" in {m.name for m in dsbench.methods()}
    spec = importlib.util.spec_from_file_location("conformance_again", __file__)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    (mark,) = [m for m in mod.test_conformance.pytestmark if m.name == "parametrize"]
    classes = {cls for cls, _ in mark.args[1]}
    assert {c.name for c in classes} == set(BUILTINS) and {"linear", "quadratic"} <= set(BUILTINS)
    assert all(c.__module__.startswith("dsbench.plugins.") for c in classes)


# --- time limits ---------------------------------------------------------------------------------
def test_a_hanging_fit_fails_at_the_time_limit_and_does_not_hang_the_suite():
    Hangs = _faulty().Hangs  # fit sleeps 600 s, conformance_timeout = 1 s
    handler = signal.getsignal(signal.SIGALRM)
    t0 = time.monotonic()
    with pytest.raises(AssertionError, match=r"check_fit_returns_self\[TinySpiral2D\] did not finish "
                                             r"within 1 s .*conformance_timeout"):
        check_method(Hangs)
    assert time.monotonic() - t0 < 10
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert signal.getsignal(signal.SIGALRM) is handler


def test_a_fit_past_the_limit_is_remembered_so_later_checks_fail_at_once():
    class Hangs2(_faulty().Hangs):
        conformance_timeout = 0.5

    chk = Check(check_batched_shapes, "TinySpiral2D")
    t0 = time.monotonic()
    with pytest.raises(AssertionError, match="did not finish within 0.5 s"):
        chk.run(Hangs2)
    t1 = time.monotonic()
    with pytest.raises(AssertionError, match="ran past the time limit in an earlier check"):
        chk.run(Hangs2)
    assert t1 - t0 < 5 and time.monotonic() - t1 < 0.5


def test_a_fit_that_swallows_exceptions_still_stops_at_the_limit():
    class Swallows(_faulty().Hangs):
        conformance_timeout = 0.5

        def fit(self, demos):
            for _ in range(3):
                try:
                    time.sleep(self.seconds)
                except Exception:
                    pass
            return super().fit(demos)

    t0 = time.monotonic()
    with pytest.raises(AssertionError, match="did not finish within 0.5 s"):
        Check(check_fit_returns_self, "TinySpiral2D").run(Swallows)
    assert time.monotonic() - t0 < 5


def test_a_raised_limit_lets_a_slow_fit_pass_and_an_outer_timer_survives():
    class Slowish(_faulty().Hangs):
        conformance_params = {"seconds": 0.3}
        conformance_timeout = 20.0

    signal.setitimer(signal.ITIMER_REAL, 100.0)  # an outer limit, as pytest-timeout would set
    try:
        assert Check(check_fit_returns_self, "TinySpiral2D").run(Slowish) is None
        left = signal.getitimer(signal.ITIMER_REAL)[0]
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    assert 90 < left < 100


def test_a_bad_time_limit_is_refused():
    class Bad(_faulty().Hangs):
        conformance_timeout = -1

    with pytest.raises(ValueError, match="conformance_timeout must be a number of seconds > 0"):
        Check(check_fit_returns_self, "TinySpiral2D").run(Bad)


# --- skips -------------------------------------------------------------------------------------
class _Contracting(DSLearner):
    """x' = -x, claiming nothing."""

    _parameter_constraints = {"rate": [POSITIVE]}

    def __init__(self, rate: float = 1.0):
        self.rate = rate

    def fit(self, demos):
        self._validate_hyperparameters()
        self.dim_ = demos.d
        self.x_max_ = demos.x_max
        return self

    def velocity(self, X):
        return -self.rate * as_points(X, self.dim_)


def test_checks_that_do_not_apply_are_skipped_with_a_reason_not_passed():
    skipped = check_method(_Contracting)
    assert skipped == {
        f"{c}[{case}]": why
        for case in ("TinySpiral2D", "TinyLinear3D")
        for c, why in [("check_one_point_energy_matches_batched",
                        "a learner without an energy_ (no energy to check)"),
                       ("check_energy_guarantees", "a learner without an energy_ (no energy to check)"),
                       ("check_equilibrium_at_goal", "equilibrium_at_goal is not claimed"),
                       ("check_energy_decreases", "globally_stable is not claimed"),
                       ("check_rollouts_reach_goal", "globally_stable is not claimed")]
    }
    check = dict(dsbench.testing.all_checks(_Contracting))["check_equilibrium_at_goal[TinySpiral2D]"]
    with pytest.raises(pytest.skip.Exception, match="equilibrium_at_goal is not claimed"):
        check(_Contracting)


# --- the reach of the globally_stable check ------------------------------------------------------
class _StableInside(_Contracting):
    """x' = -x (1 - |x|^2 / R^2) with R = 5 x_max: every start inside the ball of radius R
    reaches the goal, every start beyond it diverges. It claims global stability falsely."""

    guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})

    def velocity(self, X):
        X = as_points(X, self.dim_)
        R = 5.0 * self.x_max_
        return -X * (1.0 - np.sum(X**2, axis=1, keepdims=True) / R**2)


class _TrulyStable(_Contracting):
    guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})


def test_a_learner_diverging_beyond_5_x_max_fails_the_stability_check_from_10_x_max():
    demos = dsbench.load_case("TinySpiral2D", "all-demos")
    # the former check (40 random starts in the 3x box, |x| <= 4.05 x_max) passed it
    assert rollout_counts(_StableInside().fit(demos), demos, n=40, seed=4)["reached"] == 40
    chk = Check(dsbench.testing.conformance.check_rollouts_reach_goal, "TinySpiral2D")
    diverged = r"not reached at dt nor at dt/10: \{'diverged from 10 x_max': 8\}"
    with pytest.raises(AssertionError, match=diverged):
        chk.run(_StableInside)
    assert chk.run(_TrulyStable) is None


# --- thread limits -------------------------------------------------------------------------------
def test_a_fit_that_leaves_thread_limits_changed_fails():
    import torch
    from threadpoolctl import threadpool_info, threadpool_limits

    class LeaksTorch(_Contracting):
        def fit(self, demos):
            torch.set_num_threads(torch.get_num_threads() + 1)
            return super().fit(demos)

    class LeaksBLAS(_Contracting):
        def fit(self, demos):
            n = max(i["num_threads"] for i in threadpool_info())
            type(self).limiter = threadpool_limits(limits=n + 1)
            return super().fit(demos)

    class LeaksEnv(_Contracting):
        def fit(self, demos):
            os.environ["OMP_NUM_THREADS"] = "7"
            return super().fit(demos)

    class Restores(_Contracting):
        def fit(self, demos):
            n = torch.get_num_threads()
            torch.set_num_threads(n + 1)
            try:
                with threadpool_limits(limits=1):
                    return super().fit(demos)
            finally:
                torch.set_num_threads(n)

    n_torch, env = torch.get_num_threads(), os.environ.get("OMP_NUM_THREADS")
    chk = Check(check_fit_returns_self, "TinySpiral2D")
    try:
        with pytest.raises(AssertionError, match=r"thread limits .*torch.get_num_threads\(\)"):
            chk.run(LeaksTorch)
        torch.set_num_threads(n_torch)
        if threadpool_info():
            with pytest.raises(AssertionError, match="fit changed the caller's thread limits"):
                chk.run(LeaksBLAS)
            LeaksBLAS.limiter.restore_original_limits()
        with pytest.raises(AssertionError, match=r"\$OMP_NUM_THREADS"):
            chk.run(LeaksEnv)
    finally:
        torch.set_num_threads(n_torch)
        if env is None:
            os.environ.pop("OMP_NUM_THREADS", None)
        else:
            os.environ["OMP_NUM_THREADS"] = env
    assert chk.run(Restores) is None
