"""Where a collection's jobs run: in this process, a local process pool, or a Dask cluster.

Each job (a basis, a match, an ICP or a point map of one pair) returns (key, result, error, seconds) and
never raises.
"""

from __future__ import annotations

import os
import signal
import time

from ..errors import FmapsError, OptionError
from ..maps.pointwise import fmap_from_pointwise, pointwise_from_fmap
from ..maps.refine import icp
from ..matching.api import match
from ..parallel import hold_signals, release_signals
from ..spectral.basis import compute_basis
from .dask_connect import connect_client

__all__ = ["DaskRunner", "LocalRunner"]


# ------------------------------------------------------------------------------------- worker side
_WORKER = {}  # per-process state of local workers: meshes and bases, received once


def _single_blas(parent_pid):
    """One BLAS thread per worker process (never in the caller's own process)."""
    if os.getpid() != parent_pid and not _WORKER.get("blas"):
        from ..blas import set_blas_threads

        set_blas_threads(1)
        _WORKER["blas"] = True


def _task(task, mesh_i, mesh_j, basis_i, basis_j):
    """Run one job; returns (key, result, error, seconds) and never raises."""
    kind, key, payload, opts, parent_pid = task
    _single_blas(parent_pid)
    t = time.perf_counter()
    try:
        if kind == "basis":
            out = compute_basis(mesh_i, **opts).scaled_to_unit_area()
        else:
            if basis_i is None or basis_j is None:
                raise FmapsError("no basis (its computation failed, see that shape's error)")
            if kind == "match":
                m = match(mesh_i, mesh_j, source_basis=basis_i, target_basis=basis_j, **opts)
                C = m.C
                if "proxy" in m.info or "parts" in m.info:
                    # That C lives in the proxies' or main parts' bases (one pair's); maps compose and are made
                    # consistent in each shape's own basis (§8.2): the point map, projected there (§6.1).
                    C = fmap_from_pointwise(m.target_to_source, basis_i, basis_j)
                out = (C, m.target_to_source, m.info, m.timings)
            elif kind == "icp":
                out = icp(payload, basis_i, basis_j, n_iter=opts["icp_iterations"]) + ({}, {})
            else:  # "pointwise"
                out = (payload, pointwise_from_fmap(payload, basis_i, basis_j), {}, {})
    except Exception as exc:  # one pair's failure, whatever it is, must not stop the collection
        return key, None, f"{type(exc).__name__}: {exc}", time.perf_counter() - t
    return key, out, None, time.perf_counter() - t


def _ends(task):
    """Source and target shape of a job (a basis job has one shape: both)."""
    key = task[1]
    return key if isinstance(key, tuple) else (key, key)


def _run_with(task, meshes, bases):
    i, j = _ends(task)
    return _task(task, meshes[i], meshes[j], bases[i] if bases else None, bases[j] if bases else None)


def _local_init(meshes, bases):
    # Not the parent's handlers (the CLI's SIGTERM raises, and a worker would catch that and go on): SIGTERM ends a
    # worker (the pool's terminate()), Ctrl-C reaches the parent, which stops the workers.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # forked while the parent held them (see run): a worker takes them again
        signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGTERM, signal.SIGINT))
    _WORKER["meshes"], _WORKER["bases"] = meshes, bases


def _local_task(task):
    return _run_with(task, _WORKER["meshes"], _WORKER["bases"])


# ------------------------------------------------------------------------------------- runners
class LocalRunner:
    """Jobs in this process (n_jobs=1) or a process pool whose workers get the shapes once."""

    def __init__(self, meshes, n_jobs):
        self.meshes, self.n_jobs, self.bases, self._pool = meshes, n_jobs, None, None

    def _start(self, bases):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self.close()
        method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        # Fork: workers inherit meshes and bases without copying; spawn: pickled once per worker.
        self._pool = ProcessPoolExecutor(self.n_jobs, mp_context=mp.get_context(method),
                                         initializer=_local_init, initargs=(self.meshes, bases))

    def run(self, tasks):
        """Run the jobs here or in the pool; yields (key, result, error, seconds) per job, in completion order."""
        if self.n_jobs <= 1:
            for t in tasks:
                yield _run_with(t, self.meshes, self.bases)
            return
        from concurrent.futures import as_completed

        if self._pool is None:
            self._start(self.bases)
        held = hold_signals()  # the pool forks its workers as jobs come (see parallel.hold_signals)
        try:
            futures = [self._pool.submit(_local_task, t) for t in tasks]
        finally:
            release_signals(held)
        for f in as_completed(futures):
            yield f.result()

    def set_bases(self, bases):
        """Bases (one per shape) for the next jobs; a pool is restarted so that its workers get them once."""
        self.bases = bases
        if self.n_jobs > 1:
            self._start(bases)  # the next jobs need the bases: new workers receive them once

    def close(self, abort=False):
        """Shut the pool down; with ``abort`` (a signal, an error) stop the workers now, jobs left or not."""
        if self._pool is not None:
            if abort:
                held = hold_signals()  # a second signal must not cut the abort short: a half-stopped pool hangs
                try:
                    self._stop_workers()
                finally:
                    release_signals(held)
            else:
                self._pool.shutdown()
            self._pool = None

    def _stop_workers(self):
        """Kill the pool's workers, whatever they are doing, and shut the pool down."""
        # (No public way to stop the workers before Python 3.14.)
        workers = list((getattr(self._pool, "_processes", None) or {}).values())
        results = getattr(self._pool, "_result_queue", None)
        for w in workers:
            w.kill()
            w.join()
        if results is not None:
            # A worker killed while sending its result leaves the pool's thread reading the rest of that message,
            # which no one will write: it would block for ever, and the interpreter's exit with it. With this
            # process's write end closed too, the read ends (EOF) and the pool shuts down.
            results._writer.close()
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskRunner:
    """Jobs on a Dask distributed cluster; meshes and bases live there as one future per shape."""

    def __init__(self, meshes, scheduler):
        try:
            from dask.distributed import Client
        except ImportError:
            raise OptionError("running on a Dask cluster needs dask.distributed: "
                              "pip install 'fmaps[collection]'.") from None
        if isinstance(scheduler, Client):
            self.client, self._own = scheduler, False
        else:
            self.client, self._own = connect_client(str(scheduler)), True
        self.meshes = self.client.scatter(list(meshes))
        self.bases = [None] * len(meshes)
        self.basis_futures = None

    def run(self, tasks):
        """Run the jobs on the cluster; yields (key, result, error, seconds) per job, in completion order."""
        from dask.distributed import as_completed

        futures, keys = [], {}
        for t in tasks:
            i, j = _ends(t)
            bi = self.basis_futures[i] if self.basis_futures else None
            bj = self.basis_futures[j] if self.basis_futures else None
            futures.append(self.client.submit(_task, t, self.meshes[i], self.meshes[j], bi, bj, pure=False))
            keys[futures[-1].key] = t[1]
        for f in as_completed(futures):
            try:
                out = f.result()
            except Exception as exc:  # a lost worker or a task that could not run: that job's error only
                out = (keys[f.key], None, f"{type(exc).__name__}: {exc}", 0.0)
            f.release()
            yield out

    def submit_bases(self, tasks):
        """Basis jobs whose results stay on the cluster (one future per shape) and are also fetched once."""
        futs = [self.client.submit(_task, t, self.meshes[t[1]], None, None, None, pure=False) for t in tasks]
        results = self.client.gather(futs)
        # Ship each basis (not the whole job result) once; pair jobs then take it from the cluster.
        self.basis_futures = [self.client.submit(_first, f, pure=False) for f in futs]
        return results

    def close(self, abort=False):
        """Close the Dask client if this runner opened it (a client passed in stays open)."""
        if self._own:
            self.client.close()


def _first(result):
    return result[1]
