"""Compiled one-point kernels (numba) for the learners whose one-point step numpy cannot bring
under 50 us: their formulas are long chains of tiny operations (FDM: 150 translations, each
inverted by a Newton iteration; SDS-EF: 10 coupling layers of random-Fourier-feature nets with
their Jacobians), where every numpy call costs about a microsecond of overhead.

numba is the maintained compiler used (no hand-written C). The functions are compiled on their
first call in a process and kept in numba's on-disk cache (next to this file, else in the user's
cache folder; numba recompiles when this file or the CPU changes), so a later process, e.g. the
next job's, loads the machine code instead of compiling again (2-5 s a learner: the compile
times are in docs/performance.md). Where no cache folder is writable they are compiled in each
process (:func:`_jit`). Importing this module is cheap and nothing compiled is ever pickled: a
learner keeps only numpy arrays and builds its step on the first ``control_step`` call
(:meth:`dsbench.api.base.DSLearner.control_step`). Each kernel repeats the batched code's
arithmetic in the same order, so the two agree to rounding (tested).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def _jit(fn):
    """``njit`` with numba's on-disk cache; without it where numba finds no writable cache folder
    (it raises RuntimeError at decoration then: a read-only install with no user cache folder)."""
    try:
        return njit(cache=True, fastmath=False)(fn)
    except RuntimeError:
        return njit(cache=False, fastmath=False)(fn)


__all__ = [
    "ACTIVATION_CODES",
    "coupling_flow",
    "coupling_flow_field",
    "translation_root",
    "translations_energy_grad_rows",
    "translations_inverse",
    "translations_inverse_rows",
    "translations_pushforward",
    "translations_pushforward_rows",
    "icnn_forward",
    "icnn_value_grad",
    "mlp_forward",
    "padded_stack",
    "projected_icnn_field",
]


@_jit
def translation_root(r2: float, ww: float, wv: float, vv: float) -> float:
    """lam in [0, 1], the root of h(lam) = lam - exp(-r2 (ww - 2 lam wv + lam^2 vv)) (FDM: one
    translation y = x + exp(-rho^2 |x - c|^2) v inverted as x = y - lam v, with w = y - c,
    ww = |w|^2, wv = w^T v, vv = |v|^2); h' = 1 - 2 r2 k (wv - lam vv) > 0 for an invertible
    translation. Safeguarded Newton from lam = exp(-r2 ww) (the root when v is small): bisection
    on the bracket [lo, hi] when a step leaves it, at most 60 steps, until |h| <= 4e-16."""
    lo, hi = 0.0, 1.0
    lam = math.exp(-r2 * ww)
    for _ in range(60):
        k = math.exp(-r2 * (ww - 2 * lam * wv + lam * lam * vv))
        h = lam - k
        if h < 0:
            lo = lam
        elif h > 0:
            hi = lam
        if abs(h) <= 4e-16:
            break
        new = lam - h / (1.0 - 2 * r2 * k * (wv - lam * vv))
        lam = new if lo <= new <= hi else 0.5 * (lo + hi)
    return lam


@_jit
def _invert_into(z: np.ndarray, rho: np.ndarray, C: np.ndarray, V: np.ndarray, path: np.ndarray,
                 keep_path: bool) -> None:
    """z <- Phi^-1(z) in place, the translations inverted last to first; with ``keep_path``,
    path[j] = z_{j-1}, the point that psi_j maps (the input of translation j)."""
    d = z.shape[0]
    for j in range(rho.shape[0] - 1, -1, -1):
        ww = 0.0
        wv = 0.0
        vv = 0.0
        for i in range(d):
            w0 = z[i] - C[j, i]
            ww += w0 * w0
            wv += w0 * V[j, i]
            vv += V[j, i] * V[j, i]
        lam = translation_root(rho[j] ** 2, ww, wv, vv)
        for i in range(d):
            z[i] = z[i] - lam * V[j, i]
        if keep_path:
            for i in range(d):
                path[j, i] = z[i]


@_jit
def translations_inverse(y: np.ndarray, rho: np.ndarray, C: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Phi^-1(y) for Phi = psi_K o ... o psi_1, psi_j(x) = x + exp(-rho_j^2 |x - c_j|^2) v_j
    (FDM): each translation inverted exactly by :func:`translation_root`."""
    z = y.copy()
    _invert_into(z, rho, C, V, np.empty((0, 0)), False)
    return z


@_jit
def translations_inverse_rows(Y: np.ndarray, rho: np.ndarray, C: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Phi^-1 of every row of Y (n, d): :func:`translations_inverse` row by row, so a point's
    value never depends on the other points of the batch."""
    out = Y.copy()
    none = np.empty((0, 0))
    for r in range(Y.shape[0]):
        _invert_into(out[r], rho, C, V, none, False)
    return out


@_jit
def translations_pushforward(z: np.ndarray, u: np.ndarray, rho: np.ndarray, C: np.ndarray,
                             V: np.ndarray) -> np.ndarray:
    """J_Phi(z) u, the translations applied in order: u <- u - 2 rho^2 k (w^T u) v, z <- z + k v
    with w = z - c, k = exp(-rho^2 |w|^2) (``FDM.jacobian_vector``)."""
    d = z.shape[0]
    z = z.copy()
    u = u.copy()
    w = np.empty(d)
    for j in range(rho.shape[0]):
        r2 = rho[j] ** 2
        ww = 0.0
        wu = 0.0
        for i in range(d):
            w[i] = z[i] - C[j, i]
            ww += w[i] * w[i]
            wu += w[i] * u[i]
        k = math.exp(-r2 * ww)
        a = 2 * r2 * k * wu
        for i in range(d):
            u[i] = u[i] - a * V[j, i]
            z[i] = z[i] + k * V[j, i]
    return u


@_jit
def translations_pushforward_rows(Z: np.ndarray, U: np.ndarray, rho: np.ndarray, C: np.ndarray,
                                  V: np.ndarray) -> np.ndarray:
    """J_Phi(Z_r) U_r for every row r (both (n, d)): :func:`translations_pushforward` row by row."""
    out = np.empty_like(U)
    for r in range(Z.shape[0]):
        out[r] = translations_pushforward(Z[r], U[r], rho, C, V)
    return out


@_jit
def translations_energy_grad_rows(Y: np.ndarray, rho: np.ndarray, C: np.ndarray, V: np.ndarray,
                                  want_grad: bool) -> tuple[np.ndarray, np.ndarray]:
    """FDM's energy |x|^2, x = Phi^-1(y), and its gradient J_Phi(x)^-T 2x for every row of Y
    (n, d), all in the scaled units. The gradient is applied factor by factor, first to last,
    with Sherman-Morrison on each rank-one J_j = I - a_j v_j w_j^T:

        J_j^-T g = g + a_j (v_j^T g) / (1 - a_j w_j^T v_j) w_j,
        w_j = z_{j-1} - c_j,  a_j = 2 rho_j^2 exp(-rho_j^2 |w_j|^2).

    Without ``want_grad`` the gradient array is (0, d)."""
    n, d = Y.shape
    K = rho.shape[0]
    E = np.empty(n)
    G = np.empty((n if want_grad else 0, d))
    path = np.empty((K, d))
    z = np.empty(d)
    g = np.empty(d)
    for r in range(n):
        for i in range(d):
            z[i] = Y[r, i]
        _invert_into(z, rho, C, V, path, want_grad)
        e = 0.0
        for i in range(d):
            e += z[i] * z[i]
        E[r] = e
        if not want_grad:
            continue
        for i in range(d):
            g[i] = 2.0 * z[i]
        for j in range(K):
            r2 = rho[j] ** 2
            ww = 0.0
            wv = 0.0
            gv = 0.0
            for i in range(d):
                w0 = path[j, i] - C[j, i]
                ww += w0 * w0
                wv += w0 * V[j, i]
                gv += g[i] * V[j, i]
            al = 2 * r2 * math.exp(-r2 * ww)
            f = al * gv / (1.0 - al * wv)
            for i in range(d):
                g[i] = g[i] + f * (path[j, i] - C[j, i])
        for i in range(d):
            G[r, i] = g[i]
    return E, G


@_jit
def coupling_flow(x: np.ndarray, kept: np.ndarray, n_kept: np.ndarray, moved: np.ndarray,
                  n_moved: np.ndarray, Om_s: np.ndarray, be_s: np.ndarray, A_s: np.ndarray,
                  Om_t: np.ndarray, be_t: np.ndarray, A_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """phi(x) and J_phi(x) of an affine coupling flow (``dsbench.plugins.sds_ef.flow_forward``):
    per layer, with x_k the kept and x_m the moved coordinates,

        s = A_s cos(Om_s x_k + be_s),  t = A_t cos(Om_t x_k + be_t),  y_m = x_m + (x_m (e^s - 1) + t),
        J_m <- J_m + B J_k + (e^s - 1) J_m,   B = diag(x_m e^s) Ds + Dt,
        Ds_ij = -sum_f A_s[i, f] sin(Om_s x_k + be_s)_f Om_s[f, j]   (Dt likewise).

    Layers are padded to common sizes: layer l uses ``kept[l, :n_kept[l]]``,
    ``moved[l, :n_moved[l]]``, ``Om[l, :, :n_kept[l]]`` and ``A[l, :n_moved[l], :]``.
    """
    d = x.shape[0]
    X = x.copy()
    J = np.eye(d)
    F = be_s.shape[1]
    for layer in range(kept.shape[0]):
        nk, nm = n_kept[layer], n_moved[layer]
        if nm == 0:
            continue
        cs, ss = np.empty(F), np.empty(F)
        ct, st = np.empty(F), np.empty(F)
        for f in range(F):
            a_s = be_s[layer, f]
            a_t = be_t[layer, f]
            for j in range(nk):
                xk = X[kept[layer, j]]
                a_s += Om_s[layer, f, j] * xk
                a_t += Om_t[layer, f, j] * xk
            cs[f], ss[f] = math.cos(a_s), math.sin(a_s)
            ct[f], st[f] = math.cos(a_t), math.sin(a_t)
        Jk = np.empty((nk, d))
        for j in range(nk):
            Jk[j] = J[kept[layer, j]]
        for i in range(nm):
            s = 0.0
            t = 0.0
            for f in range(F):
                s += A_s[layer, i, f] * cs[f]
                t += A_t[layer, i, f] * ct[f]
            es = math.exp(s)
            m = moved[layer, i]
            xm = X[m]
            B = np.empty(nk)
            for j in range(nk):
                ds = 0.0
                dt = 0.0
                for f in range(F):
                    ds -= A_s[layer, i, f] * ss[f] * Om_s[layer, f, j]
                    dt -= A_t[layer, i, f] * st[f] * Om_t[layer, f, j]
                B[j] = xm * es * ds + dt
            for c in range(d):
                dj = (es - 1.0) * J[m, c]
                for j in range(nk):
                    dj += B[j] * Jk[j, c]
                J[m, c] = J[m, c] + dj
            X[m] = xm + (xm * (es - 1.0) + t)
    return X, J


@_jit
def coupling_flow_field(x: np.ndarray, y0: np.ndarray, kept: np.ndarray, n_kept: np.ndarray,
                        moved: np.ndarray, n_moved: np.ndarray, Om_s: np.ndarray, be_s: np.ndarray,
                        A_s: np.ndarray, Om_t: np.ndarray, be_t: np.ndarray, A_t: np.ndarray) -> np.ndarray:
    """-J_psi(x)^-1 psi(x), psi = phi - y0 (SDS-EF's natural-gradient field, ``field_scaled``
    without the speed), J solved by LU with partial pivoting as ``torch.linalg.solve``."""
    Y, J = coupling_flow(x, kept, n_kept, moved, n_moved, Om_s, be_s, A_s, Om_t, be_t, A_t)
    return -np.linalg.solve(J, Y - y0)


# --- networks: an MLP policy and the ICNN energy, projected (icnn-ds, snds) ----------------------
_SOFTPLUS_THRESHOLD = 20.0  # torch.nn.functional.softplus: a itself above it
ACTIVATION_CODES = {"tanh": 0, "leaky_relu": 1}


def padded_stack(mats: list[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
    """The arrays ``mats`` zero-padded to ``shape`` and stacked, (len(mats), *shape): one array a
    compiled kernel can index by layer. Padded units have zero weights in and out, so they add
    nothing (an activation with s(0) = 0 keeps them at 0; the ICNN's softplus(0) is multiplied by
    zero weights)."""
    out = np.zeros((len(mats), *shape))
    for k, m in enumerate(mats):
        m = np.asarray(m, dtype=float)
        out[(k, *(slice(0, s) for s in m.shape))] = m
    return out


@_jit
def mlp_forward(x: np.ndarray, A: np.ndarray, c: np.ndarray, n_out: int, act: int) -> np.ndarray:
    """N(x) = A_L s(... s(A_0 x + c_0) ...) + c_L (``dsbench.models.onepoint.mlp_step``), layers
    zero-padded to A (L, M, M), c (L, M); s = tanh (act 0) or leaky ReLU with slope 0.01 (act 1);
    the first ``n_out`` outputs of the last layer returned."""
    L, M = A.shape[0], A.shape[1]
    h = np.zeros(M)
    h[: x.shape[0]] = x
    nxt = np.empty(M)
    for k in range(L):
        for i in range(M):
            s = c[k, i]
            for j in range(M):
                s += A[k, i, j] * h[j]
            if k < L - 1:
                if act == 0:
                    s = math.tanh(s)
                elif s <= 0:
                    s = 0.01 * s
            nxt[i] = s
        h, nxt = nxt, h
    return h[:n_out].copy()


@_jit
def icnn_forward(x: np.ndarray, W: np.ndarray, b: np.ndarray, U: np.ndarray, u: np.ndarray,
                 w: np.ndarray, slopes: np.ndarray) -> float:
    """g(x) = u^T z_K + w^T x of the ICNN: a_0 = W_0 x + b_0, a_k = U_k z_(k-1) + W_k x + b_k,
    z_k = softplus(a_k) as torch computes it (a itself above 20); ``slopes`` (n, H) receives
    softplus'(a_k) = sigmoid(a_k). Layers zero-padded: W (n, H, d), b (n, H), U (n, H, H) (U[0]
    unused), u (H,)."""
    n, H, d = W.shape
    z = np.empty(H)
    a = np.empty(H)
    for k in range(n):
        for i in range(H):
            s = b[k, i]
            for j in range(d):
                s += W[k, i, j] * x[j]
            if k:
                for j in range(H):
                    s += U[k, i, j] * z[j]
            a[i] = s
        for i in range(H):
            if a[i] > _SOFTPLUS_THRESHOLD:
                z[i] = a[i]
                slopes[k, i] = 1.0
            else:
                ez = math.exp(a[i])
                z[i] = math.log1p(ez)
                slopes[k, i] = ez / (ez + 1.0)
    g = 0.0
    for i in range(H):
        g += u[i] * z[i]
    for j in range(d):
        g += w[j] * x[j]
    return g


@_jit
def icnn_value_grad(x: np.ndarray, W: np.ndarray, b: np.ndarray, U: np.ndarray, u: np.ndarray,
                    w: np.ndarray, g0: float, delta: float, eps: float) -> tuple[float, np.ndarray]:
    """(V(x), grad V(x)) of the ICNN energy V = ReHU_delta(g(x) - g0) + eps |x|^2
    (``dsbench.models.onepoint.icnn_step``; g of :func:`icnn_forward`, g0 = g(0)): the gradient
    by the chain rule backwards through the layers, e_K = u, delta_k = e_k * sigmoid(a_k),
    e_(k-1) = U_k^T delta_k, dg/dx = w + sum_k W_k^T delta_k."""
    n, H, d = W.shape
    slopes = np.empty((n, H))
    g = icnn_forward(x, W, b, U, u, w, slopes)
    xx = 0.0
    for j in range(d):
        xx += x[j] * x[j]
    t = g - g0
    grad = np.empty(d)
    if t <= 0:
        for j in range(d):
            grad[j] = 2.0 * eps * x[j]
        return eps * xx, grad
    gx = w.copy()
    e = u.copy()
    dk = np.empty(H)
    for k in range(n - 1, -1, -1):  # row by row: the weights are read in memory order
        for i in range(H):
            dk[i] = e[i] * slopes[k, i]
        for i in range(H):
            for j in range(d):
                gx[j] += W[k, i, j] * dk[i]
        if k:
            e[:] = 0.0
            for i in range(H):
                for j in range(H):
                    e[j] += U[k, i, j] * dk[i]
    if t < delta:
        for j in range(d):
            grad[j] = (t / delta) * gx[j] + 2.0 * eps * x[j]
        return t * t / (2.0 * delta) + eps * xx, grad
    for j in range(d):
        grad[j] = gx[j] + 2.0 * eps * x[j]
    return t - delta / 2.0 + eps * xx, grad


@_jit
def projected_icnn_field(x: np.ndarray, A: np.ndarray, c: np.ndarray, act: int, n0: np.ndarray,
                         W: np.ndarray, b: np.ndarray, U: np.ndarray, u: np.ndarray, w: np.ndarray,
                         g0: float, delta: float, eps: float, alpha: float) -> np.ndarray:
    """Manek & Kolter's f = f_hat - ReLU(grad V^T f_hat + alpha V) grad V / |grad V|^2 with the
    nominal f_hat(x) = N(x) - N(0) (:func:`mlp_forward`) and V the ICNN
    (:func:`icnn_value_grad`), at one point (``dsbench.models.onepoint.projected_step``)."""
    d = x.shape[0]
    F = mlp_forward(x, A, c, d, act) - n0
    V, G = icnn_value_grad(x, W, b, U, u, w, g0, delta, eps)
    gg = 0.0
    gf = 0.0
    for j in range(d):
        gg += G[j] * G[j]
        gf += G[j] * F[j]
    viol = gf + alpha * V
    if viol > 0 and gg > 0:
        for j in range(d):
            F[j] = F[j] - (viol / gg) * G[j]
    return F
