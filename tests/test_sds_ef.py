"""SDS-EF (Rana et al. 2020): the coupling flow is a diffeomorphism onto R^d with psi(0) = 0, its
closed-form Jacobian matches autograd, and the pulled-back field satisfies
grad V . f = -2 (v_max / x_max) |psi|^2 exactly (brute force: finite differences only)."""

import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dsbench import load_case  # noqa: E402
from dsbench.plugins.sds_ef import SDSEF, FlowEnergy, build_flow, flow_forward, learned_keys  # noqa: E402


def _random_energy(seed: int, d: int, n_layers: int = 6, n_features: int = 20, size: float = 0.5):
    """A FlowEnergy with random (large) learned weights, so every layer bends and stretches."""
    gen = torch.Generator().manual_seed(seed)
    p = build_flow(d, n_layers, n_features, 0.45, gen, torch)
    for k in learned_keys(p):
        p[k] = size * torch.randn(p[k].shape, generator=gen, dtype=torch.float64) / np.sqrt(n_features)
    e = FlowEnergy(n_layers=n_layers, n_features=n_features)
    e.flow_, e.scale_, e.dim_ = p, 2.0, d
    return e


@pytest.fixture(scope="module")
def snake():
    demos = load_case("Snake", "paper")
    m = SDSEF(n_layers=4, n_features=16, max_iter=25).fit(demos)
    return demos, m


def _fd_jacobian(fun, X, h):
    d = X.shape[1]
    cols = [(fun(X + h * np.eye(d)[j]) - fun(X - h * np.eye(d)[j])) / (2 * h) for j in range(d)]
    return np.stack(cols, axis=2)  # (n, out, d)


@pytest.mark.parametrize("d", [2, 3, 7])
def test_psi_is_invertible_and_onto(d):
    e = _random_energy(d, d)
    rng = np.random.default_rng(d)
    X = rng.normal(size=(200, d)) * e.scale_ * rng.uniform(0.01, 5, size=(200, 1))
    np.testing.assert_allclose(e.psi_inverse(e.psi(X)), X, rtol=1e-8, atol=1e-10 * e.scale_)
    # onto R^d: latent points far out (|y| up to 10, preimages ~50 x_max) map back to themselves
    # (farther out the composed Jacobian grows like |x|^L and round-off is amplified with it)
    Y = rng.normal(size=(200, d)) * rng.uniform(1, 10, size=(200, 1))
    Xi = e.psi_inverse(Y)
    assert np.all(np.isfinite(Xi))
    np.testing.assert_allclose(e.psi(Xi), Y, rtol=0, atol=1e-6)


@pytest.mark.parametrize("d", [2, 3, 7])
def test_closed_form_jacobian_matches_autograd(d):
    e = _random_energy(10 + d, d)
    X = torch.tensor(np.random.default_rng(d).normal(size=(6, d)), dtype=torch.float64)
    _, J = flow_forward(e.flow_, X, True, torch)
    auto = torch.stack([torch.autograd.functional.jacobian(
        lambda x: flow_forward(e.flow_, x[None], False, torch)[0][0], x) for x in X])
    np.testing.assert_allclose(J.numpy(), auto.numpy(), rtol=1e-10, atol=1e-12)


def test_psi_vanishes_at_the_goal_only(snake):
    demos, m = snake
    e = m.energy_
    z = np.zeros((1, 2))
    assert np.all(e.psi(z) == 0.0)
    assert e.energy(z)[0] == 0.0 and np.all(e.grad(z) == 0.0)
    X = np.random.default_rng(0).normal(size=(500, 2)) * demos.x_max
    assert np.all(e.energy(X) > 0)


def test_energy_gradient_is_2_J_transpose_psi(snake):
    """grad V from the closed form against central differences of V itself."""
    demos, m = snake
    e = m.energy_
    X = np.random.default_rng(1).normal(size=(40, 2)) * demos.x_max
    h = 1e-6 * demos.x_max
    num = _fd_jacobian(lambda Z: e.energy(Z)[:, None], X, h)[:, 0, :]
    np.testing.assert_allclose(e.grad(X), num, rtol=1e-6, atol=1e-9 * np.abs(num).max())


@pytest.mark.parametrize("which", ["fitted", "random"])
def test_energy_decrease_is_exactly_minus_2_psi_squared(which, snake):
    """grad V . f = -2 (v_max / x_max) |psi|^2, with grad V by finite differences of V."""
    demos, m = snake
    if which == "random":
        e = _random_energy(3, 2)
        m = SDSEF()
        m.flow_, m.speed_params_, m.energy_ = e.flow_, None, e
        m.scale_, m.vscale_, m.dim_ = e.scale_, 1.7, 2
    e = m.energy_
    X = np.random.default_rng(2).normal(size=(60, 2)) * 0.7 * e.scale_
    h = 1e-6 * e.scale_
    gV = _fd_jacobian(lambda Z: e.energy(Z)[:, None], X, h)[:, 0, :]
    lhs = np.sum(gV * m.velocity(X), axis=1)
    rhs = -2.0 * m.vscale_ / m.scale_ * np.sum(e.psi(X) ** 2, axis=1)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-6)
    assert np.all(lhs < 0)


def test_field_is_natural_gradient_with_finite_difference_jacobian(snake):
    """f = -v_max J^{-1} psi with J the finite-difference Jacobian of psi(x / x_max)."""
    demos, m = snake
    e = m.energy_
    X = np.random.default_rng(3).uniform(-1, 1, size=(30, 2)) * demos.x_max
    h = 1e-6 * demos.x_max
    J = _fd_jacobian(e.psi, X, h) * demos.x_max  # d psi / d (x / x_max)
    f = -np.linalg.solve(J, e.psi(X)[:, :, None])[:, :, 0] * m.vscale_
    np.testing.assert_allclose(m.velocity(X), f, rtol=1e-6, atol=1e-8 * np.abs(f).max())


def test_latent_solution_solves_the_ode(snake):
    """x(t) = psi^{-1}(psi(x0) exp(-r t)), r = v_max / x_max, satisfies dx/dt = f(x)."""
    demos, m = snake
    e = m.energy_
    r = m.vscale_ / m.scale_
    x0 = demos[0].pos[0]
    t = np.linspace(0.0, 5.0 / r, 12)
    h = 1e-5 / r
    path = lambda tt: e.psi_inverse(e.psi(x0[None]) * np.exp(-r * tt)[:, None])  # noqa: E731
    dxdt = (path(t + h) - path(t - h)) / (2 * h)
    np.testing.assert_allclose(dxdt, m.velocity(path(t)), rtol=1e-5, atol=1e-7 * demos.v_max)


def test_linearisation_at_the_goal_is_isotropic(snake):
    """Df(0) = -(v_max / x_max) I whatever psi is (psi(0) = 0): SDS-EF cannot rotate at the goal."""
    demos, m = snake
    h = 1e-6 * demos.x_max
    Df = _fd_jacobian(m.velocity, np.zeros((1, 2)), h)[0]
    np.testing.assert_allclose(Df, -m.vscale_ / m.scale_ * np.eye(2), atol=1e-6 * m.vscale_ / m.scale_)


def test_learned_speed_keeps_the_direction():
    """speed="learned" scales -J^{-1} psi by a positive factor only (same direction, dV/dt < 0)."""
    demos = load_case("TinySpiral2D", "all-demos")
    m = SDSEF(n_layers=2, n_features=8, speed="learned", speed_hidden=(8,), max_iter=15).fit(demos)
    X = np.random.default_rng(4).normal(size=(50, 2))
    f = m.velocity(X)
    e = m.energy_
    J = _fd_jacobian(e.psi, X, 1e-6) * m.scale_
    g = -np.linalg.solve(J, e.psi(X)[:, :, None])[:, :, 0]
    c = np.sum(f * g, axis=1) / np.sum(g * g, axis=1)
    assert np.all(c > 0)
    np.testing.assert_allclose(f, c[:, None] * g, rtol=1e-6, atol=1e-9)


def test_training_beats_the_identity_flow(snake):
    """The fitted flow reproduces demo velocities better than its starting point (psi = x/x_max)."""
    demos, m = snake
    X, V = demos.ds_data()
    err_fit = np.sqrt(np.mean(np.sum((m.velocity(X) - V) ** 2, axis=1)))
    err_id = np.sqrt(np.mean(np.sum((-X * m.vscale_ / m.scale_ - V) ** 2, axis=1)))
    assert err_fit < 0.8 * err_id


def test_thread_count_is_restored():
    n = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        SDSEF(n_layers=2, n_features=4, max_iter=2).fit(load_case("TinySpiral2D", "all-demos"))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(n)


@pytest.mark.parametrize("bad", [{"sigma": 0.0}, {"n_layers": 0}, {"speed": "fast"}, {"max_iter": 0}])
def test_bad_hyperparameters_raise(bad):
    with pytest.raises(ValueError):
        SDSEF(**bad).fit(load_case("TinySpiral2D", "all-demos"))


def test_a_numerically_singular_jacobian_gives_a_nan_row_not_an_error(snake, monkeypatch):
    """exp(s) can underflow far out and leave J_psi exactly singular: ``velocity`` then gives NaN
    for that point and the other points' exact values (the same LU solve), the one-point step
    gives NaN too, and training keeps the error (field_scaled without ``singular_nan``)."""
    import torch

    from dsbench.models import compiled
    from dsbench.plugins import sds_ef

    demos, m = snake
    X = np.array(demos[0].pos[::40][:3])
    F = m.velocity(X)
    real = sds_ef.psi_and_jacobian

    def singular_middle(p, Xt, want_jac, torch_):
        P, J = real(p, Xt, want_jac, torch_)
        J = J.clone()
        J[1] = 0.0
        return P, J

    monkeypatch.setattr(sds_ef, "psi_and_jacobian", singular_middle)
    G = m.velocity(X)
    assert np.isnan(G[1]).all() and np.array_equal(G[[0, 2]], F[[0, 2]])
    with pytest.raises(torch.linalg.LinAlgError):
        sds_ef.field_scaled(m.flow_, m.speed_params_, torch.tensor(X / m.scale_), torch)

    def singular_kernel(*args):
        raise np.linalg.LinAlgError("Matrix is singular to machine precision.")

    monkeypatch.setattr(compiled, "coupling_flow_field", singular_kernel)
    fresh = pickle.loads(pickle.dumps(m))  # builds its one-point step anew, with the patched kernel
    assert np.isnan(fresh.control_step(X[0])).all()


@pytest.mark.parametrize("d", [2, 3])
def test_the_one_point_energy_equals_the_batched_one_and_serves_the_minimum_search(d):
    """The compiled V and grad V at one point equal the torch batch to 1e-12 relative on a flow
    that bends and stretches, and the minimum search evaluates through it (never the batch)."""
    from dsbench.scoring.energy import local_minimisation_ends

    e = _random_energy(3, d)
    X = np.random.default_rng(0).uniform(-3.0, 3.0, size=(40, d))
    V, G = e.energy(X), e.grad(X)
    point = e.one_point_energy_and_grad()
    got = [point(x) for x in X]
    np.testing.assert_allclose([v for v, _ in got], V, rtol=1e-12, atol=1e-12 * np.abs(V).max())
    np.testing.assert_allclose(np.stack([g for _, g in got]), G, rtol=1e-12, atol=1e-12 * np.abs(G).max())

    class Counted(type(e)):
        def energy(self, X):
            raise AssertionError("batched energy called")

        grad = energy_and_grad = energy

    c = Counted(n_layers=e.n_layers, n_features=e.n_features)
    c.flow_, c.scale_, c.dim_ = e.flow_, e.scale_, e.dim_
    ends = local_minimisation_ends(c, X[:3], scale=2.0, value_scale=1.0)
    assert ends.shape == (3, d) and np.all(np.isfinite(ends))
