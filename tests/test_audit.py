"""The stability / off-demo audit: planted attractors, divergence and energy minima are found;
numbers are cross-checked against hand-worked values and against the harness's own pieces."""

import numpy as np
import pytest

from dsbench import Demos, rollout
from dsbench.api.base import DSLearner, EnergyFunction, as_points
from dsbench.api.registry import get_method
from dsbench.data.catalogue import load_case
from dsbench.scoring.audit import audit, classify, energy_audit, integrate, start_points
from dsbench.scoring.evaluate import evaluate

P_SPURIOUS = np.array([2.0, 0.0])


def _demos() -> Demos:
    """Straight demos x' = -x from four starts; box(1) = [-1.5, 1.5] x [-1, 1]."""
    t = np.linspace(0.0, 5.0, 101)
    starts = [(1.5, 1.0), (-1.5, 1.0), (1.5, -1.0), (-1.5, -1.0)]
    pos = [np.exp(-t)[:, None] * np.array(s) for s in starts]
    for p in pos:
        p[-1] = 0.0
    return Demos.from_arrays(pos, dt=t[1] - t[0], name="straight")


class _Planted(DSLearner):
    """x' = -x, except in the half plane x1 > 1 where x' = -(x - p), p = (2, 0): a spurious
    attractor at p (the half plane is invariant: x1' = 2 - x1 > 0 for 1 < x1 < 2)."""

    guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})  # a false claim

    def __init__(self, mode: str = "attractor", k: float = 1.0):
        self.mode = mode
        self.k = k

    def fit(self, demos):
        self.dim_ = demos.d
        return self

    def velocity(self, X):
        X = as_points(X, self.dim_)
        V = -self.k * X
        right = X[:, 0] > 1.0
        if self.mode == "attractor":
            V[right] = -(X[right] - P_SPURIOUS)
        elif self.mode == "diverge":
            V[right] = X[right]
        return V


class _PlantedEnergy(EnergyFunction):
    """V = |x|^2 |x - p|^2 + 0.1 |x|^2, p = (2, 0): on the x1 axis V' = 2 x1 (2 x1^2 - 6 x1 + 4.1),
    so a local minimum at x1 = (6 + sqrt(3.2)) / 4 = 1.9472 (and a saddle at 1.0528)."""

    guarantees = frozenset({"zero_at_goal", "positive_definite", "no_spurious_minimum"})  # false

    def fit(self, demos):
        self.dim_ = demos.d
        return self

    def energy(self, X):
        X = as_points(X, self.dim_)
        a, b = np.sum(X * X, 1), np.sum((X - P_SPURIOUS) ** 2, 1)
        return a * b + 0.1 * a

    def grad(self, X):
        X = as_points(X, self.dim_)
        a, b = np.sum(X * X, 1), np.sum((X - P_SPURIOUS) ** 2, 1)
        return 2 * X * b[:, None] + 2 * (X - P_SPURIOUS) * a[:, None] + 0.2 * X


FAST = {"n_energy_sample": 300, "n_energy_starts": 8, "n_ivp": 2, "field_n": 10}


def _rows(rows, check):
    return [r for r in rows if r["check"] == check]


def test_stable_linear_learner_passes_every_check():
    demos = load_case("TinySpiral2D", "paper")
    m = get_method("linear").fit(demos)
    rows, arr = audit(m, demos, seed=1, horizon=5.0, **FAST)
    assert all(r["status"] == "ok" for r in rows)
    roll = _rows(rows, "rollout")
    assert sorted((r["factor"], r["dt_divisor"]) for r in roll) == [
        (f, k) for f in (1.0, 2.0, 3.0) for k in (1.0, 2.0)]
    for r in roll:
        assert r["n_starts"] == 49 + 30 and r["n_reached"] == r["n_starts"]
        assert r["share_reached"] == 1.0 and not r["claim_violated"]
        assert 0 < r["t_reach_median_rel"] <= r["t_reach_p90_rel"] < 5.0
    # a larger box takes longer to reach the goal (x' = A x contracts every start the same way)
    med = {r["factor"]: r["t_reach_median_rel"] for r in roll if r["dt_divisor"] == 1.0}
    assert med[1.0] < med[2.0] < med[3.0]
    (summ,) = _rows(rows, "stability_summary")
    assert summ["n_failed_fine"] == 0 and not summ["claim_unmet_in_horizon"]
    (vd,) = _rows(rows, "vdot")
    assert vd["n_vdot_nonneg"] == 0
    (em,) = _rows(rows, "energy_minima")
    assert em["n_minima"] == 0
    assert em["grad_ratio_min"] == pytest.approx(2.0)  # V = |x|^2: |grad V| / |x| = 2 everywhere
    assert arr["starts"].shape == (3 * 79, 2) and arr["class_dt1"].shape == (3 * 79,)
    assert arr["field_velocity"].shape == (10, 10, 2)


def test_time_to_goal_matches_the_closed_form():
    """x' = -x from |x0| reaches |x| <= tol after ceil(log(|x0|/tol) / -log(1 - dt)) Euler steps."""
    demos = _demos()
    m = _Planted(mode="none").fit(demos)
    X0, _ = start_points(demos, 2.0, 3, 5, np.random.default_rng(0))
    dt, tol = demos[0].dt, 0.01 * demos.x_max
    XT, st, steps = integrate(m, X0, dt, 5000, tol, 1e6, chunk=37)
    with np.errstate(divide="ignore"):  # the grid's centre is the goal: 0 steps
        expect = np.ceil(np.log(np.linalg.norm(X0, axis=1) / tol) / -np.log1p(-dt))
    np.testing.assert_array_equal(steps, np.maximum(expect, 0))
    assert set(st) == {"reached"}


def test_chunked_integration_equals_one_rollout():
    demos = load_case("TinySpiral2D", "paper")
    m = get_method("linear").fit(demos)
    X0, _ = start_points(demos, 3.0, 4, 6, np.random.default_rng(3))
    XT, st, _ = integrate(m, X0, 0.05, 333, None, 1e9, chunk=50)
    ref = rollout(m, X0, 0.05, 333, diverge_radius=1e9)
    np.testing.assert_allclose(XT, ref.final, rtol=0, atol=1e-12)
    assert list(st) == list(ref.status)


def test_planted_spurious_attractor_is_found():
    demos = _demos()
    m = _Planted().fit(demos)
    rows, arr = audit(m, demos, seed=0, horizon=4.0, **FAST)
    for r in _rows(rows, "rollout"):
        mask = arr["start_factor"] == r["factor"]
        right = arr["starts"][mask, 0] > 1.0  # exactly these starts are attracted to p
        assert r["n_stalled"] == int(right.sum()) > 0
        assert r["n_reached"] == int((~right).sum())
        assert r["fail_dist_median"] == pytest.approx(2.0, abs=1e-3)
        assert r["claim_unmet_in_horizon"] and not r["claim_violated"]
    stalled = arr["stalled_starts"]
    assert np.all(stalled[:, 0] > 1.0)
    ends = arr["final_dt1"][arr["class_dt1"] == "stalled"]
    np.testing.assert_allclose(ends, np.broadcast_to(P_SPURIOUS, ends.shape),
                               atol=1e-3)
    (ref,) = _rows(rows, "rk45_reference")
    assert ref["n_starts"] == 2 and ref["n_reached"] == 0  # not a step-size artefact
    (s,) = _rows(rows, "stability_summary")
    assert s["n_discretisation_artefacts"] == 0 and s["n_stalled_fine"] > 0


def test_divergence_violates_the_claim():
    demos = _demos()
    m = _Planted(mode="diverge").fit(demos)
    rows, arr = audit(m, demos, factors=(2.0,), horizon=4.0, **FAST)
    (r1, r2) = _rows(rows, "rollout")
    right = arr["starts"][:, 0] > 1.0
    assert r1["n_diverged"] == int(right.sum()) > 0 and r1["claim_violated"]
    (s,) = _rows(rows, "stability_summary")
    assert s["claim_violated"] and "diverge" in s["reason"]


def test_euler_artefact_is_told_from_a_real_failure():
    """x' = -k x with k dt = 3: Euler at dt multiplies |x| by |1 - 3| = 2 per step (diverges);
    at dt/2 by 0.5 (converges); RK45 converges."""
    demos = _demos()
    dt = np.mean([tr.dt for tr in demos])
    m = _Planted(mode="none", k=3.0 / dt).fit(demos)
    rows, _ = audit(m, demos, factors=(1.0,), n_grid=3, n_random=5, horizon=2.0, **FAST)
    by_k = {r["dt_divisor"]: r for r in _rows(rows, "rollout")}
    n = by_k[1.0]["n_starts"]
    assert by_k[1.0]["n_diverged"] == n - 1  # the grid's centre start is the goal itself
    assert by_k[2.0]["n_reached"] == n
    (ch,) = _rows(rows, "step_refinement")
    assert ch["n_fixed_by_finer_step"] == n - 1 and ch["share_reached_change"] > 0.8
    (ref,) = _rows(rows, "rk45_reference")
    assert ref["n_reached"] == ref["n_starts"] == 2
    (s,) = _rows(rows, "stability_summary")
    assert not s["claim_violated"] and s["n_discretisation_artefacts"] == n - 1


def test_planted_energy_minimum_is_found():
    demos = _demos()
    e = _PlantedEnergy().fit(demos)
    rows, arr = audit(e, demos, seed=0, n_energy_sample=500, n_energy_starts=16)
    (r,) = rows
    assert r["check"] == "energy_minima" and r["n_minima"] == 1 and r["claim_violated"]
    np.testing.assert_allclose(arr["energy_minima"][0], [(6 + np.sqrt(3.2)) / 4, 0.0], atol=1e-4)
    assert r["grad_ratio_min"] < 1e-3 * r["grad_ratio_demo_median"] or r["grad_ratio_min"] < 1e-6


def test_energy_audit_on_quadratic_is_clean():
    demos = _demos()
    e = get_method("quadratic", P=[[2.0, 0.0], [0.0, 1.0]]).fit(demos)
    row, arr = energy_audit(e, demos, np.random.default_rng(0), n_sample=400, n_starts=8)
    assert row["n_minima"] == 0 and len(arr["energy_minima"]) == 0
    # |grad V| / |x| = 2 |P x| / |x| lies in [2, 4] for P = diag(2, 1)
    assert 2.0 <= row["grad_ratio_min"] < 2.2 and np.all(arr["energy_grad_ratio"] <= 4.0 + 1e-12)


def test_demo_reproduction_row_matches_evaluate():
    demos = load_case("TinySpiral2D", "paper")
    m = get_method("linear").fit(demos)
    rows, _ = audit(m, demos, factors=(1.0,), n_grid=2, n_random=2, horizon=1.0, **FAST)
    (r,) = _rows(rows, "demo_reproduction")
    ev, _ = evaluate(m, demos)
    assert r["demo_sea_mean"] == pytest.approx(np.mean([e["sea"] for e in ev]), rel=1e-12)


def test_classify_hand_worked():
    st = np.array(["reached", "running", "running", "diverged"])
    out = classify(st, np.array([1.0, 1.0, 1.0, 1.0]), np.array([0.0, 1e-4, 0.5, 9.0]), 1e-3)
    assert list(out) == ["reached", "stalled", "moving", "diverged"]


@pytest.mark.parametrize("bad", [{"factors": (0.0,)}, {"horizon": -1.0}, {"n_grid": 0, "n_random": 0},
                                 {"dt_divisors": (0,)}, {"no_such_option": 1}])
def test_bad_arguments_raise(bad):
    demos = _demos()
    m = _Planted().fit(demos)
    with pytest.raises(ValueError):
        audit(m, demos, **bad)


def test_rho_linear_decay_hand_worked():
    from dsbench.models.clf import rho_linear_decay, rho_paper

    X = np.array([[3.0, 4.0], [1e-4, 0.0]])
    G = np.array([[0.0, 2.0], [1.0, 0.0]])
    r = rho_linear_decay(x_max=5.0, v_max=20.0, gamma=4.0)(X, G)
    # |G| (v_M / gamma) (1 - exp(-|x| / x_M)): |x| = 5 -> 2 * 5 * (1 - e^-1); |x| = 1e-4 -> ~ 5 * 2e-5
    np.testing.assert_allclose(r, [10 * (1 - np.exp(-1.0)), 5 * -np.expm1(-2e-5)], rtol=1e-12)
    # near the goal it decays linearly, eq. (57) quadratically: the ratio grows like 2 x_M / |x|
    rp = rho_paper(5.0, 20.0, 4.0)(X, G)
    assert r[1] / rp[1] == pytest.approx(2 * 5.0 / 1e-4, rel=1e-3)
    with pytest.raises(ValueError, match="length"):
        rho_linear_decay(5.0, 20.0, 4.0, length=-1.0)


def test_stall_freezing_needs_a_sustained_stall():
    """A start that is slow only in passing is not frozen; one slow for the whole window is."""
    demos = _demos()

    class SlowPass(_Planted):
        def velocity(self, X):  # x' = -x, 1e-4 as fast in the band 0.5 < x1 < 0.6
            X = as_points(X, self.dim_)
            band = (X[:, 0] > 0.5) & (X[:, 0] < 0.6)
            return np.where(band[:, None], -1e-4, -1.0) * X

    X0 = np.array([[1.0, 0.0], [-1.0, 0.0]])
    dt = demos[0].dt
    thr = 1e-3 * np.ones(2)
    # crossing the band takes ~ log(0.6 / 0.5) / 1e-4 = 1823 time units: slow for >> 100 steps
    _, st, _ = integrate(SlowPass().fit(demos), X0, dt, 3000, 0.01, 1e3, chunk=50, stall_speed=thr,
                         stall_steps=100)
    assert list(st) == ["stalled", "reached"]
    # with a window longer than the whole run nothing is frozen early
    _, st, _ = integrate(SlowPass().fit(demos), X0, dt, 3000, 0.01, 1e3, chunk=50, stall_speed=thr,
                         stall_steps=10**6)
    assert list(st) == ["running", "reached"]


def test_neum_rho_linear_is_rho_linear_decay():
    import copy

    from dsbench.models.clf import CLFCorrectedDS, rho_linear_decay

    demos = load_case("TinySpiral2D", "paper")
    params = {**get_method("neum").conformance_params, "rho": "linear", "random_state": 0}
    m = get_method("neum", **params).fit(demos)
    ref = copy.copy(m)
    ref.ds_ = CLFCorrectedDS(m.original_, m.energy_, rho_linear_decay(demos.x_max, demos.v_max, m.gamma))
    X = np.random.default_rng(0).normal(size=(30, 2))
    np.testing.assert_array_equal(m.velocity(X), ref.velocity(X))


class _Quadratic(EnergyFunction):
    """V = x^T P x (or, with ``bump``, V = |x|^2 exp(-|x|^2): not radially unbounded)."""

    guarantees = frozenset({"zero_at_goal", "positive_definite"})

    def __init__(self, P=None, bump: bool = False):
        self.P = P
        self.bump = bump

    def fit(self, demos):
        self.dim_ = demos.d
        return self

    def energy(self, X):
        X = as_points(X, self.dim_)
        if self.bump:
            r2 = np.sum(X * X, 1)
            return r2 * np.exp(-r2)
        return np.einsum("ni,ij,nj->n", X, self.P, X)

    def grad(self, X):
        X = as_points(X, self.dim_)
        if self.bump:
            r2 = np.sum(X * X, 1)
            return (2 * X * (1 - r2)[:, None]) * np.exp(-r2)[:, None]
        return X @ (self.P + self.P.T)


class _LinearField(DSLearner):
    """x' = A x (``bump``: x' = x outside the unit circle, -x inside), with or without an energy."""

    guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})

    def __init__(self, A=None, P=None, with_energy: bool = True, bump: bool = False):
        self.A = A
        self.P = P
        self.with_energy = with_energy
        self.bump = bump

    def fit(self, demos):
        self.dim_ = demos.d
        if self.with_energy:
            self.energy_ = _Quadratic(self.P, self.bump).fit(demos)
        return self

    def velocity(self, X):
        X = as_points(X, self.dim_)
        if self.bump:
            return np.where((np.sum(X * X, 1) > 1.0)[:, None], X, -X)
        return X @ np.asarray(self.A).T


def test_far_excursion_inside_the_start_sublevel_set_is_no_divergence():
    """x1' = -x1, x2' = c x1 - x2 with c = 100 and V = x1^2 + 1e-4 x2^2: V' < 0 everywhere
    (c^2 < 4 / 1e-4) and under Euler at dt (the discrete Lyapunov matrix is negative definite),
    yet x2 peaks near c x1(0) / e, about 55, far past 10 x the largest start norm (18). With the
    energy the audit follows the paths to the goal; without it, the radius test calls them
    diverged."""
    demos = _demos()
    A, P = np.array([[-1.0, 0.0], [100.0, -1.0]]), np.diag([1.0, 1e-4])
    m = _LinearField(A, P).fit(demos)
    rows, arr = audit(m, demos, factors=(1.0,), n_grid=3, n_random=4, horizon=4.0, **FAST)
    for r in _rows(rows, "rollout"):
        assert r["n_diverged"] == 0 and r["n_left_sublevel"] == 0 and r["n_blowup"] == 0
        assert r["share_reached"] == 1.0 and not r["claim_violated"]
    (vd,) = _rows(rows, "vdot")
    r0 = np.max(np.linalg.norm(arr["starts"], axis=1))
    assert vd["path_radius_max"] > 10 * r0 and vd["n_vdot_nonneg_paths"] == 0
    (s,) = _rows(rows, "stability_summary")
    assert not s["claim_violated"] and not s["integration_unstable"] and s["energy_test"]
    bare = _LinearField(A, P, with_energy=False).fit(demos)
    rows, _ = audit(bare, demos, factors=(1.0,), n_grid=3, n_random=4, horizon=4.0, **FAST)
    (s,) = _rows(rows, "stability_summary")
    assert s["n_diverged_fine"] > 0 and s["claim_violated"]


def test_too_stiff_for_euler_is_told_from_a_false_claim():
    """x' = -k x, V = |x|^2 (V' = -2k|x|^2 < 0): with k dt = 30, Euler multiplies |x| by 29, 14
    and 2 per step at dt, dt/2 and dt/10, so every start leaves its sublevel set at each step
    tried: integration_unstable, not claim_violated. With k dt = 10, dt/10 lands on the goal in
    one step: a discretisation artefact that the refinement removes."""
    demos = _demos()
    dt = np.mean([tr.dt for tr in demos])
    for kdt, unstable in ((30.0, True), (10.0, False)):
        m = _LinearField(-kdt / dt * np.eye(2), np.eye(2)).fit(demos)
        rows, _ = audit(m, demos, factors=(1.0,), n_grid=3, n_random=4, horizon=2.0, **FAST)
        by_k = {r["dt_divisor"]: r for r in _rows(rows, "rollout")}
        n = by_k[1.0]["n_starts"]
        assert by_k[1.0]["n_diverged"] == by_k[2.0]["n_diverged"] == n - 1  # centre start = goal
        assert by_k[1.0]["n_left_sublevel"] == n - 1
        (s,) = _rows(rows, "stability_summary")
        assert s["dt_divisor_refine"] == 10.0 and not s["claim_violated"]
        assert s["integration_unstable"] is unstable
        if unstable:
            assert s["n_diverged_refined"] == n - 1 and "too stiff" in s["reason"]
        else:
            assert s["n_fixed_by_refine"] == n - 1 and s["n_diverged_refined"] == 0
        assert all(r["integration_unstable"] is unstable for r in by_k.values())


def test_escape_to_infinity_with_falling_energy_violates_the_claim():
    """V = |x|^2 exp(-|x|^2) falls along x' = x outside the unit circle (V' < 0 for |x| > 1):
    every start there runs off to the blow-up radius without leaving its sublevel set. V is not
    radially unbounded, so it certifies nothing: claim_violated."""
    demos = _demos()
    m = _LinearField(bump=True).fit(demos)
    rows, arr = audit(m, demos, factors=(1.0,), n_grid=3, n_random=4, horizon=4.0, **FAST)
    out = np.linalg.norm(arr["starts"], axis=1) > 1.0
    (r1, _) = _rows(rows, "rollout")
    assert r1["n_blowup"] == int(out.sum()) > 0 and r1["n_left_sublevel"] == 0
    (s,) = _rows(rows, "stability_summary")
    assert s["claim_violated"] and not s["integration_unstable"]
    assert s["n_blowup_refined"] == int(out.sum())


class _NaNShell(_LinearField):
    """x' = -k x with V = |x|^2, but the velocity is NaN on the shell 40 <= |x| <= 80."""

    def velocity(self, X):
        V = np.array(super().velocity(X), dtype=float)
        r = np.linalg.norm(as_points(X, self.dim_), axis=1)
        V[(r >= 40.0) & (r <= 80.0)] = np.nan
        return V


def test_a_start_that_goes_nonfinite_only_at_the_refined_step_is_counted():
    """k dt = 30: at dt/2 Euler multiplies |x| by 14 per step and jumps over the NaN shell from
    every grid start (|x0| = 1, 1.5 or 1.8: 14-25, then 196-353, then past the blow-up radius
    1,000 x 1.8), so they blow up; at dt/10 it doubles |x| and lands in the shell (32-64 ->
    NaN). A non-finite velocity that stays at dt/10 contradicts the claim. (The class
    "nonfinite" is longer than every class of the dt/2 pass: it must not be cut short.)"""
    demos = _demos()
    dt = np.mean([tr.dt for tr in demos])
    m = _NaNShell(-30.0 / dt * np.eye(2), np.eye(2)).fit(demos)
    res = audit(m, demos, factors=(1.0,), n_grid=3, n_random=0, horizon=2.0, **FAST)
    (s,) = _rows(res.rows, "stability_summary")
    assert s["n_diverged_fine"] == 8 and s["n_blowup_refined"] == 0
    assert s["n_nonfinite_refined"] == s["n_diverged_refined"] == 8
    # only the starts that RK45 (the continuous-time flow) brings home count as step artefacts
    (ref,) = _rows(res.rows, "rk45_reference")
    assert s["claim_violated"] and s["n_discretisation_artefacts"] == ref["n_euler_failures_reached"] == 2
    assert list(res.refined.classes).count("nonfinite") == 8


class _Counted(_Planted):
    """_Planted that records the batch size of every velocity call."""

    def velocity(self, X):
        self.calls_.append(len(as_points(X, self.dim_)))
        return super().velocity(X)


def test_settled_starts_cost_nothing_and_every_box_advances_as_one_batch():
    """Without an energy and without stall freezing, one pass costs one velocity call per Euler
    step for the starts of all three boxes together, each start evaluated once per step it
    took: reached and blown-up starts are not integrated on (plus one call at the starts and
    one at the ends for the speeds)."""
    demos = _demos()
    m = _Counted(mode="diverge").fit(demos)
    m.calls_ = []
    res = audit(m, demos, factors=(1.0, 2.0, 3.0), n_grid=3, n_random=4, horizon=2.0,
                dt_divisors=(1,), n_ivp=0, demo_reproduction=False, field_n=0,
                freeze_stalled=False, chunk=37, refine_divisor=1.0)  # no dt/10 pass here
    (p,) = res.passes
    n = len(p.steps)
    assert set(p.classes) == {"reached", "diverged"} and p.steps.max() < p.n_steps
    assert len(m.calls_) == p.steps.max() + 2
    assert sum(m.calls_) == p.steps.sum() + 2 * n
    assert all(r["audit_time"] == res.seconds > 0 for r in res.rows)


def test_stalled_and_reached_starts_stop_costing_with_an_energy_and_stall_freezing():
    """With an energy and stall freezing: every step of a pass is one velocity call on all the
    starts still running (three boxes together), a start costs one point per step it took, and
    the stall checks cost one point per start still running at each chunk boundary: the starts
    stalled at the spurious attractor (2, 0) are frozen and cost nothing afterwards. The energy
    is evaluated on path states, never the velocity."""
    from dsbench.scoring.audit import audit_setting, euler_pass, start_set

    demos = _demos()

    class WithEnergy(_Counted):
        def fit(self, demos):
            super().fit(demos)
            self.energy_ = _PlantedEnergy().fit(demos)
            return self

    m = WithEnergy(mode="attractor").fit(demos)
    m.calls_ = []
    setting = audit_setting(m, demos, 0, (1.0, 2.0, 3.0), 3, 4, 4.0, {"chunk": 37})
    starts = start_set(m, demos, setting, np.random.default_rng(0), has_energy=True)
    m.calls_ = []
    p = euler_pass(m, starts, setting, 1.0, m.energy_)
    classes, steps = p.classes, p.steps
    assert {"reached", "stalled"} <= set(classes) and steps.max() < p.n_steps
    chunk = 37
    boundaries = range(chunk, p.n_steps, chunk)
    stalled = p.end_status == "stalled"
    running_at = [int(np.sum((steps > b) | (stalled & (steps == b)))) for b in boundaries]
    running_at = [r for r in running_at if r]
    n = len(steps)
    assert sum(m.calls_) == steps.sum() + sum(running_at) + n  # + the speeds at the ends
    assert len(m.calls_) == steps.max() + len(running_at) + 1
    at_goal = int(np.sum(steps == 0))  # the grids' centres are the goal: reached at step 0
    assert at_goal == 3 and m.calls_[0] == n - at_goal  # every other start of every box: one call


class _OwnStep(_Counted):
    """_Counted with a one-point path of its own (counted apart in ``points_``), as the learners
    with compiled steps have; the same arithmetic as ``velocity``, so the results are equal."""

    def _one_point_step(self):
        def step(x):
            self.points_.append(1)
            return _Planted.velocity(self, np.asarray(x, dtype=float)[None])[0]
        return step


def test_the_last_few_running_starts_and_the_rk45_reference_step_through_the_one_point_path():
    """With ``point_steps_up_to=5`` an Euler step with at most 5 starts running evaluates them
    one by one through the learner's own one-point path, and the RK45 reference evaluates
    through it too; every class, step count, end state and reference row is as with batched
    calls, and no batched call is left with 5 points or fewer."""
    demos = _demos()
    kw = dict(factors=(1.0, 2.0, 3.0), n_grid=3, n_random=4, horizon=2.0, dt_divisors=(1,), n_ivp=2,
              demo_reproduction=False, field_n=0, freeze_stalled=False, chunk=37, refine_divisor=1.0)
    ref = _Counted(mode="diverge").fit(demos)
    ref.calls_ = []
    r0 = audit(ref, demos, point_steps_up_to=0, **kw)
    m = _OwnStep(mode="diverge").fit(demos)
    m.calls_, m.points_ = [], []
    r1 = audit(m, demos, point_steps_up_to=5, **kw)
    (p0,), (p1,) = r0.passes, r1.passes
    np.testing.assert_array_equal(p1.final, p0.final)
    assert list(p1.classes) == list(p0.classes) and list(p1.steps) == list(p0.steps)
    def ivp_rows(res):  # NaN-safe, without the timing
        return repr([{k: v for k, v in r.items() if k != "audit_time"}
                     for r in _rows(res.rows, "rk45_reference")])

    assert ivp_rows(r1) == ivp_rows(r0) and "RK45" in ivp_rows(r0)
    n = len(p1.steps)
    running = [int(np.sum(p1.steps >= k)) for k in range(1, p1.steps.max() + 1)]
    assert min(running) <= 5 < max(running)  # both paths are exercised
    assert m.calls_ == [n] + [r for r in running if r > 5] + [n]  # speeds at the starts and ends
    ivp_calls = len(ref.calls_) - len(running) - 2  # the reference's one-point velocity calls
    assert ivp_calls > 0 and set(ref.calls_[len(running) + 2:]) == {1}
    assert len(m.points_) == sum(r for r in running if r <= 5) + ivp_calls


class _PlantedEnergyTogether(_PlantedEnergy):
    """_PlantedEnergy with V and grad V from one call, counting the calls of each kind."""

    def fit(self, demos):
        super().fit(demos)
        self.calls_ = {"energy": 0, "grad": 0, "both": 0}
        return self

    def energy(self, X):
        self.calls_["energy"] += 1
        return super().energy(X)

    def grad(self, X):
        self.calls_["grad"] += 1
        return super().grad(X)

    def energy_and_grad(self, X):
        self.calls_["both"] += 1
        return _PlantedEnergy.energy(self, X), _PlantedEnergy.grad(self, X)


def test_the_minimum_search_takes_v_and_its_gradient_from_one_call_where_the_energy_has_it():
    """L-BFGS-B ends where it ends with separate V and grad V calls, to the bit (the same points
    are evaluated), finds the planted minimum at x1 = 1.9472, and asks one ``energy_and_grad`` per
    point instead of one ``energy`` and one ``grad``."""
    from dsbench.scoring.energy import local_minimisation_ends

    demos = _demos()
    starts = np.array([[1.8, 0.1], [1.2, -0.6], [-1.0, 0.5]])
    apart = _PlantedEnergy().fit(demos)
    together = _PlantedEnergyTogether().fit(demos)
    ends = local_minimisation_ends(apart, starts, scale=2.0, value_scale=3.0)
    ends_together = local_minimisation_ends(together, starts, scale=2.0, value_scale=3.0)
    np.testing.assert_array_equal(ends_together, ends)
    np.testing.assert_allclose(ends[0], [(6 + np.sqrt(3.2)) / 4, 0.0], atol=1e-6)
    assert together.calls_["energy"] == together.calls_["grad"] == 0 and together.calls_["both"] > 3
