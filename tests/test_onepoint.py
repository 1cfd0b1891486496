"""The one-point kernels (dsbench.models.onepoint, dsbench.models.compiled) against the batched
code they repeat, and the learner interface's ``control_step`` (its cache, pickling, refits).

Every learner's ``control_step`` is checked against its ``velocity`` by the conformance suite
(``check_control_step_matches_velocity``, tests/test_conformance.py)."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch
from sklearn.mixture import GaussianMixture

from dsbench.api.base import DSLearner
from dsbench.models import compiled
from dsbench.models.clf import CLFCorrectedDS, rho_constant, rho_linear_decay, rho_paper
from dsbench.models.gmr import GMR
from dsbench.models.gpr import EquilibriumGPR
from dsbench.models.onepoint import (
    MixtureWeights,
    as_point,
    corrected_step,
    gmr_step,
    gpr_mean_step,
    mlp_step,
    speed_bound_step,
    wsaqf_step,
)
from dsbench.plugins.icnn import (
    _build_icnn,
    _build_mlp,
    _grad_t,
    _mlp,
    _nominal,
    _project,
    projected_compiled_step,
)
from dsbench.plugins.wsaqf import WSAQF

RNG = np.random.default_rng(0)


def _spd(rng, d, k):
    M = rng.normal(size=(k, d, d))
    return M @ np.transpose(M, (0, 2, 1)) + 0.3 * np.eye(d)


def _rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("d", [2, 3])
def test_gmr_step_equals_gmr_predict(d):
    rng = np.random.default_rng(d)
    K = 4
    g = GMR.from_linear(rng.dirichlet(np.ones(K)), rng.normal(size=(K, d)), _spd(rng, d, K),
                        rng.normal(size=(K, d, d)), rng.normal(size=(K, d)))
    X = 3.0 * rng.normal(size=(40, d))
    f = gmr_step(g)
    assert _rel(np.stack([f(x) for x in X]), g.predict(X)) < 1e-12
    H = MixtureWeights.from_cholesky(g.means[:, :d], g._chol_x, g._log_priors)
    assert _rel(np.stack([H(x) for x in X]), g.responsibilities(X)) < 1e-12


def test_mixture_weights_equal_sklearn_predict_proba():
    rng = np.random.default_rng(1)
    X = np.concatenate([rng.normal(c, 0.5, size=(60, 2)) for c in ([0, 0], [3, 1], [-2, 2])])
    gm = GaussianMixture(3, covariance_type="full", random_state=0).fit(X)
    H = MixtureWeights.from_gaussian_mixture(gm)
    Q = 2.0 * rng.normal(size=(30, 2))
    assert _rel(np.stack([H(x) for x in Q]), gm.predict_proba(Q)) < 1e-12
    np.testing.assert_allclose(H(Q[0]).sum(), 1.0, rtol=1e-15)


@pytest.mark.parametrize("per_dimension", [True, False])
def test_gpr_mean_step_equals_predict(per_dimension):
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, size=(60, 2))
    Y = np.stack([-X[:, 0] + 0.3 * np.sin(3 * X[:, 1]), -X[:, 1]], axis=1)
    gp = EquilibriumGPR(per_dimension=per_dimension, random_state=0).fit(X, Y)
    f = gpr_mean_step(gp)
    Q = rng.uniform(-1.5, 1.5, size=(30, 2))
    assert _rel(np.stack([f(x) for x in Q]), gp.predict(Q)) < 1e-12
    assert np.max(np.abs(f(np.zeros(2)))) < 1e-12 * np.max(np.abs(Y))  # o(0) = 0 (eq. 39)


def test_wsaqf_step_equals_energy_and_grad():
    rng = np.random.default_rng(3)
    d, L = 3, 2
    E = WSAQF.from_parameters(_spd(rng, d, 1)[0], _spd(rng, d, L), rng.normal(size=(L, d)), scale=7.0)
    Q = 10.0 * rng.normal(size=(40, d))
    f = wsaqf_step(E.P0_, E.P_, E.mu_, E.scale_)
    V, G = E.energy_and_grad(Q)
    VG = [f(x) for x in Q]
    assert _rel([v for v, _ in VG], V) < 1e-12
    assert _rel(np.stack([g for _, g in VG]), G) < 1e-12


@pytest.mark.parametrize("kind", ["paper", "linear", "constant"])
def test_speed_bound_step_equals_batched(kind):
    rho = {"paper": rho_paper(2.0, 3.0), "linear": rho_linear_decay(2.0, 3.0),
           "constant": rho_constant(4.0)}[kind]
    X, G = RNG.normal(size=(20, 2)), RNG.normal(size=(20, 2))
    r = speed_bound_step(rho)
    assert _rel([r(x, g) for x, g in zip(X, G)], rho(X, G)) < 1e-13


class _Quadratic:
    """V = |x|^2, grad V = 2x."""

    def grad(self, X):
        return 2.0 * np.asarray(X)


def test_corrected_step_hand_worked():
    """o = (1, 0), V = |x|^2, rho = v |G| (eq. 59); at x = (1, 0): G = (2, 0), rho = 2v,
    o^T G + rho = 2 + 2v > 0,
    so g = o - (2 + 2v) / 4 G = (-v, 0): exactly on the boundary g^T G = -rho (eq. 49)."""
    v = 0.7
    ds = CLFCorrectedDS(lambda X: np.tile([1.0, 0.0], (len(X), 1)), _Quadratic(), rho_constant(v))
    f = corrected_step(ds, lambda x: np.array([1.0, 0.0]), None, 2)
    np.testing.assert_allclose(f(np.array([1.0, 0.0])), [-v, 0.0], rtol=1e-15, atol=1e-15)
    # where o already decreases V enough, no correction: x = (-3, 0), o^T G = -6 < -rho = -4.2
    np.testing.assert_array_equal(f(np.array([-3.0, 0.0])), [1.0, 0.0])
    X = RNG.normal(size=(25, 2))
    assert _rel(np.stack([f(x) for x in X]), ds.velocity(X)) < 1e-13


def test_as_point_rejects_bad_input():
    with pytest.raises(ValueError):
        as_point([1.0, np.nan], 2)
    with pytest.raises(ValueError):
        as_point([1.0, 2.0, 3.0], 2)


@pytest.mark.parametrize("activation", ["tanh", "leaky_relu"])
def test_mlp_step_equals_torch(activation):
    gen = torch.Generator().manual_seed(0)
    q = _build_mlp(3, (16, 8), gen, torch)
    n = len(q) // 2
    f = mlp_step([q[f"A{k}"].detach().numpy() for k in range(n)], [q[f"c{k}"].detach().numpy() + 0.1
                                                                    for k in range(n)], activation)
    X = RNG.normal(size=(20, 3))
    with torch.no_grad():
        h = torch.tensor(X)
        for k in range(n):
            h = h @ q[f"A{k}"].T + (q[f"c{k}"] + 0.1)
            if k < n - 1:
                h = torch.tanh(h) if activation == "tanh" else torch.nn.functional.leaky_relu(h, 0.01)
    assert _rel(np.stack([f(x) for x in X]), h.numpy()) < 1e-12
    if activation == "tanh":  # the package's own network
        with torch.no_grad():
            ref = _mlp(q, torch.tensor(X), torch).numpy()
        g = mlp_step([q[f"A{k}"].detach().numpy() for k in range(n)],
                     [q[f"c{k}"].detach().numpy() for k in range(n)])
        assert _rel(np.stack([g(x) for x in X]), ref) < 1e-12


def _padded_icnn(p, n_hidden, d):
    """The ICNN parameters ``p`` as the compiled kernels take them (zero-padded layers)."""
    sp = torch.nn.functional.softplus
    with torch.no_grad():
        W = [p[f"W{k}"].numpy() for k in range(n_hidden)]
        b = [p[f"b{k}"].numpy() for k in range(n_hidden)]
        U = [np.zeros((1, 1))] + [sp(p[f"U{k}"]).numpy() for k in range(1, n_hidden)]
        u, w = sp(p["u"]).numpy(), p["w"].numpy()
    H = max(len(v) for v in b)
    return (compiled.padded_stack(W, (H, d)), compiled.padded_stack(b, (H,)),
            compiled.padded_stack(U, (H, H)), compiled.padded_stack([u], (H,))[0], w.astype(float))


@pytest.mark.parametrize("delta", [1.0, 50.0])
def test_icnn_kernel_chain_rule_equals_autograd(delta):
    """V and grad V by the compiled chain rule (layers of unequal widths, zero-padded) against
    torch autograd, points on all three pieces of ReHU (t <= 0 near the origin, 0 < t < delta,
    t >= delta) and a softplus past its threshold (large weights)."""
    gen = torch.Generator().manual_seed(1)
    p = _build_icnn(2, (12, 12, 6), gen, torch)
    with torch.no_grad():
        p["W0"] *= 8.0  # pre-activations beyond softplus's threshold 20 at |x| ~ 3
    X = np.concatenate([1e-3 * RNG.normal(size=(5, 2)), RNG.normal(size=(20, 2)),
                        4 * RNG.normal(size=(10, 2))])
    V, G = _grad_t(p, torch.tensor(X), 3, delta, 1e-3, torch, create_graph=False)
    W, b, U, u, w = _padded_icnn(p, 3, 2)
    g0 = compiled.icnn_forward(np.zeros(2), W, b, U, u, w, np.empty((3, 12)))
    VG = [compiled.icnn_value_grad(x, W, b, U, u, w, g0, delta, 1e-3) for x in X]
    assert _rel([v for v, _ in VG], V.detach().numpy()) < 1e-12
    assert _rel(np.stack([g for _, g in VG]), G.numpy()) < 1e-12
    t = V.detach().numpy() - 1e-3 * np.sum(X**2, axis=1)  # ReHU(g - g0)
    assert (t <= 0).any() and ((t > 0) & (t < delta)).any()
    assert (t >= delta).any() == (delta == 1.0)  # the linear piece: only the narrow ReHU reaches it
    a0 = X @ p["W0"].detach().numpy().T
    assert a0.max() > 20.0  # the threshold branch was exercised


@pytest.mark.parametrize("activation", ["tanh", "leaky_relu"])
def test_projected_kernel_equals_torch_projection(activation):
    """The compiled one-point field (nominal MLP minus its value at 0, projected onto the ICNN's
    decrease condition) against the torch code the learners train with, in 3-D with networks of
    unequal widths, at points where the projection acts and where it does not."""
    from dsbench.plugins.snds import nominal

    gen = torch.Generator().manual_seed(2)
    p = _build_icnn(3, (10, 7), gen, torch)
    q = _build_mlp(3, (9, 5), gen, torch)
    X = RNG.normal(size=(40, 3))
    Xt = torch.tensor(X)
    V, G = _grad_t(p, Xt, 2, 1.0, 1e-2, torch, create_graph=False)
    V, G = V.detach(), G.detach()
    with torch.no_grad():
        F = nominal(q, Xt, activation, torch) if activation == "leaky_relu" else _nominal(q, Xt, torch)
        ref = _project(F, V, G, 0.01, torch).numpy()
        acts = (torch.sum(G * F, dim=1) + 0.01 * V > 0).numpy()
    assert acts.any() and (~acts).any()
    f = projected_compiled_step(q, p, 2, 1.0, 1e-2, 0.01, activation, 3)
    assert _rel(np.stack([f(x) for x in X]), ref) < 1e-12


def test_translations_kernels_against_forward_map():
    """FDM's compiled inverse against its forward map (Phi(Phi^-1(y)) = y), its one-point and
    row kernels against each other (same bits), and its Jacobian-vector product against central
    differences of the forward map."""
    from dsbench.models.compiled import (
        translations_inverse,
        translations_inverse_rows,
        translations_pushforward,
        translations_pushforward_rows,
    )
    from dsbench.plugins.fdm import FDM, RHO_MAX_COEF

    rng = np.random.default_rng(4)
    K, d = 12, 3
    e = FDM()
    V = rng.normal(size=(K, d))
    e.rho_ = 0.8 * RHO_MAX_COEF / np.linalg.norm(V, axis=1) * rng.uniform(0.2, 1, K)
    e.c_, e.v_, e.scale_, e.dim_ = rng.normal(size=(K, d)), V, 2.0, d
    Y = 3 * rng.normal(size=(20, d))
    Xk = np.stack([translations_inverse(y / 2.0, e.rho_, e.c_, e.v_) * 2.0 for y in Y])
    assert np.array_equal(Xk, translations_inverse_rows(Y / 2.0, e.rho_, e.c_, e.v_) * 2.0)
    assert _rel(e.forward(Xk), Y) < 1e-12  # Phi(Phi^-1(y)) = y
    U = rng.normal(size=(20, d))
    JU = np.stack([translations_pushforward(x / 2.0, u, e.rho_, e.c_, e.v_) for x, u in zip(Xk, U)])
    assert np.array_equal(JU, translations_pushforward_rows(Xk / 2.0, U, e.rho_, e.c_, e.v_))
    h = 1e-5
    fd = (e.forward(Xk + h * U) - e.forward(Xk - h * U)) / (2 * h)
    assert _rel(JU, fd) < 1e-8


@pytest.mark.parametrize("d", [2, 5])
def test_coupling_flow_kernel_equals_flow_forward(d):
    """SDS-EF's one-point step (the numba coupling-flow kernel, layers padded when d is odd)
    against its torch velocity, with non-zero learned weights."""
    from dsbench.plugins.sds_ef import SDSEF, build_flow, learned_keys

    gen = torch.Generator().manual_seed(d)
    p = build_flow(d, 4, 16, 0.5, gen, torch)
    for k in learned_keys(p):  # non-zero learned weights (the flow starts as the identity)
        p[k] = 0.3 * torch.randn(p[k].shape, generator=gen, dtype=torch.float64)
    m = SDSEF()
    m.flow_, m.speed_params_, m.scale_, m.vscale_, m.dim_ = p, None, 1.0, 1.0, d
    X = np.random.default_rng(0).normal(size=(15, d))
    # 1e-9 as the conformance suite: J_phi of a random flow is ill-conditioned at some points
    assert _rel(np.stack([m.control_step(x) for x in X]), m.velocity(X)) < 1e-9


class _Doubler(DSLearner):
    """f(x) = a x with a fitted scalar a_ (a learner without a one-point step of its own)."""

    def __init__(self, a: float = 2.0):
        self.a = a

    def fit(self, demos=None):
        self.a_ = float(self.a)
        self.dim_ = 2
        return self

    def velocity(self, X):
        self._check_fitted()
        return self.a_ * np.atleast_2d(np.asarray(X, float))


def test_default_control_step_is_velocity_and_follows_refits():
    m = _Doubler(2.0).fit()
    x = np.array([1.0, -3.0])
    np.testing.assert_array_equal(m.control_step(x), m.velocity(x[None])[0])
    assert m.control_step(x).shape == (2,)
    m.set_params(a=5.0).fit()  # a refit drops the cached step
    np.testing.assert_array_equal(m.control_step(x), [5.0, -15.0])
    m2 = pickle.loads(pickle.dumps(m))
    assert "_step" not in m2.__dict__
    np.testing.assert_array_equal(m2.control_step(x), [5.0, -15.0])


class _OwnDoubler(_Doubler):
    """_Doubler with a one-point path of its own, unless ``a`` is 0."""

    def _one_point_step(self):
        return (lambda x: self.a_ * np.asarray(x, float)) if self.a_ else None


def test_has_own_control_step_tells_a_learners_own_path_from_velocity():
    """The audit steps its last running starts through ``control_step`` only where it is the
    learner's own path: a learner without one, or whose ``_one_point_step`` gives None, is not."""
    assert not _Doubler(2.0).fit().has_own_control_step
    assert _OwnDoubler(2.0).fit().has_own_control_step
    assert not _OwnDoubler(0.0).fit().has_own_control_step
    m = pickle.loads(pickle.dumps(_OwnDoubler(3.0).fit()))
    assert m.has_own_control_step
    np.testing.assert_array_equal(m.control_step(np.array([1.0, 2.0])), [3.0, 6.0])


def test_unfitted_control_step_raises():
    from dsbench.api.base import NotFittedError

    with pytest.raises(NotFittedError):
        _Doubler().control_step(np.zeros(2))


def test_compiled_kernels_are_loaded_from_numbas_cache_by_a_later_process(tmp_path):
    """The first process compiles a kernel and writes it to the cache folder; a second one loads
    it from there (numba's own hit counter) and computes the same bits."""
    code = ("from dsbench.models.compiled import translation_root as f\n"
            "v = f(0.5, 1.0, 0.1, 0.2)\n"
            "print(sum(f.stats.cache_hits.values()), sum(f.stats.cache_misses.values()), v.hex())")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           check=True).stdout.split() for _ in range(2)]
    assert runs[0][:2] == ["0", "1"] and runs[1][:2] == ["1", "0"]
    assert runs[0][2] == runs[1][2]
    assert any(p.suffix == ".nbc" for p in tmp_path.rglob("*"))


def test_compiled_kernels_fall_back_to_compiling_in_each_process_without_a_cache_folder(monkeypatch):
    """numba raises RuntimeError at decoration where no cache folder is writable: the kernel is
    then compiled without the cache instead of failing the import."""
    asked = []

    def njit(cache, fastmath):
        asked.append(cache)
        if cache:
            raise RuntimeError("cannot cache function 'f': no locator available for file 'f.py'")
        return lambda fn: ("compiled", fn)

    monkeypatch.setattr(compiled, "njit", njit)

    def f():
        return 1.0

    assert compiled._jit(f) == ("compiled", f) and asked == [True, False]
