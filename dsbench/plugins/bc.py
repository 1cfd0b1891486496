"""Behaviour cloning: an unconstrained MLP regressing velocities on positions, in torch (float64).

    f(x) = v_max * N(x / x_max),   N = tanh MLP (``hidden`` units), trained by least squares

    min_theta (1/n) sum_i |N(x_i / x_max) - xdot_i / v_max|^2 + (l2 / 2) |theta|^2

on the protocol's DS points, full-batch L-BFGS (strong-Wolfe line search) on one torch thread
(the caller's thread count is restored). The network is the harness's nominal net (the one of
``icnn-ds``: tanh, last layer initialised small), so ``bc`` is the reference for what the
stability construction of the other learners costs in accuracy. Nothing is certified: f(0) need
not vanish, and rollouts may stop short of the goal, circle or leave.
"""

from __future__ import annotations

import time

import numpy as np

from dsbench.api.base import DSLearner, as_points
from dsbench.api.params import NON_NEGATIVE, POSITIVE_INT, check_layer_sizes
from dsbench.api.registry import register
from dsbench.plugins.icnn import _build_mlp, _mlp

__all__ = ["BC"]


def _torch():
    import torch

    return torch


@register("bc")
class BC(DSLearner):
    """Behaviour cloning, f(x) = v_max N(x / x_max) with N an unconstrained tanh MLP.

    Hyperparameters: ``hidden`` ((64, 64), as ``icnn-ds``'s nominal net), ``l2`` (weight decay,
    1e-6), ``max_iter`` (L-BFGS iterations, 500), ``random_state``. No guarantee is declared.
    """

    guarantees = frozenset()
    requires = ("torch",)
    conformance_params = {"hidden": (16, 16), "max_iter": 30}

    _parameter_constraints = {
        "hidden": ["array-like"],  # of positive sizes: _check_params
        "l2": [NON_NEGATIVE],
        "max_iter": [POSITIVE_INT],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        hidden: tuple[int, ...] = (64, 64),
        l2: float = 1e-6,
        max_iter: int = 500,
        random_state: int | None = 0,
    ):
        self.hidden = hidden
        self.l2 = l2
        self.max_iter = max_iter
        self.random_state = random_state

    def _check_params(self) -> None:
        check_layer_sizes(type(self).__name__, "hidden", self.hidden)

    def fit(self, demos, y=None) -> BC:
        """Least squares on ``demos.ds_data()`` (positions / x_max, velocities / v_max)."""
        self._validate_hyperparameters()
        hid = tuple(int(h) for h in self.hidden)
        torch = _torch()
        t0, cpu0 = time.perf_counter(), time.process_time()
        X, Xdot = demos.ds_data()
        scale, vscale = float(demos.x_max), float(demos.v_max)
        if not (np.isfinite(scale) and scale > 0 and np.isfinite(vscale) and vscale > 0):
            raise ValueError("the demos have no extent or no motion (x_max or v_max = 0)")
        seed = int(np.random.default_rng(self.random_state).integers(2**31))
        q = _build_mlp(demos.d, hid, torch.Generator().manual_seed(seed), torch)
        Xs = torch.tensor(X / scale, dtype=torch.float64)
        Vs = torch.tensor(Xdot / vscale, dtype=torch.float64)
        params = list(q.values())
        opt = torch.optim.LBFGS(params, lr=1.0, max_iter=int(self.max_iter), history_size=20,
                                line_search_fn="strong_wolfe", tolerance_grad=1e-12,
                                tolerance_change=1e-14)
        state = {"evals": 0, "loss": float("nan")}

        def closure():
            opt.zero_grad()
            loss = torch.mean(torch.sum((_mlp(q, Xs, torch) - Vs) ** 2, dim=1))
            if self.l2 > 0:
                loss = loss + 0.5 * self.l2 * sum(torch.sum(t**2) for t in params)
            loss.backward()
            state["evals"] += 1
            state["loss"] = float(loss.detach())
            return loss

        n_threads = torch.get_num_threads()
        torch.set_num_threads(1)  # small dense problem: extra threads only contend
        try:
            opt.step(closure)
        finally:
            torch.set_num_threads(n_threads)
        self.params_ = {k: t.detach().clone() for k, t in q.items()}
        self.scale_, self.vscale_, self.dim_ = scale, vscale, demos.d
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
        """f(X) = v_max N(X / x_max), (n, d)."""
        self._check_fitted()
        torch = _torch()
        X = as_points(X, self.dim_)
        with torch.no_grad():
            F = _mlp(self.params_, torch.tensor(X / self.scale_, dtype=torch.float64), torch)
        return F.numpy() * self.vscale_

    def _one_point_step(self):
        """v_max N(x / x_max) at one point in numpy (weights copied from the fitted tensors)."""
        from dsbench.models.onepoint import as_point
        from dsbench.plugins.icnn import mlp_numpy_step

        net, d, sc, vs = mlp_numpy_step(self.params_), self.dim_, self.scale_, self.vscale_
        return lambda x: net(as_point(x, d) / sc) * vs
