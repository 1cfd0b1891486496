"""Figures as pure functions of stored results (rows, rollouts and 2-D fields kept per job).

Figures are written as PNG and PDF. Fig. 10: E1/E2 bars with one std; Fig. 11: energy contours
with demo points satisfying (red dot, ∇Vᵀẋ < 0) or violating (blue cross) the energy; Fig. 12 (and
Fig. 9-style grids): demos and reproductions; Fig. 14: velocity fields away from the demos
(:func:`plot_generalisation`); the audit's starts by class (:func:`plot_audit`).

Every figure is a :class:`matplotlib.figure.Figure` built with the object API: no pyplot state
and no backend switch, so drawing a figure changes nothing global in the calling program.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from dsbench.data.catalogue import load_case
from dsbench.data.demos import Demos
from dsbench.run.files import atomic_write
from dsbench.scoring.jobs import JobResult

__all__ = ["fig_energy_bars", "fig_energy_contours", "fig_reproductions", "fig_oneshot", "fig_joints",
           "fig_tradeoff", "plot_audit", "plot_generalisation", "save"]


#: per format, the metadata a figure file is written with: no creation date in a PDF, so the
#: same figure rebuilt from the same results is the same bytes (PNGs carry no date)
_METADATA = {"png": None, "pdf": {"CreationDate": None}}


def save(fig: Figure, path_stem: str) -> list[str]:
    """Write ``fig`` as ``<path_stem>.png`` and ``.pdf`` (atomically, without a creation date:
    the same figure is the same bytes); returns the paths."""
    out = []
    for ext in ("png", "pdf"):
        p = f"{path_stem}.{ext}"
        atomic_write(p, lambda tmp, ext=ext: fig.savefig(tmp, format=ext, dpi=130, bbox_inches="tight",
                                                         metadata=_METADATA[ext]))
        out.append(p)
    return out


def fig_energy_bars(summary: pd.DataFrame, title: str = ""):
    """Fig. 10: E1 (top) and E2 (bottom), mean ± one std, cases × energies."""
    cases = list(dict.fromkeys(summary["case"]))
    labels = list(dict.fromkeys(summary["label"]))
    fig = Figure(figsize=(max(8, 1.6 * len(cases)), 6))
    axes = fig.subplots(2, 1, sharex=True)
    w = 0.8 / max(len(labels), 1)
    x = np.arange(len(cases))
    for ax, m in zip(axes, ("e1", "e2")):
        for i, lab in enumerate(labels):
            s = summary[summary["label"] == lab].set_index("case").reindex(cases)
            mean = s.get(f"{m}_mean", pd.Series(np.nan, index=cases)).to_numpy(float)
            std = s.get(f"{m}_std", pd.Series(np.nan, index=cases)).to_numpy(float)
            ax.bar(x + (i - (len(labels) - 1) / 2) * w, np.nan_to_num(mean), w, yerr=np.nan_to_num(std),
                   label=lab, capsize=2)
        ax.set_ylabel(m.upper())
        ax.set_ylim(bottom=0)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(ncol=min(len(labels), 5), fontsize=8, loc="upper left")
    axes[-1].set_xticks(x, cases, rotation=15)
    if title:
        axes[0].set_title(title)
    return fig


def _demos_for(res: JobResult):
    return load_case(res.job.case, res.job.protocol)


def _panel_figure(grid, draw, title: str = "", cases: Sequence[str] | None = None, wrap: int = 6):
    """A (label row) x (case column) grid of panels; ``draw(ax, res)`` draws one stored result
    and returns False when the result has nothing to draw. A single label over more than
    ``wrap`` cases is wrapped into rows of ``wrap`` panels, each titled with its case."""
    if len(grid) == 1 and len(grid[0]) > wrap:
        label = grid[0][0][0]
        flat = list(grid[0])
        cases = None
        grid = [[(label if k == 0 else "", r) for _, r in flat[k:k + wrap]]
                for k in range(0, len(flat), wrap)]
    nr, nc = len(grid), max(len(r) for r in grid)
    fig = Figure(figsize=(2.6 * nc, 2.5 * nr))
    axes = fig.subplots(nr, nc, squeeze=False)
    for i, row in enumerate(grid):
        for j, (label, res) in enumerate(row):
            ax = axes[i, j]
            ax.set_xticks([])
            ax.set_yticks([])
            if res is None or draw(ax, res) is False:
                ax.text(0.5, 0.5, "no result", ha="center", va="center", transform=ax.transAxes)
            else:
                ax.plot(0, 0, "k*", ms=6)
            if i == 0 or cases is None:
                case = cases[j] if cases is not None else (res.job.case if res is not None else "")
                ax.set_title(case, fontsize=8)
            if j == 0:
                ax.set_ylabel(label, fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def _draw_energy(ax, res: JobResult):
    a = res.artifacts
    if "energy" not in a:
        return False
    E = a["energy"]
    levels = np.unique(np.quantile(E, np.linspace(0.0, 1.0, 25) ** 2))
    ax.contour(a["grid_x"], a["grid_y"], E, levels=levels, linewidths=0.5, cmap="viridis")
    X = np.concatenate([tr.pos for tr in _demos_for(res).trajectories])
    good = a["demo_vdot"] < 0
    ax.plot(X[good, 0], X[good, 1], ".", color="red", ms=1.5)
    ax.plot(X[~good, 0], X[~good, 1], "x", color="blue", ms=2.5)
    return True


def _draw_reproduction(ax, res: JobResult, streamlines: bool = False):
    a = res.artifacts
    if streamlines and "velocity" in a:
        V = a["velocity"]
        ax.streamplot(a["grid_x"], a["grid_y"], V[..., 0], V[..., 1],
                      color=np.linalg.norm(V, axis=2), cmap="Greys", density=0.8, linewidth=0.5,
                      arrowsize=0.5)
    for tr in _demos_for(res).trajectories:
        ax.plot(tr.pos[:, 0], tr.pos[:, 1], color="tab:red", lw=1.5, alpha=0.5)
        ax.plot(*tr.pos[0], "ko", ms=2)
    for path in res.paths.values():
        ax.plot(path[:, 0], path[:, 1], color="k", lw=0.8)
    P, r = res.hyperparameters.get("P"), res.hyperparameters.get("r_thres") or 0.0
    if P is not None and r > 0:  # the position constraint's set {x^T P x = r^2} (Fig. 13)
        t = np.linspace(0, 2 * np.pi, 200)
        w, U = np.linalg.eigh(np.asarray(P, float))
        E = (U @ np.diag(1 / np.sqrt(np.maximum(w, 1e-12))) @ np.stack([np.cos(t), np.sin(t)])) * r
        ax.fill(E[0], E[1], color="0.8", alpha=0.6, zorder=0)
    if res.status != "ok":
        ax.text(0.02, 0.02, res.status, transform=ax.transAxes, color="red", fontsize=7)
    return True


def fig_oneshot(table: pd.DataFrame, title: str = ""):
    """Fig. 15 (a, c): E2 and SEA per demo, learned from that demo alone against from all demos."""
    cases = list(dict.fromkeys(table["case"]))
    fig = Figure(figsize=(2.8 * len(cases), 5))
    axes = fig.subplots(2, len(cases), squeeze=False)
    for j, case in enumerate(cases):
        g = table[table["case"] == case]
        x = np.arange(len(g))
        for i, m in enumerate(("e2", "sea")):
            ax = axes[i, j]
            if f"{m}_full" not in g:
                ax.set_axis_off()
                continue
            ax.bar(x - 0.2, g[f"{m}_full"], 0.4, label="all demos")
            ax.bar(x + 0.2, g[f"{m}_oneshot"], 0.4, label="one demo")
            ax.set_xticks(x, [f"T{k - 1}" for k in g["demo"]], fontsize=7)
            ax.set_title(f"{case}: {m.upper()}", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def fig_joints(res: JobResult, title: str = ""):
    """Fig. 19 style: each coordinate (joint) against time, demos (red) and reproductions (black)."""
    demos = _demos_for(res)
    d = demos.d
    nc = min(d, 4)
    nr = int(np.ceil(d / nc))
    fig = Figure(figsize=(3.2 * nc, 2.4 * nr))
    axes = fig.subplots(nr, nc, squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        if k >= d:
            ax.set_axis_off()
            continue
        for tr in demos.trajectories:
            ax.plot(tr.t - tr.t[0], tr.pos[:, k], color="tab:red", lw=1.2, alpha=0.5)
        for idx, path in res.paths.items():
            tr = demos.trajectories[demos.indices.index(idx)]
            ax.plot(tr.t - tr.t[0], path[:, k], color="k", lw=0.8)
        ax.set_title(f"x{k + 1}", fontsize=8)
        ax.axhline(0.0, color="0.6", lw=0.5)
    fig.suptitle(title or f"{res.job.label} on {res.job.case}")
    fig.tight_layout()
    return fig


def fig_energy_contours(grid: Sequence[Sequence[tuple[str, JobResult | None]]], title: str = "",
                        cases: Sequence[str] | None = None):
    """Fig. 11: energy contours per (energy row, case column), demo points red where
    grad V . xdot < 0 (consistent) and blue crosses where not, from the stored 2-D fields."""
    return _panel_figure(grid, _draw_energy, title, cases)


def fig_reproductions(grid: Sequence[Sequence[tuple[str, JobResult | None]]], title: str = "",
                      streamlines: bool = False, cases: Sequence[str] | None = None):
    """Fig. 12 / Fig. 9 style: demos (red) and reproductions (black) per (learner, case)."""
    return _panel_figure(grid, lambda ax, res: _draw_reproduction(ax, res, streamlines), title, cases)


def fig_tradeoff(table: pd.DataFrame, title: str = ""):
    """The accuracy-convergence trade-off from :func:`dsbench.report.tables.tradeoff_table` rows (with
    ``label`` and, optionally, ``paper_setting``): SEA on the demos against the median time to
    the goal from off-demo starts, one line per method through its settings. Points carry a
    number; the key beside the axes gives each number's setting and share of starts reached, so
    close points stay readable. The paper's settings are starred."""
    fig = Figure(figsize=(11, 5.2))
    ax, key = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 1.35]})
    lines = []
    n = 0
    for i, (meth, g) in enumerate(table.groupby("method", sort=False)):
        col = f"C{i % 10}"
        g = g.sort_values("t_reach")
        ax.plot(g["t_reach"], g["sea"], "-o", c=col, ms=5, label=meth)
        for _, r in g.iterrows():
            n += 1
            ax.annotate(str(n), (r["t_reach"], r["sea"]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points", color=col, fontweight="bold")
            star = bool(r.get("paper_setting", False))
            if star:
                ax.plot(r["t_reach"], r["sea"], "*", c=col, ms=15, mec="k", zorder=5)
            lines.append((col, f"{n:2d}  {r['label']}{' *' if star else ''}  ({100 * r['reached']:.0f} %)"))
    ax.set_xscale("log")
    from matplotlib.ticker import FormatStrFormatter

    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(FormatStrFormatter("%g"))
    ax.tick_params(axis="x", which="minor", labelsize=7)
    ax.set_xlabel("median time to the goal from off-demo starts (× demo duration, log scale)")
    ax.set_ylabel("SEA on the demos, mean over cases (mm²)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title or "accuracy on the demos against convergence away from them", fontsize=9)
    key.axis("off")
    for j, (col, text) in enumerate(lines):
        key.text(0.0, 1.0 - j * 0.95 / max(len(lines), 1), text, color=col, fontsize=7,
                 family="monospace", va="top", transform=key.transAxes)
    key.text(0.0, 0.0, "* the published setting; (share of starts reached)", fontsize=7,
             transform=key.transAxes)
    fig.tight_layout()
    return fig


# --- the stability audit's arrays (dsbench.scoring.audit) ---------------------------------------
_CLASS_COLOURS = {"reached": "tab:green", "stalled": "tab:orange", "moving": "tab:blue",
                  "diverged": "tab:red", "nonfinite": "black"}


def plot_audit(arrays: dict, demos: Demos | None = None, tag: str = "dt1", ax=None, title: str = ""):
    """The audit's starts coloured by their class at the step ``tag`` (2-D: first two
    coordinates), the ends of failed starts as squares, energy minima as black crosses; drawn
    into ``ax`` if given, else into a new figure. Returns the figure."""
    if ax is None:
        ax = Figure(figsize=(5, 4.5)).subplots()
    X0, cls = arrays.get("starts"), arrays.get(f"class_{tag}")
    if X0 is not None and cls is not None:
        for c, col in _CLASS_COLOURS.items():
            m = cls == c
            if m.any():
                ax.scatter(X0[m, 0], X0[m, 1], s=12, c=col, label=f"{c} ({int(m.sum())})")
        fin = arrays.get(f"final_{tag}")
        bad = cls != "reached"
        if fin is not None and bad.any():
            ax.scatter(fin[bad, 0], fin[bad, 1], s=20, marker="s", facecolors="none",
                       edgecolors="k", label="end of failed starts")
    mins = arrays.get("energy_minima")
    if mins is not None and len(mins):
        ax.scatter(mins[:, 0], mins[:, 1], marker="x", c="k", s=60, label="energy minimum")
    if demos is not None:
        for tr in demos:
            ax.plot(tr.pos[:, 0], tr.pos[:, 1], c="0.5", lw=0.8)
    ax.plot([0], [0], "k*", ms=10)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=6, loc="best")
    ax.set_aspect("equal", adjustable="datalim")
    return ax.figure


def plot_generalisation(fields: dict[str, dict], demos: dict | None = None, ncols: int = 3) -> Figure:
    """The paper's Fig. 14: velocity field and streamlines away from the demos, one panel per
    entry of ``fields`` ({label: arrays with ``field_x``, ``field_y``, ``field_velocity`` — or
    ``grid_x``, ``grid_y``, ``velocity`` as stored by the score task}); ``demos`` maps label ->
    Demos to overlay."""
    n = max(len(fields), 1)
    ncols = min(ncols, n)
    nrows = int(math.ceil(n / ncols))
    fig = Figure(figsize=(4 * ncols, 3.8 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax, (label, a) in zip(axes.ravel(), fields.items()):
        gx = a.get("field_x", a.get("grid_x"))
        gy = a.get("field_y", a.get("grid_y"))
        V = a.get("field_velocity", a.get("velocity"))
        if gx is None or V is None:
            ax.set_title(f"{label}: no 2-D field", fontsize=9)
            continue
        speed = np.linalg.norm(V, axis=2)
        ax.streamplot(gx, gy, V[..., 0], V[..., 1], color=np.log10(speed + 1e-12), cmap="viridis",
                      density=1.2, linewidth=0.7, arrowsize=0.7)
        if demos and label in demos:
            for tr in demos[label]:
                ax.plot(tr.pos[:, 0], tr.pos[:, 1], c="r", lw=1.0)
        ax.plot([0], [0], "k*", ms=9)
        ax.set_title(label, fontsize=9)
        ax.set_xlim(gx[0], gx[-1])
        ax.set_ylim(gy[0], gy[-1])
    for ax in axes.ravel()[len(fields):]:
        ax.axis("off")
    fig.tight_layout()
    return fig
