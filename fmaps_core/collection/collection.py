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

from ..errors import MeshError, OptionError
from ..geometry.mesh import as_mesh
from ..matching.result import Match
from .consistency import confidences, cycle_scores, diffuse_maps, icsm
from .files import pair_file_names
from .runners import DaskRunner, LocalRunner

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
        """Number of shapes in the collection."""
        return len(self.names)

    @property
    def final(self) -> dict:
        """The maps of the last stage computed: {(i, j): Match}."""
        return self.maps[[s for s in STAGES if s in self.maps][-1]]

    def functional_maps(self, stage: str = "initial") -> dict:
        """The functional maps of ``stage``: {(i, j): C}, C of shape (k_j, k_i) (target x source)."""
        return {p: m.C for p, m in self.maps[stage].items()}

    def status(self, pair) -> str:
        """Status of a pair (i, j): "ok", "failed", or "composed" (failed but filled in by ICSM)."""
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
        runner = DaskRunner(meshes, scheduler)
    else:
        jobs = (os.cpu_count() or 1) if n_jobs is None else int(n_jobs)
        runner = LocalRunner(meshes, max(1, min(jobs, len(pairs))))
    try:
        # 1. one basis per shape
        t = time.perf_counter()
        opts = {"k": k, "weights": laplacian_weights, "cache_dir": cache_dir}
        tasks = [("basis", i, None, opts, pid) for i in range(n)]
        results = runner.submit_bases(tasks) if isinstance(runner, DaskRunner) else list(runner.run(tasks))
        bases = [None] * n
        result = CollectionResult([m.name for m in meshes], bases)
        for done, (i, basis, err, _) in enumerate(sorted(results, key=lambda r: r[0]), 1):
            bases[i] = basis
            if err:
                result.basis_failures[i] = err
            report("basis", done, n, i, err)
        if isinstance(runner, LocalRunner):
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
