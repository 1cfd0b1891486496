"""Fit times of the GPR-based learners (neum-ds, clf-dm) and what their shared GPR costs, with the
accuracy of each setting side by side.

    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 \\
    .venv/bin/python benchmarks/fit_times.py [--cases Joint7D,IiwaScan7D] [--max-points config,500]
                                             [--seed 0] [--out results/bench/fit_times.json]

For each case and GPR setting (``config``: the per-case settings of ``dsbench/resources/configs``;
a number M: the same with ``gpr_max_points=M``, a seeded subsample of M DS points; ``all``: the
same with every DS point; ``direct``: with ``gpr_likelihood="direct"``; parts combine with ``+``,
``all+direct``), in one process with one shared-component store
(:class:`dsbench.models.components.MemoryStore`, as the runner's store on disk within a run):

- ``neum-ds`` is fitted first (it fits the GPR), then ``clf-dm`` (it reuses it);
- CPU seconds (``time.process_time``) of the GPR fit, of each learner's fit, and of CLF-DM as if it
  had fitted the GPR itself (its fit + the GPR's);
- SEA and DTWD (means over the scored demos, harness rollout) of both learners, so a faster
  setting's accuracy cost is read beside its time.

Prints a Markdown table and writes the raw numbers to ``--out``. ``--profile CASE`` instead
profiles one ``EquilibriumGPR`` fit on CASE's DS points (paper protocol, every point; add
``--likelihood direct``) with cProfile and prints its CPU time and the largest own times.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from dsbench.api.registry import get_method
from dsbench.data.catalogue import load_case
from dsbench.models.components import MemoryStore, recording, use_store
from dsbench.scoring.evaluate import evaluate
from dsbench.study.configs import case_params


class _TimedStore(MemoryStore):
    """A memory store that also notes the CPU time of each fit it makes."""

    def __init__(self):
        super().__init__()
        self.cpu: dict[str, float] = {}

    def get_or_fit(self, key, fit_fn):
        t0 = time.process_time()

        def timed():
            out = fit_fn()
            self.cpu[key] = time.process_time() - t0
            return out

        return super().get_or_fit(key, timed)


def _params(method: str, case: str, setting: str) -> dict:
    """The per-case settings, changed by each ``+``-separated part of ``setting``: ``config``
    (nothing), ``all`` (every DS point), a number M (``gpr_max_points=M``), ``direct``
    (``gpr_likelihood="direct"``)."""
    p = dict(case_params(method, case))
    for part in setting.split("+"):
        if part == "all":
            p["gpr_max_points"] = None
        elif part == "direct":
            p["gpr_likelihood"] = "direct"
        elif part != "config":
            p["gpr_max_points"] = int(part)
    return p


def measure(case: str, setting: str, seed: int) -> dict:
    demos = load_case(case, protocol="paper")
    store = _TimedStore()
    out: dict = {"case": case, "setting": setting, "n_ds_points": int(demos.ds_data()[0].shape[0])}
    with use_store(store), recording() as log:
        for name in ("neum-ds", "clf-dm"):
            params = _params(name, case, setting)
            m = get_method(name, **params).set_params(random_state=seed)
            t0 = time.process_time()
            m.fit(demos)
            cpu = time.process_time() - t0
            rows, _ = evaluate(m, demos)
            out[name] = {"params": {k: v for k, v in params.items() if k.startswith("gpr")},
                         "fit_cpu": cpu, "sea": float(np.mean([r["sea"] for r in rows])),
                         "dtwd": float(np.mean([r["dtwd"] for r in rows])),
                         "gpr_source": log[-1].source}
    out["gpr_cpu"] = sum(store.cpu.values())
    out["gpr_fits"] = store.n_fits
    out["clf-dm"]["fit_cpu_alone"] = out["clf-dm"]["fit_cpu"] + (
        out["gpr_cpu"] if out["clf-dm"]["gpr_source"] == "reused" else 0.0)
    return out


def profile_gpr(case: str, likelihood: str) -> None:
    import cProfile
    import pstats

    from dsbench.models.gpr import EquilibriumGPR

    X, Y = load_case(case, protocol="paper").ds_data()
    prof = cProfile.Profile()
    t0 = time.process_time()
    prof.enable()
    gp = EquilibriumGPR(likelihood=likelihood, random_state=0).fit(X, Y)
    prof.disable()
    print(f"{case}: {X.shape[0]} points in {X.shape[1]}-D, likelihood={likelihood}: "
          f"{time.process_time() - t0:.1f} s CPU; {gp.fit_info_['kernels']}")
    pstats.Stats(prof).sort_stats("tottime").print_stats(12)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="Joint7D,IiwaScan7D")
    ap.add_argument("--max-points", default="config,500")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=os.path.join("results", "bench", "fit_times.json"))
    ap.add_argument("--profile", metavar="CASE")
    ap.add_argument("--likelihood", default="sklearn")
    a = ap.parse_args()
    if a.profile:
        profile_gpr(a.profile, a.likelihood)
        return
    res = []
    print("| case | GPR setting | DS points | GPR fit (s CPU) | neum-ds fit | clf-dm fit (GPR reused) "
          "| clf-dm alone | neum-ds SEA / DTWD | clf-dm SEA / DTWD |")
    print("|---|---|---:|---:|---:|---:|---:|---|---|")
    for case in a.cases.split(","):
        for setting in a.max_points.split(","):
            r = measure(case, setting, a.seed)
            res.append(r)
            n, c = r["neum-ds"], r["clf-dm"]
            mp = n["params"].get("gpr_max_points")
            lk = n["params"].get("gpr_likelihood", "sklearn")
            print(f"| {case} | {setting} (max_points={mp}, {lk}) | {r['n_ds_points']} | {r['gpr_cpu']:.1f} "
                  f"| {n['fit_cpu']:.1f} | {c['fit_cpu']:.1f} | {c['fit_cpu_alone']:.1f} "
                  f"| {n['sea']:.4g} / {n['dtwd']:.4g} | {c['sea']:.4g} / {c['dtwd']:.4g} |", flush=True)
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
