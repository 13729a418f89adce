"""Command line: ``fmaps match SOURCE TARGET --out OUT.npz``, ``fmaps improve SOURCE TARGET --map IN.txt --out OUT.txt``,
``fmaps collection DIR --out maps/``
(also ``python -m fmaps_core``)."""

from __future__ import annotations

import argparse
import os
import sys
import time


def _parser():
    p = argparse.ArgumentParser(prog="fmaps", description="Functional maps between triangle meshes.")
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("match", help="map SOURCE to TARGET; writes C and the target-to-source point map")
    m.add_argument("source", help="source mesh (OBJ, OFF, PLY)")
    m.add_argument("target", help="target mesh (OBJ, OFF, PLY)")
    m.add_argument("--out", required=True, help="output .npz (C, target_to_source, info)")
    m.add_argument("--point-map", help="also write target_to_source as text, one source index per target vertex")
    m.add_argument("--k", type=int, default=100, help="eigenfunctions per shape (default 100)")
    m.add_argument("--k-init", type=int, default=20, help="size of the initial map (default 20)")
    m.add_argument("--descriptors", choices=["wks", "hks", "both"], default="wks")
    m.add_argument("--refine", choices=["zoomout", "icp", "none"], default="zoomout")
    m.add_argument("--orientation", choices=["preserving", "reversing", "any"], default="preserving")
    m.add_argument("--method", choices=["default", "paper2012"], default="default",
                   help="default pipeline, or the paper's segment-based one (§7.1)")
    m.add_argument("--landmarks", help="text file of landmark pairs, one 'source_index target_index' per line")
    m.add_argument("--cache-dir", help="directory to cache Laplace-Beltrami bases in")
    m.add_argument("--proxy-vertices", type=int, default=None,
                   help="proxy size for meshes above --proxy-above vertices (default 24000): fewer is faster")
    m.add_argument("--proxy-above", type=int, default=50000,
                   help="meshes above this many vertices are matched on a proxy (default 50000; 0: never)")
    m.add_argument("--separate-proxies", action="store_true",
                   help="a proxy of each mesh even when both have the same faces (by default such meshes share one)")
    m.add_argument("--jobs", type=int, default=2, help="processes for the two meshes' bases and descriptors (default 2)")
    m.add_argument("--truth", help="text file of true target_to_source indices: print the geodesic error")
    m.add_argument("--require-good", action="store_true",
                   help="exit with status 3 and write nothing unless the quality verdict is 'good'")
    i = sub.add_parser("improve", help="improve a given target-to-source point map (paper §8.1: map -> C -> ICP -> map)")
    i.add_argument("source", help="source mesh (OBJ, OFF, PLY)")
    i.add_argument("target", help="target mesh (OBJ, OFF, PLY)")
    i.add_argument("--map", required=True, help="input target_to_source, one source index per target vertex")
    i.add_argument("--out", required=True, help="output text file, one source index per target vertex")
    i.add_argument("--k", type=int, default=100, help="eigenfunctions per shape (default 100)")
    i.add_argument("--n-iter", type=int, default=20, help="ICP iterations (default 20)")
    i.add_argument("--orthonormal", action="store_true", help="orthonormal C in every ICP step (the paper's §6.2)")
    i.add_argument("--cache-dir", help="directory to cache Laplace-Beltrami bases in")
    i.add_argument("--jobs", type=int, default=2, help="processes for the two Laplace-Beltrami bases (default 2)")
    i.add_argument("--truth", help="text file of true target_to_source indices: print the error before and after")
    c = sub.add_parser("collection", help="maps between all pairs of a collection, made consistent (ICSM, diffusion)")
    c.add_argument("shapes", nargs="+", help="a folder of meshes, a text file listing mesh paths, or mesh files")
    c.add_argument("--out", required=True, help="output folder: one .npz per ordered pair, summary.json, summary.csv")
    c.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default: local processes")
    c.add_argument("--jobs", type=int, default=None, help="local worker processes (default: all cores)")
    c.add_argument("--k", type=int, default=50, help="eigenfunctions per shape (default 50)")
    c.add_argument("--consistency", choices=["none", "icsm", "diffusion"], default="diffusion")
    c.add_argument("--cache-dir", help="directory to cache Laplace-Beltrami bases in")
    return p


def _load_indices(path, what, columns):
    """Whole-number indices from a text file, ``columns`` per line; one clear error otherwise."""
    import numpy as np

    from .errors import OptionError

    try:
        with open(path) as fh:
            rows = [ln.split("#", 1)[0].split() for ln in fh]
    except OSError as exc:
        raise OptionError(f"{path}: cannot read {what} ({exc.strerror}).") from None
    rows = [r for r in rows if r]
    if columns == 1:  # one index per vertex: layout does not matter, the count is checked by the caller
        rows = [[x] for r in rows for x in r]
    elif not rows:
        raise OptionError(f"{path}: the {what} file is empty.")
    elif any(len(r) != columns for r in rows):
        raise OptionError(f"{path}: cannot read {what}: lines must be pairs of vertex indices 'source target'.")
    try:
        values = [[int(x) for x in r] for r in rows]
    except ValueError:
        raise OptionError(f"{path}: cannot read {what}: indices must be whole numbers.") from None
    out = np.asarray(values, dtype=np.int64).reshape(-1, columns)
    return out[:, 0] if columns == 1 else out


def _stage(path):
    """A fresh temporary file next to ``path`` (renamed onto it only when everything succeeded)."""
    import tempfile

    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise OSError(21, "is a folder", path)
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    os.close(fd)
    return tmp


def run_match(args) -> int:
    import numpy as np

    from .blas import set_blas_threads
    from .matching.api import match
    from .geometry.mesh import Mesh
    from .matching.proxy import DEFAULT_VERTICES

    t0 = time.perf_counter()
    set_blas_threads(1)  # small matrices: threads cost more than they give; bases run in 2 processes
    source = Mesh.load(args.source)
    target = Mesh.load(args.target)
    landmarks = _load_indices(args.landmarks, "landmarks", 2) if args.landmarks else None
    truth = _load_point_map(args.truth, "truth", source, target) if args.truth else None
    print(f"source {source.name}: {source.n_vertices} vertices, {source.n_faces} faces")
    print(f"target {target.name}: {target.n_vertices} vertices, {target.n_faces} faces")
    result = match(
        source, target, k=args.k, k_init=args.k_init, descriptors=args.descriptors, refine=args.refine,
        orientation=args.orientation, landmarks=landmarks, cache_dir=args.cache_dir, n_jobs=args.jobs,
        method=args.method, proxy_above=args.proxy_above or None,
        proxy_vertices=DEFAULT_VERTICES if args.proxy_vertices is None else args.proxy_vertices,
        proxy_shared=not args.separate_proxies,
    )
    stages = ", ".join(f"{k} {v:.2f}s" for k, v in result.timings.items() if k != "total")
    print(f"stages: {stages}")
    print(result.summary())
    if truth is not None:
        from .maps.evaluate import geodesic_errors

        err = geodesic_errors(source, result.target_to_source, truth)
        print(f"geodesic error (x100, normalised by sqrt(area)): mean {100 * err.mean():.2f}, median {100 * np.median(err):.2f}")
    quality = result.info.get("quality") or {"verdict": "not assessed", "reasons": ["method paper2012"]}  # see quality.py
    print(f"quality: {quality['verdict']} ({'; '.join(quality['reasons']) or 'no doubt found'})")
    if args.require_good and quality["verdict"] != "good":
        print("not written: --require-good and the map is not good", file=sys.stderr)
        return 3
    outputs = [(args.out, result.save)]
    if args.point_map:
        outputs.append((args.point_map, lambda fh: np.savetxt(fh, result.target_to_source, fmt="%d")))
    _write_all(outputs)
    print(f"wrote {args.out}" + (f" and {args.point_map}" if args.point_map else ""))
    print(f"total {time.perf_counter() - t0:.2f}s")
    return 0


def _load_point_map(path, what, source, target):
    """A target_to_source map from a text file, checked against both meshes."""
    from .errors import OptionError

    T = _load_indices(path, what, 1)
    if T.shape != (target.n_vertices,):
        raise OptionError(f"{path}: {T.size} indices for {target.n_vertices} target vertices.")
    if T.min() < 0 or T.max() >= source.n_vertices:
        raise OptionError(f"{path}: indices outside 0..{source.n_vertices - 1} (the source vertices).")
    return T


def _write_all(outputs):
    """Write every (path, write(fh)) to a temporary file first; rename them only when all are complete."""
    staged = []
    try:
        for path, write in outputs:
            tmp = _stage(path)
            staged.append((tmp, path))
            with open(tmp, "wb") as fh:
                write(fh)
        for tmp, path in staged:
            os.replace(tmp, path)
    finally:
        for tmp, _ in staged:
            if os.path.exists(tmp):
                os.remove(tmp)


def run_improve(args) -> int:
    import numpy as np

    from .blas import set_blas_threads
    from .spectral.basis import compute_bases
    from .maps.improve import improve_point_map
    from .geometry.mesh import Mesh

    t0 = time.perf_counter()
    set_blas_threads(1)
    source = Mesh.load(args.source)
    target = Mesh.load(args.target)
    given = _load_point_map(args.map, "point map", source, target)
    truth = _load_point_map(args.truth, "truth", source, target) if args.truth else None
    print(f"source {source.name}: {source.n_vertices} vertices; target {target.name}: {target.n_vertices} vertices")
    t = time.perf_counter()
    bs, bt = compute_bases([source, target], args.k, n_jobs=args.jobs, cache_dir=args.cache_dir)
    t_basis = time.perf_counter() - t
    t = time.perf_counter()
    improved = improve_point_map(bs, bt, given, k=args.k, n_iter=args.n_iter, orthonormal=args.orthonormal)
    print(f"stages: basis {t_basis:.2f}s, improve {time.perf_counter() - t:.2f}s")
    print(f"changed {np.mean(improved != given) * 100:.0f}% of the matches")
    if truth is not None:
        from .maps.evaluate import geodesic_errors

        # One call: the heat solves are per distinct true vertex, shared by both maps.
        both = geodesic_errors(source, np.concatenate([given, improved]), np.concatenate([truth, truth]))
        for label, err in (("input", both[: len(truth)]), ("improved", both[len(truth) :])):
            print(f"geodesic error of the {label} map (x100, normalised by sqrt(area)): mean {100 * err.mean():.2f}, "
                  f"median {100 * np.median(err):.2f}")
    _write_all([(args.out, lambda fh: np.savetxt(fh, improved, fmt="%d"))])
    print(f"wrote {args.out}")
    print(f"total {time.perf_counter() - t0:.2f}s")
    return 0


def run_collection(args) -> int:
    from .blas import set_blas_threads
    from .collection.collection import collection_paths, map_collection
    from .errors import FmapsError, OptionError
    from .geometry.mesh import Mesh

    t0 = time.perf_counter()
    if args.jobs is not None and args.jobs < 1:
        raise OptionError(f"--jobs must be at least 1, got {args.jobs}.")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise OptionError(f"{args.out}: exists and is not a folder; --out takes a folder.")
    set_blas_threads(1)  # this process composes small matrices; workers set their own
    meshes = [Mesh.load(p) for p in collection_paths(args.shapes)]
    print(f"{len(meshes)} shapes, {len(meshes) * (len(meshes) - 1)} ordered pairs")

    def progress(stage, done, total, key, error):
        if error or done == total or stage == "match":
            what = "" if key is None else (f" {meshes[key[0]].name} -> {meshes[key[1]].name}" if isinstance(key, tuple)
                                            else f" {meshes[key].name}")
            print(f"{stage} {done}/{total}{what}" + (f": failed ({error})" if error else ""), flush=True)

    result = map_collection(meshes, k=args.k, consistency=args.consistency, n_jobs=args.jobs,
                            scheduler=args.scheduler, cache_dir=args.cache_dir, progress=progress)
    if not result.final:
        raise FmapsError("every pair failed; see the errors above (nothing written).")
    result.save(args.out)
    failed = sum(result.status(p) == "failed" for p in result.failures)
    print(f"wrote {len(result.final)} maps and summary.json, summary.csv to {args.out}"
          + (f"; {failed} pairs failed" if failed else ""))
    print(f"total {time.perf_counter() - t0:.2f}s")
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from .errors import FmapsError

    try:
        if args.command == "match":
            return run_match(args)
        if args.command == "improve":
            return run_improve(args)
        if args.command == "collection":
            return run_collection(args)
    except FmapsError as exc:
        print(f"fmaps: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"fmaps: error: {exc.filename or ''}: {exc.strerror or exc}; nothing written", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fmaps: interrupted; nothing written", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
