"""Messy meshes: `fmaps_core.match` between all ordered pairs of the ten camel-gallop poses (pyFM data).

The camels are remeshed independently; several have non-manifold edges and duplicate faces. There is no
ground truth, so the script reports what each mesh has, that every pair maps without error, and the round
trip a -> b -> a (geodesic distance on a between each vertex and its image through both maps, / sqrt(area),
x100), which is small only when both maps are consistent.

    python benchmarks/camels.py --data ../shared/data
"""

import argparse
import glob
import json
import os
import time

import numpy as np

import fmaps_core as fc
from fmaps_core.geometry.clean import choose_weights

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out"))
    ap.add_argument("--k", type=int, default=100)
    args = ap.parse_args()
    paths = sorted(glob.glob(os.path.join(args.data, "pyfm", "camel_gallop", "*.off")))
    if not paths:
        raise SystemExit(f"no camels under {args.data}/pyfm/camel_gallop")
    meshes = [fc.Mesh.load(p) for p in paths]
    print("| mesh | vertices | non-manifold edges | duplicate faces | Laplacian (auto) |")
    print("|---|---|---|---|---|")
    for m in meshes:
        r = m.report()
        dup = len(m.faces) - len(np.unique(np.sort(m.faces, axis=1), axis=0))
        print(f"| {m.name} | {m.n_vertices} | {r['non_manifold_edges']} | {dup} | {choose_weights(m, 'auto')} |")
    t = time.perf_counter()
    bases = [fc.compute_basis(m, args.k) for m in meshes]
    t_bases = time.perf_counter() - t
    maps, failures, times = {}, [], []
    for i, a in enumerate(meshes):
        for j, b in enumerate(meshes):
            if i == j:
                continue
            t = time.perf_counter()
            try:
                r = fc.match(a, b, k=args.k, source_basis=bases[i], target_basis=bases[j])
            except fc.FmapsError as exc:
                failures.append((a.name, b.name, str(exc)))
                continue
            times.append(time.perf_counter() - t)
            assert r.target_to_source.shape == (b.n_vertices,)
            maps[i, j] = r.target_to_source  # vertices of b -> vertices of a
    round_trip = []
    for i, a in enumerate(meshes):
        geo = fc.HeatGeodesics(a)
        for j in range(len(meshes)):
            if (i, j) in maps and (j, i) in maps:
                # a -> b -> a: vertex x of a goes to maps[j, i][x] on b, then back to a via maps[i, j].
                back = maps[i, j][maps[j, i]]
                sample = np.arange(0, a.n_vertices, 5)
                round_trip.append(float(fc.geodesic_errors(a, back[sample], sample, geodesics=geo).mean() * 100))
    rt = np.array(round_trip)
    print(f"\n{len(maps)} of {len(meshes) * (len(meshes) - 1)} ordered pairs mapped, {len(failures)} errors")
    for f in failures:
        print("  FAILED", *f)
    print(f"bases: {t_bases:.1f} s for {len(meshes)} meshes; match with bases given: median {np.median(times):.2f} s")
    print(f"round trip a->b->a: mean {rt.mean():.2f}, median {np.median(rt):.2f}, worst {rt.max():.2f}, "
          f"above 10: {(rt > 10).sum()} of {len(rt)}")
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "camels.json"), "w") as fh:
        json.dump({"pairs": len(maps), "failures": failures, "round_trip": round_trip, "match_s": times}, fh)


if __name__ == "__main__":
    main()
