"""ICNN energy and projected stable dynamics (Manek & Kolter, NeurIPS 2019), in torch (float64).

Energy (registry ``icnn-energy``, alias ``icnn``):

    g(x):  z_1 = s(W_0 x + b_0),  z_{k+1} = s(U_k z_k + W_k x + b_k),  g = u^T z_K + w^T x + b,
    V(x) = ReHU_delta(g(x) - g(0)) + eps |x|^2,
    ReHU_delta(t) = 0 (t <= 0), t^2 / (2 delta) (0 < t < delta), t - delta / 2 (t >= delta),

with U_k, u >= 0 (softplus-reparametrised) and s = softplus (convex, non-decreasing), so g is
convex; ReHU is convex, non-decreasing and C^1, so V is C^1 and strictly convex with V(0) = 0
and grad V(0) = 0. Hence, by construction: V > 0 away from 0, grad V(x)^T x >= V(x) > 0 (no
other critical point; V increases along every ray). Inputs are scaled by the largest demo norm.
The paper's size "four layers of 100 units" is read as two hidden layers of 100 (input, two
hidden, output: four layers of nodes, as NILC's "three layers" are input, hidden, output).

Objectives (``objective``):

- ``"fair"``: the paper's tanh-of-cosine (eq. 30-31, Remark 3) on grad V at the energy training
  points, plus ``l2`` weight decay (as NEUM's eq. 32);
- ``"own"``: Manek-Kolter learn V only jointly with the dynamics: a nominal network f_hat
  (f_hat(0) = 0) and V are trained together so that the projected field
  f = f_hat - ReLU(grad V^T f_hat + alpha V) grad V / |grad V|^2 matches the demonstrated
  velocities (mean squared error on the energy training points); V is the by-product.

Learner (registry ``icnn-ds``): the same joint training on the protocol's DS points, with every
setting taken from its component ``energy`` (an ICNN energy with ``objective="own"``; nested
``energy__hidden``, ``energy__alpha``, ...); its velocity is the projected f, which satisfies
dV/dt <= -alpha V everywhere (globally exponentially stable; f(0) = 0 because f_hat(0) = 0).

Training: full-batch L-BFGS (torch, strong-Wolfe line search) for ``max_iter`` iterations, on
one torch thread (restored afterwards): the problem is small, and extra threads only contend.

The NEUM authors ran ICNN differently (labelled variant, :data:`ICNN_AUTHORS_PORT`,
docs/energies.md): ReHU hidden activations (``activation="rehu"``, width ``delta``; ReHU is
convex and non-decreasing, so g stays convex), no skip connections (``skip=False``: no W_k x for
k >= 1 and no w^T x, so z_{k+1} = s(U_k z_k + b_k), g = u^T z_K), raw units (``scaling="none"``),
eps = 1e-10 and scipy ``trust-constr`` for 100 iterations (``solver="trust-constr"``, objective and
gradient from torch, scipy's default quasi-Newton Hessian, the xtol = 1e-50 / gtol = 1e-20 of
their other ports so it runs every iteration). The defaults are this harness's settings.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from dsbench.api.base import DSLearner, EnergyFunction, as_points
from dsbench.api.params import NON_NEGATIVE, POSITIVE, POSITIVE_INT, StrOptions, invalid_parameter
from dsbench.api.registry import register
from dsbench.models.objectives import OBJECTIVES, tanh_cosine_torch

__all__ = ["ICNN", "ICNNDS", "ICNN_AUTHORS_PORT"]

#: How the NEUM authors ran the ICNN energy (issue facts measured against their code; docs/energies.md).
ICNN_AUTHORS_PORT: dict = {"activation": "rehu", "skip": False, "scaling": "none", "eps": 1e-10,
                           "solver": "trust-constr", "max_iter": 100}


def _torch():
    import torch

    return torch


def _rehu(t, delta: float):
    torch = _torch()
    return torch.where(
        t <= 0, torch.zeros_like(t), torch.where(t < delta, t**2 / (2 * delta), t - delta / 2)
    )


def _build_icnn(d: int, hidden: tuple[int, ...], gen, torch, skip: bool = True):
    """Parameters of g as a dict of float64 leaf tensors (raw U's: softplus gives U >= 0);
    ``skip=False`` leaves out the input's skip connections W_k (k >= 1) and w."""
    p = {}
    h0 = hidden[0]
    p["W0"] = torch.randn(h0, d, generator=gen, dtype=torch.float64) / np.sqrt(d)
    p["b0"] = torch.zeros(h0, dtype=torch.float64)
    for k in range(1, len(hidden)):
        hk, hp = hidden[k], hidden[k - 1]
        # softplus(raw) ~ 1 / fan_in so activations neither blow up nor vanish with depth
        raw = 0.1 * torch.randn(hk, hp, generator=gen, dtype=torch.float64)
        p[f"U{k}"] = np.log(np.expm1(1.0 / hp)) + raw
        if skip:
            p[f"W{k}"] = torch.randn(hk, d, generator=gen, dtype=torch.float64) / np.sqrt(d)
        p[f"b{k}"] = torch.zeros(hk, dtype=torch.float64)
    hl = hidden[-1]
    p["u"] = np.log(np.expm1(1.0 / hl)) + 0.1 * torch.randn(hl, generator=gen, dtype=torch.float64)
    if skip:
        p["w"] = torch.zeros(d, dtype=torch.float64)
    for t in p.values():
        t.requires_grad_(True)
    return p


def _g(p, X, n_hidden: int, torch, activation: str = "softplus", delta: float = 1.0):
    """g(X); the skip connections are those ``p`` holds (W_k, w), the hidden activation
    softplus or ReHU of width ``delta``."""
    sp = torch.nn.functional.softplus
    act = sp if activation == "softplus" else (lambda t: _rehu(t, delta))
    z = act(X @ p["W0"].T + p["b0"])
    for k in range(1, n_hidden):
        if f"W{k}" in p:  # (z U^T + X W^T) + b in this order: the defaults' rounding, bit for bit
            z = act(z @ sp(p[f"U{k}"]).T + X @ p[f"W{k}"].T + p[f"b{k}"])
        else:
            z = act(z @ sp(p[f"U{k}"]).T + p[f"b{k}"])
    g = z @ sp(p["u"])
    return g + X @ p["w"] if "w" in p else g


def _energy_t(p, X, n_hidden, delta, eps, torch, activation: str = "softplus"):
    """V(X) in the model's coordinates (torch)."""
    g = _g(p, X, n_hidden, torch, activation, delta)
    g0 = _g(p, torch.zeros(1, X.shape[1], dtype=X.dtype), n_hidden, torch, activation, delta)
    return _rehu(g - g0, delta) + eps * torch.sum(X**2, dim=1)


def _grad_t(p, X, n_hidden, delta, eps, torch, create_graph: bool, activation: str = "softplus"):
    X = X.detach().requires_grad_(True)
    V = _energy_t(p, X, n_hidden, delta, eps, torch, activation)
    (G,) = torch.autograd.grad(V.sum(), X, create_graph=create_graph)
    return V, G


def _build_mlp(d: int, hidden: tuple[int, ...], gen, torch):
    p = {}
    sizes = (d, *hidden, d)
    for k in range(len(sizes) - 1):
        A = torch.randn(sizes[k + 1], sizes[k], generator=gen, dtype=torch.float64)
        p[f"A{k}"] = A / np.sqrt(sizes[k])
        p[f"c{k}"] = torch.zeros(sizes[k + 1], dtype=torch.float64)
    p[f"A{len(sizes) - 2}"] = p[f"A{len(sizes) - 2}"] * 0.1
    for t in p.values():
        t.requires_grad_(True)
    return p


def _mlp(q, X, torch):
    n = len(q) // 2
    h = X
    for k in range(n):
        h = h @ q[f"A{k}"].T + q[f"c{k}"]
        if k < n - 1:
            h = torch.tanh(h)
    return h


def _nominal(q, X, torch):
    """f_hat(x) = mlp(x) - mlp(0), so f_hat(0) = 0."""
    return _mlp(q, X, torch) - _mlp(q, torch.zeros(1, X.shape[1], dtype=X.dtype), torch)


def _project(F, V, G, alpha, torch):
    """Manek-Kolter projection f = f_hat - ReLU(G^T f_hat + alpha V) G / |G|^2 (G = 0 -> f_hat)."""
    gg = torch.sum(G**2, dim=1)
    viol = torch.relu(torch.sum(G * F, dim=1) + alpha * V)
    coef = torch.where(gg > 0, viol / torch.where(gg > 0, gg, torch.ones_like(gg)), torch.zeros_like(gg))
    return F - coef[:, None] * G


def mlp_numpy_step(q: dict, activation: str = "tanh"):
    """The network of :func:`_mlp` (weights ``A{k}``, biases ``c{k}``) as the numpy kernel
    :func:`dsbench.models.onepoint.mlp_step`."""
    from dsbench.models.onepoint import mlp_step

    n = len(q) // 2
    return mlp_step([q[f"A{k}"].detach().numpy().copy() for k in range(n)],
                    [q[f"c{k}"].detach().numpy().copy() for k in range(n)], activation)


def projected_compiled_step(nominal: dict, energy: dict, n_hidden: int, delta: float, eps: float,
                            alpha: float, activation: str, d: int):
    """Manek & Kolter's projected field at one point (scaled coordinates) through the numba kernel
    :func:`dsbench.models.compiled.projected_icnn_field`: the nominal network of :func:`_mlp`
    (weights ``A{k}``, ``c{k}``) minus its value at 0, projected onto the ICNN ``energy``'s
    decrease condition. The layers are zero-padded to common sizes; the ICNN's non-negative
    weights are taken through torch's own softplus. The numpy kernels above take some 40 array
    operations a step, whose per-call overhead alone is close to 50 us; the compiled step does the
    same arithmetic in one call."""
    from dsbench.models import compiled

    torch = _torch()
    sp = torch.nn.functional.softplus
    with torch.no_grad():
        A = [nominal[f"A{k}"].detach().numpy() for k in range(len(nominal) // 2)]
        c = [nominal[f"c{k}"].detach().numpy() for k in range(len(nominal) // 2)]
        W = [energy[f"W{k}"].numpy() for k in range(n_hidden)]
        b = [energy[f"b{k}"].numpy() for k in range(n_hidden)]
        U = [np.zeros((1, 1))] + [sp(energy[f"U{k}"]).numpy() for k in range(1, n_hidden)]
        u, w = sp(energy["u"]).numpy().astype(float), energy["w"].numpy().astype(float)
    M = max(max(m.shape) for m in A)
    H = max(len(v) for v in b)
    A3, c2 = compiled.padded_stack(A, (M, M)), compiled.padded_stack(c, (M,))
    W3, b2 = compiled.padded_stack(W, (H, d)), compiled.padded_stack(b, (H,))
    U3 = compiled.padded_stack(U, (H, H))
    u = compiled.padded_stack([u], (H,))[0]
    act = compiled.ACTIVATION_CODES[activation]
    zero = np.zeros(d)
    n0 = compiled.mlp_forward(zero, A3, c2, d, act)
    g0 = compiled.icnn_forward(zero, W3, b2, U3, u, w, np.empty((n_hidden, H)))
    delta, eps, alpha = float(delta), float(eps), float(alpha)

    def step(x: np.ndarray) -> np.ndarray:
        return compiled.projected_icnn_field(x, A3, c2, act, n0, W3, b2, U3, u, w, g0, delta, eps, alpha)

    return step


def _positive_sizes(value) -> bool:
    try:
        sizes = tuple(value)
    except TypeError:
        return False
    return bool(sizes) and all(isinstance(h, (int, np.integer)) and not isinstance(h, bool) and h >= 1
                               for h in sizes)


def _trust_constr(params, loss_of, max_iter: int, torch) -> float:
    """Minimise ``loss_of()`` over the torch leaves ``params`` by scipy's trust-constr (objective
    and gradient from torch, scipy's default quasi-Newton Hessian), as the NEUM authors trained
    their ICNN; the leaves hold the result. Returns the final loss."""
    import warnings

    from scipy.optimize import minimize

    shapes = [t.shape for t in params]
    sizes = [t.numel() for t in params]

    def assign(theta):
        with torch.no_grad():
            for t, chunk in zip(params, np.split(np.asarray(theta, float), np.cumsum(sizes)[:-1])):
                t.copy_(torch.from_numpy(chunk.reshape(tuple(t.shape))))

    def fun(theta):
        assign(theta)
        for t in params:
            t.grad = None
        loss = loss_of()
        loss.backward()
        grad = np.concatenate([(t.grad if t.grad is not None else torch.zeros(s)).reshape(-1).numpy()
                               for t, s in zip(params, shapes)])
        return float(loss.detach()), grad

    theta0 = np.concatenate([t.detach().reshape(-1).numpy() for t in params])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "delta_grad == 0.0" on flat stretches
        res = minimize(fun, theta0, jac=True, method="trust-constr",
                       options={"maxiter": max_iter, "xtol": 1e-50, "gtol": 1e-20})
    return fun(res.x)[0]


class _ICNNBase:
    """Shared data scaling and training (mixed into the energy and the learner)."""

    def _scaled_data(self, X, Xdot, demos):
        scale = float(demos.x_max)
        vscale = float(demos.v_max)
        if not (np.isfinite(scale) and scale > 0 and np.isfinite(vscale) and vscale > 0):
            raise ValueError("the demos have no extent or no motion (x_max or v_max = 0)")
        if getattr(self, "scaling", "x_max") == "none":  # raw units (the authors' port)
            scale = vscale = 1.0
        keep = np.linalg.norm(Xdot, axis=1) > 0
        if not keep.any():
            raise ValueError("no training point has a non-zero velocity")
        return X[keep] / scale, Xdot[keep] / vscale, scale, vscale

    def _train(self, Xs, Vs, mode: str):
        """mode 'fair': tanh-cosine on grad V; 'joint': MSE of the projected dynamics."""
        torch = _torch()
        gen = torch.Generator().manual_seed(int(np.random.default_rng(self.random_state).integers(2**31)))
        d = Xs.shape[1]
        hid = tuple(int(h) for h in self.hidden)
        p = _build_icnn(d, hid, gen, torch, skip=bool(self.skip))
        q = _build_mlp(d, tuple(int(h) for h in self.ds_hidden), gen, torch) if mode == "joint" else {}
        X = torch.tensor(Xs, dtype=torch.float64)
        Vd = torch.tensor(Vs, dtype=torch.float64)
        n = len(X)
        params = list(p.values()) + list(q.values())
        state = {"evals": 0, "loss": float("nan")}

        def loss_of():
            V, G = _grad_t(p, X, len(hid), self.delta, self.eps, torch, create_graph=True,
                           activation=self.activation)
            if mode == "fair":
                loss = tanh_cosine_torch(G, Vd, self.beta) / n
            else:
                F = _project(_nominal(q, X, torch), V, G, self.alpha, torch)
                loss = torch.mean(torch.sum((F - Vd) ** 2, dim=1))
            if self.l2 > 0:
                loss = loss + 0.5 * self.l2 * sum(torch.sum(t**2) for t in params)
            state["evals"] += 1
            return loss

        n_threads = torch.get_num_threads()
        torch.set_num_threads(1)  # small dense problems: threads only add contention
        try:
            if self.solver == "lbfgs":
                opt = torch.optim.LBFGS(params, lr=1.0, max_iter=int(self.max_iter), history_size=20,
                                        line_search_fn="strong_wolfe", tolerance_grad=1e-12,
                                        tolerance_change=1e-14)

                def closure():
                    opt.zero_grad()
                    loss = loss_of()
                    loss.backward()
                    state["loss"] = float(loss.detach())
                    return loss

                opt.step(closure)
            else:
                state["loss"] = _trust_constr(params, loss_of, int(self.max_iter), torch)
        finally:
            torch.set_num_threads(n_threads)
        detached = {k: t.detach().clone() for k, t in p.items()}
        dq = {k: t.detach().clone() for k, t in q.items()}
        return detached, dq, state


@register("icnn-energy", aliases=("icnn",))
class ICNN(_ICNNBase, EnergyFunction):
    """ICNN Lyapunov candidate V = ReHU(g(x) - g(0)) + eps |x|^2 (Manek & Kolter 2019).

    Hyperparameters: ``hidden`` ((100, 100)), ``objective`` ("fair" | "own"), ``beta`` (fair
    slope, 1.0), ``delta`` (ReHU width, 1.0), ``eps`` (1e-3, scaled units), ``alpha`` (decay
    rate of the "own" projected dynamics, 0.1 in time units x_max / v_max), ``ds_hidden``
    (nominal net of "own", (64, 64)), ``l2`` (1e-6), ``max_iter`` (iterations, 200),
    ``activation`` (hidden units: "softplus", the default, or "rehu" of width ``delta``),
    ``skip`` (the input's skip connections W_k x, w^T x: True), ``scaling`` ("x_max": positions
    / x_max and velocities / v_max, the default; "none": raw units), ``solver`` ("lbfgs": torch's
    full-batch L-BFGS, the default; "trust-constr": scipy's), ``random_state``.
    :data:`ICNN_AUTHORS_PORT` holds the NEUM authors' settings (eps then in raw units).
    """

    default_guarantees = frozenset(
        {"zero_at_goal", "positive_definite", "no_spurious_minimum", "radially_increasing"}
    )
    requires = ("torch",)
    conformance_params = {"hidden": (16, 16), "max_iter": 20}
    _parameter_constraints = {
        "hidden": ["array-like"],  # of positive sizes: _check_params
        "objective": [StrOptions(set(OBJECTIVES))],
        "beta": [POSITIVE],
        "delta": [POSITIVE],
        "eps": [POSITIVE],  # V strictly convex: the guarantees need eps > 0
        "alpha": [POSITIVE],
        "ds_hidden": ["array-like"],
        "l2": [NON_NEGATIVE],
        "max_iter": [POSITIVE_INT],
        "activation": [StrOptions({"softplus", "rehu"})],
        "skip": ["boolean"],
        "scaling": [StrOptions({"x_max", "none"})],
        "solver": [StrOptions({"lbfgs", "trust-constr"})],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        hidden: tuple[int, ...] = (100, 100),
        objective: str = "fair",
        beta: float = 1.0,
        delta: float = 1.0,
        eps: float = 1e-3,
        alpha: float = 0.1,
        ds_hidden: tuple[int, ...] = (64, 64),
        l2: float = 1e-6,
        max_iter: int = 200,
        activation: str = "softplus",
        skip: bool = True,
        scaling: str = "x_max",
        solver: str = "lbfgs",
        random_state: int | None = 0,
    ):
        self.hidden = hidden
        self.objective = objective
        self.beta = beta
        self.delta = delta
        self.eps = eps
        self.alpha = alpha
        self.ds_hidden = ds_hidden
        self.l2 = l2
        self.max_iter = max_iter
        self.activation = activation
        self.skip = skip
        self.scaling = scaling
        self.solver = solver
        self.random_state = random_state

    def _check_params(self) -> None:
        for name in ("hidden", "ds_hidden"):
            if not _positive_sizes(getattr(self, name)):
                raise invalid_parameter(name, "ICNN", "a non-empty sequence of positive integer layer sizes",
                                        getattr(self, name))

    def fit(self, demos, y=None) -> ICNN:
        """Fit on the protocol's energy training points ``demos.energy_data()``."""
        self._validate_hyperparameters()
        t0, cpu0 = time.perf_counter(), time.process_time()
        X, Xdot = demos.energy_data()
        Xs, Vs, scale, _ = self._scaled_data(X, Xdot, demos)
        p, q, state = self._train(Xs, Vs, "fair" if self.objective == "fair" else "joint")
        self.params_ = p
        self.nominal_params_ = q or None
        self.scale_ = scale
        self.dim_ = demos.d
        self.fit_info_ = {
            "objective": state["loss"],
            "objective_name": "fair (tanh-cosine / n)" if self.objective == "fair"
            else "own (MSE of the projected dynamics, velocities / v_max)",
            "iterations": int(self.max_iter),
            "solver": self.solver,
            "function_evaluations": state["evals"],
            "n_points": int(len(Xs)),
            "time": time.perf_counter() - t0,
            "cpu_time": time.process_time() - cpu0,
        }
        return self

    # --- evaluation ----------------------------------------------------------------------------
    def _eval(self, X, want_grad: bool):
        torch = _torch()
        X = as_points(X, self.dim_)
        Xt = torch.tensor(X / self.scale_, dtype=torch.float64)
        nh = len(tuple(self.hidden))
        if not want_grad:
            with torch.no_grad():
                return _energy_t(self.params_, Xt, nh, self.delta, self.eps, torch,
                                 self.activation).numpy(), None
        V, G = _grad_t(self.params_, Xt, nh, self.delta, self.eps, torch, create_graph=False,
                       activation=self.activation)
        return V.detach().numpy(), G.numpy() / self.scale_

    def energy(self, X) -> np.ndarray:
        """V(X), (n,)."""
        self._check_fitted()
        return self._eval(X, False)[0]

    def grad(self, X) -> np.ndarray:
        """grad V(X), (n, d), by autograd."""
        self._check_fitted()
        return self._eval(X, True)[1]

    def energy_and_grad(self, X) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        return self._eval(X, True)


@register("icnn-ds")
class ICNNDS(DSLearner):
    """Manek-Kolter's stable dynamics: f = f_hat - ReLU(grad V^T f_hat + alpha V) grad V / |grad V|^2.

    V is the ICNN energy and f_hat a tanh network with f_hat(0) = 0, trained jointly (MSE of f
    against the protocol's DS points, velocities scaled by v_max, positions by x_max). Then
    dV/dt <= -alpha V everywhere. Hyperparameters: ``energy``, the ICNN energy (default
    ``ICNN(objective="own")``, the joint training this learner runs) that holds every training
    setting (``hidden``, ``delta``, ``eps``, ``alpha``, ``ds_hidden``, ``l2``, ``max_iter``,
    nested as ``energy__hidden``, ...), and ``random_state`` (the seed of the joint training).
    ``energy_`` is the fitted ICNN.
    """

    default_guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})
    requires = ("torch",)
    default_components = {"energy": functools.partial(ICNN, objective="own")}
    conformance_params = {"energy__hidden": (16, 16), "energy__ds_hidden": (16, 16), "energy__max_iter": 30}
    _parameter_constraints = {"energy": [ICNN, str, None], "random_state": ["random_state"]}

    def __init__(self, energy: ICNN | str | None = None, random_state: int | None = 0):
        self.energy = energy
        self.random_state = random_state

    def _check_params(self) -> None:
        e = self._component("energy")
        if not isinstance(e, ICNN) or e.objective != "own":
            raise invalid_parameter("energy", "ICNNDS", "an ICNN energy with objective='own' (the learner "
                                    "trains V jointly with the dynamics)", self.energy)

    def fit(self, demos, y=None) -> ICNNDS:
        self._validate_hyperparameters()
        t0, cpu0 = time.perf_counter(), time.process_time()
        e = self._new_component("energy", self.random_state)  # its _train is the joint training
        X, Xdot = demos.ds_data()
        Xs, Vs, scale, vscale = e._scaled_data(X, Xdot, demos)
        p, q, state = e._train(Xs, Vs, "joint")
        e.params_, e.nominal_params_, e.scale_, e.dim_ = p, q, scale, demos.d
        e.fit_info_ = {"objective": state["loss"], "trained_by": "icnn-ds (joint, DS points)"}
        self.energy_ = e
        self.nominal_params_ = q
        self.scale_, self.vscale_ = scale, vscale
        self.dim_ = demos.d
        self.fit_info_ = {
            "objective": state["loss"],
            "objective_name": "MSE of the projected dynamics (velocities / v_max)",
            "iterations": int(e.max_iter),
            "function_evaluations": state["evals"],
            "n_points": int(len(Xs)),
            "time": time.perf_counter() - t0,
            "cpu_time": time.process_time() - cpu0,
        }
        return self

    def velocity(self, X) -> np.ndarray:
        """The projected field f(X), (n, d), in the demos' units."""
        self._check_fitted()
        torch = _torch()
        X = as_points(X, self.dim_)
        Xt = torch.tensor(X / self.scale_, dtype=torch.float64)
        e = self.energy_
        V, G = _grad_t(e.params_, Xt, len(tuple(e.hidden)), e.delta, e.eps, torch, False,
                       activation=e.activation)
        with torch.no_grad():
            F = _project(_nominal(self.nominal_params_, Xt, torch), V, G, e.alpha, torch)
        return F.numpy() * self.vscale_

    def _one_point_step(self):
        """The projected f at one point by the numba kernel of :func:`projected_compiled_step`
        (weights copied from the fitted tensors; grad V by the chain rule). It is written for the
        default ICNN (softplus units, skip connections); the authors' variant (ReHU units, no
        skip connections) steps through ``velocity``."""
        from dsbench.models.onepoint import as_point

        e, d, sc, vs = self.energy_, self.dim_, self.scale_, self.vscale_
        if e.activation != "softplus" or not e.skip:
            return None
        f = projected_compiled_step(self.nominal_params_, e.params_, len(tuple(e.hidden)), e.delta,
                                    e.eps, e.alpha, "tanh", d)
        return lambda x: f(as_point(x, d) / sc) * vs
