"""ICNN (Manek & Kolter 2019): V convex with a unique minimum at 0 by construction, exact
autograd gradients, fits, and the projected dynamics' decrease condition dV/dt <= -alpha V."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dsbench import metrics  # noqa: E402
from dsbench.data.catalogue import load_case  # noqa: E402
from dsbench.plugins.icnn import ICNN, ICNNDS, _build_icnn, _rehu  # noqa: E402


def _random_icnn(seed, d=2, hidden=(20, 20, 20)):
    """An ICNN with random weights (biases and skip weights large, so ReHU's pieces all occur)."""
    gen = torch.Generator().manual_seed(seed)
    p = _build_icnn(d, hidden, gen, torch)
    with torch.no_grad():
        for k, t in p.items():
            t.add_(torch.randn(t.shape, generator=gen, dtype=torch.float64) * (2.0 if k[0] in "bUw" else 1.0))
    e = ICNN(hidden=hidden, delta=0.5, eps=1e-3)
    e.params_, e.scale_, e.dim_ = {k: t.detach() for k, t in p.items()}, 3.0, d
    return e


@pytest.fixture(scope="module")
def fitted():
    demos = load_case("Snake", "paper")
    return demos, ICNN(hidden=(32, 32), max_iter=60).fit(demos)


def test_rehu_pieces():
    t = torch.tensor([-1.0, 0.0, 0.25, 0.5, 2.0], dtype=torch.float64)
    np.testing.assert_allclose(_rehu(t, 0.5).numpy(), [0, 0, 0.0625, 0.25, 1.75])


def _unique_minimum(e, d, scale, seed):
    rng = np.random.default_rng(seed)
    z = np.zeros((1, d))
    assert abs(e.energy(z)[0]) < 1e-15
    assert np.linalg.norm(e.grad(z)) < 1e-15
    X = rng.normal(size=(500, d)) * scale * rng.uniform(1e-3, 5, size=(500, 1))
    V, G = e.energy(X), e.grad(X)
    assert np.all(V > 0)
    assert np.all(np.linalg.norm(G, axis=1) > 0)
    # convexity with V(0) = 0 minimal: grad V(x) . x >= V(x) > 0
    assert np.all(np.sum(G * X, axis=1) >= V * (1 - 1e-9))
    # convexity along random chords
    Y = rng.normal(size=X.shape) * scale
    assert np.all(e.energy(0.5 * (X + Y)) <= 0.5 * (V + e.energy(Y)) + 1e-12 * np.abs(V).max())
    U = rng.normal(size=(30, d))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    r = scale * np.geomspace(1e-3, 5, 100)
    Vr = e.energy((r[None, :, None] * U[:, None, :]).reshape(-1, d)).reshape(30, -1)
    assert np.all(np.diff(Vr, axis=1) > 0)


@pytest.mark.parametrize("seed", range(3))
def test_random_weights_have_a_unique_minimum(seed):
    e = _random_icnn(seed, d=2 + seed % 2)
    _unique_minimum(e, e.dim_, e.scale_, seed)


def test_fitted_weights_have_a_unique_minimum(fitted):
    demos, e = fitted
    _unique_minimum(e, 2, demos.x_max, 0)


@pytest.mark.parametrize("which", ["random", "fitted"])
def test_gradient_matches_finite_differences(which, fitted):
    demos, fe = fitted
    e = _random_icnn(7) if which == "random" else fe
    scale = e.scale_
    X = np.random.default_rng(1).normal(size=(30, 2)) * scale
    h = 1e-6 * scale
    num = np.stack([(e.energy(X + h * np.eye(2)[j]) - e.energy(X - h * np.eye(2)[j])) / (2 * h)
                    for j in range(2)], axis=1)
    np.testing.assert_allclose(e.grad(X), num, rtol=1e-5, atol=1e-7 * np.abs(num).max())


@pytest.mark.parametrize("case", ["TinySpiral2D", "TinyStraight2D"])
def test_fair_fit_reaches_small_e1_on_known_ds(case):
    demos = load_case(case, "all-demos")
    e = ICNN(max_iter=100, random_state=0).fit(demos)  # the paper's size, (100, 100)
    assert np.mean([metrics.e1(e, tr.pos, tr.vel) for tr in demos]) < 0.01


def test_projected_dynamics_decrease_energy_at_rate_alpha():
    demos = load_case("TinySpiral2D", "all-demos")
    ds = ICNNDS(energy=ICNN(objective="own", hidden=(32, 32), ds_hidden=(16, 16), max_iter=60,
                            alpha=0.1)).fit(demos)
    X = np.random.default_rng(3).uniform(*demos.box(3), size=(400, 2))
    e = ds.energy_
    vdot = np.sum(e.grad(X) * ds.velocity(X), axis=1)
    rate = 0.1 * ds.vscale_ / ds.scale_  # alpha in time units x_max / v_max
    assert np.all(vdot <= -rate * e.energy(X) * (1 - 1e-9))
    assert np.linalg.norm(ds.velocity(np.zeros((1, 2)))) == 0.0
    # the fit follows the demos: velocity RMSE well below the speed scale
    rmse = np.mean([metrics.velocity_rmse(ds, tr.pos, tr.vel) for tr in demos])
    assert rmse < 0.2 * demos.v_max


def test_bad_settings_are_rejected(fitted):
    demos, e = fitted
    with pytest.raises(ValueError, match="objective"):
        ICNN(objective="mse").fit(demos)
    with pytest.raises(ValueError, match="eps"):
        ICNN(eps=0.0).fit(demos)
    with pytest.raises(ValueError, match="columns"):
        e.grad(np.ones((2, 3)))


@pytest.mark.parametrize("variant", [{}, {"activation": "rehu", "skip": False}])
def test_control_step_equals_velocity_for_every_icnn_variant(variant):
    # the compiled one-point step is written for softplus units with skip connections; the
    # authors' variant (ReHU, no skips) must step through velocity, not through that kernel
    demos = load_case("TinySpiral2D", "all-demos")
    ds = ICNNDS(energy=ICNN(objective="own", hidden=(8, 8), ds_hidden=(8, 8), max_iter=5,
                            **variant)).fit(demos)
    X = np.random.default_rng(5).uniform(*demos.box(2), size=(30, 2))
    ref = ds.velocity(X)
    step = np.stack([ds.control_step(x) for x in X])
    assert np.max(np.abs(step - ref)) <= 1e-9 * np.max(np.abs(ref))
    assert (ds._one_point_step() is None) == bool(variant)
