"""Numbers you can trust: no replayed failure, a crash is a row, a killed parent takes its workers
with it, a plugin cannot take a name silently, a corrupt or stale cache entry is recomputed."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import joblib
import psutil
import pytest

from dsbench.api import registry
from dsbench.run import cache as cache_mod
from dsbench.run.runner import run_jobs
from dsbench.scoring.jobs import Job

TESTS = Path(__file__).resolve().parent


pytestmark = pytest.mark.usefixtures("planted_plugins")


def _ok_job(case="TinySpiral2D"):
    return Job.make("linear", case)


def test_a_timeout_is_not_cached_and_reruns_under_the_new_limit(tmp_path):
    job = Job.make("test-hangs", "TinySpiral2D", params={"seconds": 2.5})
    (first,) = run_jobs([job], n_jobs=1, cache_dir=str(tmp_path), timeout=1, progress=False)
    assert first.status == "timeout" and "time limit of 1 s" in first.reason
    assert not list(tmp_path.glob("*.pkl"))
    (second,) = run_jobs([job], n_jobs=1, cache_dir=str(tmp_path), timeout=60, progress=False)
    assert second.status == "ok"
    assert len(list(tmp_path.glob("*.pkl"))) == 1


@pytest.mark.parametrize("n_jobs", [1, 2])
@pytest.mark.parametrize("sig", [signal.SIGSEGV, signal.SIGKILL, 0])
def test_a_crashed_worker_is_a_crashed_row_and_the_run_completes(tmp_path, n_jobs, sig):
    jobs = [Job.make("test-crashes", "TinySpiral2D", params={"signal": int(sig)}),
            _ok_job("TinySpiral2D"), _ok_job("TinyStraight2D")]
    crashed, a, b = run_jobs(jobs, n_jobs=n_jobs, cache_dir=str(tmp_path), progress=False)
    assert crashed.status == "crashed"
    want = f"killed by {signal.Signals(sig).name}" if sig else "exited with code 3"
    assert want in crashed.reason
    assert all(r["status"] == "crashed" for r in crashed.rows) and len(crashed.rows) == 3
    assert a.status == b.status == "ok"
    assert len(list(tmp_path.glob("*.pkl"))) == 2  # the crash is not cached: the next run retries it


def _children(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _wait_for_children(proc, n: int, seconds: float = 60) -> list[psutil.Process]:
    deadline = time.time() + seconds
    while time.time() < deadline:
        kids = _children(proc.pid)
        if len(kids) >= n:
            return kids
        time.sleep(0.1)
    raise AssertionError(f"the run did not start {n} workers")


def _default_ctrl_c() -> None:
    """Ctrl-C at its default in the CLI under test: a test run started in the background (``cmd
    &`` in a script) inherits SIGINT ignored, and so would the CLI."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(args, cwd, **kw):
    env = {**os.environ, "DSBENCH_PLUGINS": "plugins.faulty",
           "PYTHONPATH": os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")]))}
    return subprocess.Popen([sys.executable, "-m", "dsbench", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_ctrl_c, **kw)


def test_a_killed_parent_takes_its_workers_with_it(tmp_path):
    proc = _cli(["run", "--methods", "test-hangs[seconds=120]", "--cases", "TinySpiral2D,TinyStraight2D",
                 "-j", "2", "--cache", str(tmp_path / "c")], tmp_path)
    kids = _wait_for_children(proc, 2)
    proc.kill()
    proc.wait()
    gone, alive = psutil.wait_procs(kids, timeout=10)
    assert not alive, f"workers outlived their parent: {alive}"


def test_ctrl_c_stops_with_one_line_and_no_worker_left(tmp_path):
    proc = _cli(["run", "--methods", "test-hangs[seconds=120]", "--cases", "TinySpiral2D",
                 "-j", "1", "--cache", str(tmp_path / "c")], tmp_path)
    kids = _wait_for_children(proc, 1)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert "Traceback" not in err and "interrupted" in err.strip().splitlines()[-1]
    gone, alive = psutil.wait_procs(kids, timeout=10)
    assert not alive


@pytest.mark.parametrize("another_thread", [False, True])
def test_ctrl_c_during_the_fork_of_a_job_is_not_lost(another_thread):
    """An interrupt landing inside fork() runs in the interpreter's at-fork handlers, which only
    print it: the runner holds Ctrl-C back while it forks and raises it just after. With another
    thread alive (a library's worker thread) the kernel hands the blocked signal to that thread
    and Python runs the handler in the main thread at the next bytecode, inside the at-fork
    handler: the runner records it there and raises it once the child is started."""
    import threading

    from dsbench.run.isolation import ChildTask, ForkedJob

    armed, sent, stop = {"now": False}, [], threading.Event()

    def interrupt_in_fork():  # stands in for a Ctrl-C pressed during the fork
        if armed["now"] and os.getpid() == parent:
            armed["now"] = False
            sent.append(True)
            os.kill(parent, signal.SIGINT)
            t_end = time.monotonic() + 0.2
            while time.monotonic() < t_end:  # Python code for the handler to run in
                pass

    parent = os.getpid()
    if another_thread:
        threading.Thread(target=stop.wait, daemon=True).start()
    os.register_at_fork(after_in_parent=interrupt_in_fork)  # cannot be unregistered: armed once
    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in an interactive run
    try:
        armed["now"] = True
        with pytest.raises(KeyboardInterrupt):
            ForkedJob(ChildTask(_ok_job()), timeout=60)
    finally:
        armed["now"] = False
        signal.signal(signal.SIGINT, before)
        stop.set()
        for child in psutil.Process(parent).children():
            child.kill()
    assert sent == [True]  # the interrupt was sent from inside the fork


_CTRL_C_IN_IMPORT = """
import runpy, sys
class CtrlCOnImport:  # stands in for a Ctrl-C pressed while the command line's modules import
    def find_spec(self, name, path=None, target=None):
        if name == "dsbench.api.registry":
            raise KeyboardInterrupt
sys.meta_path.insert(0, CtrlCOnImport())
sys.argv = ["dsbench", "list"]
runpy.run_module("dsbench", run_name="__main__")
"""


def test_ctrl_c_while_the_command_line_imports_is_one_line():
    proc = subprocess.run([sys.executable, "-c", _CTRL_C_IN_IMPORT], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 130
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == ["dsbench: interrupted while starting; nothing was run"]


def test_a_plugin_cannot_take_a_builtin_name_without_saying_so():
    with pytest.raises(ValueError, match=r"'linear' is taken: dsbench.plugins.linear_ds.LinearDS owns it"):
        @registry.register("linear")
        class LinearDS(registry.Method):  # same class name as the built-in, another module
            kind = "learner"
    assert registry.method_info("linear").module == "dsbench.plugins.linear_ds"

    @registry.register("linear", replaces=True)
    class Mine(registry.Method):
        kind = "learner"

    try:
        assert registry.method_info("linear").cls is Mine
    finally:
        import dsbench.plugins.linear_ds as builtin

        registry.register("linear", replaces=True)(builtin.LinearDS)
    assert registry.method_info("linear").cls is builtin.LinearDS


def test_a_corrupt_entry_is_recomputed_with_one_warning(tmp_path, capsys):
    job = _ok_job()
    run_jobs([job], n_jobs=1, cache_dir=str(tmp_path), progress=False)
    (entry,) = tmp_path.glob("*.pkl")
    entry.write_bytes(entry.read_bytes()[:100])  # truncated
    (res,) = run_jobs([job], n_jobs=1, cache_dir=str(tmp_path), progress=False)
    err = capsys.readouterr().err
    assert res.status == "ok"
    assert err.count("corrupt cache entry") == 1 and "recomputing" in err
    assert joblib.load(entry).job == job  # written again, whole


def test_an_entry_written_for_another_job_is_not_served(tmp_path, capsys):
    a, b = _ok_job("TinySpiral2D"), _ok_job("TinyStraight2D")
    run_jobs([a, b], n_jobs=1, cache_dir=str(tmp_path), progress=False)
    cache = cache_mod.Cache(str(tmp_path))
    os.replace(cache.path(a), cache.path(b))
    (res,) = run_jobs([b], n_jobs=1, cache_dir=str(tmp_path), progress=False)
    assert res.job == b and "corrupt cache entry" in capsys.readouterr().err


def test_the_key_changes_with_a_numerical_library_version(monkeypatch):
    job = _ok_job()
    before = cache_mod.job_key(job)
    real = cache_mod.versions()
    monkeypatch.setattr(cache_mod, "versions", lambda: {**real, "numpy": "0.0.1"})
    assert cache_mod.job_key(job) != before


def test_the_cache_folder_is_absolute_whatever_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    c = cache_mod.Cache("results/cache")
    assert c.root == str(tmp_path / "results" / "cache")


def test_result_files_respect_the_umask(tmp_path):
    from dsbench.run.files import atomic_write_text

    old = os.umask(0o022)
    try:
        atomic_write_text(str(tmp_path / "t.csv"), "a\n")
    finally:
        os.umask(old)
    assert (tmp_path / "t.csv").stat().st_mode & 0o777 == 0o644
