"""Figures of the robot scenarios in the style of the paper's Figs. 17 and 19 (PNG and PDF).

- :func:`fig_assembly` (Fig. 17): one row per learner, one 3-D panel per scenario, tool paths in
  metres relative to the goal with the demos in grey: reproduction (c), new starts (d), moved
  goals (e, goals as stars), pushes (f, the pushed run dashed black, the push stretch red, the
  unpushed run blue) and the cylinder P = diag(1, 1, 0), r = 0.1 m (g: the unconstrained runs
  dashed, a constrained refit solid; the title counts the runs that leave the cylinder after
  entering it, past the softened band).
- :func:`fig_scan` (Fig. 19): one row per learner, one panel per joint against time: demos red,
  reproductions black, new starts blue dashed.
"""

from __future__ import annotations

import os

import numpy as np

from dsbench.scoring.scenarios import CYLINDER

__all__ = ["fig_assembly", "fig_scan", "save"]

TITLES = {"reproduction": "(c) reproduction", "new_starts": "(d) new starts", "moved_goal": "(e) moved goal",
          "push": "(f) push", "cylinder": "(g) cylinder"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path_stem: str) -> list[str]:
    """Write ``path_stem``.png and .pdf (each through a temporary file), close the figure."""
    os.makedirs(os.path.dirname(path_stem) or ".", exist_ok=True)
    out = []
    for ext in ("png", "pdf"):
        p = f"{path_stem}.{ext}"
        tmp = f"{p}.tmp.{ext}"
        fig.savefig(tmp, dpi=120, bbox_inches="tight")
        os.replace(tmp, p)
        out.append(p)
    _plt().close(fig)
    return out


def _rows(per_label: dict) -> list[str]:
    return [lab for lab in per_label if not lab.endswith("+cylinder")]


def _demos3d(ax, demos) -> None:
    for tr in demos.trajectories:
        ax.plot(tr.pos[:, 0], tr.pos[:, 1], tr.pos[:, 2], color="0.6", lw=0.9)
    ax.scatter([0], [0], [0], color="k", marker="*", s=30)


def _cylinder(ax, z_top: float) -> None:
    r = CYLINDER["r_thres"]
    a = np.linspace(0, 2 * np.pi, 60)
    for z in (0.0, z_top):
        ax.plot(r * np.cos(a), r * np.sin(a), np.full_like(a, z), color="tab:green", lw=0.6)
    for ang in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        ax.plot([r * np.cos(ang)] * 2, [r * np.sin(ang)] * 2, [0.0, z_top], color="tab:green", lw=0.4)


def _path3d(ax, p, **kw) -> None:
    ax.plot(p[:, 0], p[:, 1], p[:, 2], **kw)


def fig_assembly(demos, per_label: dict, title: str = ""):
    """Fig. 17 style grid (module docstring); ``per_label``: {label: [RunOutcome, ...]}."""
    plt = _plt()
    labels = _rows(per_label)
    cols = ["reproduction", "new_starts", "moved_goal", "push", "cylinder"]
    fig = plt.figure(figsize=(3.3 * len(cols), 3.0 * max(len(labels), 1)))
    z_top = max(float(np.max(tr.pos[:, 2])) for tr in demos.trajectories)
    for r, label in enumerate(labels):
        outs = per_label[label]
        for c, scen in enumerate(cols):
            ax = fig.add_subplot(len(labels), len(cols), r * len(cols) + c + 1, projection="3d")
            _demos3d(ax, demos)
            mine = [o for o in outs if o.run.scenario == scen]
            if scen == "push":
                repro = {o.run.demo: o for o in outs if o.run.scenario == "reproduction"}
                for o in mine:
                    if o.run.demo in repro:
                        _path3d(ax, repro[o.run.demo].path, color="tab:blue", lw=1.0)
                    _path3d(ax, o.path, color="k", lw=1.0, ls="--")
                    on = (o.t >= o.run.push.start) & (o.t < o.run.push.end)
                    _path3d(ax, o.path[on], color="tab:red", lw=2.0)
            elif scen == "cylinder":
                _cylinder(ax, z_top)
                for o in mine:
                    _path3d(ax, o.path, color="tab:blue", lw=0.9, ls="--")
                for o in per_label.get(f"{label}+cylinder", []):
                    _path3d(ax, o.path, color="tab:blue", lw=1.2)
            else:
                for o in mine:
                    _path3d(ax, o.path, color="tab:blue", lw=1.0)
                    if scen == "moved_goal":
                        g = o.run.goal_shift
                        ax.scatter([g[0]], [g[1]], [g[2]], color="tab:red", marker="*", s=40)
            if scen == "cylinder":
                n_out = sum(bool(o.row.get("cyl_violation")) for o in mine)
                note = f"{label}: {n_out}/{len(mine)} leave it"
                constrained = per_label.get(f"{label}+cylinder", [])
                if constrained:
                    n_c = sum(bool(o.row.get("cyl_violation")) for o in constrained)
                    note += f", constrained {n_c}/{len(constrained)}"
            else:
                n_ok = sum(o.row["status"] == "ok" and o.row["reached"] for o in mine)
                note = f"{label}: {n_ok}/{len(mine)} reached"
            head = TITLES[scen] if r == 0 else ""
            ax.set_title(f"{head}\n{note}" if head else note, fontsize=7)
            ax.tick_params(labelsize=5)
            for axis, name in ((ax.xaxis, "x1"), (ax.yaxis, "x2"), (ax.zaxis, "x3")):
                axis.set_label_text(f"{name} (m)", fontsize=6)
            ax.view_init(elev=22, azim=-60)
    fig.suptitle(title or f"{demos.name}: tool paths relative to the goal (demos grey)", fontsize=9)
    fig.tight_layout()
    return fig


def fig_scan(demos, per_label: dict, title: str = ""):
    """Fig. 19 style grid (module docstring); ``per_label``: {label: [RunOutcome, ...]}."""
    plt = _plt()
    labels = _rows(per_label)
    d = demos.d
    fig, axes = plt.subplots(max(len(labels), 1), d, figsize=(2.1 * d, 1.9 * max(len(labels), 1)),
                             squeeze=False, sharex=True)
    for r, label in enumerate(labels):
        outs = per_label[label]
        for k in range(d):
            ax = axes[r, k]
            for tr in demos.trajectories:
                ax.plot(tr.t, tr.pos[:, k], color="tab:red", lw=1.1, alpha=0.6)
            for o in outs:
                if o.run.scenario == "reproduction":
                    ax.plot(o.t, o.path[:, k], color="k", lw=0.7)
                elif o.run.scenario == "new_starts":
                    ax.plot(o.t, o.path[:, k], color="tab:blue", lw=0.7, ls="--")
            ax.axhline(0.0, color="0.7", lw=0.5)
            ax.tick_params(labelsize=6)
            if r == 0:
                ax.set_title(f"joint {k + 1} (rad)", fontsize=8)
            if k == 0:
                ax.set_ylabel(label, fontsize=8)
            if r == len(labels) - 1:
                ax.set_xlabel("t (s)", fontsize=7)
    fig.suptitle(title or f"{demos.name}: q - q_goal per joint (demos red, reproductions black, "
                 "new starts blue dashed)", fontsize=9)
    fig.tight_layout()
    return fig
