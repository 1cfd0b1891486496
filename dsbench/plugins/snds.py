"""SNDS: stable neural dynamical system (Abyaneh, Sosa Guzman & Lin, ICRA 2024), in torch (float64).

A neural policy f_hat and a convex Lyapunov candidate V are trained jointly; the decrease
condition is enforced by construction with Manek & Kolter's projection (NeurIPS 2019), which
the authors' code uses:

    f(x) = f_hat(x) - ReLU(grad V(x)^T f_hat(x) + alpha V(x)) grad V(x) / |grad V(x)|^2,

so grad V(x)^T f(x) = min(grad V^T f_hat, -alpha V) <= -alpha V(x) at every x.

    f_hat(x) = N(x) - N(0)                   (an MLP shifted so that f_hat(0) = 0),
    V(x) = ReHU_delta(g(x) - g(0)) + eps |x|^2,    g an input-convex network (ICNN),

V is the ``icnn`` energy of this package (strictly convex, V(0) = 0, grad V(0) = 0, V >= eps|x|^2,
grad V = 0 only at 0). With dV/dt <= -alpha V and V radially unbounded, the origin is globally
exponentially stable; f(0) = 0 because f_hat(0) = 0 and grad V(0) = 0.

Readings (where the authors' code is unsound or the paper is silent; see docs/learners.md):
V uses Manek-Kolter's ReHU(g(x) - g(0)) + eps|x|^2; the authors' code subtracts g(0) without
the ReHU, which leaves V convex but not positive definite whenever grad g(0) != 0 (then V < 0
along -grad g(0) near 0), and uses leaky-ReLU layers (V not C^1). Here g uses softplus, so V is
C^1 and the projected field continuous. f_hat uses the authors' leaky-ReLU (slope 0.01) by
default. The ICNN size (64, 64), eps = 0.01 and alpha = 0.01 are the authors' (positions / x_max,
velocities / v_max, as their per-demo normalisation); the policy is (64, 64), theirs (256, 256,
256), which doubles the cost per iteration for no clear gain (measured in docs/learners.md).
Training: the MSE of f against the DS points; full-batch L-BFGS (``solver="lbfgs"``), or the
authors' Adam (``solver="adam"``: minibatches, learning rate decayed linearly by 100x, gradient
norm clipped at 0.5), on one torch thread (restored after).
"""

from __future__ import annotations

import time

import numpy as np

from dsbench.api.base import DSLearner, as_points
from dsbench.api.params import NON_NEGATIVE, POSITIVE, POSITIVE_INT, StrOptions, check_layer_sizes
from dsbench.api.registry import register
from dsbench.plugins.icnn import ICNN, _build_icnn, _grad_t, _project

__all__ = ["SNDS"]

SOLVERS = ("lbfgs", "adam")
ACTIVATIONS = ("leaky_relu", "tanh")


def _torch():
    import torch

    return torch


def _build_policy(d: int, hidden: tuple[int, ...], gen, torch) -> dict:
    """Weights of N: Glorot-uniform, zero biases (the authors' initialisation)."""
    q = {}
    sizes = (d, *hidden, d)
    for k in range(len(sizes) - 1):
        bound = np.sqrt(6.0 / (sizes[k] + sizes[k + 1]))
        W = (2.0 * torch.rand(sizes[k + 1], sizes[k], generator=gen, dtype=torch.float64) - 1.0) * bound
        q[f"A{k}"] = W
        q[f"c{k}"] = torch.zeros(sizes[k + 1], dtype=torch.float64)
    return q


def _policy_net(q: dict, X, activation: str, torch):
    n = len(q) // 2
    act = (lambda h: torch.nn.functional.leaky_relu(h, 0.01)) if activation == "leaky_relu" else torch.tanh
    h = X
    for k in range(n):
        h = h @ q[f"A{k}"].T + q[f"c{k}"]
        if k < n - 1:
            h = act(h)
    return h


def nominal(q: dict, X, activation: str, torch):
    """f_hat(X) = N(X) - N(0), so f_hat(0) = 0."""
    zero = torch.zeros(1, X.shape[1], dtype=X.dtype)
    return _policy_net(q, X, activation, torch) - _policy_net(q, zero, activation, torch)


@register("snds")
class SNDS(DSLearner):
    """SNDS (Abyaneh et al. 2024): a policy f_hat and an ICNN Lyapunov candidate V trained jointly,
    f = f_hat - ReLU(grad V^T f_hat + alpha V) grad V / |grad V|^2, so dV/dt <= -alpha V.

    Hyperparameters: ``hidden`` (ICNN, (64, 64)), ``policy_hidden`` ((64, 64); the authors'
    is (256, 256, 256)),
    ``activation`` (of the policy, "leaky_relu" | "tanh"), ``eps`` (0.01), ``alpha`` (0.01, in
    units v_max / x_max), ``delta`` (ReHU width, 1.0), ``solver`` ("lbfgs" | "adam"),
    ``max_iter`` (L-BFGS iterations or Adam epochs, 200), ``batch_size`` (Adam, 128), ``lr``
    (Adam's initial rate, 1e-3), ``l2`` (0.0), ``random_state``. ``energy_`` is the fitted V.
    """

    guarantees = frozenset({"equilibrium_at_goal", "globally_stable"})
    requires = ("torch",)
    conformance_params = {"hidden": (16, 16), "policy_hidden": (16, 16), "max_iter": 30}

    _parameter_constraints = {
        "hidden": ["array-like"],  # of positive sizes: _check_params
        "policy_hidden": ["array-like"],
        "activation": [StrOptions(set(ACTIVATIONS))],
        "eps": [POSITIVE],
        "alpha": [POSITIVE],
        "delta": [POSITIVE],
        "solver": [StrOptions(set(SOLVERS))],
        "max_iter": [POSITIVE_INT],
        "batch_size": [POSITIVE_INT],
        "lr": [POSITIVE],
        "l2": [NON_NEGATIVE],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        hidden: tuple[int, ...] = (64, 64),
        policy_hidden: tuple[int, ...] = (64, 64),
        activation: str = "leaky_relu",
        eps: float = 0.01,
        alpha: float = 0.01,
        delta: float = 1.0,
        solver: str = "lbfgs",
        max_iter: int = 200,
        batch_size: int = 128,
        lr: float = 1e-3,
        l2: float = 0.0,
        random_state: int | None = 0,
    ):
        self.hidden = hidden
        self.policy_hidden = policy_hidden
        self.activation = activation
        self.eps = eps
        self.alpha = alpha
        self.delta = delta
        self.solver = solver
        self.max_iter = max_iter
        self.batch_size = batch_size
        self.lr = lr
        self.l2 = l2
        self.random_state = random_state

    def _check_params(self) -> None:
        for name in ("hidden", "policy_hidden"):
            check_layer_sizes(type(self).__name__, name, getattr(self, name))

    def _field(self, p: dict, q: dict, X, create_graph: bool, torch):
        """Projected f(X) and (V, grad V) at X (scaled units)."""
        V, G = _grad_t(p, X, len(tuple(self.hidden)), self.delta, self.eps, torch, create_graph)
        return _project(nominal(q, X, self.activation, torch), V, G, self.alpha, torch), V, G

    def fit(self, demos, y=None) -> SNDS:
        """Fit on ``demos.ds_data()`` (positions / x_max, velocities / v_max)."""
        self._validate_hyperparameters()
        torch = _torch()
        t0, cpu0 = time.perf_counter(), time.process_time()
        X, Xdot = demos.ds_data()
        scale, vscale = float(demos.x_max), float(demos.v_max)
        if not (np.isfinite(scale) and scale > 0 and np.isfinite(vscale) and vscale > 0):
            raise ValueError("the demos have no extent or no motion (x_max or v_max = 0)")
        rng = np.random.default_rng(self.random_state)
        gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
        d = demos.d
        p = _build_icnn(d, tuple(int(h) for h in self.hidden), gen, torch)
        q = _build_policy(d, tuple(int(h) for h in self.policy_hidden), gen, torch)
        for t in q.values():
            t.requires_grad_(True)
        Xs = torch.tensor(X / scale, dtype=torch.float64)
        Vs = torch.tensor(Xdot / vscale, dtype=torch.float64)
        params = list(p.values()) + list(q.values())

        def loss_on(idx):
            F, _, _ = self._field(p, q, Xs[idx], True, torch)
            loss = torch.mean(torch.sum((F - Vs[idx]) ** 2, dim=1))
            if self.l2 > 0:
                loss = loss + 0.5 * self.l2 * sum(torch.sum(t**2) for t in params)
            return loss

        n_threads = torch.get_num_threads()
        torch.set_num_threads(1)  # small dense problems: extra threads only contend
        try:
            if self.solver == "lbfgs":
                state = self._train_lbfgs(params, loss_on, len(Xs), torch)
            else:
                state = self._train_adam(params, loss_on, len(Xs), gen, torch)
        finally:
            torch.set_num_threads(n_threads)
        self.policy_params_ = {k: t.detach().clone() for k, t in q.items()}
        e = ICNN(hidden=self.hidden, objective="own", delta=self.delta, eps=self.eps,
                 alpha=self.alpha, ds_hidden=self.policy_hidden, l2=self.l2,
                 max_iter=self.max_iter, random_state=self.random_state)
        e.params_ = {k: t.detach().clone() for k, t in p.items()}
        e.nominal_params_, e.scale_, e.dim_ = None, scale, d
        e.fit_info_ = {"objective": state["loss"], "trained_by": "snds (joint, DS points)"}
        self.energy_ = e
        self.scale_, self.vscale_, self.dim_ = scale, vscale, d
        self.fit_info_ = {
            "objective": state["loss"],
            "objective_name": "MSE of the projected dynamics (velocities / v_max)",
            "solver": self.solver,
            "iterations": int(self.max_iter),
            "function_evaluations": state["evals"],
            "n_points": int(len(X)),
            "time": time.perf_counter() - t0,
            "cpu_time": time.process_time() - cpu0,
        }
        return self

    def _train_lbfgs(self, params, loss_on, n: int, torch) -> dict:
        opt = torch.optim.LBFGS(params, lr=1.0, max_iter=int(self.max_iter), history_size=20,
                                line_search_fn="strong_wolfe", tolerance_grad=1e-12,
                                tolerance_change=1e-14)
        state = {"evals": 0, "loss": float("nan")}
        every = slice(None)

        def closure():
            opt.zero_grad()
            loss = loss_on(every)
            loss.backward()
            state["evals"] += 1
            state["loss"] = float(loss.detach())
            return loss

        opt.step(closure)
        return state

    def _train_adam(self, params, loss_on, n: int, gen, torch) -> dict:
        """The authors' schedule: Adam, shuffled minibatches, learning rate decayed linearly to
        lr / 100 over the epochs, gradient norm clipped at 0.5."""
        epochs = int(self.max_iter)
        opt = torch.optim.Adam(params, lr=float(self.lr))
        sched = torch.optim.lr_scheduler.LinearLR(opt, start_factor=1.0, end_factor=0.01,
                                                  total_iters=epochs)
        bs = int(self.batch_size)
        state = {"evals": 0, "loss": float("nan")}
        for _ in range(epochs):
            perm = torch.randperm(n, generator=gen)
            total = 0.0
            for i in range(0, n, bs):
                idx = perm[i:i + bs]
                opt.zero_grad()
                loss = loss_on(idx)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, 0.5)
                opt.step()
                state["evals"] += 1
                total += float(loss.detach()) * len(idx)
            sched.step()
            state["loss"] = total / n
        return state

    def velocity(self, X) -> np.ndarray:
        """The projected field f(X), (n, d), in the demos' units."""
        self._check_fitted()
        torch = _torch()
        X = as_points(X, self.dim_)
        Xt = torch.tensor(X / self.scale_, dtype=torch.float64)
        F, _, _ = self._field(self.energy_.params_, self.policy_params_, Xt, False, torch)
        return F.detach().numpy() * self.vscale_

    def _one_point_step(self):
        """The projected f at one point by the numba kernel of
        :func:`dsbench.plugins.icnn.projected_compiled_step` (weights copied from the fitted
        tensors; grad V by the chain rule)."""
        from dsbench.models.onepoint import as_point
        from dsbench.plugins.icnn import projected_compiled_step

        d, sc, vs = self.dim_, self.scale_, self.vscale_
        f = projected_compiled_step(self.policy_params_, self.energy_.params_, len(tuple(self.hidden)),
                                    self.delta, self.eps, self.alpha, self.activation, d)
        return lambda x: f(as_point(x, d) / sc) * vs
