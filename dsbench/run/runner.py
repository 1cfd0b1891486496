"""The runner: jobs in parallel, each in a child process of its own, cached, resumable.

- ``backend="local"`` (the default): up to ``n_jobs`` forked child processes at a time, managed
  from the main thread (:mod:`dsbench.run.isolation`); ``n_jobs=1`` runs one child at a time.
- ``backend="dask"``: the same jobs on a ``dask.distributed`` cluster (``scheduler`` is its
  address; without one a local cluster of ``n_jobs`` workers is started). Each job runs in a
  subprocess of its worker, so a time limit or a crash is handled as locally.
- Workers never touch the cache: results come back to this process, which stores them, so a
  cluster's workers need no shared folder and a rerun on the cluster is served from the cache.
- A job that raises, returns non-finite numbers or diverges is a finished result (cached with
  the code that produced it). A job that crashed, timed out or met an error of the harness is a
  row with that status; it is never cached and is run again next time.
- BLAS, OpenMP and torch use one thread per job.
- Progress (jobs done, failed, time left) goes to stderr as results come back.
- An audit or closed-loop (``robot``) job whose score job (same method, parameters, case,
  protocol, seed) is in the same run waits for it and studies that very fitted model
  (``fit_source`` in the rows says so); the model is held until the last such job has settled.
  A score job's model stored in the cache (the partner of an audit, or ``keep_models_of``)
  serves such a job in a later run the same way.
- Fitted components (the GPR original DS of the PA and CLF-DM) are shared between jobs through
  ``<cache>/components/`` (:mod:`dsbench.run.components`; ``component_source`` in the rows).
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import multiprocessing.connection
import os
import sys
import time
from collections import Counter
from collections.abc import Iterable

import pandas as pd

from dsbench.run.cache import DEFAULT_CACHE_DIR, Cache
from dsbench.run.components import COMPONENTS_FOLDER
from dsbench.run.isolation import ChildTask, ForkedJob, run_in_subprocess
from dsbench.run.machine import float_platform
from dsbench.scoring.jobs import Job, JobResult, reuses_fit, score_job_of

__all__ = ["run_jobs", "results_frame", "BACKENDS", "DEFAULT_TIMEOUT", "plugin_module_names",
           "check_plugins_on_workers"]

BACKENDS = ("local", "dask")
#: per-job time limit in seconds, the one default of the CLI, studies and the Python API
DEFAULT_TIMEOUT = 900.0


def plugin_module_names() -> tuple[str, ...]:
    """The modules named in ``DSBENCH_PLUGINS``."""
    return tuple(filter(None, (s.strip() for s in os.environ.get("DSBENCH_PLUGINS", "").split(","))))


def _progress(done: int, failed: int, total: int, t0: float, stream, ran: int = 0, todo: int = 0) -> None:
    """One status line: a live bar on a terminal, a line per ~5 % of the jobs in a log."""
    el = time.perf_counter() - t0
    eta = el / ran * (todo - ran) if ran else float("nan")
    tty = getattr(stream, "isatty", lambda: False)()
    if not tty and ran not in (1, todo) and ran % max(1, todo // 20):
        return
    msg = f"[{done}/{total}] failed {failed}  elapsed {el:5.0f}s  left ~{eta:5.0f}s"
    stream.write(("\r" + msg) if tty else (msg + "\n"))
    stream.flush()


class _Plan:
    """The jobs still to run, in order (score jobs first), with the partners of the jobs that
    reuse a fit (audits, closed-loop scenarios) and how many of those still wait for each."""

    def __init__(self, todo: list[Job], all_jobs: list[Job], cache: Cache,
                 component_dir: str | None = None, components_not_before: float | None = None,
                 keep_models_of: Iterable[Job] = ()):
        self.pending = sorted(todo, key=lambda j: j.task != "score")
        self.partners = {score_job_of(j) for j in all_jobs if reuses_fit(j)}
        self.waiting = Counter(score_job_of(j) for j in todo if reuses_fit(j))
        self.kept = self.partners | set(keep_models_of)  # run with their model (it is cached)
        self.unsettled = set(todo)
        self.cache = cache
        self.models: dict[Job, JobResult] = {}
        self.component_dir = component_dir
        self.components_not_before = components_not_before

    def next_startable(self) -> Job | None:
        for i, job in enumerate(self.pending):
            if not reuses_fit(job) or score_job_of(job) not in self.unsettled:
                return self.pending.pop(i)
        return None

    def task(self, job: Job, keep_model: bool) -> ChildTask:
        fitted = None
        if reuses_fit(job):
            partner = score_job_of(job)
            fitted = self.models.get(partner)
            if fitted is None:
                try:
                    fitted = self.cache.get(partner)
                except Exception:  # an unreadable entry only means fitting again
                    fitted = None
        return ChildTask(job, fitted, keep_model or job in self.kept, plugin_module_names(),
                         component_dir=self.component_dir,
                         components_not_before=self.components_not_before)

    def settle(self, job: Job, res: JobResult) -> None:
        self.unsettled.discard(job)
        if job in self.partners and res.model is not None:
            self.models[job] = dataclasses.replace(res)  # the caller may drop res.model
        if reuses_fit(job):
            partner = score_job_of(job)
            self.waiting[partner] -= 1
            if self.waiting[partner] <= 0:
                self.models.pop(partner, None)


def _run_local(plan: _Plan, n_jobs: int, timeout: float | None, keep_model: bool):
    """Yield each job's result as it settles; at most ``n_jobs`` children at a time."""
    running: list[ForkedJob] = []
    try:
        while plan.pending or running:
            while len(running) < n_jobs:
                job = plan.next_startable()
                if job is None:
                    break
                running.append(ForkedJob(plan.task(job, keep_model), timeout))
            wait_for = max(0.0, min(min(r.deadline for r in running) - time.monotonic(), 1.0))
            multiprocessing.connection.wait([w for r in running for w in r.waitables], timeout=wait_for)
            for r in list(running):
                res = r.poll()
                if res is not None:
                    running.remove(r)
                    plan.settle(r.task.job, res)
                    yield res
    finally:
        for r in running:  # Ctrl-C or an error in the caller: no child outlives the run
            r.kill()


def _dask_job(task: ChildTask, timeout: float | None) -> JobResult:
    """Dask worker side: the job in a subprocess that sees the worker's import path (so a plugin
    module uploaded to the worker imports there too)."""
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    return run_in_subprocess(task, timeout)


def _worker_can_import(name: str) -> bool:
    return importlib.util.find_spec(name) is not None


def check_plugins_on_workers(client, names: Iterable[str]) -> None:
    """Make every ``DSBENCH_PLUGINS`` module importable on every worker: a single-file module is
    uploaded (``Client.upload_file``); anything else must be installed there, else ValueError."""
    for name in names:
        ok = client.run(_worker_can_import, name)
        if all(ok.values()):
            continue
        mod = importlib.import_module(name)
        path = getattr(mod, "__file__", "") or ""
        if path.endswith(".py") and os.path.basename(path) != "__init__.py":
            client.upload_file(path)
            ok = client.run(_worker_can_import, name)
        missing = sorted(w for w, v in ok.items() if not v)
        if missing:
            raise ValueError(
                f"plugin module {name!r} (DSBENCH_PLUGINS) cannot be imported on dask worker(s) "
                f"{', '.join(missing)}: install its package on the workers (pip install ...) or put "
                "it on their PYTHONPATH")


def _dask_client(scheduler: str | None, n_jobs: int, stack):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as e:
        raise RuntimeError("the dask backend needs the optional extra: pip install 'dsbench[dask]'") from e
    if scheduler:
        return stack.enter_context(Client(scheduler, timeout=10))
    cluster = stack.enter_context(LocalCluster(n_workers=n_jobs, threads_per_worker=1, processes=True,
                                               dashboard_address=None))
    return stack.enter_context(Client(cluster))


def _run_dask(plan: _Plan, n_jobs: int, timeout: float | None, keep_model: bool, scheduler: str | None):
    """Yield each job's result as it settles on the cluster; an audit is sent once its partner
    score job has settled."""
    import contextlib

    from dask.distributed import as_completed

    with contextlib.ExitStack() as stack:
        client = _dask_client(scheduler, n_jobs, stack)
        check_plugins_on_workers(client, plugin_module_names())
        futures = as_completed()
        in_flight = {}

        def submit_startable():
            while True:
                job = plan.next_startable()
                if job is None:
                    return
                fut = client.submit(_dask_job, plan.task(job, keep_model), timeout, pure=False)
                in_flight[fut.key] = job
                futures.add(fut)

        submit_startable()
        try:
            for fut in futures:
                job = in_flight.pop(fut.key)
                try:
                    res = fut.result()
                except Exception as e:  # the worker itself died or the cluster lost the task
                    from dsbench.scoring.jobs import error_result

                    res = error_result(job, "crashed", f"the dask task failed: {type(e).__name__}: {e}")
                plan.settle(job, res)
                yield res
                submit_startable()
        finally:
            for fut in list(futures.futures):
                fut.cancel()


def run_jobs(
    jobs: Iterable[Job],
    n_jobs: int = 2,
    backend: str = "local",
    scheduler: str | None = None,
    cache_dir: str = DEFAULT_CACHE_DIR,
    force: bool = False,
    timeout: float | None = DEFAULT_TIMEOUT,
    keep_model: bool = False,
    progress: bool = True,
    stream=None,
    keep_models_of: Iterable[Job] = (),
    rows_ok: bool = False,
) -> list[JobResult]:
    """Run (or load from the cache) every job; results in the order of ``jobs``.

    ``keep_models_of``: score jobs whose fitted model is stored in the cache with their result
    when they run (as for the partner of an audit in the same run), so that an audit run later
    reuses the fit; a cached result without its model is not run again for it. ``rows_ok``: an
    imported rows-only result (:mod:`dsbench.run.cache`) serves, for a caller that reads rows
    only."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid backends: {', '.join(BACKENDS)}")
    stream = stream or sys.stderr
    jobs = list(dict.fromkeys(jobs))  # unique, order kept
    cache = Cache(cache_dir)
    results: dict[Job, JobResult] = {}
    todo = []
    for job in jobs:
        hit = None if force else cache.get(job, rows_ok=rows_ok)
        if hit is not None and (not keep_model or hit.model is not None or hit.status != "ok"):
            results[job] = hit
        else:
            todo.append(job)
    component_dir = None
    if todo:  # the shared fitted components (dsbench.run.components), refitted under --force
        float_platform()  # found once here: forked children inherit it for their rows
        component_dir = os.path.join(cache.root, COMPONENTS_FOLDER)
        os.makedirs(component_dir, exist_ok=True)
    plan = _Plan(todo, jobs, cache, component_dir, time.time() if force else None,
                 keep_models_of)
    t0 = time.perf_counter()
    done = len(results)
    failed = sum(r.status != "ok" for r in results.values())
    if progress:
        stream.write(f"{len(jobs)} jobs: {len(results)} cached, {len(todo)} to run "
                     f"({backend}, {n_jobs} workers)\n")
    if todo:
        ran = 0
        settled = (_run_local(plan, n_jobs, timeout, keep_model) if backend == "local"
                   else _run_dask(plan, n_jobs, timeout, keep_model, scheduler))
        for res in settled:
            try:
                cache.put(res.job, res)
            except Exception as e:  # an unpicklable model must not lose the scores
                res.model = None
                cache.put(res.job, res)
                res.reason = res.reason or f"model not cached: {e}"
            if not keep_model:
                res.model = None
            results[res.job] = res
            done += 1
            ran += 1
            failed += res.status != "ok"
            if progress:
                _progress(done, failed, len(jobs), t0, stream, ran, len(todo))
        if progress and getattr(stream, "isatty", lambda: False)():
            stream.write("\n")
    return [results[j] for j in jobs]


def results_frame(results: Iterable[JobResult], label_of: dict | None = None) -> pd.DataFrame:
    """Tidy rows (one per job and demo) of a list of results; ``label_of`` maps Job -> label."""
    rows = []
    for res in results:
        for r in res.rows:
            row = dict(r)
            if label_of is not None and res.job in label_of:
                row["label"] = label_of[res.job]
            rows.append(row)
    return pd.DataFrame(rows)
