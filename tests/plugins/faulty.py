"""Misbehaving learners for the runner's fault-isolation tests."""

import time

import numpy as np

from dsbench import DSLearner, as_points, register
from dsbench.api.params import NON_NEGATIVE, NON_NEGATIVE_INT


class _Base(DSLearner):
    _parameter_constraints = {"seconds": [NON_NEGATIVE]}

    def __init__(self, seconds: float = 0.0):
        self.seconds = seconds

    def fit(self, demos):
        self._validate_hyperparameters()
        self.dim_ = demos.d
        return self


@register("test-raises")
class Raises(_Base):
    """Raises in fit."""

    def fit(self, demos):
        raise RuntimeError("deliberate failure in fit")


@register("test-hangs")
class Hangs(_Base):
    """Sleeps in fit for ``seconds``; under the conformance suite for far longer than its
    (short) time limit."""

    conformance_params = {"seconds": 600.0}
    conformance_timeout = 1.0

    def fit(self, demos):
        self._validate_hyperparameters()
        time.sleep(self.seconds)
        self.dim_ = demos.d
        return self

    def velocity(self, X):
        return -as_points(X, self.dim_)


@register("test-nan")
class NaNs(_Base):
    """Returns NaN velocities."""

    def velocity(self, X):
        return np.full_like(as_points(X, self.dim_), np.nan)


@register("test-slow")
class Slow(_Base):
    """A stable DS x' = -x whose fit takes ``seconds`` of real computation."""

    def fit(self, demos):
        t0 = time.perf_counter()
        x = 0.0
        while time.perf_counter() - t0 < self.seconds:
            x += float(np.sum(np.sqrt(np.arange(1000.0))))
        self.dim_ = demos.d
        return self

    def velocity(self, X):
        return -as_points(X, self.dim_)


@register("test-crashes")
class Crashes(_Base):
    """Its fit kills its own process: by ``signal`` (a number) or, with ``signal=0``, by
    ``os._exit(3)`` (as a segfault, an OOM kill or a C library's exit would)."""

    _parameter_constraints = {"seconds": [NON_NEGATIVE], "signal": [NON_NEGATIVE_INT]}

    def __init__(self, seconds: float = 0.0, signal: int = 11):
        self.seconds = seconds
        self.signal = signal

    def fit(self, demos):
        import faulthandler
        import os

        faulthandler.disable()  # a planted crash: no traceback dump in the test output
        time.sleep(self.seconds)
        if self.signal:
            os.kill(os.getpid(), self.signal)
        os._exit(3)


@register("test-unstable")
class Unstable(_Base):
    """An unstable DS x' = ``gain`` x (away from the goal): on the simulated arm it overspeeds or
    runs into a joint limit within a fraction of a second."""

    _parameter_constraints = {"seconds": [NON_NEGATIVE], "gain": [NON_NEGATIVE]}

    def __init__(self, seconds: float = 0.0, gain: float = 20.0):
        self.seconds = seconds
        self.gain = gain

    def velocity(self, X):
        return self.gain * as_points(X, self.dim_)
