"""Improving a given point map (paper §8.1, fmaps_core.improve_point_map): accuracy on perturbed FAUST maps, speed at 50k.

Reads the research meshes from --data (default ../shared/data); writes nothing derived from them into the
repository (a JSON summary goes to --out, default bench_out/, which git ignores).

Accuracy: for FAUST pairs (ground truth: identity), the true target_to_source map is perturbed in two ways,
(a) noise: every target vertex's match is replaced by a random source vertex within a Euclidean radius
(--radius, a fraction of sqrt(source area)) of the true one; (b) a flipped region: the 10% of target
vertices farthest to one side along the left/right axis (an arm, mostly) take the mirrored truth (FAUST's
template symmetry, as in benchmarks/faust_accuracy.py). Error: geodesic distance on the source between
matched and true vertex / sqrt(area) x 100, mean over a fixed sample of target vertices (fmaps_core.evaluate).

Speed: a FAUST pair subdivided once (trimesh) and refined by splitting the largest faces at their centroid
to --speed-vertices vertices (the same faces on both shapes, so the truth stays the identity), computed
here, never stored; basis time reported separately from the improvement time; medians of --repeats.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import trimesh
from scipy.spatial import cKDTree

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)
from faust_accuracy import FAUST_PAIRS, faust, template_symmetry  # noqa: E402

import fmaps_core as fc  # noqa: E402


def noisy_map(source, truth, radius, rng):
    """Each match replaced by a random source vertex within ``radius`` (Euclidean) of the true one."""
    balls = cKDTree(source.vertices).query_ball_point(source.vertices[truth], radius)
    return np.array([b[rng.integers(len(b))] for b in balls], dtype=np.int64)


def flipped_region_map(source, target, truth, sym, share=0.1):
    """The truth, except that the ``share`` of target vertices farthest to one side take their mirror."""
    axis = int(np.argmax(np.abs(source.vertices - source.vertices[sym]).mean(axis=0)))  # left/right axis
    side = target.vertices[:, axis] - target.vertices[:, axis].mean()
    region = side > np.quantile(side, 1.0 - share)
    T = truth.copy()
    T[region] = sym[truth[region]]
    return T


def refined_pair(path_a, path_b, n_vertices):
    """Two FAUST meshes subdivided once and then split at the centroids of the same largest faces."""
    meshes = [trimesh.load(p, process=False).subdivide() for p in (path_a, path_b)]
    f = meshes[0].faces
    n_split = max(0, n_vertices - len(meshes[0].vertices))
    pick = np.sort(np.argsort(-meshes[0].area_faces, kind="stable")[:n_split])
    keep = np.setdiff1d(np.arange(len(f)), pick)
    n0 = len(meshes[0].vertices)
    p = n0 + np.arange(n_split)
    a, b, c = f[pick].T
    faces = np.vstack([f[keep], np.column_stack([a, b, p]), np.column_stack([b, c, p]), np.column_stack([c, a, p])])
    out = []
    for m, name in zip(meshes, ("a", "b"), strict=True):
        v = np.vstack([m.vertices, m.vertices[f[pick]].mean(axis=1)])
        out.append(fc.Mesh(v, faces, name=f"{os.path.basename(path_a if name == 'a' else path_b)}-refined"))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out"))
    ap.add_argument("--pairs", type=int, default=8, help="number of FAUST pairs (from faust_accuracy's list)")
    ap.add_argument("--samples", type=int, default=1000, help="target vertices the error is averaged over")
    ap.add_argument("--radius", type=float, default=0.05, help="noise radius, fraction of sqrt(source area)")
    ap.add_argument("--k", type=int, default=100)
    ap.add_argument("--n-iter", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--speed-vertices", type=int, default=50000)
    ap.add_argument("--only", choices=["accuracy", "speed"], default=None)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    summary = {}
    rng = np.random.default_rng(0)

    if args.only != "speed":
        sym = template_symmetry(args.data)
        sample = np.sort(rng.choice(6890, size=min(args.samples, 6890), replace=False))
        cols = np.arange(len(sample))
        methods = {"input": None, "projection only (n_iter=0)": dict(n_iter=0),
                   "improved (default)": {}, "improved, orthonormal C (paper §6.2 step)": dict(orthonormal=True)}
        rows = []
        for a, b in FAUST_PAIRS[: args.pairs]:
            src, tgt = fc.Mesh.load(faust(args.data, a)), fc.Mesh.load(faust(args.data, b))
            bs, bt = fc.compute_basis(src, args.k), fc.compute_basis(tgt, args.k)
            d_true = fc.HeatGeodesics(src).distances(sample)  # one solve per sampled vertex; errors are lookups
            scale = np.sqrt(src.area)
            truth = np.arange(tgt.n_vertices)
            inputs = {"noise": noisy_map(src, truth, args.radius * scale, rng),
                      "flipped region": flipped_region_map(src, tgt, truth, sym)}
            for kind, T_in in inputs.items():
                row = {"pair": f"{a:03d} -> {b:03d}", "perturbation": kind}
                for label, kw in methods.items():
                    T = T_in if kw is None else fc.improve_point_map(bs, bt, T_in, **{"k": args.k, "n_iter": args.n_iter, **kw})
                    row[label] = 100 * float(d_true[T[sample], cols].mean() / scale)
                rows.append(row)
                print(f"{row['pair']} {kind:15s} " + ", ".join(f"{m} {row[m]:.2f}" for m in methods), flush=True)
        print(f"\nmedian over {args.pairs} FAUST pairs (error x100 / sqrt(area)):")
        print("| perturbation | " + " | ".join(methods) + " |")
        print("|---|" + "---|" * len(methods))
        for kind in ("noise", "flipped region"):
            sel = [r for r in rows if r["perturbation"] == kind]
            med = {m: float(np.median([r[m] for r in sel])) for m in methods}
            worse = sum(r["improved (default)"] > r["input"] for r in sel)
            print(f"| {kind} | " + " | ".join(f"{med[m]:.2f}" for m in methods)
                  + f" |  (default worse than input on {worse} of {len(sel)})")
            summary[kind] = med
        summary["rows"] = rows

    if args.only != "accuracy":
        src, tgt = refined_pair(faust(args.data, 3), faust(args.data, 17), args.speed_vertices)
        t = time.perf_counter()
        bs = fc.compute_basis(src, args.k)
        bt = fc.compute_basis(tgt, args.k)
        t_basis = time.perf_counter() - t
        truth = np.arange(tgt.n_vertices)
        T_in = noisy_map(src, truth, args.radius * np.sqrt(src.area), rng)
        times, cpu = [], []
        for _ in range(args.repeats):
            t, c = time.perf_counter(), time.process_time()
            T = fc.improve_point_map(bs, bt, T_in, k=args.k, n_iter=args.n_iter)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)  # CPU time of this process: wall minus waiting for a core
        pick = np.sort(rng.choice(tgt.n_vertices, size=min(args.samples, tgt.n_vertices), replace=False))
        geo = fc.HeatGeodesics(src)
        e_in = 100 * fc.geodesic_errors(src, T_in[pick], truth[pick], geodesics=geo).mean()
        e_out = 100 * fc.geodesic_errors(src, T[pick], truth[pick], geodesics=geo).mean()
        print(f"\nspeed: {src.n_vertices} / {tgt.n_vertices} vertices, k={args.k}, n_iter={args.n_iter}: "
              f"improve_point_map median {np.median(times):.2f}s wall ({', '.join(f'{x:.2f}' for x in times)}), "
              f"{np.median(cpu):.2f}s CPU, of {args.repeats}; load average {os.getloadavg()[0]:.1f}; "
              f"bases {t_basis:.1f}s (both, separately); noisy input error {e_in:.2f} -> {e_out:.2f}")
        summary["speed"] = {"vertices": [src.n_vertices, tgt.n_vertices], "improve_seconds": times, "improve_cpu_seconds": cpu,
                            "basis_seconds": t_basis, "error_in": e_in, "error_out": e_out}
    with open(os.path.join(args.out, "improve_map.json"), "w") as fh:
        json.dump(summary, fh, indent=1)


if __name__ == "__main__":
    main()
