"""Does the sweep's reduced audit reach the full-size audit's verdicts? Per learner, from two off-demo tables.

    .venv/bin/python benchmarks/audit_size_against_sweep.py FULL [--reduced tables/sweep_offdemo.csv]

``FULL`` is the off-demo table of the full-size audit (7 x 7 grid + 30 draws per box, horizon 20
demo durations: ``tables/matrix_audit_offdemo.csv`` from ``report matrix_audit``); the reduced one
is the committed sweep's (5 x 5 grid + 10 draws per box, horizon 10). Both audit the same seed-0
fits on the paper protocol (``docs/stability.md``). For every learner and case in both tables it
compares the two verdicts of a case (the claim violated, integration unstable: true when any box
says so) and the shares of starts that reached the goal and that diverged, box by box. Cases the
full table does not hold (a partial run) are left out and counted.
"""

from __future__ import annotations

import argparse

import pandas as pd

VERDICTS = ("claim_violated", "integration_unstable")


def _verdicts(table: pd.DataFrame) -> pd.DataFrame:
    return table.groupby(["label", "case"])[list(VERDICTS)].any()


def compare(full: pd.DataFrame, reduced: pd.DataFrame) -> pd.DataFrame:
    """One row per learner: cases compared, verdicts that differ, share differences (module doc)."""
    vf, vr = _verdicts(full), _verdicts(reduced)
    both = vf.index.intersection(vr.index)
    keys = ["label", "case", "factor"]
    boxes = full.merge(reduced, on=keys, suffixes=("_full", "_reduced"))
    rows = []
    for label in sorted({lab for lab, _ in both}):
        cases = [c for lab, c in both if lab == label]
        f, r = vf.loc[label].loc[cases], vr.loc[label].loc[cases]
        b = boxes[(boxes["label"] == label) & boxes["case"].isin(cases)]
        row = {"learner": label, "cases": len(cases)}
        for v in VERDICTS:
            row[f"{v}_full"] = int(f[v].sum())
            row[f"{v}_reduced"] = int(r[v].sum())
            row[f"{v}_only_full"] = ", ".join(c for c in cases if f.loc[c, v] and not r.loc[c, v])
            row[f"{v}_only_reduced"] = ", ".join(c for c in cases if r.loc[c, v] and not f.loc[c, v])
        for share in ("share_reached", "share_diverged"):
            d = (b[f"{share}_full"] - b[f"{share}_reduced"]).abs()
            row[f"{share}_max_abs_diff"] = float(d.max())
            row[f"{share}_mean_abs_diff"] = float(d.mean())
        rows.append(row)
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("full")
    p.add_argument("--reduced", default="tables/sweep_offdemo.csv")
    args = p.parse_args(argv)
    full, reduced = pd.read_csv(args.full), pd.read_csv(args.reduced)
    full = full[full["n_starts"] > 0] if "n_starts" in full else full
    t = compare(full, reduced)
    n_reduced = reduced.groupby(["label", "case"]).ngroups
    print(f"{int(t['cases'].sum()) if len(t) else 0} of the reduced table's {n_reduced} (learner, case) "
          "pairs are in the full table.\n")
    print("| learner | cases | claim violated: full / reduced | only in full | only in reduced | "
          "integration unstable: full / reduced | only in full | only in reduced | share reached, "
          "largest (mean) abs. difference per box | share diverged, largest (mean) |")
    print("|---|---:|---:|---|---|---:|---|---|---:|---:|")
    for _, r in t.iterrows():
        cells = [r["learner"], r["cases"]]
        for v in VERDICTS:
            cells += [f"{r[v + '_full']} / {r[v + '_reduced']}", r[v + "_only_full"] or "–",
                      r[v + "_only_reduced"] or "–"]
        for share in ("share_reached", "share_diverged"):
            cells.append(f"{r[share + '_max_abs_diff']:.3f} ({r[share + '_mean_abs_diff']:.3f})")
        print("| " + " | ".join(str(c) for c in cells) + " |")


if __name__ == "__main__":
    main()
