"""The harness's rollout: exact on a linear DS, batched, flags divergence and non-finite states."""

import numpy as np
import pytest

from dsbench import rollout


class Lin:
    def __init__(self, A):
        self.A = np.asarray(A, float)

    def velocity(self, X):
        return np.asarray(X) @ self.A.T


def test_rollout_is_explicit_euler_batched():
    A = np.array([[-1.0, 2.0], [-2.0, -1.0]])
    x0 = np.array([[1.0, 0.0], [0.0, 2.0], [3.0, -1.0]])
    res = rollout(Lin(A), x0, 0.01, 50)
    assert res.path.shape == (51, 3, 2)
    M = np.linalg.matrix_power(np.eye(2) + 0.01 * A, 50)
    np.testing.assert_allclose(res.final, x0 @ M.T, rtol=1e-12)
    assert list(res.status) == ["running"] * 3


def test_rollout_stops_at_goal_tolerance_and_freezes():
    res = rollout(Lin(-np.eye(2)), [[1.0, 0.0], [10.0, 0.0]], 0.1, 200, tol=0.5)
    assert list(res.status) == ["reached", "reached"]
    # 0.9^k <= 0.5 first at k = 7; 10*0.9^k <= 0.5 first at k = 29
    assert list(res.steps) == [7, 29]
    assert np.all(res.path[8:, 0] == res.path[7, 0])


def test_rollout_flags_divergence_and_nonfinite():
    class Bad:
        def velocity(self, X):
            X = np.asarray(X)
            v = X.copy()  # x' = x diverges
            v[X[:, 0] < 0] = np.nan
            return v

    res = rollout(Bad(), [[1.0, 0.0], [-1.0, 0.0]], 0.1, 100)
    assert res.status[0] == "diverged" and res.status[1] == "nonfinite"
    assert np.all(np.isfinite(res.path))
    assert res.steps[1] == 0
    np.testing.assert_array_equal(res.path[-1, 1], [-1.0, 0.0])


def test_rollout_rejects_bad_arguments():
    with pytest.raises(ValueError, match="dt"):
        rollout(Lin(-np.eye(2)), [1.0, 0.0], 0.0, 5)
    with pytest.raises(ValueError, match="non-finite"):
        rollout(Lin(-np.eye(2)), [np.nan, 0.0], 0.1, 5)
    with pytest.raises(ValueError, match="shape"):
        rollout(Lin(-np.eye(2)), np.zeros((2, 2, 2)), 0.1, 5)


@pytest.mark.parametrize("n_steps", [2.7, 3.0, np.float64(3.0), "3", True, None, [3]])
def test_rollout_refuses_a_step_count_that_is_not_an_integer(n_steps):
    with pytest.raises(ValueError, match="n_steps must be an integer"):
        rollout(Lin(-np.eye(2)), [1.0, 0.0], 0.1, n_steps)


def test_rollout_takes_python_and_numpy_integers():
    a = rollout(Lin(-np.eye(2)), [1.0, 0.0], 0.1, 3)
    b = rollout(Lin(-np.eye(2)), [1.0, 0.0], 0.1, np.int64(3))
    assert a.path.shape == b.path.shape == (4, 1, 2)
    np.testing.assert_allclose(b.final, [[0.9**3, 0.0]], rtol=1e-15)
    with pytest.raises(ValueError, match="n_steps must be >= 0"):
        rollout(Lin(-np.eye(2)), [1.0, 0.0], 0.1, -1)


@pytest.mark.parametrize("dt, match", [(-0.1, "dt must be positive"), (-np.inf, "dt must be positive"),
                                       ("0.1", "dt must be a real number"),
                                       (np.array([0.1, 0.2]), "dt must be a real number"),
                                       (None, "dt must be a real number")])
def test_rollout_refuses_a_negative_or_non_numeric_dt(dt, match):
    with pytest.raises(ValueError, match=match):
        rollout(Lin(-np.eye(2)), [1.0, 0.0], dt, 3)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_rollout_refuses_a_non_finite_start_and_names_it(bad):
    x0 = np.ones((3, 2))
    x0[2, 1] = bad
    with pytest.raises(ValueError, match=r"x0 has a non-finite value .* at index \(2, 1\)"):
        rollout(Lin(-np.eye(2)), x0, 0.1, 3)


class LinWithStep(Lin):
    """Lin with a one-point path of its own (as a learner's ``control_step``), both counted."""

    has_own_control_step = True

    def __init__(self, A):
        super().__init__(A)
        self.batches, self.points = [], 0

    def velocity(self, X):
        self.batches.append(len(X))
        return super().velocity(X)

    def control_step(self, x):
        self.points += 1
        return super().velocity(np.asarray(x)[None])[0]


def test_point_steps_take_the_last_few_running_starts_one_by_one_with_the_same_result():
    """x' = -x from r = 1, 2, 4, 8 with tol 0.5, dt 0.1: reached at steps 7, 14, 20 and 27
    (0.9^k r <= 0.5), so 4 starts run in steps 1-7, 3 in 8-14, 2 in 15-20 and 1 in 21-27. With
    ``point_steps_up_to=2`` the last 13 steps go point by point: 6 x 2 + 7 x 1 = 19 one-point
    calls, and 14 batched calls of 4 and 3; the path is the same to the bit."""
    x0 = [[r, 0.0] for r in (1.0, 2.0, 4.0, 8.0)]
    ref = rollout(Lin(-np.eye(2)), x0, 0.1, 40, tol=0.5)
    assert list(ref.steps) == [7, 14, 20, 27]
    m = LinWithStep(-np.eye(2))
    res = rollout(m, x0, 0.1, 40, tol=0.5, point_steps_up_to=2)
    np.testing.assert_array_equal(res.path, ref.path)
    assert list(res.steps) == [7, 14, 20, 27] and list(res.status) == ["reached"] * 4
    assert m.batches == [4] * 7 + [3] * 7 and m.points == 19

    plain = LinWithStep(-np.eye(2))  # default: batched all the way
    rollout(plain, x0, 0.1, 40, tol=0.5)
    assert plain.points == 0 and plain.batches == [4] * 7 + [3] * 7 + [2] * 6 + [1] * 7
    plain.has_own_control_step = False  # control_step is velocity on a (1, d) batch: never used
    plain.batches, plain.points = [], 0
    rollout(plain, x0, 0.1, 40, tol=0.5, point_steps_up_to=2)
    assert plain.points == 0 and len(plain.batches) == 27
    with pytest.raises(ValueError, match="point_steps_up_to must be an integer"):
        rollout(m, x0, 0.1, 4, point_steps_up_to=2.0)
