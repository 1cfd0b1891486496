"""A learner whose hyperparameter ``memorise`` is planted so that the reported metric and the
inner folds disagree, for the selection tests.

``memorise=1``: steer each point that lies on a fitted demo to that sample's successor (the
fitted demos are retraced: in-sample SEA ~ 0) and leave every other point where it is (a demo
it never saw is not followed at all: large SEA). ``memorise=0``: the plain linear DS
f(x) = -x / tau, which follows no demo exactly but every demo alike. SEA on the fitted demos
prefers 1, SEA on left-out demos prefers 0. Every fit appends the 0-based indices of its demos
to :data:`FITS`, so a test can see which demos a selection fitted on.
"""

import numpy as np
from scipy.spatial import cKDTree

from dsbench import DSLearner, as_points, register
from dsbench.api.params import Interval, Real

#: demo indices of every fit in this process, in order
FITS: list[list[int]] = []


@register("test-select-planted")
class SelectPlanted(DSLearner):
    _parameter_constraints = {"memorise": [Interval(Real, 0, 1, closed="both")]}

    def __init__(self, memorise: float = 0.0):
        self.memorise = memorise

    def fit(self, demos):
        self._validate_hyperparameters()
        FITS.append(list(demos.indices))
        pts = np.vstack([tr.pos for tr in demos.trajectories])
        nxt = np.vstack([np.vstack([tr.pos[1:], tr.pos[-1:]]) for tr in demos.trajectories])
        self.points_, self.next_ = pts, nxt
        self.dt_ = demos.trajectories[0].dt
        self.tau_ = float(np.mean([tr.T * tr.dt for tr in demos.trajectories])) / 5.0
        self.tree_ = cKDTree(pts)
        self.dim_ = demos.d
        return self

    def velocity(self, X):
        X = as_points(X, self.dim_)
        linear = -X / self.tau_
        if self.memorise < 0.5:
            return linear
        dist, i = self.tree_.query(X)
        on_demo = (dist < 1e-9)[:, None]
        return np.where(on_demo, (self.next_[i] - X) / self.dt_, 0.0)
