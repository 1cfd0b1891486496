"""The faster fit paths give the results of the code they replaced (docs/performance.md, "Fit time
of every learner"): each reference below is the replaced code, verbatim."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import expit

from dsbench.plugins import nilc
from dsbench.plugins.nilc import NILC, NILCDS, SCREEN_BLOCK


# --- the replaced NILC code ----------------------------------------------------------------------
def energy_screen_reference(e: NILC, C: np.ndarray, w: np.ndarray):
    """NILC.fit's screening over all candidates at once (float32)."""
    A32, w32 = e.A_.astype(np.float32), w.astype(np.float32)
    sc = expit(C.astype(np.float32) @ A32.T + e.b_.astype(np.float32))
    Lc = (sc @ w32).astype(float)
    Gc = (((sc * (1 - sc)) * w32) @ A32).astype(float)
    cos_neg = -np.sum(Gc * C, axis=1) / np.maximum(
        np.linalg.norm(Gc, axis=1) * np.linalg.norm(C, axis=1), 1e-300)
    return Lc, cos_neg


def ds_cosines_reference(m: NILCDS, C: np.ndarray) -> np.ndarray:
    """NILCDS.fit's check of a round over all candidates at once (float64)."""
    gL = m.energy_.grad(C * m.scale_)
    F = m._h(C) @ m.W_.T
    return np.sum(gL * F, axis=1) / np.maximum(np.linalg.norm(gL, axis=1) * np.linalg.norm(F, axis=1),
                                               1e-300)


def ds_round_reference(m: NILCDS, C: np.ndarray) -> tuple[float, int]:
    cos = ds_cosines_reference(m, C)
    return float(np.mean(cos < 0)), int(np.argmax(cos))


# --- random models with the fitted attributes -----------------------------------------------------
def random_energy(rng, d: int, R: int = 100, scale: float = 30.0) -> NILC:
    e = NILC(n_hidden=R)
    e.A_ = rng.normal(0.0, 3.0, size=(R, d))
    e.b_ = rng.normal(0.0, 0.1, size=R)
    e.w_ = rng.normal(size=R)
    e.scale_, e.dim_ = scale, d
    return e


def random_ds(rng, d: int, R: int = 100, scale: float = 30.0) -> NILCDS:
    m = NILCDS(n_hidden=R)
    m.energy_ = random_energy(rng, d, R, scale)
    m.Win_ = rng.normal(0.0, 3.0, size=(R, d))
    m.bh_ = rng.normal(0.0, 1.0, size=R)
    m.W_ = rng.normal(size=(d, R))
    m.scale_, m.vscale_, m.dim_ = scale, 5.0, d
    return m


N_CANDIDATES = 20_000  # past the BLAS's small-matrix size, as the default 1e5 (nilc.SCREEN_BLOCK)


@pytest.mark.parametrize("d", [2, 7])
def test_blocked_energy_screen_is_bit_identical(d):
    rng = np.random.default_rng(d)
    e = random_energy(rng, d)
    C = rng.uniform(-1.0, 1.0, size=(N_CANDIDATES, d))
    w = rng.normal(size=len(e.b_))
    Lc, cos_neg = e._screen(C, w)
    L_ref, cos_ref = energy_screen_reference(e, C, w)
    assert np.array_equal(Lc, L_ref) and np.array_equal(cos_neg, cos_ref)


@pytest.mark.parametrize("d", [2, 3, 7])
def test_blocked_ds_cosines_are_bit_identical(d):
    rng = np.random.default_rng(10 + d)
    m = random_ds(rng, d)
    C = rng.uniform(-1.0, 1.0, size=(N_CANDIDATES, d))
    cos, err = m._decrease_cosines(C)
    assert np.array_equal(cos, ds_cosines_reference(m, C))
    assert np.all(err > 0)


def test_fast_sigmoid_is_within_the_assumed_ulps():
    z = np.random.default_rng(0).normal(0.0, 4.0, size=50_000)
    fast = nilc._fast_sigmoid(z.copy())
    assert np.max(np.abs(fast - expit(z))) <= 8 * np.finfo(float).eps


@pytest.mark.parametrize("seed", range(6))
def test_round_check_decides_as_the_exact_screen(seed):
    """Share and most violating candidate equal those of scipy's sigmoid on every candidate,
    also with W drawn so that many cosines are near 0 (W nearly orthogonal to grad L)."""
    rng = np.random.default_rng(100 + seed)
    d = (2, 3, 7)[seed % 3]
    m = random_ds(rng, d)
    C = rng.uniform(-1.0, 1.0, size=(3 * SCREEN_BLOCK + 17, d))
    if seed >= 3:  # f nearly tangent to the level sets: cosines crowd around 0
        m.W_ *= 1e-3
        m.W_[:, :5] += rng.normal(size=(d, 5))
    assert m._round_check(C) == ds_round_reference(m, C)


def test_round_check_survives_a_perturbed_fast_sigmoid(monkeypatch):
    """Errors up to the bound's 8 eps in the screening sigmoid never change a decision; and the
    exact recomputation touches few candidates."""
    rng = np.random.default_rng(7)
    m = random_ds(rng, 2)
    C = rng.uniform(-1.0, 1.0, size=(20_000, 2))
    eps = np.finfo(float).eps
    for sign in (1.0, -1.0):
        monkeypatch.setattr(nilc, "_fast_sigmoid", lambda z, s=sign: expit(z) + s * 4 * eps)
        assert m._round_check(C) == ds_round_reference(m, C)
    cos, err = m._decrease_cosines(C, nilc._fast_sigmoid)
    top = int(np.argmax(cos))
    doubt = (np.abs(cos) <= err) | (cos + err >= cos[top] - err[top])
    assert doubt.sum() < 0.01 * len(C)


def test_nilc_ds_fit_is_bit_identical_to_the_unblocked_screen(monkeypatch):
    """A whole fit (candidate rounds of the energy and of the DS) against the replaced code."""
    import dsbench

    demos = dsbench.load_case("BendedLine", "paper")
    params = dict(n_hidden=30, n_candidates=2 * SCREEN_BLOCK + 5, max_rounds=4, n_initial=20,
                  energy=NILC(objective="own", n_hidden=30, n_candidates=2 * SCREEN_BLOCK + 5,
                              max_rounds=4, audit_points=400))
    new = NILCDS(**params).fit(demos)
    monkeypatch.setattr(NILC, "_screen", energy_screen_reference)
    monkeypatch.setattr(NILCDS, "_round_check", ds_round_reference)
    ref = NILCDS(**params).fit(demos)
    assert new.fit_info_["rounds"] == ref.fit_info_["rounds"]
    assert np.array_equal(new.energy_.w_, ref.energy_.w_)
    assert np.array_equal(new.W_, ref.W_) and np.array_equal(new.U_, ref.U_)


# --- SDS-EF: one autograd node for cos and sin ----------------------------------------------------
class _PlainCosSin:
    """The replaced code: torch's own cos and sin nodes."""

    @staticmethod
    def apply(z):
        import torch

        return torch.cos(z), torch.sin(z)


def test_cos_sin_node_gives_torchs_values_and_gradients_to_the_bit():
    import torch

    from dsbench.plugins.sds_ef import _cos_sin

    gen = torch.Generator().manual_seed(0)
    z0 = 3.0 * torch.randn(300, 50, generator=gen, dtype=torch.float64)
    wc, ws = torch.randn(50, 2, generator=gen, dtype=torch.float64), torch.randn(50, 2, generator=gen,
                                                                                  dtype=torch.float64)
    out = []
    for node in (_cos_sin(torch), _PlainCosSin):
        z = z0.clone().requires_grad_(True)
        c, s = node.apply(z)
        loss = torch.sum(torch.tanh(c @ wc) * (s @ ws))
        (g,) = torch.autograd.grad(loss, z)
        out.append((c.detach(), s.detach(), g))
    assert all(torch.equal(a, b) for a, b in zip(*out))


@pytest.mark.parametrize("case", ["BendedLine", "Joint7D"])
def test_sds_ef_fit_is_bit_identical_to_torchs_cos_and_sin(case, monkeypatch):
    import dsbench
    from dsbench.plugins import sds_ef

    demos = dsbench.load_case(case, "paper")
    X = demos.ds_data()[0][:40]
    new = dsbench.get_method("sds-ef", n_layers=4, n_features=16, max_iter=10).fit(demos)
    monkeypatch.setattr(sds_ef, "_cos_sin", lambda torch: _PlainCosSin)
    ref = dsbench.get_method("sds-ef", n_layers=4, n_features=16, max_iter=10).fit(demos)
    assert new.fit_info_["objective"] == ref.fit_info_["objective"]
    assert np.array_equal(new.velocity(X), ref.velocity(X))
