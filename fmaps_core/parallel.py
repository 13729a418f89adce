"""Independent jobs on the machine's cores: forked worker processes, no threads, no pickled inputs.

The eigensolver is single-threaded Python around ARPACK, so the two meshes of a match on two cores
take the time of one. Each worker is a plain ``os.fork`` of the caller: it sees the caller's memory
as it is at the fork (inputs travel for free) and sends back only its pickled results. No helper
thread is started, so nothing is forked while another thread holds a lock (which is what Python
3.12+ warns about for process pools with fork).
"""

from __future__ import annotations

import os
import pickle
import signal
import sys

__all__ = ["fork_map", "hold_signals", "release_signals"]

_HELD = (signal.SIGTERM, signal.SIGINT)


def hold_signals():
    """Hold SIGTERM and SIGINT back (returns the previous mask, or None where signals cannot be held).

    For forking: Python runs its at-fork callbacks (logging's lock among them) in Python code, and a
    handler that raises there (the CLI's SIGTERM) is ignored, or leaves the lock taken and the process
    hung. Held, the signal comes at :func:`release_signals`, in plain code.
    """
    if not hasattr(signal, "pthread_sigmask"):
        return None
    return signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)


def release_signals(previous) -> None:
    """Undo :func:`hold_signals`: a signal that came meanwhile is handled now."""
    if previous is not None:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _can_fork() -> bool:
    """Linux only, and only while this process runs no other thread.

    macOS has fork, but its system libraries are not safe to use in a forked child (Python's
    multiprocessing stopped forking there in 3.8), and Windows has none. A thread of the host (a
    notebook kernel's, a server's) may hold a lock at the moment of the fork that the child then waits
    for forever; Python 3.12+ warns about exactly that.
    """
    import threading

    return sys.platform.startswith("linux") and hasattr(os, "fork") and threading.active_count() == 1


def _end_with(parent: int) -> None:
    """Make this forked child end when ``parent`` ends, however it ends (a SIGKILL, a killed pool worker).

    Otherwise an orphan computes on for nothing and keeps the parent's pipes (a pool's, a caller's stdout)
    open, so whoever waits for those waits for it too. Linux's PR_SET_PDEATHSIG; elsewhere we do not fork.
    """
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent ended before the call: no signal will come
        os._exit(1)


def _read_all(fd) -> bytes:
    chunks = []
    while True:
        chunk = os.read(fd, 1 << 20)
        if not chunk:
            return b"".join(chunks)
        chunks.append(chunk)


def n_processes(n_jobs: int, n_items: int) -> int:
    """How many processes :func:`fork_map` runs ``n_items`` items in (1: here, one after the other)."""
    n = min(int(n_jobs), n_items)
    return n if n > 1 and _can_fork() else 1


def fork_map(fn, items, n_jobs: int = 1) -> list:
    """``[fn(x) for x in items]``, with ``n_jobs`` > 1 spread over forked processes.

    The items are dealt round-robin into ``n_jobs`` groups; this process does the first group while
    one forked child does each other. An exception in a child is raised here. Off Linux or beside
    other threads (see :func:`_can_fork`), and with ``n_jobs=1`` (the default, safe inside Blender), the items are
    done one after the other. BLAS runs single-threaded meanwhile (restored after): processes that
    each spin BLAS threads on shared cores slow each other down.
    """
    items = list(items)
    n_groups = n_processes(n_jobs, len(items))
    if n_groups == 1:
        return [fn(x) for x in items]
    from .blas import blas_threads

    groups = [list(range(g, len(items), n_groups)) for g in range(n_groups)]
    children = []  # (pid, read end, indices)
    results = [None] * len(items)
    with blas_threads(1):
        try:
            parent = os.getpid()
            for indices in groups[1:]:
                r, w = os.pipe()
                held = hold_signals()
                try:
                    pid = os.fork()
                except BaseException:
                    release_signals(held)
                    raise
                if pid == 0:  # the child: compute, send, and leave without running the parent's exit code
                    _end_with(parent)
                    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler: just end
                    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the parent, which stops us
                    release_signals(held)
                    os.close(r)
                    status = 0
                    try:
                        try:
                            payload = (True, [fn(items[i]) for i in indices])
                        except BaseException as exc:  # sent to the parent, which raises it
                            payload = (False, exc)
                        data = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
                        view = memoryview(data)
                        while view:
                            view = view[os.write(w, view):]
                    except BaseException:
                        status = 1
                    finally:
                        os._exit(status)
                os.close(w)
                children.append((pid, r, indices))
                release_signals(held)  # a signal meanwhile is raised now, with the child listed to be stopped
            for i in groups[0]:
                results[i] = fn(items[i])
            error = None
            while children:
                pid, r, indices = children[0]  # still listed while it is read: a signal now stops it too
                data = _read_all(r)
                _, status = os.waitpid(pid, 0)
                children.pop(0)
                os.close(r)
                if not data:
                    error = error or RuntimeError(f"a worker process ended without a result (status {status}).")
                    continue
                ok, value = pickle.loads(data)
                if not ok:
                    error = error or value
                    continue
                for i, v in zip(indices, value, strict=True):
                    results[i] = v
            if error is not None:
                raise error
        finally:
            for pid, r, _ in children:  # only left when this process failed first: stop the others
                try:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                except OSError:
                    pass
                os.close(r)
    return results
