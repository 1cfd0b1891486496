"""Command line: ``python -m dsbench list | run | audit | select | study | report | cache``.

Every argument is checked before the first job runs; a mistake is one line on stderr and exit
status 2, with nothing run and nothing written. Ctrl-C stops with one line (status 130).
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from dataclasses import dataclass

from dsbench.api.registry import method_info, methods, validate_spec
from dsbench.api.specs import parse_method_spec, split_list
from dsbench.data.catalogue import UnknownNameError, case_info, cases, n_demos
from dsbench.data.protocol import (
    PROTOCOL_FAMILIES,
    PROTOCOLS,
    describe_protocol,
    get_protocol,
    needs_demo_count,
    protocol_seeds,
)
from dsbench.run.options import (
    EXIT_INTERRUPTED,
    EXIT_STATUS_HELP,
    EXIT_USAGE,
    MAX_REPEATS,
    OptionError,
    check_output_file,
    check_runner_options,
    exit_status,
    statuses_of,
)
from dsbench.run.runner import BACKENDS, DEFAULT_TIMEOUT
from dsbench.scoring.metrics import DTWD_CONVENTION, METRIC_COLUMNS
from dsbench.scoring.selection import CRITERIA as SELECTION_CRITERIA

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (and exit status 2)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _cmd_list(args) -> int:
    print("Cases:")
    for name in cases():
        info = case_info(name)
        print(f"  {name:<18} {info.family:<10} {info.description}")
    print("\nMethods:")
    for m in methods():
        state = "available" if m.available else f"UNAVAILABLE ({m.reason})"
        print(f"  {m.name:<18} {m.kind:<8} {state}")
        if m.aliases:
            print(f"  {'':<18} {'':<8} aliases: {', '.join(m.aliases)}")
        if m.available and m.guarantees:
            print(f"  {'':<18} {'':<8} guarantees: {', '.join(sorted(m.guarantees))}")
    print("\nProtocols:")
    for p in PROTOCOLS.values():
        print(f"  {p.name:<18} {p.description}")
    print(f"  {'demo-K':<18} one-shot: demo K only (1-based), same strides as 'paper'")
    print(f"  {'lodo-K':<18} leave-one-demo-out fold K: fit on every demo but K, score on demo K")
    print(f"  {'inner-J-of-P':<18} inner fold J of protocol P (selection): fit on P's fit demos but J, "
          "score on demo J")
    for name, text in PROTOCOL_FAMILIES.items():
        print(f"  {name:<18} {text}")
    return 0


def summary_table(df):
    """Mean and standard deviation over demos of every metric, per (method spec, case)."""
    import numpy as np
    import pandas as pd

    cols = [c for c in METRIC_COLUMNS if c in df]
    out = []
    for (spec, case), g in df.groupby(["spec", "case"], sort=False):
        ok = g[g["status"] == "ok"]
        row = {"method": spec, "case": case, "demos": f"{len(ok)}/{len(g)}"}
        for c in cols:
            v = ok[c].dropna() if c in ok else []
            row[c] = f"{np.mean(v):.4g} ± {np.std(v):.3g}" if len(v) else "-"
        bad = g[g["status"] != "ok"]
        row["note"] = "" if bad.empty else f"{bad['status'].iloc[0]}: {bad['reason'].iloc[0]}"
        out.append(row)
    return pd.DataFrame(out)


# ---------------------------------------------------------------- checks made before any job


def _check_spec(name: str, params: dict) -> str:
    """The method exists, is available and takes these hyperparameters with these values (each
    checked against its declared constraints); returns its registry name (an alias resolved)."""
    info = method_info(name)  # UnknownNameError lists the valid names
    if not info.available:
        raise OptionError(f"method {name!r} is unavailable: {info.reason}")
    validate_spec(info.name, params)
    return info.name


def _specs_from_yaml(path: str) -> list[tuple[str, dict]]:
    """A YAML file of method specs: a list of ``{method: name, params: {...}}`` or a mapping
    ``name: {params}``."""
    import yaml

    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except OSError as e:
        raise OptionError(f"--methods {path}: cannot be read ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise OptionError(f"--methods {path}: not valid YAML ({getattr(e, 'problem', e)})") from None
    if isinstance(data, dict) and all(isinstance(v, (dict, type(None))) for v in data.values()):
        return [(str(k), dict(v or {})) for k, v in data.items()]
    if isinstance(data, list) and all(isinstance(d, dict) and isinstance(d.get("method"), str)
                                      and isinstance(d.get("params") or {}, dict) for d in data):
        return [(d["method"], dict(d.get("params") or {})) for d in data]
    raise OptionError(f"--methods {path}: expected a list of {{method: NAME, params: {{...}}}} or a "
                      "mapping NAME: {params}")


def _specs(text: str) -> list[tuple[str, dict]]:
    specs = []
    for s in split_list(text):
        specs.extend(_specs_from_yaml(s) if s.endswith((".yaml", ".yml")) else [parse_method_spec(s)])
    if not specs:
        raise OptionError(f"--methods names no method ({text!r}); see 'python -m dsbench list'")
    return specs


def _case_names(text: str) -> list[str]:
    names = split_list(text)
    if not names:
        raise OptionError(f"--cases names no case ({text!r}); see 'python -m dsbench list'")
    for c in names:
        case_info(c)
    return names


def _seeds(first: int, repeats: int) -> list[int]:
    if not 0 <= first < 2**32:
        raise OptionError(f"--seed must be in [0, 2**32), got {first}")
    if not 1 <= repeats <= MAX_REPEATS:
        raise OptionError(f"--repeats must be from 1 to {MAX_REPEATS}, got {repeats}")
    if first + repeats > 2**32:
        raise OptionError("--seed + --repeats must stay below 2**32")
    return list(range(first, first + repeats))


def _check_runner(args) -> None:
    check_runner_options(args.jobs, args.backend, args.scheduler, args.timeout, args.cache)


def _protocol_name(name: str) -> str:
    """A protocol or protocol family name, checked (ValueError lists the valid ones)."""
    return name if name in PROTOCOL_FAMILIES else get_protocol(name).name


@dataclass
class _Plan:
    jobs: list
    out: str
    protocol: str


def _jobs_for(args, task: str = "score", task_params: dict | None = None) -> _Plan:
    """Every job of a run/audit command, each checked; nothing has run yet."""
    from dsbench.scoring.jobs import Job
    from dsbench.scoring.selection import make_job
    from dsbench.study.configs import case_params, merge_params

    specs = _specs(args.methods)
    case_names = _case_names(args.cases)
    protocol = _protocol_name(args.protocol)
    seeds = _seeds(args.seed, getattr(args, "repeats", 1))
    runs = {}
    for case in case_names:
        try:
            runs[case] = protocol_seeds(protocol, n_demos(case) if needs_demo_count(protocol) else None,
                                        seeds)
        except ValueError as e:
            raise OptionError(f"--protocol {protocol} on case {case}: {e}") from None
    _check_runner(args)
    out = args.out or os.path.join(
        "results", f"{args.command}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.csv")
    check_output_file(out, overwrite=args.overwrite)
    jobs = []
    for name, params in specs:
        name = _check_spec(name, params)
        for case in case_names:
            merged = merge_params({} if args.no_config else case_params(name, case), params)
            _check_spec(name, merged)
            make = Job.make if args.no_config else functools.partial(make_job, given=params)
            jobs += [make(name, case, p, s, merged, task=task, task_params=task_params)
                     for p, s in runs[case]]
    return _Plan(jobs, out, protocol)


# ---------------------------------------------------------------- commands


def _runner_kwargs(args) -> dict:
    return dict(n_jobs=args.jobs, backend=args.backend, scheduler=args.scheduler,
                cache_dir=args.cache, force=args.force, timeout=args.timeout)


def _report_failures(results) -> None:
    for res in results:
        if res.status != "ok":
            print(f"{res.job.label} on {res.job.case} (seed {res.job.seed}): {res.status}: "
                  f"{res.reason}", file=sys.stderr)


def _cmd_run(args) -> int:
    import pandas as pd

    from dsbench.run.files import atomic_write_csv
    from dsbench.run.runner import run_jobs

    plan = _jobs_for(args)
    t0 = time.perf_counter()
    args.started = True  # from here on an error is not the input's
    results = run_jobs(plan.jobs, **_runner_kwargs(args))
    _report_failures(results)
    df = pd.DataFrame([r for res in results for r in res.rows])
    atomic_write_csv(df, plan.out)
    with pd.option_context("display.width", 200, "display.max_columns", 20, "display.max_colwidth", 60):
        print(summary_table(df).to_string(index=False))
    p = plan.protocol
    print("\nhyperparameters: " + ("class defaults (--no-config)" if args.no_config else
          "dsbench/resources/configs per case, then the command line") + "; every row records them")
    print(f"protocol: {p} ({describe_protocol(p)}); seeds {args.seed}..{args.seed + args.repeats - 1}"
          f"{' (fold K adds K - 1)' if p in PROTOCOL_FAMILIES else ''}; "
          f"SEA in squared position units; DTWD = {DTWD_CONVENTION}")
    print(f"per-demo rows: {plan.out}  ({time.perf_counter() - t0:.1f}s)")
    return exit_status(statuses_of(results))


def _select_param(text: str) -> tuple[str, list]:
    """``--param NAME=V1,V2,...`` -> (NAME, [V1, V2, ...]) (values read as in method specs)."""
    from dsbench.api.specs import parse_value

    name, sep, values = text.partition("=")
    if not sep or not name.strip() or not split_list(values):
        raise OptionError(f"--param must be NAME=V1,V2,... (e.g. energy__l2=1e-4,1e-3,1e-2), got {text!r}")
    try:
        return name.strip(), [parse_value(v) for v in split_list(values)]
    except Exception:
        raise OptionError(f"--param {text!r}: cannot read its values") from None


def _select_seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in split_list(text)]
    except ValueError:
        raise OptionError(f"--seeds must be a comma list of whole numbers, got {text!r}") from None
    if not seeds or any(not 0 <= s < 2**32 for s in seeds):
        raise OptionError(f"--seeds must name seeds in [0, 2**32), got {text!r}")
    return seeds


def _cmd_select(args) -> int:
    import shlex

    import pandas as pd

    from dsbench.api.configs import write_selection
    from dsbench.run.files import atomic_write_csv
    from dsbench.run.runner import run_jobs
    from dsbench.scoring.provenance import git_commit
    from dsbench.study import selection as sel

    specs = _specs(args.method)
    if len(specs) != 1:
        raise OptionError(f"select takes one method, got {len(specs)} ({args.method!r})")
    name, given = specs[0]
    name = _check_spec(name, given)
    param, candidates = _select_param(args.param)
    case_names = _case_names(args.cases)
    seeds = _select_seeds(args.seeds)
    _check_runner(args)
    write = None
    if args.write is not None:
        write = sel.config_file_of(name) if args.write == "" else args.write
        if not os.path.isfile(write) or not os.access(write, os.W_OK):
            raise OptionError(f"--write {write!r}: not a writable config file")
    out = args.out or os.path.join("results", f"select-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.csv")
    check_output_file(out, overwrite=args.overwrite)
    plan = sel.plan_selection(name, given, param, candidates, case_names, args.criterion,
                              args.protocol, seeds, use_config=not args.no_config, check=_check_spec)
    args.started = True  # from here on an error is not the input's
    t0 = time.perf_counter()
    results = run_jobs(plan.jobs, **_runner_kwargs(args))
    _report_failures(results)
    atomic_write_csv(pd.DataFrame([r for res in results for r in res.rows]), out)
    summary = sel.summarise(plan, results)
    table = pd.DataFrame([{"case": c, **{f"{param}={v}": s["scores"][k] for k, v in enumerate(candidates)},
                           "chosen": s["chosen"], "demos used": ",".join(str(d + 1) for d in s["demos"])}
                          for c, s in summary.items()])
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(table.to_string(index=False))
    print(f"\ncriterion: {args.criterion} ({sel.get_criterion(args.criterion).description}); "
          f"outer protocol {plan.protocol}; seeds {','.join(map(str, seeds))}; demos used are 1-based")
    command = "python -m dsbench " + shlex.join(args.argv)
    run = sel.run_record(plan, command, git_commit())
    cases = sel.case_records(summary)
    if write:
        write_selection(write, name, param, run, cases)
        print(f"wrote {len(cases)} value(s) and their records to {write}")
    else:
        print("\n" + sel.yaml_block(name, param, run, cases).rstrip())
        print("(add --write to record these in the config file)")
    print(f"per-fold rows: {out}  ({time.perf_counter() - t0:.1f}s)")
    failed = [c for c, s in summary.items() if s["chosen"] is None]
    for c in failed:
        print(f"{c}: every candidate failed: {summary[c].get('failed')}", file=sys.stderr)
    return exit_status(statuses_of(results))


def _audit_params(args) -> dict:
    try:
        factors = [float(f) for f in split_list(args.factors)]
    except ValueError:
        raise OptionError(f"--factors must be a comma list of numbers, got {args.factors!r}") from None
    if not factors or any(not f > 0 for f in factors):
        raise OptionError(f"--factors must be positive numbers, got {args.factors!r}")
    if args.n_random < 0 or args.n_grid < 0 or args.n_random + args.n_grid == 0:
        raise OptionError("--n-random and --n-grid must be >= 0, not both 0")
    if not args.horizon > 0:
        raise OptionError(f"--horizon must be above 0, got {args.horizon}")
    return {"factors": factors, "n_random": args.n_random, "n_grid": args.n_grid, "horizon": args.horizon}


def _cmd_audit(args) -> int:
    import pandas as pd

    from dsbench.report.artefacts import blank_missing
    from dsbench.run.files import atomic_write_csv
    from dsbench.run.runner import run_jobs

    plan = _jobs_for(args, task="audit", task_params=_audit_params(args))
    args.started = True  # from here on an error is not the input's
    results = run_jobs(plan.jobs, **_runner_kwargs(args))
    _report_failures(results)
    df = pd.DataFrame([r for res in results for r in res.rows])
    atomic_write_csv(df, plan.out)
    show = [c for c in ("spec", "case", "check", "factor", "dt_divisor", "n_starts", "share_reached",
                        "share_stalled", "share_moving", "share_diverged", "t_reach_median_rel",
                        "t_reach_p90_rel", "claim_violated", "integration_unstable",
                        "claim_unmet_in_horizon", "status", "reason") if c in df]
    with pd.option_context("display.width", 250, "display.max_rows", 500, "display.max_colwidth", 60):
        print(blank_missing(df[show].round(3), "").to_string(index=False))
    print(f"\naudit rows: {plan.out}")
    return exit_status(statuses_of(results))


def _study_overrides(args) -> dict:
    seeds = None
    if args.seeds is not None:
        try:
            seeds = [int(s) for s in split_list(args.seeds)]
        except ValueError:
            raise OptionError(f"--seeds must be a comma list of whole numbers, got {args.seeds!r}") from None
        if not seeds or any(not 0 <= s < 2**32 for s in seeds):
            raise OptionError(f"--seeds must name seeds in [0, 2**32), got {args.seeds!r}")
    case_list = _case_names(args.cases) if args.cases is not None else None
    protocol = _protocol_name(args.protocol) if args.protocol is not None else None
    return {"seeds": seeds, "cases": case_list, "protocol": protocol}


def _cmd_html(args) -> int:
    from dsbench.report.html import DEFAULT_HTML, write_html

    if args.name is not None:
        raise OptionError("report --html takes no study name: it shows every table and figure")
    out = write_html(args.out or DEFAULT_HTML, args.tables, args.figures)
    print(f"wrote {out} ({os.path.getsize(out) / 1e6:.1f} MB, self-contained)")
    return 0


def _cmd_study(args) -> int:
    from dsbench.report import artefacts
    from dsbench.study.studies import load_study

    archive = getattr(args, "archive", None)
    if getattr(args, "html", False):
        if archive is not None:
            raise OptionError("--archive goes with a study name, not with --html")
        return _cmd_html(args)
    if args.name is None:
        raise OptionError("report needs a study name (or --html for the page of every result)")
    if getattr(args, "out", None) is not None:
        raise OptionError("--out goes with --html")
    study = load_study(args.name, **_study_overrides(args))
    bad = [a for a in study.artefacts if a not in artefacts.ARTEFACTS]
    if bad:
        raise OptionError(f"study {study.name}: unknown artefact {bad[0]!r}; valid: "
                          f"{', '.join(artefacts.ARTEFACTS)}")
    _check_runner(args)
    for _row, job in study.jobs():
        _check_spec(job.method, job.param_dict)
    if archive is not None:
        if not artefacts.reads_rows_only(study):
            raise OptionError(f"study {study.name} draws reproductions or reuses fitted models "
                              "(artefacts beyond rows); a rows-only --archive cannot build it")
        args.archive_results = _archive_results(archive)
    args.started = True
    return artefacts.build_study(args.name, args, refit=args.command == "study")


def _archive_results(paths: list[str]) -> dict:
    """``report --archive``: the archives' results by job (:func:`archived_results`), saying
    on stderr how many were computed by other code or versions than this checkout's. A job in
    two of the archives is refused: which of its results the tables hold would be arbitrary."""
    from dsbench.run.cache import archived_results, read_archive

    for path in paths:
        if not os.path.isfile(path):
            raise OptionError(f"--archive {path}: no such file")
    merged: dict = {}
    source: dict = {}
    said = []
    for path in paths:
        by_job, other_code = archived_results(read_archive(path, any_platform=True))
        both = next((job for job in by_job if job in merged), None)
        if both is not None:
            raise OptionError(f"--archive: job {both.method} on {both.case} ({both.protocol}, seed "
                              f"{both.seed}, {both.task}) is in both {source[both]} and {path}")
        merged.update(by_job)
        source.update(dict.fromkeys(by_job, path))
        said.append(f"dsbench report: results from {path} ({len(by_job)} finished jobs; "
                    f"{other_code} of them computed by other code or versions than this "
                    "checkout's: each row's git_commit, versions and platform say which)")
    print("\n".join(said), file=sys.stderr)
    return merged


def _cmd_cache(args) -> int:
    """``cache status STUDY``: per row label, how many of its jobs are stored and their seconds;
    ``cache export STUDY --out FILE``: the rows-only archive of the study's stored results;
    ``cache import FILE``: its entries into ``--cache`` (:mod:`dsbench.run.cache`)."""
    from dsbench.run.cache import ROWS_ONLY_FOLDER, Cache, export_rows, read_archive, store_rows
    from dsbench.study.studies import load_study

    check_runner_options(1, "local", None, DEFAULT_TIMEOUT, args.cache)
    cache = Cache(args.cache)
    if args.action == "status":
        for opt in ("out", "overwrite", "any_platform"):
            if getattr(args, opt):
                raise OptionError(f"--{opt.replace('_', '-')} does not go with cache status")
        study = load_study(args.target, **_study_overrides(args))
        args.started = True
        _print_status(study, cache)
        return 0
    if args.action == "export":
        if args.out is None:
            raise OptionError("cache export needs --out FILE (the archive to write)")
        if args.any_platform:
            raise OptionError("--any-platform goes with cache import")
        study = load_study(args.target, **_study_overrides(args))
        check_output_file(args.out, args.overwrite)
        args.started = True
        n, missing = export_rows([j for _, j in study.jobs()], cache, args.out)
        print(f"wrote {args.out}: {n} of {n + missing} jobs of study {study.name} "
              f"({missing} not stored in {cache.root})")
        return 0
    if not os.path.isfile(args.target):
        raise OptionError(f"cache import: no archive file {args.target!r}")
    for opt in ("out", "seeds", "cases", "protocol"):
        if getattr(args, opt) is not None:
            raise OptionError(f"--{opt} goes with cache export")
    entries = read_archive(args.target, args.any_platform)  # not an archive, or of another platform
    args.started = True
    n, present, skipped = store_rows(entries, cache)
    print(f"imported {n} rows-only results into {os.path.join(cache.root, ROWS_ONLY_FOLDER)} "
          f"({present} already stored; {skipped} skipped: their key differs under this code)")
    return 0


def _print_status(study, cache) -> None:
    """``cache status``: per row label of ``study``, its stored jobs and their seconds."""
    from collections import Counter

    from dsbench.run.cache import stored_status

    rows = stored_status(((row.label, job) for row, job in study.jobs()), cache)
    total = {k: sum(r[k] for r in rows) for k in ("jobs", "stored", "rows_only", "missing",
                                                   "job_seconds", "cpu_seconds")}
    statuses = sum((r["statuses"] for r in rows), Counter())
    width = max(len(r["label"]) for r in [*rows, {"label": "label"}])
    print(f"{'label':{width}}  {'jobs':>5} {'stored':>6} {'rows-only':>9} {'missing':>7} "
          f"{'job-s':>9} {'cpu-s':>9}  statuses")
    for r in [*rows, {"label": "all", **total, "statuses": statuses}]:
        st = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses"].items()))
        print(f"{r['label']:{width}}  {r['jobs']:5d} {r['stored']:6d} {r['rows_only']:9d} "
              f"{r['missing']:7d} {r['job_seconds']:9.0f} {r['cpu_seconds']:9.0f}  {st}")
    print(f"study {study.name}: {total['stored'] + total['rows_only']} of {total['jobs']} jobs stored "
          f"in {cache.root}")


def _runner_args(p) -> None:
    p.add_argument("-j", "--jobs", type=int, default=2, help="parallel workers (default 2)")
    p.add_argument("--backend", default="local", help=f"one of {', '.join(BACKENDS)} (default local)")
    p.add_argument("--scheduler", default=None,
                   help="address of a running dask.distributed scheduler (with --backend dask)")
    p.add_argument("--cache", default=os.path.join("results", "cache"), help="cache folder")
    p.add_argument("--force", action="store_true", help="refit even when a cached result exists")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                   help=f"per-job time limit in seconds (default {DEFAULT_TIMEOUT:g})")


def _method_case_args(p, what: str) -> None:
    """The options ``run`` and ``audit`` share."""
    p.add_argument("--methods", required=True,
                   help="comma list; hyperparameters as name[k=v,...]; or a YAML file of specs")
    p.add_argument("--cases", required=True, help="comma list of case names")
    p.add_argument("--protocol", default="paper",
                   help=f"one of {', '.join(PROTOCOLS)}, demo-K, lodo-K, or lodo (every fold)")
    p.add_argument("--seed", type=int, default=0, help="first seed (random_state)")
    p.add_argument("--out", default=None, help=f"CSV path for the {what} rows (a new file)")
    p.add_argument("--overwrite", action="store_true", help="allow --out to replace an existing file")
    p.add_argument("--no-config", action="store_true",
                   help="ignore the per-case hyperparameters of dsbench/resources/configs")
    _runner_args(p)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="dsbench", description=__doc__, epilog=EXIT_STATUS_HELP)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("list", help="cases, methods (with kind and availability), protocols")
    r = sub.add_parser("run", help="fit and score methods on cases", epilog=EXIT_STATUS_HELP)
    _method_case_args(r, "per-demo")
    r.add_argument("--repeats", type=int, default=1, help=f"number of seeds (1 to {MAX_REPEATS})")
    a = sub.add_parser("audit", help="stability and off-demo audit of methods on cases",
                       epilog=EXIT_STATUS_HELP)
    _method_case_args(a, "audit")
    a.add_argument("--factors", default="1,2,3", help="start boxes, in multiples of the demos' extent")
    a.add_argument("--n-random", type=int, default=30, help="random starts per box")
    a.add_argument("--n-grid", type=int, default=7, help="grid starts per axis per box (2-D)")
    a.add_argument("--horizon", type=float, default=20.0, help="integration time / demo duration")
    se = sub.add_parser("select", help="choose a hyperparameter per case by a criterion that never "
                                       "reads the reported metric on the reported demos "
                                       "(docs/selection.md)", epilog=EXIT_STATUS_HELP)
    se.add_argument("method", help="one method, optionally with fixed hyperparameters: name[k=v,...]")
    se.add_argument("--param", required=True, help="NAME=V1,V2,...: the candidates of one hyperparameter")
    se.add_argument("--cases", required=True, help="comma list of case names")
    se.add_argument("--criterion", default="inner-lodo-sea",
                    help=f"one of {', '.join(SELECTION_CRITERIA)} (default inner-lodo-sea)")
    se.add_argument("--protocol", default="paper",
                    help="the outer protocol whose fit demos the selection may use (default paper)")
    se.add_argument("--seeds", default="0", help="comma list of seeds; scores are means over them")
    se.add_argument("--write", nargs="?", const="", default=None, metavar="PATH",
                    help="write the values and records into the config file that configures the "
                         "method (or PATH); without it they are printed as YAML")
    se.add_argument("--out", default=None, help="CSV path for the per-fold rows (a new file)")
    se.add_argument("--overwrite", action="store_true", help="allow --out to replace an existing file")
    se.add_argument("--no-config", action="store_true",
                    help="start from the class defaults instead of the per-case configs")
    _runner_args(se)
    for name, help_ in [("study", "run a study and build its artefacts"),
                        ("report", "rebuild a study's tables and figures from stored results only"),
                        ("robot", "= study robot: every learner closing the loop on the simulated iiwa "
                                  "(docs/robot.md)")]:
        s = sub.add_parser(name, help=help_, epilog=EXIT_STATUS_HELP)
        if name != "robot":
            s.add_argument("name", nargs="?" if name == "report" else None,
                           help="study name: table1, fig10, sweep, smoke, robot, ... or a YAML path")
        s.add_argument("--seeds", default=None, help="comma list of seeds (overrides the study)")
        s.add_argument("--cases", default=None, help="comma list of cases (overrides the study)")
        s.add_argument("--protocol", default=None, help="protocol (overrides the study)")
        s.add_argument("--tables", default="tables", help="folder for tables")
        s.add_argument("--figures", default="figures", help="folder for figures")
        if name == "report":
            s.add_argument("--partial", action="store_true",
                           help="build from the jobs that have a stored result; the others are rows "
                                "with status 'missing'")
            s.add_argument("--html", action="store_true",
                           help="instead: one self-contained HTML page of every table and figure in "
                                "--tables and --figures (no study name)")
            s.add_argument("--out", default=None, help="path of the HTML page (with --html; default "
                                                       "results/report.html)")
            s.add_argument("--archive", action="append", default=None, metavar="FILE",
                           help="build from a rows-only archive (cache export) instead of the cache: "
                                "its results matched by job, whatever code they were computed with "
                                "(each row keeps its commit, versions and platform); repeat it to "
                                "build from several archives holding different jobs")
        _runner_args(s)
    c = sub.add_parser("cache", help="how much of a study is stored; move a study's results between "
                                     "machines: export its stored results as a rows-only archive, "
                                     "or import one",
                       epilog=EXIT_STATUS_HELP)
    c.add_argument("action", choices=("status", "export", "import"))
    c.add_argument("target", help="status, export: the study name or YAML path; import: the "
                                  "archive file")
    c.add_argument("--out", default=None, help="export: the archive file to write (a new file)")
    c.add_argument("--overwrite", action="store_true", help="export: allow --out to replace a file")
    c.add_argument("--seeds", default=None, help="status, export: comma list of seeds (overrides the "
                                                 "study)")
    c.add_argument("--cases", default=None, help="status, export: comma list of cases (overrides the "
                                                 "study)")
    c.add_argument("--protocol", default=None, help="status, export: protocol (overrides the study)")
    c.add_argument("--any-platform", action="store_true",
                   help="import: take an archive exported on another floating-point platform")
    c.add_argument("--cache", default=os.path.join("results", "cache"), help="cache folder")
    return p


def _cmd_robot(args) -> int:
    """``robot``: the study ``robot`` (``study robot`` with the same options)."""
    args.name, args.command = "robot", "study"
    return _cmd_study(args)


_COMMANDS = {"list": _cmd_list, "run": _cmd_run, "audit": _cmd_audit, "select": _cmd_select,
             "study": _cmd_study,
             "report": _cmd_study, "robot": _cmd_robot, "cache": _cmd_cache}


def _one_line(e: BaseException) -> str:
    msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
    return " ".join(str(msg).split())


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return _COMMANDS[args.command](args)
    except (UnknownNameError, ValueError) as e:
        if getattr(args, "started", False):
            raise
        print(f"dsbench {args.command}: {_one_line(e)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"\ndsbench {args.command}: interrupted; finished jobs are cached, the same command "
              "resumes", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # the output was piped into a command that stopped reading
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
