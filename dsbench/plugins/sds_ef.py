"""SDS-EF: Euclideanizing flows (Rana, Li, Ratliff, Boots et al., L4DC 2020), in torch (float64).

A learned diffeomorphism phi of R^d, a composition of L affine coupling layers (RealNVP),

    y = x * exp(s_k(m_k * x)) + t_k(m_k * x),    s_k, t_k zero on the kept coordinates m_k,

whose scale and translation nets are random-Fourier-feature regressions (the authors' choice):
s_k(z) = A_k cos(Omega_k z + beta_k), Omega_k ~ N(0, 1 / sigma^2) and beta_k ~ U(0, 2 pi) drawn
once and kept fixed, A_k learned (zero at the start, so phi starts as the identity). Masks
alternate between the even and the odd coordinates. With psi(x) = phi(x) - phi(0) (the goal is
the origin, so psi(0) = 0 exactly), the pulled-back gradient flow of |y|^2 / 2 is

    f(x) = -J_psi(x)^{-1} psi(x)                               (natural gradient descent),

optionally times a learned positive speed s(x) = exp(h(x)) (``speed="learned"``, the authors'
code). Along f, V(x) = |psi(x)|^2 obeys dV/dt = 2 psi^T J_psi f = -2 s(x) |psi(x)|^2 (times
v_max / x_max in the demos' units of time).

What the construction certifies. Each coupling layer is a bijection of R^d onto R^d (for fixed
kept coordinates the others undergo a one-dimensional affine map with slope exp(s) > 0; its
inverse x_u = (y_u - t) exp(-s) is explicit) and smooth with a smooth inverse, so psi is a
diffeomorphism of R^d onto all of R^d, hence proper: |psi(x)| -> infinity as |x| -> infinity.
Therefore V > 0 away from 0, V(0) = 0, grad V = 2 J_psi^T psi vanishes only at 0 (J_psi is
invertible), V is radially unbounded with compact sublevel sets, and dV/dt < 0 away from 0: the
origin is globally asymptotically stable (in latent coordinates y(t) = y(0) exp(-t) when s = 1).
V is not certified to increase along rays.

Scaling: positions are divided by the largest demo norm (x_max) and velocities by v_max, so
``sigma`` is in units of x_max. Training: full-batch L-BFGS (strong-Wolfe line search) on the
mean squared velocity error, on one torch thread (the caller's thread count is restored).
Jacobians are computed in closed form layer by layer (chain rule), not by autograd.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np

from dsbench.api.base import DSLearner, EnergyFunction, as_points
from dsbench.api.params import NON_NEGATIVE, POSITIVE, POSITIVE_INT, StrOptions, check_layer_sizes
from dsbench.api.registry import register
from dsbench.plugins.icnn import _mlp

__all__ = ["SDSEF", "FlowEnergy"]

SPEEDS = ("none", "learned")


def _torch():
    import torch

    return torch


@contextmanager
def _one_thread(torch):
    """Run on one torch thread and restore the caller's setting (small dense problems)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def _partition(d: int, n_layers: int) -> list[tuple[list[int], list[int]]]:
    """(kept, moved) coordinates of each layer: odd coordinates kept first, then even, alternating."""
    out = []
    for k in range(int(n_layers)):
        kept = [j for j in range(d) if j % 2 == (1 - k % 2)]
        out.append((kept, [j for j in range(d) if j not in kept]))
    return out


def build_flow(d: int, n_layers: int, n_features: int, sigma: float, gen, torch) -> dict:
    """Per layer k: fixed random features (``Om_s{k}``, ``be_s{k}`` for the scale net, ``Om_t{k}``,
    ``be_t{k}`` for the translation net; Omega only over the kept coordinates, the others are
    masked out) and zero learned output weights ``A_s{k}``, ``A_t{k}`` (moved coordinates x F)."""
    F = int(n_features)
    p: dict = {"d": d, "layers": _partition(d, n_layers)}
    for k, (kept, moved) in enumerate(p["layers"]):
        for net in ("s", "t"):
            p[f"Om_{net}{k}"] = torch.randn(F, len(kept), generator=gen, dtype=torch.float64) / sigma
            p[f"be_{net}{k}"] = 2.0 * np.pi * torch.rand(F, generator=gen, dtype=torch.float64)
            p[f"A_{net}{k}"] = torch.zeros(len(moved), F, dtype=torch.float64)
    return p


def learned_keys(p: dict) -> list[str]:
    return [f"A_{net}{k}" for k in range(len(p["layers"])) for net in ("s", "t")]


def _scale_shift(p: dict, k: int, Xk, want_sin: bool, torch):
    """s_k, t_k at the kept coordinates Xk (n, |kept|): RFF regressions A cos(Om z + be)."""
    out = []
    for net in ("s", "t"):
        arg = Xk @ p[f"Om_{net}{k}"].T + p[f"be_{net}{k}"]
        if want_sin:
            cos, sin = _cos_sin(torch).apply(arg)
        else:
            cos, sin = torch.cos(arg), None
        out.append(cos @ p[f"A_{net}{k}"].T)
        out.append(sin)
    return out


_COS_SIN = None


def _cos_sin(torch):
    """(cos z, sin z) as one autograd node whose backward reuses both values: d cos = -sin dz,
    d sin = cos dz. torch's own cos and sin nodes recompute sin z and cos z in their backward;
    the products are the same (grad * -sin z, grad * cos z, summed), so are the bits
    (tests/test_fit_speed.py), for two fewer trigonometric passes per feature map."""
    global _COS_SIN
    if _COS_SIN is None:
        class CosSin(torch.autograd.Function):
            @staticmethod
            def forward(ctx, z):
                c, s = torch.cos(z), torch.sin(z)
                ctx.save_for_backward(c, s)
                return c, s

            @staticmethod
            def backward(ctx, gc, gs):
                c, s = ctx.saved_tensors
                out = None if gc is None else gc * -s
                if gs is not None:
                    out = gs * c if out is None else out + gs * c
                return out

        _COS_SIN = CosSin
    return _COS_SIN


def _feature_jacobian(p: dict, net: str, k: int, sin_arg, torch):
    """d(net_k)_i / d(kept)_j = -sum_f A[i, f] sin(arg)_f Om[f, j], (n, |moved|, |kept|), as one
    matrix product with C[f, (i, j)] = A[i, f] Om[f, j]."""
    A, Om = p[f"A_{net}{k}"], p[f"Om_{net}{k}"]
    C = (A.T[:, :, None] * Om[:, None, :]).reshape(A.shape[1], -1)
    return -(sin_arg @ C).reshape(-1, A.shape[0], Om.shape[1])


def flow_forward(p: dict, X, want_jac: bool, torch):
    """phi(X) (n, d) and, if asked, J_phi(X) (n, d, d), composed layer by layer:
    y_moved = x_moved exp(s(x_kept)) + t(x_kept), y_kept = x_kept;
    J_k = [[I, 0], [diag(x_moved exp(s)) Ds + Dt, diag(exp(s))]] in (kept, moved) blocks."""
    n, d = X.shape
    J = torch.eye(d, dtype=X.dtype).expand(n, d, d) if want_jac else None
    for k, (kept, moved) in enumerate(p["layers"]):
        if not moved:
            continue
        ik, im = _index(kept, torch), _index(moved, torch)
        Xk, Xm = X.index_select(1, ik), X.index_select(1, im)
        s, sin_s, t, sin_t = _scale_shift(p, k, Xk, want_jac, torch)
        es = torch.exp(s)
        if want_jac:
            B = (Xm * es)[:, :, None] * _feature_jacobian(p, "s", k, sin_s, torch) \
                + _feature_jacobian(p, "t", k, sin_t, torch)
            dJ = B @ J.index_select(1, ik) + (es - 1.0)[:, :, None] * J.index_select(1, im)
            J = J.index_add(1, im, dJ)
        X = X.index_add(1, im, Xm * (es - 1.0) + t)
    return X, J


_INDEX: dict = {}


def _index(cols: list[int], torch):
    """The index tensor of ``cols``, made once per column list (read-only)."""
    key = tuple(cols)
    if key not in _INDEX:
        _INDEX[key] = torch.tensor(cols, dtype=torch.long)
    return _INDEX[key]


def flow_inverse(p: dict, Y, torch):
    """phi^{-1}(Y): layers in reverse, x_moved = (y_moved - t(y_kept)) exp(-s(y_kept))."""
    for k in reversed(range(len(p["layers"]))):
        kept, moved = p["layers"][k]
        if not moved:
            continue
        ik, im = _index(kept, torch), _index(moved, torch)
        Ym = Y.index_select(1, im)
        s, _, t, _ = _scale_shift(p, k, Y.index_select(1, ik), False, torch)
        Y = Y.index_add(1, im, (Ym - t) * torch.exp(-s) - Ym)
    return Y


def psi_and_jacobian(p: dict, X, want_jac: bool, torch):
    """psi(X) = phi(X) - phi(0) (so psi(0) = 0) and J_psi(X) = J_phi(X)."""
    Y, J = flow_forward(p, X, want_jac, torch)
    Y0, _ = flow_forward(p, torch.zeros(1, X.shape[1], dtype=X.dtype), False, torch)
    return Y - Y0, J


def _build_speed_net(d: int, hidden: tuple[int, ...], gen, torch) -> dict:
    """h(x): tanh network to a scalar, last layer zero (s = exp(h) = 1 at the start)."""
    q = {}
    sizes = (d, *hidden, 1)
    for k in range(len(sizes) - 1):
        W = torch.randn(sizes[k + 1], sizes[k], generator=gen, dtype=torch.float64)
        q[f"A{k}"] = W / np.sqrt(sizes[k])
        q[f"c{k}"] = torch.zeros(sizes[k + 1], dtype=torch.float64)
    q[f"A{len(sizes) - 2}"] = torch.zeros(1, sizes[-2], dtype=torch.float64)
    return q


def _speed(q: dict, X, torch):
    """s(X) = exp(h(X)) > 0, (n,)."""
    return torch.exp(_mlp(q, X, torch)[:, 0])


def field_scaled(p: dict, q: dict | None, X, torch, singular_nan: bool = False):
    """f(X) = -s(X) J_psi(X)^{-1} psi(X) in scaled units, with psi (n, d). J_psi is invertible in
    exact arithmetic (module doc), but in floating point exp(s) can underflow far out and leave
    an exactly singular J; ``torch.linalg.solve`` then raises for the whole batch. With
    ``singular_nan`` (evaluation) such a row is NaN instead, the others are unchanged (the same
    LU solve, ``solve_ex`` without the error check); training keeps the error."""
    P, J = psi_and_jacobian(p, X, True, torch)
    if singular_nan:
        S, info = torch.linalg.solve_ex(J, P.unsqueeze(-1))
        S[info != 0] = float("nan")
    else:
        S = torch.linalg.solve(J, P.unsqueeze(-1))
    F = -S.squeeze(-1)
    if q is not None:
        F = F * _speed(q, X, torch)[:, None]
    return F, P


def compiled_flow(p: dict, d: int) -> tuple[tuple, np.ndarray]:
    """The fitted flow as the arrays of :func:`dsbench.models.compiled.coupling_flow` (weights
    copied from the tensors, layers zero-padded to common sizes), and phi(0)."""
    torch = _torch()
    layers = p["layers"]
    L, F = len(layers), int(p["be_s0"].shape[0])
    nk = np.array([len(k) for k, _ in layers], dtype=np.int64)
    nm = np.array([len(m) for _, m in layers], dtype=np.int64)
    kept, moved = np.zeros((L, max(nk.max(), 1)), np.int64), np.zeros((L, max(nm.max(), 1)), np.int64)
    arrays = {net: (np.zeros((L, F, kept.shape[1])), np.zeros((L, F)), np.zeros((L, moved.shape[1], F)))
              for net in ("s", "t")}
    for i, (k, m) in enumerate(layers):
        kept[i, :len(k)], moved[i, :len(m)] = k, m
        for net, (Om, be, A) in arrays.items():
            Om[i, :, :len(k)] = p[f"Om_{net}{i}"].numpy()
            be[i] = p[f"be_{net}{i}"].numpy()
            A[i, :len(m)] = p[f"A_{net}{i}"].numpy()
    args = tuple(np.ascontiguousarray(a) for a in (kept, nk, moved, nm, *arrays["s"], *arrays["t"]))
    with torch.no_grad():
        y0 = flow_forward(p, torch.zeros(1, d, dtype=torch.float64), False, torch)[0].numpy()[0].copy()
    return args, y0


class FlowEnergy(EnergyFunction):
    """V(x) = |psi(x / x_max)|^2 of a fitted SDS-EF flow; grad V = 2 J_psi^T psi / x_max.

    Built by :class:`SDSEF` (it is the flow's certificate, not trained on its own).
    """

    guarantees = frozenset({"zero_at_goal", "positive_definite", "no_spurious_minimum"})
    requires = ("torch",)

    def __init__(self, n_layers: int = 10, n_features: int = 50, sigma: float = 0.45):
        self.n_layers = n_layers
        self.n_features = n_features
        self.sigma = sigma

    def fit(self, demos, y=None):  # pragma: no cover - built by SDSEF
        raise TypeError("FlowEnergy is the certificate of a fitted sds-ef learner; fit that instead")

    def _psi(self, X, want_jac: bool):
        torch = _torch()
        X = as_points(X, self.dim_)
        Xt = torch.tensor(X / self.scale_, dtype=torch.float64)
        with torch.no_grad():
            return psi_and_jacobian(self.flow_, Xt, want_jac, torch)

    def energy(self, X) -> np.ndarray:
        """V(X) = |psi(X / x_max)|^2, (n,)."""
        self._check_fitted()
        P, _ = self._psi(X, False)
        return (P**2).sum(dim=1).numpy()

    def grad(self, X) -> np.ndarray:
        """grad V(X) = 2 J_psi^T psi / x_max, (n, d)."""
        self._check_fitted()
        return self.energy_and_grad(X)[1]

    def energy_and_grad(self, X) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        P, J = self._psi(X, True)
        G = 2.0 * (J.transpose(1, 2) @ P.unsqueeze(-1)).squeeze(-1) / self.scale_
        return (P**2).sum(dim=1).numpy(), G.numpy()

    def one_point_energy_and_grad(self):
        """V and grad V at one point by the compiled flow and Jacobian (as the learner's step):
        psi = phi(x / x_max) - phi(0), V = |psi|^2, grad V = 2 J^T psi / x_max."""
        from dsbench.models.compiled import coupling_flow
        from dsbench.models.onepoint import as_point

        self._check_fitted()
        d, sc = self.dim_, self.scale_
        args, y0 = compiled_flow(self.flow_, d)

        def energy_and_grad(x) -> tuple[float, np.ndarray]:
            Y, J = coupling_flow(as_point(x, d) / sc, *args)
            P = Y - y0
            return float(P @ P), 2.0 * (J.T @ P) / sc

        return energy_and_grad

    def psi(self, X) -> np.ndarray:
        """The latent coordinates psi(X / x_max), (n, d)."""
        self._check_fitted()
        return self._psi(X, False)[0].numpy()

    def psi_inverse(self, Y) -> np.ndarray:
        """psi^{-1}(Y) in the demos' units: x_max * phi^{-1}(Y + phi(0)), (n, d)."""
        self._check_fitted()
        torch = _torch()
        Yt = torch.tensor(as_points(Y, self.dim_, "Y"), dtype=torch.float64)
        with torch.no_grad():
            Y0, _ = flow_forward(self.flow_, torch.zeros(1, self.dim_, dtype=torch.float64), False, torch)
            return flow_inverse(self.flow_, Yt + Y0, torch).numpy() * self.scale_


@register("sds-ef")
class SDSEF(DSLearner):
    """Euclideanizing flow: f(x) = -s(x) J_psi(x)^{-1} psi(x) (Rana et al. 2020, natural gradient
    descent on |psi|^2 / 2 pulled back through an RFF coupling flow psi with psi(0) = 0).

    Hyperparameters: ``n_layers`` (coupling layers, 10), ``n_features`` (random Fourier
    features per scale / translation net, 50; the authors use 200), ``sigma`` (their length
    scale in units of x_max, 0.45), ``speed`` ("none": s = 1, the pure pulled-back flow;
    "learned": s = exp(h(x)) with h a tanh net of ``speed_hidden`` units, as in the authors'
    code), ``l2`` (weight decay, 1e-8), ``max_iter`` (L-BFGS iterations, 200),
    ``random_state``. ``energy_`` is V = |psi|^2.
    """

    guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})
    requires = ("torch",)
    conformance_params = {"n_layers": 4, "n_features": 32, "max_iter": 30}
    _parameter_constraints = {
        "n_layers": [POSITIVE_INT],
        "n_features": [POSITIVE_INT],
        "sigma": [POSITIVE],
        "speed": [StrOptions(set(SPEEDS))],
        "speed_hidden": ["array-like"],  # of positive sizes: _check_params
        "l2": [NON_NEGATIVE],
        "max_iter": [POSITIVE_INT],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        n_layers: int = 10,
        n_features: int = 50,
        sigma: float = 0.45,
        speed: str = "none",
        speed_hidden: tuple[int, ...] = (32, 32),
        l2: float = 1e-8,
        max_iter: int = 200,
        random_state: int | None = 0,
    ):
        self.n_layers = n_layers
        self.n_features = n_features
        self.sigma = sigma
        self.speed = speed
        self.speed_hidden = speed_hidden
        self.l2 = l2
        self.max_iter = max_iter
        self.random_state = random_state

    def _check_params(self) -> None:
        check_layer_sizes(type(self).__name__, "speed_hidden", self.speed_hidden)

    def fit(self, demos, y=None) -> SDSEF:
        """Fit on the protocol's DS points ``demos.ds_data()`` (velocities / v_max)."""
        self._validate_hyperparameters()
        torch = _torch()
        t0, cpu0 = time.perf_counter(), time.process_time()
        X, Xdot = demos.ds_data()
        scale, vscale = float(demos.x_max), float(demos.v_max)
        if not (np.isfinite(scale) and scale > 0 and np.isfinite(vscale) and vscale > 0):
            raise ValueError("the demos have no extent or no motion (x_max or v_max = 0)")
        seed = int(np.random.default_rng(self.random_state).integers(2**31))
        gen = torch.Generator().manual_seed(seed)
        d = demos.d
        p = build_flow(d, self.n_layers, self.n_features, float(self.sigma), gen, torch)
        q = _build_speed_net(d, tuple(int(h) for h in self.speed_hidden), gen, torch) \
            if self.speed == "learned" else None
        Xs = torch.tensor(X / scale, dtype=torch.float64)
        Vs = torch.tensor(Xdot / vscale, dtype=torch.float64)
        learned = [p[k] for k in learned_keys(p)] + (list(q.values()) if q else [])
        for t in learned:
            t.requires_grad_(True)
        state = {"evals": 0, "loss": float("nan")}
        opt = torch.optim.LBFGS(learned, lr=1.0, max_iter=int(self.max_iter), history_size=20,
                                line_search_fn="strong_wolfe", tolerance_grad=1e-12,
                                tolerance_change=1e-14)

        def closure():
            opt.zero_grad()
            F, _ = field_scaled(p, q, Xs, torch)
            loss = torch.mean(torch.sum((F - Vs) ** 2, dim=1))
            if self.l2 > 0:
                loss = loss + 0.5 * self.l2 * sum(torch.sum(t**2) for t in learned)
            loss.backward()
            state["evals"] += 1
            state["loss"] = float(loss.detach())
            return loss

        with _one_thread(torch):
            opt.step(closure)
        self.flow_ = {k: (t.detach().clone() if hasattr(t, 'detach') else t) for k, t in p.items()}
        self.speed_params_ = {k: t.detach().clone() for k, t in q.items()} if q else None
        self.scale_, self.vscale_, self.dim_ = scale, vscale, d
        e = FlowEnergy(n_layers=self.n_layers, n_features=self.n_features, sigma=self.sigma)
        e.flow_, e.scale_, e.dim_ = self.flow_, scale, d
        self.energy_ = e
        self.fit_info_ = {
            "objective": state["loss"],
            "objective_name": "MSE of the velocity (velocities / v_max, positions / x_max)",
            "iterations": int(self.max_iter),
            "function_evaluations": state["evals"],
            "n_points": int(len(X)),
            "time": time.perf_counter() - t0,
            "cpu_time": time.process_time() - cpu0,
        }
        return self

    def velocity(self, X) -> np.ndarray:
        """f(X) = -v_max s J_psi^{-1} psi at X / x_max, (n, d), in the demos' units; NaN rows where
        J_psi is numerically singular (:func:`field_scaled`)."""
        self._check_fitted()
        torch = _torch()
        X = as_points(X, self.dim_)
        Xt = torch.tensor(X / self.scale_, dtype=torch.float64)
        with torch.no_grad():
            F, _ = field_scaled(self.flow_, self.speed_params_, Xt, torch, singular_nan=True)
        return F.numpy() * self.vscale_

    def _one_point_step(self):
        """-v_max s(x) J_psi^-1 psi at one point: the flow and its Jacobian by the numba kernel
        :func:`dsbench.models.compiled.coupling_flow` (weights copied from the fitted tensors,
        layers padded to common sizes), the speed net in numpy."""
        from dsbench.models.compiled import coupling_flow_field
        from dsbench.models.onepoint import as_point
        from dsbench.plugins.icnn import mlp_numpy_step

        d, sc, vs = self.dim_, self.scale_, self.vscale_
        args, y0 = compiled_flow(self.flow_, d)
        speed = None if self.speed_params_ is None else mlp_numpy_step(self.speed_params_)

        def step(x) -> np.ndarray:
            xs = as_point(x, d) / sc
            try:
                f = coupling_flow_field(xs, y0, *args)
            except np.linalg.LinAlgError:  # J singular, or not finite: NaN, as ``velocity`` gives
                return np.full(d, np.nan)
            return (f if speed is None else f * np.exp(speed(xs)[0])) * vs

        return step
