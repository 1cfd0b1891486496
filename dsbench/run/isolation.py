"""Every job in a child process of its own, so that its death cannot take the run with it.

A job's child process fits and scores it (:func:`dsbench.scoring.jobs.run_job`) and sends the
result back through a pipe. The parent watches the child:

- a result arrives: the job finished (a method's own exception is a finished result);
- the child dies first (a segfault, an OOM kill, ``os._exit``): a ``crashed`` result naming the
  signal or the exit code;
- the time limit passes: the child is killed (SIGKILL, so a blocking call in C stops too) and the
  result is a ``timeout``.

Two ways to start a child:

- :class:`ForkedJob` forks the calling process (``multiprocessing``'s ``fork`` context): no
  start-up cost, and the child sees every plugin the parent registered. The local runner forks
  from its main thread only, and nothing of the parent's threads is used in the child.
- :func:`run_in_subprocess` starts ``python -m dsbench.run.child`` (used inside a Dask worker,
  which is multi-threaded and may be daemonic, so it must not fork): the job goes in on stdin,
  the result comes back in a file.

The standard library's process pools (and joblib's loky) are not used for this: one dead worker
breaks such a pool for every job in flight, and it cannot say which job killed it.

A child stops by itself within a second when the process that started the run is gone, so a
killed parent never leaves workers behind.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field

from dsbench.models.components import use_store
from dsbench.run.components import DiskComponentStore
from dsbench.run.machine import float_platform
from dsbench.scoring.jobs import Job, JobResult, error_result, run_job

__all__ = ["ForkedJob", "run_in_subprocess", "limit_threads", "crash_reason", "ChildTask",
           "component_store"]


@dataclass
class ChildTask:
    """What a child needs: the job, the fitted result an audit reuses, whether to send the model
    back, the plugin modules to import first, the pid to watch, and the folder of shared fitted
    components (:mod:`dsbench.run.components`; used only if the child sees it) with the time
    before which its entries are ignored (``--force``)."""

    job: Job
    fitted: JobResult | None = None
    keep_model: bool = False
    plugins: tuple[str, ...] = ()
    watch_pid: int = field(default_factory=os.getpid)
    component_dir: str | None = None
    components_not_before: float | None = None


def component_store(task: ChildTask) -> DiskComponentStore | None:
    """The job's store of shared components: the task's folder if this process sees it (on a
    cluster without a shared file system it does not, and the job fits its own), else None."""
    d = task.component_dir
    if d and os.path.isdir(d):
        return DiskComponentStore(d, task.components_not_before)
    return None


def limit_threads() -> None:
    """One BLAS/OpenMP/torch thread in this (child) process."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # threadpoolctl is optional: the environment variables still apply
        pass
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _watch_parent(pid: int, period: float = 0.5) -> None:
    """Exit this process soon after process ``pid`` is gone."""
    ppid = os.getppid()

    def loop():
        while True:
            time.sleep(period)
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                os._exit(75)
            except PermissionError:  # exists, owned by another user: still alive
                pass
            if os.getppid() != ppid:
                os._exit(75)

    threading.Thread(target=loop, daemon=True, name="dsbench-parent-watch").start()


def _import_plugins(names: tuple[str, ...]) -> None:
    if all(n in sys.modules for n in names):  # a forked child has them already
        return
    os.environ["DSBENCH_PLUGINS"] = ",".join(names)
    from dsbench.api.registry import discover

    discover(force=True)


def execute(task: ChildTask, on_ready=None) -> JobResult:
    """Child side: run the job (a method's failure is a result, see ``run_job``); ``on_ready`` is
    called once the imports are done, when the job's own time starts. Every row gets the job's
    wall seconds (``job_time``), the CPU seconds of this child process (``job_cpu``: what the
    job costs on a core of its own, whatever else the machine runs) and the floating-point
    platform it ran on (``platform``, :func:`dsbench.run.machine.float_platform`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what Ctrl-C stops
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # held back by the fork (below)
    _watch_parent(task.watch_pid)
    limit_threads()
    _import_plugins(task.plugins)
    from dsbench.api.registry import discover

    discover()
    if on_ready is not None:
        on_ready()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with use_store(component_store(task)):
            res = run_job(task.job, keep_model=task.keep_model, fitted=task.fitted)
    except Exception as e:  # run_job isolates method errors; this is the harness's own
        res = error_result(task.job, "harness-error", f"{type(e).__name__}: {e}")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    where = float_platform()
    for r in res.rows:
        r["job_time"], r["job_cpu"], r["platform"] = wall, cpu, where
    return res


def _sendable(res: JobResult) -> bytes:
    """The pickled result; without its model when the model does not pickle."""
    try:
        return pickle.dumps(res, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as e:
        res.model = None
        res.reason = res.reason or f"model not kept: {type(e).__name__}: {e}"
        return pickle.dumps(res, protocol=pickle.HIGHEST_PROTOCOL)


def _child_main(conn, task: ChildTask) -> None:
    try:
        data = _sendable(execute(task))
    except BaseException as e:  # noqa: BLE001 - reported to the parent as the job's harness error
        data = pickle.dumps(error_result(task.job, "harness-error", f"{type(e).__name__}: {e}"))
    conn.send_bytes(data)
    conn.close()


def crash_reason(exitcode: int | None) -> str:
    if exitcode is None:
        return "the worker process vanished"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"the worker process was killed by {name} (exit code {exitcode})"
    return f"the worker process exited with code {exitcode} before returning a result"


@contextlib.contextmanager
def _ctrl_c_held_back():
    """Ctrl-C held back while a child is forked. An interrupt that lands inside ``fork()`` is
    raised in the interpreter's at-fork handlers, which only print it ("Exception ignored in
    ..."): the run would go on as if nothing had been pressed. So SIGINT is blocked in this
    thread, and, since the kernel hands a blocked signal to any other thread of the process (a
    library's worker thread) and Python then runs the handler here at the next bytecode, the
    Python handler is replaced by one that only records it. Afterwards the handler is restored
    and a recorded or pending interrupt is raised, right after the fork, where the runner stops
    cleanly."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler = signal.getsignal(signal.SIGINT)
    pressed: list[int] = []
    swap = callable(handler)
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    if swap:
        signal.signal(signal.SIGINT, lambda signum, frame: pressed.append(signum))
    try:
        yield
    finally:
        if swap:
            signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, old)  # one pending here is raised now
        if pressed:
            signal.raise_signal(signal.SIGINT)


class ForkedJob:
    """One job in a forked child; :meth:`poll` tells when it is settled."""

    _ctx = multiprocessing.get_context("fork")

    def __init__(self, task: ChildTask, timeout: float | None):
        self.task = task
        self.timeout = timeout
        self.recv, send = self._ctx.Pipe(duplex=False)
        self.proc = self._ctx.Process(target=_child_main, args=(send, task), daemon=False,
                                      name=f"dsbench-job-{task.job.method}-{task.job.case}")
        self.t0 = time.monotonic()
        with _ctrl_c_held_back():
            self.proc.start()
        send.close()
        self.result: JobResult | None = None

    @property
    def deadline(self) -> float:
        return self.t0 + self.timeout if self.timeout else float("inf")

    @property
    def waitables(self) -> list:
        return [self.recv, self.proc.sentinel]

    def poll(self) -> JobResult | None:
        """The result once the job is settled (finished, crashed or timed out), else ``None``."""
        if self.result is not None:
            return self.result
        if self.recv.poll():
            try:
                self.result = pickle.loads(self.recv.recv_bytes())
            except (EOFError, OSError):
                self.proc.join(5)
                self.result = error_result(self.task.job, "crashed", crash_reason(self.proc.exitcode))
        elif not self.proc.is_alive():
            self.proc.join()
            self.result = error_result(self.task.job, "crashed", crash_reason(self.proc.exitcode))
        elif time.monotonic() >= self.deadline:
            self.kill()
            self.result = error_result(self.task.job, "timeout",
                                       f"job exceeded its time limit of {self.timeout:g} s "
                                       "(its process was killed)")
        if self.result is not None:
            self.proc.join(5)
            self.recv.close()
        return self.result

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)


#: seconds a subprocess may take to start (interpreter and imports) before its job's time starts
STARTUP_LIMIT = 300.0


def _wait_ready(proc: subprocess.Popen, seconds: float) -> bool:
    """True once the child wrote its ready byte (its imports are done)."""
    import select

    ready, _, _ = select.select([proc.stdout], [], [], seconds)
    return bool(ready) and proc.stdout.read(1) == b"r"


def run_in_subprocess(task: ChildTask, timeout: float | None) -> JobResult:
    """Run one job in ``python -m dsbench.run.child`` and wait for it (a Dask worker's way). The
    time limit starts when the child has imported everything (it writes one byte to say so)."""
    task.watch_pid = os.getpid()
    with tempfile.TemporaryDirectory(prefix="dsbench-job-") as d:
        out = os.path.join(d, "result.pkl")
        proc = subprocess.Popen([sys.executable, "-m", "dsbench.run.child", out],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True)
        try:
            proc.stdin.write(pickle.dumps(task, protocol=pickle.HIGHEST_PROTOCOL))
            proc.stdin.close()
        except BrokenPipeError:
            pass
        if not _wait_ready(proc, STARTUP_LIMIT) and proc.poll() is None:
            proc.kill()
            proc.wait()
            return error_result(task.job, "harness-error",
                                f"the job's process did not start within {STARTUP_LIMIT:g} s")
        try:
            code = proc.wait(timeout=timeout or None)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return error_result(task.job, "timeout", f"job exceeded its time limit of {timeout:g} s "
                                                     "(its process was killed)")
        if code == 0 and os.path.exists(out):
            with open(out, "rb") as f:
                return pickle.load(f)
        return error_result(task.job, "crashed", crash_reason(code))
