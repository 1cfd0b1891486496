"""NEUM and the PA learner: the paper's Propositions 3-7 and Theorem 1, checked numerically."""

import numpy as np
import pytest

from dsbench.data.catalogue import load_case
from dsbench.models.clf import CLFCorrectedDS, PositionConstraint, rho_paper
from dsbench.plugins.neum import (
    NEUMEnergy,
    NEUMLearner,
    _Approach1,
    _Approach2,
    neum_energy,
    neum_grad,
    satisfies_18,
)
from dsbench.scoring.rollout import rollout

EPS, ALPHA = 1e-10, 1e-10


def _random18(d, H=8, seed=0, spread=1.0):
    rng = np.random.default_rng(seed)
    a1 = rng.uniform(0.05, 3.0, H) * spread
    U = rng.normal(size=(H, d))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    A = np.column_stack([a1, (a1 * rng.uniform(0, 0.999, H))[:, None] * U])
    return A, rng.uniform(-3, 3, H) * spread, rng.uniform(1e-3, 3, H)


def _rays(d, n=40, seed=1):
    U = np.random.default_rng(seed).normal(size=(n, d))
    return U / np.linalg.norm(U, axis=1, keepdims=True)


def _check_props_3_4(V, G, d, r_max):
    """V(0) = 0, grad V(0) = 0, V > 0 and strictly increasing along rays, grad V . x > 0."""
    z = np.zeros((1, d))
    assert V(z)[0] == 0.0 and np.all(G(z) == 0.0)
    U = _rays(d)
    r = r_max * np.geomspace(1e-6, 5.0, 60)
    X = (r[None, :, None] * U[:, None, :]).reshape(-1, d)
    v = V(X).reshape(len(U), len(r))
    assert np.all(v > 0)
    assert np.all(np.diff(v, axis=1) > 0)
    assert np.all(np.sum(G(X) * X, axis=1) > 0)


def _fd_check(V, G, X, h):
    d = X.shape[1]
    num = np.column_stack([(V(X + h * e) - V(X - h * e)) / (2 * h) for e in np.eye(d)])
    assert np.max(np.abs(num - G(X))) <= 1e-6 * (np.max(np.abs(num)) + 1e-300)


@pytest.mark.parametrize("d", [2, 3, 7])
def test_props_3_4_random_parameters_satisfying_18(d):
    for seed in range(5):
        A, b, w = _random18(d, seed=seed)
        assert satisfies_18(A, w)

        def V(X, A=A, b=b, w=w):
            return neum_energy(A, b, w, X, EPS, ALPHA, 1.0)

        def G(X, A=A, b=b, w=w):
            return neum_grad(A, b, w, X, EPS, ALPHA, 1.0)

        _check_props_3_4(V, G, d, 1.0)
        X = np.random.default_rng(seed).normal(size=(30, d))
        _fd_check(V, G, X, 1e-6)


def test_tiny_x_no_nan_and_gradient_near_zero():
    """|x|^eps at tiny |x|: finite values, V > 0; with eps = 0.5 grad V -> 0 like |x|^eps (Prop. 4);
    with the authors' eps = 1e-10 it does not shrink in floating point (documented, docs/neum.md)."""
    A, b, w = _random18(2, seed=3)
    u = _rays(2, 5)
    for t in [1e-300, 5e-324, 1e-12]:
        X = t * u
        assert np.all(np.isfinite(neum_energy(A, b, w, X, EPS, ALPHA, 1.0)))
        assert np.all(np.isfinite(neum_grad(A, b, w, X, EPS, ALPHA, 1.0)))
        assert np.all(neum_energy(A, b, w, X, EPS, ALPHA, 1.0) > 0)  # no underflow to V = 0
        assert np.all(np.linalg.norm(neum_grad(A, b, w, X, EPS, ALPHA, 1.0), axis=1) > 0)
    ts = np.geomspace(1e-12, 1e-2, 11)
    for eps in (0.5, 0.25):
        g = np.array([np.linalg.norm(neum_grad(A, b, w, t * u, eps, ALPHA, 1.0), axis=1) for t in ts])
        assert np.all(np.diff(g, axis=0) > 0)  # shrinks monotonically towards 0
        ratio = g / ts[:, None] ** eps
        assert ratio.max() / ratio.min() < 3.0  # |grad V| ~ |x|^eps: continuous at 0
    g = np.linalg.norm(neum_grad(A, b, w, 1e-300 * u, EPS, ALPHA, 1.0), axis=1)
    g1 = np.linalg.norm(neum_grad(A, b, w, 1e-3 * u, EPS, ALPHA, 1.0), axis=1)
    assert np.all(g / g1 > 0.99)  # eps = 1e-10: the limit 0 is not reached in floating point


@pytest.fixture(scope="module")
def fitted_energies():
    out = {}
    for case, proto in [("Leaf_2", "paper"), ("TinyLinear3D", "all-demos"), ("Joint7D", "paper")]:
        demos = load_case(case, proto)
        out[case] = (demos, NEUMEnergy(d_H=6, solver="lbfgs", maxiter=300, random_state=0).fit(demos))
    return out


@pytest.mark.parametrize("case", ["Leaf_2", "TinyLinear3D", "Joint7D"])
def test_props_3_4_fitted_models(fitted_energies, case):
    demos, e = fitted_energies[case]
    assert satisfies_18(e.A_, e.w_)
    _check_props_3_4(e.energy, e.grad, demos.d, demos.x_max)
    X, _ = demos.energy_data()
    X = X[np.linalg.norm(X, axis=1) > 0.05 * demos.x_max]  # V is cone-like at 0 (eps = 1e-10)
    _fd_check(e.energy, e.grad, X[::5], 1e-6 * demos.x_max)
    # the fit learned something: most training velocities point downhill
    Xe, Ve = demos.energy_data()
    assert np.mean(np.sum(e.grad(Xe) * Ve, axis=1) < 0) > 0.8


def test_z_scale_is_authors_and_makes_z_order_one(fitted_energies):
    demos, e = fitted_energies["Leaf_2"]
    X, _ = demos.energy_data()
    xbar = np.max(np.linalg.norm(X, axis=1))
    assert e.scale_ == pytest.approx((xbar / 2) ** (1 + EPS))


def test_approach2_gradients_are_exact():
    rng = np.random.default_rng(0)
    X, Xd = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    p = _Approach2(X, Xd, 5, 1e-3, 1e-4, 1.3, 2.0, 1e-3)
    th, phi = rng.uniform(-0.5, 0.5, p.n), rng.uniform(-0.5, 0.5, p.n)
    E = np.eye(p.n) * 1e-6
    for f, x in [(p.natural, th), (p.free_obj, phi)]:
        g = f(x)[1]
        num = np.array([(f(x + e)[0] - f(x - e)[0]) / 2e-6 for e in E])
        assert np.max(np.abs(num - g)) <= 1e-6 * np.max(np.abs(g))
    num = np.array([(p.cons(th + e) - p.cons(th - e)) / 2e-6 for e in E]).T
    assert np.max(np.abs(num - p.cons_jac(th))) <= 1e-7
    v = rng.normal(size=5)
    num = np.array([(v @ p.cons_jac(th + e) - v @ p.cons_jac(th - e)) / 2e-6 for e in E])
    assert np.max(np.abs(num - p.cons_hess(th, v))) <= 1e-6
    # the reparametrisation always satisfies (18)
    for _ in range(20):
        A, _, w = p.unpack(p.from_free(rng.normal(size=p.n) * 5)[0])
        assert satisfies_18(A, w)


def test_prop5_approach1_convex_and_solvers_agree():
    demos = load_case("Leaf_2", "paper")
    base = dict(approach=1, d_H=25, beta=1.0, maxiter=500, random_state=0)
    fits = {s: NEUMEnergy(solver=s, **base).fit(demos) for s in ("lbfgs", "cvxopt", "trust-constr")}
    J = {s: f.fit_info_["objective"] for s, f in fits.items()}
    e = fits["lbfgs"]
    X, Xd = demos.energy_data()
    prob = _Approach1(X, Xd, e.A_, e.b_, e.eps, e.alpha, e.scale_, e.beta)
    # convex along random chords in the box (Prop. 5) and the Hessian is PSD
    rng = np.random.default_rng(0)
    lo, hi = e.omega_bounds
    for _ in range(50):
        a, c = rng.uniform(lo, hi, 25), rng.uniform(lo, hi, 25)
        lam = rng.uniform()
        mid = prob.obj(lam * a + (1 - lam) * c)[0]
        assert mid <= lam * prob.obj(a)[0] + (1 - lam) * prob.obj(c)[0] + 1e-12
    assert np.linalg.eigvalsh(prob.hess(rng.uniform(lo, hi, 25))).min() >= -1e-12
    # three solvers and many random starts reach the same optimum: it is global
    starts = [prob.obj(w)[0] for w in _lbfgs_from_starts(prob, lo, hi, 25, rng, 8)]
    allJ = list(J.values()) + starts
    assert max(allJ) - min(allJ) <= 1e-6 * max(1.0, abs(min(allJ)))
    assert np.all(fits["lbfgs"].A_ == fits["cvxopt"].A_)  # same fixed features (same seed)


def _lbfgs_from_starts(prob, lo, hi, H, rng, n):
    from scipy.optimize import minimize

    for _ in range(n):
        res = minimize(prob.obj, rng.uniform(lo, hi, H), jac=True, method="L-BFGS-B",
                       bounds=[(lo, hi)] * H, options={"maxiter": 2000, "ftol": 1e-15, "gtol": 1e-12})
        yield res.x


def test_both_approach2_solvers_feasible_and_recorded():
    demos = load_case("TinySpiral2D", "all-demos")
    for solver in ("trust-constr", "lbfgs"):
        e = NEUMEnergy(d_H=4, solver=solver, maxiter=60, random_state=1).fit(demos)
        assert satisfies_18(e.A_, e.w_)
        info = e.fit_info_
        for k in ("objective", "iterations", "time", "status", "solver", "objective_used"):
            assert k in info
        assert info["solver"] == solver and info["iterations"] <= 60
        assert -1.0 - 1e-9 <= info["objective"] < 0  # mean tanh of cosines, downhill on average


def test_seed_determines_the_fit():
    demos = load_case("TinySpiral2D", "all-demos")
    X = np.random.default_rng(0).normal(size=(10, 2))
    e1 = NEUMEnergy(d_H=3, solver="lbfgs", maxiter=50, random_state=5).fit(demos)
    e2 = NEUMEnergy(d_H=3, solver="lbfgs", maxiter=50, random_state=5).fit(demos)
    e3 = NEUMEnergy(d_H=3, solver="lbfgs", maxiter=50, random_state=6).fit(demos)
    np.testing.assert_array_equal(e1.energy(X), e2.energy(X))
    assert not np.allclose(e1.energy(X), e3.energy(X))


def test_bad_settings_and_data_are_named():
    demos = load_case("TinySpiral2D", "all-demos")
    with pytest.raises(ValueError, match="approach"):
        NEUMEnergy(approach=3).fit(demos)
    with pytest.raises(ValueError, match="solver"):
        NEUMEnergy(approach=2, solver="cvxopt").fit(demos)
    with pytest.raises(ValueError, match="objective"):
        NEUMEnergy(objective="mine").fit(demos)
    with pytest.raises(ValueError, match="eps"):
        NEUMEnergy(eps=0.0).fit(demos)
    X, Xd = demos.energy_data()
    X = X.copy()
    X[2, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        NEUMEnergy().fit_points(X, Xd)
    with pytest.raises(ValueError, match="rho"):
        NEUMLearner(rho="fast").fit(demos)


# --- the PA learner ----------------------------------------------------------------------------
SMALL = dict(energy=NEUMEnergy(d_H=6, solver="lbfgs", maxiter=300), gpr_max_points=300, random_state=0)


@pytest.fixture(scope="module")
def leaf2():
    demos = load_case("Leaf_2", "paper")
    return demos, NEUMLearner(**SMALL).fit(demos)


def test_prop6_learner_equilibrium(leaf2):
    demos, m = leaf2
    z = np.zeros((1, 2))
    assert np.max(np.abs(m.original_velocity(z))) <= 1e-10
    assert np.max(m.original_.predict_var(z)) <= 1e-10
    assert np.all(m.velocity(z) == m.original_velocity(z))  # u(0) = 0 since grad V(0) = 0


def test_theorem1_descent_along_rollouts_on_lasa_and_stalls_only_where_v_is_flat(leaf2):
    """60 random starts in the 3x box, the paper's rho (gamma = 10), Euler at 5x the demo step, 40
    demo durations. What Theorem 1 guarantees, at every visited state: the corrected field meets
    (47a), grad V . f <= -rho(x); V decreases up to the Euler error (a rise within the gradient's
    change over the step); nothing diverges. Reaching the goal in a given time it does not
    guarantee: rho of eq. (57) scales with |grad V|, so where the fitted V is nearly flat away from
    the goal a start creeps. So every start must reach 0.1 x_M or end where V is numerically flat,
    |grad V| |x| / V < 1e-3. Which happens depends on the fit's last bits: on an Intel Xeon
    (AVX-512) all 60 reached; on an AMD EPYC (AVX2) this fit has a near-critical point of V
    48.6 mm from the goal (|grad V| ~ 1e-5, |grad V| |x| / V ~ 2e-5) where 15 starts end
    (docs/neum.md). Not 0.01 x_M for the others: a start that passes the goal meets o(x) pointing
    away from it, the correction keeps only the rho-descent, and rho ~ |x|^2 near 0 (eq. 57)."""
    demos, m = leaf2
    lo, hi = demos.box(3.0)
    X0 = np.random.default_rng(0).uniform(lo, hi, size=(60, 2))
    res = rollout(m, X0, 5 * demos[0].dt, 8 * demos[0].T, tol=0.1 * demos.x_max)
    counts = res.counts()
    assert counts["diverged"] == 0 and counts["nonfinite"] == 0, counts
    X = res.path.reshape(-1, 2)
    G = m.energy_.grad(X)
    rho = m.ds_.rho(X, G)
    descent = np.sum(G * m.velocity(X), axis=1)
    assert np.all(descent <= -rho + 1e-9 * np.abs(rho).max())  # (47a) wherever the path went
    # V decreases up to the Euler error: V(x + dx) - V(x) = grad V(x) . dx + the integral of
    # (grad V(x + t dx) - grad V(x)) . dx, where grad V(x) . dx = dt grad V . f < 0; a rise must
    # come from the gradient's change over the step, bounded here by its secant |dG| |dx|
    V = m.energy_.energy(X).reshape(-1, 60)
    dV = np.diff(V, axis=0)
    step = np.linalg.norm(np.diff(res.path, axis=0), axis=2)
    dG = np.linalg.norm(np.diff(G.reshape(-1, 60, 2), axis=0), axis=2)
    assert np.all(dV <= dG * step + 1e-12 * V.max())
    end = res.path[-1]
    short = np.linalg.norm(end, axis=1) > 0.1 * demos.x_max
    flatness = (np.linalg.norm(m.energy_.grad(end), axis=1) * np.linalg.norm(end, axis=1)
                / m.energy_.energy(end))
    assert np.all(flatness[short] < 1e-3), (counts, flatness[short])
    assert counts["reached"] + counts["running"] == 60


def test_theorem1_rollouts_reach_goal_on_joint7d():
    demos = load_case("Joint7D", "paper")
    m = NEUMLearner(**SMALL).fit(demos)
    lo, hi = demos.box(3.0)
    X0 = np.random.default_rng(1).uniform(lo, hi, size=(40, 7))
    res = rollout(m, X0, 5 * demos[0].dt, 5 * demos[0].T, tol=0.02 * demos.x_max)
    assert res.counts()["reached"] == 40, res.counts()


def test_theorem1_position_constraint_set_is_invariant():
    """Rollouts that enter {x^T P x <= r^2} never pass the softened band's outer edge (Remark 2:
    (47b) holds at every Euler step inside the band, so x^T P x can grow by O(dt^2) only);
    P = diag(1, 1, 0), r = 0.1, eta = 0.1 (Fig. 17g). The original DS is made adversarial (an
    outward push in x1, x2 added to the GPR) so that without (47b) the rollouts do leave."""
    demos = load_case("Assembly3D", "paper")
    P = np.diag([1.0, 1.0, 0.0])
    r, eta = 0.1, 0.1
    m = NEUMLearner(**SMALL).fit(demos)

    def push(X):
        return m.original_.predict(X) + 2.0 * X @ P

    rho = rho_paper(demos.x_max, demos.v_max, 10.0)
    on = CLFCorrectedDS(push, m.energy_, rho, PositionConstraint(P, r, eta))
    off = CLFCorrectedDS(push, m.energy_, rho)
    rng = np.random.default_rng(2)
    U = rng.normal(size=(40, 3)) * [1, 1, 0]
    X0 = U / np.linalg.norm(U, axis=1, keepdims=True) * r * rng.uniform(0.2, 0.99, (40, 1))
    X0[:, 2] = rng.uniform(0.0, 0.3, 40)  # start inside the cylinder at heights up to 0.3 m
    for ds, stays in [(on, True), (off, False)]:
        res = rollout(ds, X0, demos[0].dt, 1500)
        q = np.einsum("tni,ij,tnj->tn", res.path, P, res.path)
        assert (q.max() <= (1 + eta) * r**2) == stays, q.max() / r**2
    # the learner itself with the constraint switched on: same guarantee from its own field
    mc = NEUMLearner(**SMALL, P=P, r_thres=r, eta=eta).fit(demos)
    res = rollout(mc, X0, demos[0].dt, 1500)
    q = np.einsum("tni,ij,tnj->tn", res.path, P, res.path)
    assert q.max() <= (1 + eta) * r**2


def test_learner_records_fit_info_and_exposes_energy(leaf2):
    _, m = leaf2
    assert isinstance(m.energy_, NEUMEnergy)
    info = m.fit_info_
    assert {"energy", "gpr", "time", "objective"} <= set(info)
    assert info["gpr"]["n_points"] == 300


@pytest.mark.parametrize("rho", ["paper", "constant", "linear"])
def test_control_step_equals_velocity_at_single_points(rho):
    """The fused one-point control step is the same field as the batched velocity."""
    import dsbench

    demos = load_case("Leaf_2", "paper")
    m = dsbench.get_method("neum", energy__d_H=4, energy__maxiter=60, gpr_max_points=200, rho=rho,
                           random_state=0).fit(demos)
    lo, hi = demos.box(2.0)
    X = np.random.default_rng(0).uniform(lo, hi, size=(50, 2))
    X = np.vstack([X, demos[0].pos[::100], np.zeros((1, 2))])
    V = m.velocity(X)
    S = np.stack([m.control_step(x) for x in X])
    np.testing.assert_allclose(S, V, rtol=1e-9, atol=1e-9 * np.abs(V).max())
    import pickle

    assert np.allclose(pickle.loads(pickle.dumps(m)).velocity(X[:3]), V[:3])  # picklable


def test_n_init_keeps_the_best_of_its_seeded_starts():
    demos = load_case("TinySpiral2D", "paper")
    kw = dict(d_H=4, solver="lbfgs", maxiter=60, random_state=5)
    one = NEUMEnergy(**kw).fit(demos)
    same = NEUMEnergy(**kw, n_init=1).fit(demos)
    np.testing.assert_array_equal(one.A_, same.A_)  # n_init=1 is the single start of before
    three = NEUMEnergy(**kw, n_init=3).fit(demos)
    J = three.fit_info_["start_objectives"]
    assert len(J) == 3 and J[0] == pytest.approx(one.fit_info_["objective"], rel=1e-9, abs=1e-12)
    assert three.fit_info_["objective"] == pytest.approx(min(J), rel=1e-9, abs=1e-12)
    assert three.fit_info_["iterations_total"] >= three.fit_info_["iterations"]
    with pytest.raises(ValueError, match="n_init"):
        NEUMEnergy(n_init=0).fit(demos)
