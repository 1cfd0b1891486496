"""``tables/selection.csv``: every selected value in ``configs/`` with its criterion and the score of
each candidate, one row per (method, hyperparameter, case), from the configs' ``_selected``
records (docs/selection.md shows it).

Command: ``python -m dsbench.report.selection [--out tables/selection.csv]``.
"""

from __future__ import annotations

import argparse
import os

import pandas as pd

from dsbench.api.configs import CONFIG_DIR, SELECTED_KEY, load_configs, selection_records
from dsbench.run.files import atomic_write_csv

__all__ = ["selection_table", "main", "DEFAULT_OUT"]

DEFAULT_OUT = os.path.join("tables", "selection.csv")


def _fmt(v) -> str:
    return "failed" if v is None else f"{v:.4g}"


def selection_table(directory: str = CONFIG_DIR) -> pd.DataFrame:
    """One row per selected value: method, param, case, chosen, criterion, protocol, seeds,
    candidates and scores (in candidate order, " / "-separated), demos used (1-based), commit."""
    rows = []
    for method, entry in load_configs(directory).items():
        for param, sel in (entry.get(SELECTED_KEY) or {}).items():
            for case in sel.get("cases") or {}:
                rec = next(r for r in selection_records(method, case, directory) if r["param"] == param)
                rows.append({
                    "method": method, "param": param, "case": case, "chosen": rec["chosen"],
                    "criterion": rec["criterion"], "protocol": rec["protocol"],
                    "seeds": ",".join(map(str, rec["seeds"])),
                    "candidates": " / ".join(f"{c:g}" if isinstance(c, float) else str(c)
                                             for c in rec["candidates"]),
                    "scores": " / ".join(_fmt(s) for s in rec["scores"]),
                    "demos": ",".join(str(d + 1) for d in rec["demos"]), "commit": rec["commit"],
                })
    return pd.DataFrame(rows, columns=["method", "param", "case", "chosen", "criterion", "protocol",
                                       "seeds", "candidates", "scores", "demos", "commit"])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dsbench.report.selection", description=__doc__)
    p.add_argument("--out", default=DEFAULT_OUT, help=f"CSV path (default {DEFAULT_OUT})")
    args = p.parse_args(argv)
    atomic_write_csv(selection_table(), args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
