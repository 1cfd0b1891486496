"""One self-contained HTML page of the committed results: ``python -m dsbench report --html``.

Built from the CSV tables in ``tables/`` and the PNG figures in ``figures/`` only (never a refit,
never the cache). Every image is embedded as a ``data:`` URI and the style sheet is inline, so
the page needs no network and no other file. Sections, in order:

1. Table I beside the paper's values (``table1.csv``) and its reproductions figure;
2. rankings, when a ranking study has been run: the settings side by side, then per metric and
   setting the ranking table with its CD diagram, and the bootstrap intervals (recognised by
   their columns, whatever the study's name), and any older mean-rank table;
3. off-demo and audit summaries (``*_offdemo_summary.csv``, ``*_offdemo.csv``, the trade-off);
4. per-case and per-study figures (every other PNG);
5. every other table;
6. provenance: per study, the protocols, seeds, commits and library versions of its
   ``*.provenance.json``, and the commit this page was built at.

Each table is rendered whole (long ones inside a closed ``<details>``) with
``data-source="<file>.csv"``, so a reader (or a test) can match it row for row with its CSV.
"""

from __future__ import annotations

import base64
import glob
import html
import json
import os
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from dsbench.run.files import atomic_write_text
from dsbench.scoring.provenance import git_commit, versions

__all__ = ["build_html", "write_html", "DEFAULT_HTML"]

DEFAULT_HTML = os.path.join("results", "report.html")

#: a table longer than this is shown folded (still rendered whole)
FOLD_ROWS = 40

#: what the committed figures show, by file stem (others are captioned by their stem)
FIGURE_CAPTIONS = {
    "table1_reproductions": "Table I learners' reproductions of the six cases (the paper's Fig. 12)",
    "fig9_reproductions": "The PA on all 30 LASA shapes: reproductions (Fig. 9)",
    "fig9_energy_contours": "The PA on all 30 LASA shapes: learned energies (Fig. 9)",
    "fig10_energy_bars": "E1 and E2 of every energy, mean ± std (Fig. 10)",
    "fig10_energy_contours": "Learned energies (Fig. 11)",
    "fig13_reproductions": "The PA under the position constraint (Fig. 13)",
    "fig14_streamlines": "Reproductions over the learned fields, every learner (Fig. 14)",
    "fig15_oneshot": "One demo against all: SEA and E2 (Fig. 15)",
    "tradeoff": "SEA on the demos against the time to the goal from off-demo starts",
    "scaling": "Control-step cost against training-set size (docs/performance.md)",
    "robot_assembly": "Simulated iiwa, assembly set: tool paths per learner and scenario (docs/robot.md)",
    "robot_scan": "Simulated iiwa, scan set: each joint against time per learner (docs/robot.md)",
}

STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1500px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
h3 { font-size: 1.05em; margin-top: 1.5em; }
table { border-collapse: collapse; font-size: 0.8em; margin: 0.5em 0 1em; }
th, td { border: 1px solid #ddd; padding: 2px 6px; text-align: right; white-space: nowrap; }
th { background: #f3f3f3; position: sticky; top: 0; }
td.text { text-align: left; }
figure { margin: 1em 0; } img { max-width: 100%; border: 1px solid #eee; }
figcaption, .note { font-size: 0.85em; color: #555; }
details > summary { cursor: pointer; color: #225; }
.pair { display: flex; flex-wrap: wrap; gap: 1.5em; align-items: flex-start; }
nav a { margin-right: 1em; }
"""


@dataclass
class _Sources:
    """The files the page is built from, each used once (``used`` holds those placed so far)."""

    tables: str
    figures: str
    csv: dict[str, str] = field(default_factory=dict)  # stem -> path
    png: dict[str, str] = field(default_factory=dict)
    provenance: dict[str, str] = field(default_factory=dict)
    used: set = field(default_factory=set)

    @classmethod
    def scan(cls, tables: str, figures: str) -> _Sources:
        def stems(folder: str, ext: str) -> dict[str, str]:
            paths = sorted(glob.glob(os.path.join(folder, f"*{ext}")))
            return {os.path.basename(p)[: -len(ext)]: p for p in paths}

        return cls(tables, figures, stems(tables, ".csv"), stems(figures, ".png"),
                   stems(tables, ".provenance.json"))

    def take_csv(self, stem: str) -> str | None:
        if stem in self.csv and ("csv", stem) not in self.used:
            self.used.add(("csv", stem))
            return self.csv[stem]
        return None

    def take_png(self, stem: str) -> str | None:
        if stem in self.png and ("png", stem) not in self.used:
            self.used.add(("png", stem))
            return self.png[stem]
        return None

    def unused(self, kind: str) -> list[str]:
        pool = self.csv if kind == "csv" else self.png
        return [s for s in pool if (kind, s) not in self.used]


# --- rendering pieces ------------------------------------------------------------------------
def _cell(v) -> str:
    """One table cell: numbers to 4 significant digits, missing values as an en dash."""
    if isinstance(v, (bool, np.bool_)):
        return f"<td class='text'>{v}</td>"
    if isinstance(v, (int, np.integer)):
        return f"<td>{int(v)}</td>"
    if isinstance(v, (float, np.floating)):
        return "<td>–</td>" if not np.isfinite(v) else f"<td>{float(v):.4g}</td>"
    text = "" if v is None else str(v)
    return f"<td class='text'>{html.escape(text) if text else '–'}</td>"


def table_html(df: pd.DataFrame, source: str, caption: str = "") -> str:
    """``df`` as an HTML table tagged with its CSV (``data-source``); folded when long."""
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = "\n".join("<tr>" + "".join(_cell(v) for v in row) + "</tr>"
                     for row in df.itertuples(index=False, name=None))
    cap = f"<caption class='note'>{html.escape(caption)}</caption>" if caption else ""
    table = (f"<table data-source='{html.escape(source)}' data-rows='{len(df)}'>{cap}"
             f"<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody></table>")
    if len(df) > FOLD_ROWS:
        return (f"<details><summary>{html.escape(source)}: {len(df)} rows (click to show)</summary>"
                f"{table}</details>")
    return table


def _read_csv(path: str) -> pd.DataFrame:
    return pd.read_csv(path, keep_default_na=True)


def _csv_block(src: _Sources, stem: str, title: str = "", caption: str = "") -> str:
    path = src.take_csv(stem)
    if path is None:
        return ""
    heading = f"<h3>{html.escape(title or stem)}</h3>"
    return heading + table_html(_read_csv(path), os.path.basename(path), caption)


def image_html(path: str, caption: str = "") -> str:
    """A PNG embedded as a data URI, with its caption."""
    with open(path, "rb") as f:
        data = base64.b64encode(f.read()).decode("ascii")
    stem = os.path.basename(path)[:-4]
    cap = html.escape(caption or FIGURE_CAPTIONS.get(stem, stem))
    return (f"<figure><img alt='{html.escape(stem)}' data-source='{html.escape(stem)}.png' "
            f"src='data:image/png;base64,{data}'><figcaption>{cap} "
            f"(<code>{html.escape(stem)}.png</code>)</figcaption></figure>")


def _png_block(src: _Sources, stem: str, caption: str = "") -> str:
    path = src.take_png(stem)
    return image_html(path, caption) if path else ""


def _columns(path: str) -> set[str]:
    with open(path) as f:
        return set(f.readline().strip().split(","))


# --- the sections ----------------------------------------------------------------------------
def _table1_section(src: _Sources) -> str:
    path = src.take_csv("table1")
    if path is None:
        return "<p class='note'>No tables/table1.csv: run <code>make table1</code>.</p>"
    t = _read_csv(path)

    def ms(m, s):
        return "–" if not np.isfinite(m) else f"{m:.1f} ± {s:.1f}"

    variant = t["variant"].fillna("") if "variant" in t else pd.Series("", index=t.index)
    beside = pd.DataFrame({
        "case": t["case"], "method": t["method"], "variant": variant, "n_ok": t["n_ok"],
        "SEA ours": [ms(m, s) for m, s in zip(t["sea_mean"], t["sea_std"])],
        "SEA paper": [ms(m, s) for m, s in zip(t["paper_sea_mean"], t["paper_sea_std"])],
        "SEA ratio": t["sea_ratio"],
        "DTWD ours": [ms(m, s) for m, s in zip(t["dtwd_mean"], t["dtwd_std"])],
        "DTWD paper": [ms(m, s) for m, s in zip(t["paper_dtwd_mean"], t["paper_dtwd_std"])],
        "DTWD ratio": t["dtwd_ratio"],
    })
    out = table_html(beside, "table1.csv", "SEA (mm²) and DTWD (mm), mean ± std over the demos; "
                     "ratio = ours / paper; variant: what each row is, no paper "
                     "value for the extended rows (docs/table1.md)")
    return out + _png_block(src, "table1_reproductions")


def _ranking_section(src: _Sources) -> str:
    def kind(stem: str) -> str:
        cols = _columns(src.csv[stem])
        if {"metric", "method", "mean_rank", "friedman_p", "group"} <= cols:
            return "ranking"
        if {"metric", "method"} <= cols and any(c.startswith("mean_rank_") for c in cols):
            return "overview"
        if {"metric", "ci_low", "ci_high", "seed_std"} <= cols:
            return "intervals"
        if any(c.endswith("_mean_rank") for c in cols):
            return "mean_ranks"
        return ""

    kinds = {s: kind(s) for s in src.unused("csv")}
    parts = []
    for stem in [s for s, k in kinds.items() if k == "overview"]:
        parts.append(_csv_block(src, stem, f"{stem}: the settings side by side",
                                "mean rank (1 = best), group letters (a shared letter: not "
                                "significantly different), Friedman p and Nemenyi CD per setting"))
    for stem in sorted((s for s, k in kinds.items() if k == "ranking"), key=lambda s: _ranking_order(src, s)):
        table = _csv_block(src, stem, stem)
        parts.append(f"<div class='pair'><div>{table}</div><div>{_png_block(src, stem)}</div></div>")
    for stem in [s for s, k in kinds.items() if k == "intervals"]:
        parts.append(_csv_block(src, stem, f"{stem}: 95 % bootstrap intervals",
                                "per (label, case): mean over seeds x demos (or folds), its "
                                "bootstrap interval, and the seed spread apart"))
    for stem in [s for s, k in kinds.items() if k == "mean_ranks"]:
        parts.append(_csv_block(src, stem, f"{stem}: mean ranks over the cases"))
    if not parts:
        return "<p class='note'>No ranking tables: run <code>make ranking</code>.</p>"
    return "\n".join(parts)


def _ranking_order(src: _Sources, stem: str) -> tuple:
    """Ranking tables by metric (in the order they are ranked), in-sample before held out."""
    from dsbench.data.protocol import PROTOCOL_FAMILIES
    from dsbench.report.ranking import RANKED_METRICS

    first = pd.read_csv(src.csv[stem], nrows=1)
    metric = str(first["metric"].iloc[0]) if len(first) else ""
    rank = RANKED_METRICS.index(metric) if metric in RANKED_METRICS else len(RANKED_METRICS)
    held_out = any(stem.endswith(f"_{f}") for f in PROTOCOL_FAMILIES)
    return rank, metric, held_out, stem


def _offdemo_section(src: _Sources) -> str:
    parts = []
    for stem in [s for s in src.unused("csv") if s.endswith("_offdemo_summary")]:
        parts.append(_csv_block(src, stem, f"{stem}: off-demo starts, per learner and start box"))
    for stem in [s for s in src.unused("csv") if s.endswith("_offdemo")]:
        parts.append(_csv_block(src, stem, f"{stem}: per learner, case and start box"))
    if "tradeoff" in src.csv:
        parts.append(_csv_block(src, "tradeoff", "tradeoff: accuracy against convergence"))
        parts.append(_png_block(src, "tradeoff"))
    return "\n".join(p for p in parts if p) or "<p class='note'>No audit tables.</p>"


def _figures_section(src: _Sources) -> str:
    return "\n".join(_png_block(src, s) for s in src.unused("png")) or "<p class='note'>No figures.</p>"


def _tables_section(src: _Sources) -> str:
    return "\n".join(_csv_block(src, s) for s in src.unused("csv")) or "<p class='note'>None.</p>"


def _provenance_section(src: _Sources) -> str:
    rows = []
    for stem, path in src.provenance.items():
        with open(path) as f:
            p = json.load(f)
        rows.append({
            "study": stem,
            "protocols": " ".join(_short_protocols(p.get("protocol", []))),
            "seeds": " ".join(str(s) for s in p.get("seeds", [])),
            "jobs": len(p.get("jobs", [])),
            "commits": " ".join(p.get("git_commit", [])),
            "versions": ", ".join(f"{k} {v}" for k, v in sorted(p.get("versions", {}).items())),
            "dtwd_convention": p.get("dtwd_convention", ""),
        })
    here = (f"<p class='note'>Page built at commit <code>{html.escape(git_commit())}</code> with "
            + html.escape(", ".join(f"{k} {v}" for k, v in sorted(versions().items())))
            + "; every number above is read from the tables, not recomputed.</p>")
    if not rows:
        return here + "<p class='note'>No provenance files.</p>"
    return here + table_html(pd.DataFrame(rows), "provenance.json",
                             "one row per *.provenance.json in the tables folder")


def _short_protocols(names: list[str]) -> list[str]:
    """Protocol names with a family's folds shown once (``lodo-1..lodo-7`` -> ``lodo (7 folds)``)."""
    folds = sorted((n for n in names if n.startswith("lodo-")), key=lambda n: int(n[5:]))
    rest = [n for n in names if not n.startswith("lodo-")]
    return rest + ([f"lodo ({len(folds)} folds: {folds[0]}..{folds[-1]})"] if folds else [])


SECTIONS = (
    ("table1", "Table I beside the paper", _table1_section),
    ("rankings", "Rankings", _ranking_section),
    ("offdemo", "Off-demo behaviour and audit", _offdemo_section),
    ("figures", "Figures", _figures_section),
    ("tables", "Other tables", _tables_section),
    ("provenance", "Provenance", _provenance_section),
)


def build_html(tables: str = "tables", figures: str = "figures") -> str:
    """The page as one string, from the CSVs of ``tables`` and the PNGs of ``figures``."""
    if not os.path.isdir(tables):
        raise ValueError(f"no tables folder {tables!r}: build the tables first (make table1)")
    src = _Sources.scan(tables, figures)
    nav = " ".join(f"<a href='#{key}'>{title}</a>" for key, title, _ in SECTIONS)
    body = "\n".join(f"<section id='{key}'><h2>{title}</h2>\n{build(src)}\n</section>"
                     for key, title, build in SECTIONS)
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            "<title>dsbench results</title>"
            f"<style>{STYLE}</style></head>\n<body><h1>dsbench results</h1>"
            f"<p class='note'>From <code>{html.escape(tables)}/*.csv</code> and "
            f"<code>{html.escape(figures)}/*.png</code>: {len(src.csv)} tables, {len(src.png)} "
            f"figures, {len(src.provenance)} provenance files.</p><nav>{nav}</nav>\n{body}\n"
            "</body></html>\n")


def write_html(out: str = DEFAULT_HTML, tables: str = "tables", figures: str = "figures") -> str:
    """Write :func:`build_html` to ``out`` (atomically); returns the path."""
    atomic_write_text(out, build_html(tables, figures))
    return out
