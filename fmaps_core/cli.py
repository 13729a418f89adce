"""The ``fmaps`` command line (also ``python -m fmaps_core``).

``fmaps match SOURCE TARGET --out OUT.npz``, ``fmaps improve SOURCE TARGET --map IN.txt --out OUT.txt``,
``fmaps collection DIR --out maps/``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def _default(option):
    """The default of one of match()'s options, as declared in matching/options.py."""
    from .matching.options import declared

    return declared(option).default


def _choices(option):
    """The allowed values of one of match()'s options, as declared in matching/options.py."""
    from .matching.options import declared

    return list(declared(option).choices)


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (what is wrong, and where the options are listed), exit status 2."""

    def error(self, message):
        self.exit(2, f"fmaps: error: {message} (see '{self.prog} --help').\n")


def _at_least_1(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread like KeyboardInterrupt: temp files go, workers are stopped."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def _parser():
    p = _Parser(prog="fmaps", description="Functional maps between triangle meshes.")
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("match", help="map SOURCE to TARGET; writes C and the target-to-source point map")
    m.add_argument("source", help="source mesh (OBJ, OFF, PLY)")
    m.add_argument("target", help="target mesh (OBJ, OFF, PLY)")
    m.add_argument("--out", required=True, help="output .npz (C, target_to_source, info)")
    m.add_argument("--point-map", help="also write target_to_source as text, one source index per target vertex")
    m.add_argument("--k", type=int, default=_default("k"), help=f"eigenfunctions per shape (default {_default('k')})")
    m.add_argument("--k-init", type=int, default=_default("k_init"),
                   help=f"size of the initial map (default {_default('k_init')})")
    m.add_argument("--k-precise", type=int, default=_default("k_precise"),
                   help="precision stage: ZoomOut on every vertex in bases of this size, above --k, then a "
                        "deformation of the source onto the target, for shapes of one kind (default: off; 150: about "
                        "2.3-3x the time)")
    m.add_argument("--descriptors", choices=_choices("descriptors"), default=_default("descriptors"))
    m.add_argument("--refine", choices=_choices("refine"), default=_default("refine"))
    m.add_argument("--orientation", choices=_choices("orientation"), default=_default("orientation"))
    m.add_argument("--method", choices=_choices("method"), default=_default("method"),
                   help="default pipeline, or the paper's segment-based one (§7.1)")
    m.add_argument("--landmarks", help="text file of landmark pairs, one 'source_index target_index' per line")
    m.add_argument("--cache-dir", help="directory to cache Laplace-Beltrami bases in")
    m.add_argument("--proxy-vertices", type=int, default=_default("proxy_vertices"),
                   help=f"proxy size for meshes above --proxy-above vertices (default {_default('proxy_vertices')}): "
                        "fewer is faster")
    m.add_argument("--proxy-above", type=int, default=_default("proxy_above"),
                   help=f"meshes above this many vertices are matched on a proxy (default {_default('proxy_above')}; 0: never)")
    m.add_argument("--separate-proxies", action="store_true",
                   help="a proxy of each mesh even when both have the same faces (by default such meshes share one)")
    m.add_argument("--jobs", type=_at_least_1, default=2, help="processes for the two meshes' bases and descriptors (default 2)")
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
    i.add_argument("--jobs", type=_at_least_1, default=2, help="processes for the two Laplace-Beltrami bases (default 2)")
    i.add_argument("--truth", help="text file of true target_to_source indices: print the error before and after")
    c = sub.add_parser("collection", help="maps between all pairs of a collection, made consistent (ICSM, diffusion)")
    c.add_argument("shapes", nargs="+", help="a folder of meshes, a text file listing mesh paths, or mesh files")
    c.add_argument("--out", required=True, help="output folder: one .npz per ordered pair, summary.json, summary.csv")
    c.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786); default: local processes")
    c.add_argument("--jobs", type=_at_least_1, default=None, help="local worker processes (default: all cores)")
    c.add_argument("--k", type=int, default=50, help="eigenfunctions per shape (default 50)")
    c.add_argument("--consistency", choices=["none", "icsm", "diffusion"], default="diffusion")
    c.add_argument("--cache-dir", help="directory to cache Laplace-Beltrami bases in")
    return p


def _check_k(k, meshes):
    """--k at most the vertex count of every mesh (checked once the meshes are loaded, before any work)."""
    from .errors import OptionError

    small = min(meshes, key=lambda m: m.n_vertices)
    if k > small.n_vertices:
        raise OptionError(f"--k {k}: {small.name} has only {small.n_vertices} vertices, and a mesh has at most "
                          f"as many eigenfunctions; give --k {small.n_vertices} or less.")


def run_match(args) -> int:
    """``fmaps match``: match two meshes and write the match (and point map); exit status 0, or 3 for ``--require-good``."""
    import numpy as np

    from .blas import set_blas_threads
    from .geometry.mesh import Mesh
    from .indexfiles import load_indices
    from .matching.api import match
    from .outputs import check_outputs, write_outputs

    t0 = time.perf_counter()
    check_outputs([(args.out, "--out"), (args.point_map, "--point-map")],
                  inputs=[args.source, args.target, args.landmarks, args.truth])
    set_blas_threads(1)  # small matrices: threads cost more than they give; bases run in 2 processes
    source = Mesh.load(args.source)
    target = Mesh.load(args.target)
    _check_k(args.k, [source, target])
    landmarks = load_indices(args.landmarks, "landmarks", 2) if args.landmarks else None
    truth = _load_point_map(args.truth, "truth", source, target) if args.truth else None
    print(f"source {source.name}: {source.n_vertices} vertices, {source.n_faces} faces")
    print(f"target {target.name}: {target.n_vertices} vertices, {target.n_faces} faces")
    result = match(
        source, target, k=args.k, k_init=args.k_init, k_precise=args.k_precise, descriptors=args.descriptors,
        refine=args.refine, orientation=args.orientation, landmarks=landmarks, cache_dir=args.cache_dir, n_jobs=args.jobs,
        method=args.method, proxy_above=args.proxy_above or None,
        proxy_vertices=args.proxy_vertices,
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
    write_outputs(outputs)
    args.wrote = True
    print(f"wrote {args.out}" + (f" and {args.point_map}" if args.point_map else ""))
    print(f"total {time.perf_counter() - t0:.2f}s")
    return 0


def _load_point_map(path, what, source, target):
    """A target_to_source map from a text file, checked against both meshes."""
    from .errors import OptionError
    from .indexfiles import load_indices

    T = load_indices(path, what, 1)
    if T.shape != (target.n_vertices,):
        raise OptionError(f"{path}: {T.size} indices for {target.n_vertices} target vertices.")
    if T.min() < 0 or T.max() >= source.n_vertices:
        raise OptionError(f"{path}: indices outside 0..{source.n_vertices - 1} (the source vertices).")
    return T


def run_improve(args) -> int:
    """``fmaps improve``: refine a given point map between two meshes and write it; exit status 0."""
    import numpy as np

    from .blas import set_blas_threads
    from .geometry.mesh import Mesh
    from .maps.improve import improve_point_map
    from .outputs import check_outputs, write_outputs
    from .spectral.basis import compute_bases

    t0 = time.perf_counter()
    check_outputs([(args.out, "--out")], inputs=[args.source, args.target, args.map, args.truth])
    set_blas_threads(1)
    source = Mesh.load(args.source)
    target = Mesh.load(args.target)
    _check_k(args.k, [source, target])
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
    write_outputs([(args.out, lambda fh: np.savetxt(fh, improved, fmt="%d"))])
    args.wrote = True
    print(f"wrote {args.out}")
    print(f"total {time.perf_counter() - t0:.2f}s")
    return 0


def run_collection(args) -> int:
    """``fmaps collection``: map every pair of a collection of meshes and write the maps to a folder; exit status 0."""
    from .blas import set_blas_threads
    from .collection.collection import MESH_EXTENSIONS, collection_paths, map_collection
    from .collection.files import SUMMARY_FILES, pair_file_names
    from .errors import FmapsError
    from .geometry.mesh import Mesh
    from .indexfiles import read_text
    from .outputs import check_folder_output, write_folder

    t0 = time.perf_counter()
    for item in args.shapes:  # a list file: binary or undecodable content is one clear error
        if os.path.isfile(item) and not item.lower().endswith(MESH_EXTENSIONS):
            read_text(item, "collection list")
    paths = collection_paths(args.shapes)
    names = [os.path.basename(p) for p in paths]
    check_folder_output(args.out, list(pair_file_names(names).values()) + list(SUMMARY_FILES),
                        inputs=paths + [x for x in args.shapes if os.path.isfile(x)])
    set_blas_threads(1)  # this process composes small matrices; workers set their own
    meshes = [Mesh.load(p) for p in paths]
    _check_k(args.k, meshes)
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
    written = write_folder(args.out, result.save)
    args.wrote = True
    failed = sum(result.status(p) == "failed" for p in result.failures)
    n_maps = sum(n.endswith(".npz") for n in written)
    others = ", ".join(n for n in written if not n.endswith(".npz"))
    print(f"wrote {n_maps} maps and {others} to {args.out}" + (f"; {failed} pairs failed" if failed else ""))
    print(f"total {time.perf_counter() - t0:.2f}s")
    return 0


def main(argv=None) -> int:
    """Run the ``fmaps`` command line on ``argv`` (default ``sys.argv[1:]``).

    Returns the exit status: 0, 2 for an error, 3 for a map that is not good with ``--require-good``,
    130 or 143 if interrupted or terminated.
    """
    import signal
    import warnings

    args = _parser().parse_args(argv)
    from .errors import FmapsError

    formatwarning = warnings.formatwarning
    warnings.formatwarning = lambda message, *_, **__: f"fmaps: warning: {message}\n"  # one line, no source
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (an embedding host): SIGTERM keeps its handler
        previous = None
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
        print("fmaps: interrupted" + ("" if getattr(args, "wrote", False) else "; nothing written"), file=sys.stderr)
        return 130
    except _Terminated:
        print("fmaps: terminated (SIGTERM)" + ("" if getattr(args, "wrote", False) else "; nothing written"),
              file=sys.stderr)
        return 143
    finally:
        warnings.formatwarning = formatwarning
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 1


if __name__ == "__main__":
    sys.exit(main())
