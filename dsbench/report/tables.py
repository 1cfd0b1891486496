"""Tables as pure functions of stored results (never a refit).

Every table counts only rows with ``status == "ok"`` and says how many demos (× seeds) that is;
a cell with no ok row is "-" with the failure reason in the ``note`` column, never NaN.
Means and standard deviations pool every ok demo of every seed (population std, ``ddof=0``);
with several seeds, ``seed_range`` gives the smallest and largest per-seed mean.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pandas as pd

from dsbench.resources import PAPER_TABLE1
from dsbench.run.files import atomic_write_csv, atomic_write_text
from dsbench.run.machine import UNRECORDED_PLATFORM
from dsbench.scoring.metrics import DTWD_CONVENTION, METRIC_COLUMNS

__all__ = ["summarise", "table1", "write_table1", "energy_table", "write_energy_table",
           "tradeoff_table", "PAPER_TABLE1", "format_mean_std"]


def format_mean_std(m: float, s: float, digits: int = 1) -> str:
    if not np.isfinite(m):
        return "-"
    return f"{m:.{digits}f} ± {s:.{digits}f}"


def summarise(df: pd.DataFrame, by=("label", "case")) -> pd.DataFrame:
    """Mean, std, count over ok rows of every metric, per group."""
    by = [b for b in by if b in df]
    out = []
    for key, g in df.groupby(by, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        ok = g[g["status"] == "ok"]
        row = dict(zip(by, key))
        row["n_ok"], row["n"] = len(ok), len(g)
        row["seeds"] = ",".join(str(s) for s in sorted(g["seed"].unique()))
        for m in METRIC_COLUMNS:
            if m in ok and ok[m].notna().any():
                v = ok[m].dropna().to_numpy(float)
                row[f"{m}_mean"], row[f"{m}_std"] = float(np.mean(v)), float(np.std(v))
                per_seed = ok.groupby("seed")[m].mean()
                row[f"{m}_seed_range"] = (
                    f"{per_seed.min():.4g}–{per_seed.max():.4g}" if len(per_seed) > 1 else ""
                )
        bad = g[g["status"] != "ok"]
        row["note"] = "" if bad.empty else (
            f"{len(bad)} not ok: {bad['status'].iloc[0]}: {str(bad['reason'].iloc[0])[:160]}"
        )
        out.append(row)
    return pd.DataFrame(out)


#: Table I's row groups, in the order the LaTeX table shows them, with their headings.
TABLE1_GROUPS = {
    "paper": "the paper's rows (this harness's readings)",
    "variant": "labelled variants: as the NEUM authors' code runs them",
    "extended": "extended rows: learners the paper does not report (no paper value)",
}


def _row_info(rows, label: str, paper: pd.DataFrame) -> tuple[str | None, str, str]:
    """(paper row, variant, group) of a study row label; without study rows, a label is its own
    paper row when the paper has it, else an extended row."""
    for r in rows or ():
        if r.label == label:
            return r.paper_name, r.variant, r.group
    if (paper.method == label).any():
        return label, "", "paper"
    return None, "", "extended"


def table1(df: pd.DataFrame, paper_csv: str = PAPER_TABLE1, rows=None) -> pd.DataFrame:
    """Table I: SEA and DTWD (mean, std) per (case, method) beside the paper's, with ratios.

    ``rows``: the study's rows (:class:`dsbench.study.studies.StudyRow`), which say for each
    label which paper row its paper columns show (``paper_name``; none: empty paper columns and no
    ratio), what it is (``variant``) and its ``group`` (paper / variant / extended)."""
    s = summarise(df)
    paper = pd.read_csv(paper_csv)
    out = []
    for _, r in s.iterrows():
        paper_row, variant, group = _row_info(rows, r["label"], paper)
        p = paper[(paper.case == r["case"]) & (paper.method == paper_row)] if paper_row else paper.iloc[:0]
        row = {"case": r["case"], "method": r["label"], "group": group, "variant": variant,
               "n_ok": f"{r['n_ok']}/{r['n']}", "seeds": r["seeds"]}
        for m in ("sea", "dtwd"):
            mean, std = r.get(f"{m}_mean", np.nan), r.get(f"{m}_std", np.nan)
            row[f"{m}_mean"], row[f"{m}_std"] = mean, std
            pm = float(p[f"{m}_mean"].iloc[0]) if len(p) else np.nan
            ps = float(p[f"{m}_std"].iloc[0]) if len(p) else np.nan
            row[f"paper_{m}_mean"], row[f"paper_{m}_std"] = pm, ps
            row[f"{m}_ratio"] = mean / pm if np.isfinite(mean) and np.isfinite(pm) else np.nan
            if r.get(f"{m}_seed_range"):
                row[f"{m}_seed_range"] = r[f"{m}_seed_range"]
        row["note"] = r["note"]
        out.append(row)
    return pd.DataFrame(out)


def _latex_escape(s: str) -> str:
    return str(s).replace("_", r"\_").replace("&", r"\&").replace("%", r"\%").replace("τ", r"$\tau$")


def _latex_block(t: pd.DataFrame) -> list[str]:
    """One tabular: a row per case, SEA then DTWD per method, the paper's value in brackets."""
    methods = list(dict.fromkeys(t["method"]))
    ref = " [paper]" if np.isfinite(t[["paper_sea_mean", "paper_dtwd_mean"]].to_numpy(float)).any() else ""
    lines = [
        r"\begin{tabular}{l" + "c" * (2 * len(methods)) + "}", r"\hline",
        rf"Case & \multicolumn{{{len(methods)}}}{{c}}{{SEA (std){ref}}} & "
        rf"\multicolumn{{{len(methods)}}}{{c}}{{DTWD (std){ref}}} \\",
        " & " + " & ".join(_latex_escape(m) for m in methods * 2) + r" \\", r"\hline",
    ]
    for case, g in t.groupby("case", sort=False):
        cells = []
        for m in ("sea", "dtwd"):
            for meth in methods:
                r = g[g["method"] == meth]
                if r.empty or not np.isfinite(r[f"{m}_mean"].iloc[0]):
                    cells.append("-")
                    continue
                r = r.iloc[0]
                paper = (f" [{r[f'paper_{m}_mean']:.1f}]" if np.isfinite(r[f"paper_{m}_mean"]) else "")
                cells.append(f"{r[f'{m}_mean']:.1f} ({r[f'{m}_std']:.1f}){paper}")
        lines.append(_latex_escape(case) + " & " + " & ".join(cells) + r" \\")
    lines += [r"\hline", r"\end{tabular}"]
    return lines


def table1_latex(t: pd.DataFrame, caption: str) -> str:
    """Table I as LaTeX: one tabular per row group (the paper's rows, the labelled variants, the
    extended rows), each under its heading, so no tabular grows wider than the paper's."""
    groups = t["group"] if "group" in t else pd.Series("paper", index=t.index)
    present = [g for g in TABLE1_GROUPS if (groups == g).any()]
    lines = [r"\begin{table}[t]", r"\centering", r"\caption{" + _latex_escape(caption) + "}"]
    for k, g in enumerate(present):
        if len(present) > 1:
            heading = r"\par\textit{" + _latex_escape(TABLE1_GROUPS[g]) + r"}\par"
            lines += ([r"\medskip"] if k else []) + [heading]
        lines += _latex_block(t[groups == g])
    lines += [r"\end{table}", ""]
    return "\n".join(lines)


def provenance(df: pd.DataFrame) -> dict:
    """Protocol, seeds, conventions, commits, versions, the platforms the rows were computed on
    and every job's hyperparameters."""
    cols = [c for c in ("label", "case", "method", "hyperparameters", "protocol", "seed") if c in df]
    hp = df[cols].drop_duplicates().to_dict(orient="records") if cols else []
    first = df.iloc[0] if len(df) else {}
    return {
        "protocol": sorted(df["protocol"].dropna().unique().tolist()) if "protocol" in df else [],
        "seeds": sorted(int(s) for s in df["seed"].dropna().unique()) if "seed" in df else [],
        "dtwd_convention": f"{DTWD_CONVENTION} (docs/metrics.md)",
        "sea_units": "squared position units (mm^2 on LASA)",
        "git_commit": sorted(df["git_commit"].dropna().unique().tolist()) if "git_commit" in df else [],
        "versions": json.loads(first["versions"]) if "versions" in df and isinstance(first["versions"], str)
        else {},
        "platforms": platform_counts(df),
        "jobs": hp,
    }


def platform_counts(df: pd.DataFrame) -> dict[str, int]:
    """Rows per floating-point platform they were computed on (:mod:`dsbench.run.machine`; the
    same code and seed can give other numbers on another one); rows of jobs not run (``missing``
    in a partial report) are not counted."""
    if "status" in df:
        df = df[df["status"] != "missing"]
    col = df["platform"] if "platform" in df else pd.Series(index=df.index, dtype=object)
    return {str(k): int(v) for k, v in col.fillna(UNRECORDED_PLATFORM).value_counts().sort_index().items()}


def write_table1(df: pd.DataFrame, out_dir: str = "tables", name: str = "table1", rows=None) -> pd.DataFrame:
    """Write ``<name>.csv``, ``<name>.tex`` and ``<name>.provenance.json``; return the table
    (``rows``: the study's rows, as :func:`table1`)."""
    t = table1(df, rows=rows)
    atomic_write_csv(t.round(4), os.path.join(out_dir, f"{name}.csv"))
    seeds = ",".join(str(s) for s in sorted(df["seed"].unique()))
    cap = (f"SEA and DTWD, mean (std) over demos, ours beside the paper's [in brackets]; protocol "
           f"{', '.join(df['protocol'].unique())}; seeds {seeds}; DTWD = {DTWD_CONVENTION}")
    atomic_write_text(os.path.join(out_dir, f"{name}.tex"), table1_latex(t, cap))
    atomic_write_text(os.path.join(out_dir, f"{name}.provenance.json"),
                      json.dumps(provenance(df), indent=1, default=str))
    return t


def energy_table(df: pd.DataFrame, rows=None) -> pd.DataFrame:
    """E1 and E2 (mean, std) per (case, energy) — the numbers of Fig. 10; ``variant`` says what
    each row is (the study rows' ``variant``, when ``rows`` are given)."""
    s = summarise(df)
    variants = {r.label: r.variant for r in rows or ()}
    s["variant"] = [variants.get(lab, "") for lab in s["label"]]
    keep = ["case", "label", "variant", "n_ok", "n", "seeds", "e1_mean", "e1_std", "e2_mean", "e2_std",
            "note"]
    return s[[c for c in keep if c in s]]


def write_energy_table(df: pd.DataFrame, out_dir: str = "tables", name: str = "fig10",
                       rows=None) -> pd.DataFrame:
    t = energy_table(df, rows)
    atomic_write_csv(t.round(4), os.path.join(out_dir, f"{name}.csv"))
    labels = list(dict.fromkeys(t["label"]))
    lines = [r"\begin{tabular}{l" + "cc" * len(labels) + "}", r"\hline",
             "Case & " + " & ".join(r"\multicolumn{2}{c}{" + _latex_escape(x) + "}" for x in labels)
             + r" \\", " & " + " & ".join(["E1", "E2"] * len(labels)) + r" \\", r"\hline"]
    for case, g in t.groupby("case", sort=False):
        cells = []
        for lab in labels:
            r = g[g["label"] == lab]
            for m in ("e1", "e2"):
                if r.empty or f"{m}_mean" not in r or not np.isfinite(r[f"{m}_mean"].iloc[0]):
                    cells.append("-")
                else:
                    cells.append(f"{r[f'{m}_mean'].iloc[0]:.3f} ({r[f'{m}_std'].iloc[0]:.3f})")
        lines.append(_latex_escape(case) + " & " + " & ".join(cells) + r" \\")
    lines += [r"\hline", r"\end{tabular}", ""]
    atomic_write_text(os.path.join(out_dir, f"{name}.tex"), "\n".join(lines))
    atomic_write_text(os.path.join(out_dir, f"{name}.provenance.json"),
                      json.dumps(provenance(df), indent=1, default=str))
    return t


def print_table1(t: pd.DataFrame) -> str:
    """Human-readable Table I with the paper's values and ratios side by side."""
    rows = []
    for _, r in t.iterrows():
        rows.append({
            "case": r["case"], "method": r["method"], "ok": r["n_ok"],
            "SEA ours": format_mean_std(r["sea_mean"], r["sea_std"]),
            "SEA paper": format_mean_std(r["paper_sea_mean"], r["paper_sea_std"]),
            "SEA ratio": f"{r['sea_ratio']:.2f}" if np.isfinite(r["sea_ratio"]) else "-",
            "DTWD ours": format_mean_std(r["dtwd_mean"], r["dtwd_std"]),
            "DTWD paper": format_mean_std(r["paper_dtwd_mean"], r["paper_dtwd_std"]),
            "DTWD ratio": f"{r['dtwd_ratio']:.2f}" if np.isfinite(r["dtwd_ratio"]) else "-",
            "note": r["note"][:70],
        })
    with pd.option_context("display.width", 250, "display.max_colwidth", 70):
        return pd.DataFrame(rows).to_string(index=False)


def tradeoff_table(audit_df: pd.DataFrame, score_df: pd.DataFrame | None = None, factor: float = 2.0,
                   dt_divisor: float = 1.0) -> pd.DataFrame:
    """Per setting (``label`` where the rows have one, else ``spec``): mean SEA on the demos over
    cases (from ``score_df`` rows if given, else the audit's ``demo_reproduction`` rows) against
    the median time to the goal (relative to the demos' duration, mean over cases) and the share
    reached, from off-demo starts in the ``factor`` box at the ``dt_divisor`` step."""
    key = "label" if "label" in audit_df and audit_df["label"].notna().all() else "spec"
    a = audit_df[(audit_df.get("check") == "rollout") & (audit_df["factor"] == factor)
                 & (audit_df["dt_divisor"] == dt_divisor) & (audit_df["status"] == "ok")]
    keys = ["method", key, "case"]
    off = a.groupby(keys, sort=False).agg(t_reach=("t_reach_median_rel", "mean"),
                                           reached=("share_reached", "mean")).reset_index()
    if score_df is not None:
        s = score_df[score_df["status"] == "ok"].groupby(keys, sort=False)["sea"].mean()
    else:
        d = audit_df[audit_df.get("check") == "demo_reproduction"]
        s = d.groupby(keys, sort=False)["demo_sea_mean"].mean()
    off = off.merge(s.rename("sea").reset_index(), on=keys, how="left")
    hp = audit_df.drop_duplicates(key).set_index(key)["hyperparameters"]
    out = off.groupby(["method", key], sort=False).agg(
        sea=("sea", "mean"), t_reach=("t_reach", "mean"), reached=("reached", "mean"),
        n_cases=("case", "nunique")).reset_index()
    if key == "label":
        spec = audit_df.drop_duplicates("label").set_index("label")["spec"]
        out.insert(2, "spec", out["label"].map(spec))
    out["hyperparameters"] = out[key].map(hp)
    return pd.DataFrame(out)
