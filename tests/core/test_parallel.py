"""fork_map: the serial result from forked workers, errors raised in the caller, no process left."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import alive

from fmaps_core.errors import OptionError
from fmaps_core.parallel import fork_map

ROOT = Path(__file__).resolve().parents[2]


def children():
    """Pids of this process's children, running or ended but not reaped (Linux /proc)."""
    out = set()
    for name in os.listdir("/proc"):
        try:
            with open(f"/proc/{name}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == os.getpid():  # zombies too: a worker not reaped is a leak
            out.add(int(name))
    return out


def square_and_pid(x):
    return x * x, os.getpid()


def fail_on_three(x):
    if x == 3:
        raise OptionError(f"bad item {x}")
    return x


# Forcing a fork beside threads an earlier test left (dask's) makes Python 3.12+ warn; that is what these
# tests do on purpose, so the warning is expected here.
FORK_BESIDE_THREADS = pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")


@pytest.fixture
def forkable(monkeypatch):
    """Forking allowed even if an earlier test left a thread running in this process (dask does)."""
    from fmaps_core import parallel
    monkeypatch.setattr(parallel, "_can_fork", lambda: True)


@FORK_BESIDE_THREADS
@pytest.mark.parametrize("n_jobs", [1, 2, 3, 8])
def test_results_in_order_and_spread_over_processes(forkable, n_jobs):
    out = fork_map(square_and_pid, range(7), n_jobs)
    assert [v for v, _ in out] == [x * x for x in range(7)]
    assert len({pid for _, pid in out}) == min(n_jobs, 7)
    assert out[0][1] == os.getpid()  # the first group runs in the caller


@FORK_BESIDE_THREADS
@pytest.mark.parametrize("n_jobs", [1, 2])
def test_an_error_in_any_process_is_raised_here(forkable, n_jobs):
    # item 3 falls to a worker with n_jobs=2 (items 1, 3, 5) and to the caller with n_jobs=1
    before = children()
    with pytest.raises(OptionError, match="bad item 3"):
        fork_map(fail_on_three, range(6), n_jobs)
    with pytest.raises(OptionError, match="bad item 3"):
        fork_map(fail_on_three, [3, 1], 2)  # in the caller, while a worker runs
    assert children() <= before  # every worker was reaped


def test_serial_where_forking_is_unsafe(monkeypatch):
    from fmaps_core import parallel
    monkeypatch.setattr(parallel, "_can_fork", lambda: False)  # macOS, Windows
    out = fork_map(square_and_pid, range(5), 2)
    assert [v for v, _ in out] == [x * x for x in range(5)]
    assert {pid for _, pid in out} == {os.getpid()}


def test_serial_beside_other_threads():
    import threading

    from fmaps_core import parallel
    stop = threading.Event()
    helper = threading.Thread(target=stop.wait)
    helper.start()
    try:
        assert not parallel._can_fork()
        assert {pid for _, pid in fork_map(square_and_pid, range(4), 2)} == {os.getpid()}
    finally:
        stop.set()
        helper.join()


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="POSIX signal masks")
def test_a_signal_held_while_forking_comes_at_release():
    """SIGTERM is held back across a fork (Python's at-fork callbacks must not see the CLI's handler raise)
    and handled once released. In a fresh single-threaded interpreter, as the CLI forks: a signal mask is per
    thread, and pytest's worker has threads that would take the signal."""
    code = """
import os, signal
from fmaps_core.parallel import hold_signals, release_signals
got = []
signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
held = hold_signals()
os.kill(os.getpid(), signal.SIGTERM)
before = (list(got), signal.SIGTERM in signal.sigpending())
release_signals(held)
print(before, got, signal.SIGTERM in signal.sigpending())
"""
    # One BLAS thread: OpenBLAS's own threads would not block the signal and could take it.
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60,
                         env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["([],", "True)", "[15]", "False"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork: Linux")
def test_a_forked_child_ends_with_its_parent(tmp_path):
    """A child left by a parent that was killed outright (SIGKILL, or a killed pool worker) does not compute
    on for nothing with the parent's pipes open."""
    code = f"""
import os, time
from fmaps_core.parallel import fork_map

def job(x):
    if x == 1:
        with open({str(tmp_path / "child")!r}, "w") as fh:
            fh.write(str(os.getpid()))
    time.sleep(600)

fork_map(job, [0, 1], n_jobs=2)
"""
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    try:
        for _ in range(3000):
            if (tmp_path / "child").exists() and (tmp_path / "child").read_text():
                break
            time.sleep(0.01)
        child = int((tmp_path / "child").read_text())
        proc.kill()
        proc.wait(timeout=30)
        for _ in range(500):
            if not alive(child):
                break
            time.sleep(0.01)
        assert not alive(child), "the child outlived its parent"
    finally:
        proc.kill()
        if "child" in locals() and alive(child):
            os.kill(child, signal.SIGKILL)
