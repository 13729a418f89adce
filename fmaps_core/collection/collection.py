"""Maps between all pairs of a shape collection (§8.2), locally in processes or on a Dask cluster.

Every shape's basis is computed once and shipped once to each worker (inherited by forked local
workers; scattered on Dask), never per pair. The maps are then made consistent (``consistency``):
ICSM replaces inconsistent maps by compositions along shortest paths of the shape graph, map
diffusion reads all maps from the SuperMap block matrix, and spectral ICP refines the result
(see :mod:`fmaps_core.collection.consistency`). A pair that fails records its error; the rest carry on, and
ICSM fills the failed pair in by composition when it can.
"""

from __future__ import annotations

import csv
import json
import os
import time

import numpy as np

from ..spectral.basis import compute_basis
from .consistency import confidences, cycle_scores, diffuse_maps, icsm
from .dask_connect import connect_client
from .files import pair_file_names
from ..errors import FmapsError, MeshError, OptionError
from ..matching.result import Match
from ..geometry.mesh import as_mesh
from ..matching.api import match
from ..maps.pointwise import fmap_from_pointwise, pointwise_from_fmap
from ..maps.refine import icp

__all__ = ["CollectionResult", "map_collection", "collection_paths"]

MESH_EXTENSIONS = (".off", ".obj", ".ply", ".stl")
STAGES = ("initial", "icsm", "diffusion")


def collection_paths(items) -> list:
    """Mesh files of a collection: a folder (its meshes, sorted), a text file listing paths, or paths."""
    items = [os.fspath(x) for x in ([items] if isinstance(items, (str, os.PathLike)) else items)]
    out = []
    for item in items:
        if os.path.isdir(item):
            out += sorted(os.path.join(item, f) for f in os.listdir(item) if f.lower().endswith(MESH_EXTENSIONS))
        elif item.lower().endswith(MESH_EXTENSIONS):
            out.append(item)
        elif os.path.isfile(item):
            base = os.path.dirname(os.path.abspath(item))
            with open(item) as fh:
                rows = [ln.split("#", 1)[0].strip() for ln in fh]
            out += [r if os.path.isabs(r) else os.path.join(base, r) for r in rows if r]
        else:
            raise MeshError(f"{item}: no such folder or file; give a folder of meshes, a list file or mesh files.")
    if len(out) < 2:
        raise MeshError(f"{', '.join(items)}: a collection needs at least 2 meshes, found {len(out)}.")
    return out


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
    _WORKER["meshes"], _WORKER["bases"] = meshes, bases


def _local_task(task):
    return _run_with(task, _WORKER["meshes"], _WORKER["bases"])


# ------------------------------------------------------------------------------------- runners
class _LocalRunner:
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
        if self.n_jobs <= 1:
            for t in tasks:
                yield _run_with(t, self.meshes, self.bases)
            return
        from concurrent.futures import as_completed

        if self._pool is None:
            self._start(self.bases)
        for f in as_completed([self._pool.submit(_local_task, t) for t in tasks]):
            yield f.result()

    def set_bases(self, bases):
        self.bases = bases
        if self.n_jobs > 1:
            self._start(bases)  # the next jobs need the bases: new workers receive them once

    def close(self, abort=False):
        """Shut the pool down; with ``abort`` (a signal, an error) stop the workers now, jobs left or not."""
        if self._pool is not None:
            if abort:
                workers = list(getattr(self._pool, "_processes", {}).values())  # (no public way before 3.14)
                self._pool.shutdown(wait=False, cancel_futures=True)
                for w in workers:
                    w.kill()
                    w.join()
            self._pool.shutdown()
            self._pool = None


class _DaskRunner:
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
        if self._own:
            self.client.close()


def _first(result):
    return result[1]


# ------------------------------------------------------------------------------------- result
def _number(x):
    """A finite float, or None (empty in CSV, null in JSON) for what is missing."""
    return float(x) if x is not None and np.isfinite(x) else None

class CollectionResult:
    """Maps of a collection, by stage: ``maps[stage][(i, j)]`` is a :class:`Match` from shape i to j.

    Stages: "initial" (pairwise :func:`match`), "icsm" (after ICSM) and "diffusion" (after map diffusion
    and ICP); ``final`` is the last stage computed. ``failures[(i, j)]`` holds the error of a pair whose
    matching failed (ICSM may still fill it in: status "composed"), ``stage_errors`` errors of later
    stages (the pair keeps its previous map), ``basis_failures[i]`` those of shapes without a basis,
    ``scores`` the 3-cycle score of each initial map, ``paths`` and ``confidences`` the ICSM shortest
    path and confidence of each pair, ``seconds`` the time of each pair's match.
    """

    def __init__(self, names, bases):
        self.names = list(names)
        self.bases = bases
        self.maps = {}
        self.failures = {}
        self.stage_errors = {}
        self.basis_failures = {}
        self.scores = {}
        self.paths = {}
        self.confidences = {}
        self.seconds = {}
        self.timings = {}

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def final(self) -> dict:
        return self.maps[[s for s in STAGES if s in self.maps][-1]]

    def functional_maps(self, stage: str = "initial") -> dict:
        return {p: m.C for p, m in self.maps[stage].items()}

    def status(self, pair) -> str:
        if pair in self.failures:
            return "composed" if pair in self.final else "failed"
        return "ok"

    def rows(self) -> list:
        """One summary row per ordered pair."""
        files = self._file_names()
        rows = []
        for i in range(self.n):
            for j in range(self.n):
                if i == j:
                    continue
                p = (i, j)
                path = self.paths.get(p)
                rows.append({
                    "source": self.names[i], "target": self.names[j], "status": self.status(p),
                    "error": self.failures.get(p, self.stage_errors.get(p, "")),
                    "seconds": _number(self.seconds.get(p)),
                    "icsm_score": _number(self.scores.get(p)),
                    "icsm_path": ">".join(self.names[x] for x in path) if path else "",
                    "confidence": _number(self.confidences.get(p)),
                    "file": files[p] if p in self.final else "",
                })
        return rows

    def _file_names(self):
        return pair_file_names(self.names)

    def save(self, folder) -> None:
        """One npz per pair (:meth:`Match.save`, final stage) plus summary.json and summary.csv."""
        os.makedirs(folder, exist_ok=True)
        files = self._file_names()
        for p, m in self.final.items():
            m.save(os.path.join(folder, files[p]))
        rows = self.rows()
        summary = {"shapes": self.names, "stages": [s for s in STAGES if s in self.maps],
                   "timings": self.timings,
                   "basis_failures": {self.names[i]: e for i, e in self.basis_failures.items()},
                   "pairs": rows}
        with open(os.path.join(folder, "summary.json"), "w") as fh:
            json.dump(summary, fh, indent=1, default=float)
        with open(os.path.join(folder, "summary.csv"), "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)

    def __repr__(self) -> str:
        return f"CollectionResult(shapes={self.n}, stages={list(self.maps)}, failures={len(self.failures)})"


# ------------------------------------------------------------------------------------- driver
def map_collection(
    shapes,
    *,
    k: int = 50,
    consistency: str = "diffusion",
    k_cycle: int | None = 30,
    diffusion_steps: int | None = None,
    icp_iterations: int = 5,
    pairs=None,
    initial_maps=None,
    pair_options=None,
    n_jobs: int | None = None,
    scheduler=None,
    progress=None,
    cache_dir=None,
    laplacian_weights: str = "cotangent",
    **match_options,
) -> CollectionResult:
    """Functional maps between all ordered pairs of ``shapes`` (Meshes, paths, or (vertices, faces)).

    Options (defaults in brackets): k [50] eigenfunctions per shape; consistency ["diffusion"]: "none"
    (pairwise maps only), "icsm" or "diffusion" (ICSM, then map diffusion and ICP); k_cycle [30] leading
    functions compared in 3-cycle scores; diffusion_steps [None: top eigenvectors of the SuperMap] or a
    power; icp_iterations [5] after diffusion; pairs [None: all] ordered (i, j) pairs to match;
    initial_maps [None] {(i, j): C} used instead of matching those pairs; pair_options [None] {(i, j):
    dict} extra :func:`match` options per pair (e.g. landmarks); n_jobs [None: all cores] local worker
    processes, 1 runs here; scheduler [None] a Dask scheduler address or ``dask.distributed.Client``
    (then n_jobs is ignored); progress [None] called as progress(stage, done, total, pair, error) after
    every job; cache_dir [None] for bases on disk; other keywords go to :func:`match`.
    """
    t_start = time.perf_counter()
    if consistency not in ("none", "icsm", "diffusion"):
        raise OptionError(f"consistency must be 'none', 'icsm' or 'diffusion', got {consistency!r}.")
    if int(icp_iterations) != icp_iterations or icp_iterations < 0:
        raise OptionError(f"icp_iterations must be a whole number >= 0, got {icp_iterations!r}.")
    meshes = [as_mesh(s, f"shape {i}") for i, s in enumerate(shapes)]
    n = len(meshes)
    if n < 2:
        raise OptionError(f"a collection needs at least 2 shapes, got {n}.")
    all_pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
    pairs = all_pairs if pairs is None else [tuple(int(x) for x in p) for p in pairs]
    valid = set(all_pairs)
    bad = [p for p in pairs if p not in valid]
    if bad:
        raise OptionError(f"pair {bad[0]} is not two different shapes among 0..{n - 1}.")
    initial_maps = {tuple(p): np.asarray(C, float) for p, C in (initial_maps or {}).items()}
    pair_options = {tuple(p): dict(o) for p, o in (pair_options or {}).items()}
    match_options = {"k": k, "laplacian_weights": laplacian_weights, **match_options}
    pid = os.getpid()

    def report(stage, done, total, key, err):
        if progress is not None:
            progress(stage, done, total, key, err)

    def collect(stage, tasks, keep, info):
        """Run pair jobs into Matches; a failed pair keeps its map from ``keep`` and records the error."""
        maps = {}
        for done, (p, out, err, sec) in enumerate(runner.run(tasks), 1):
            if err and stage == "match":
                result.failures[p] = err
            elif err:
                result.stage_errors[p] = f"{stage}: {err}"
            if stage == "match":
                result.seconds[p] = sec
            if not err:
                C, T, inf, timings = out
                maps[p] = Match(C, T, bases[p[0]], bases[p[1]], timings=timings, info={**inf, **info(p)})
            elif p in keep:
                maps[p] = keep[p]
            report(stage, done, len(tasks), p, err)
        return dict(sorted(maps.items()))

    if scheduler is not None:
        runner = _DaskRunner(meshes, scheduler)
    else:
        jobs = (os.cpu_count() or 1) if n_jobs is None else int(n_jobs)
        runner = _LocalRunner(meshes, max(1, min(jobs, len(pairs))))
    try:
        # 1. one basis per shape
        t = time.perf_counter()
        opts = {"k": k, "weights": laplacian_weights, "cache_dir": cache_dir}
        tasks = [("basis", i, None, opts, pid) for i in range(n)]
        results = runner.submit_bases(tasks) if isinstance(runner, _DaskRunner) else list(runner.run(tasks))
        bases = [None] * n
        result = CollectionResult([m.name for m in meshes], bases)
        for done, (i, basis, err, _) in enumerate(sorted(results, key=lambda r: r[0]), 1):
            bases[i] = basis
            if err:
                result.basis_failures[i] = err
            report("basis", done, n, i, err)
        if isinstance(runner, _LocalRunner):
            runner.set_bases(bases)
        result.timings["bases"] = time.perf_counter() - t

        # 2. pairwise maps
        t = time.perf_counter()
        tasks = [("pointwise", p, initial_maps[p], None, pid) if p in initial_maps else
                 ("match", p, None, {**match_options, **pair_options.get(p, {})}, pid) for p in pairs]
        initial = result.maps["initial"] = collect("match", tasks, {}, lambda p: {"given": p in initial_maps})
        result.timings["match"] = time.perf_counter() - t
        if consistency == "none":
            return result

        # 3. ICSM: 3-cycle scores, shortest paths, compositions (matrix products only)
        t = time.perf_counter()
        C0 = result.functional_maps("initial")
        result.scores = cycle_scores(C0, n, k_cycle=k_cycle)
        C1, result.paths, costs = icsm(C0, result.scores, n)
        result.confidences = confidences(costs)
        changed = [("pointwise", p, C, None, pid) for p, C in C1.items() if len(result.paths[p]) > 2]
        kept = {p: initial[p] for p in C1 if len(result.paths[p]) == 2}  # maps that are their own shortest path
        composed = collect("icsm", changed, initial, lambda p: {"icsm_path": result.paths[p]})
        icsm_maps = result.maps["icsm"] = dict(sorted({**kept, **composed}.items()))
        result.timings["icsm"] = time.perf_counter() - t
        if consistency == "icsm":
            return result

        # 4. map diffusion on the SuperMap, then spectral ICP on every map
        t = time.perf_counter()
        C2 = diffuse_maps(C1, result.confidences, n, steps=diffusion_steps)
        if icp_iterations == 0:
            tasks = [("pointwise", p, C, None, pid) for p, C in C2.items()]
        else:
            tasks = [("icp", p, C, {"icp_iterations": int(icp_iterations)}, pid) for p, C in C2.items()]
        result.maps["diffusion"] = collect("diffusion", tasks, icsm_maps, lambda p: {"icsm_path": result.paths[p]})
        result.timings["diffusion"] = time.perf_counter() - t
        return result
    except BaseException:
        runner.close(abort=True)  # a signal or an error: no worker runs on
        raise
    finally:
        runner.close()
        if "result" in locals():
            result.timings["total"] = time.perf_counter() - t_start
