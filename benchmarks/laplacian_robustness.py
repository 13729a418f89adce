"""Cotangent vs robust (tufted intrinsic Delaunay) Laplacian: sphere spectra on badly triangulated spheres,
negative weights, and the cost on real meshes (FAUST, a camel) from --data.

    python benchmarks/laplacian_robustness.py --data ../shared/data
"""

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests", "core"))  # the generated test meshes

from messy_shapes import fin, sliver_sphere, sphere_band_evals  # noqa: E402
from shapes import icosphere  # noqa: E402

import fmaps_core as fc  # noqa: E402


def negative_weights(L):
    c = L.tocoo()
    return int(np.sum((c.row != c.col) & (c.data > 1e-12)) // 2)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    args = ap.parse_args()
    want = sphere_band_evals(36)[1:]
    cases = [
        ("icosphere (642 v.)", icosphere(3)),
        ("every face split next to an edge (sliver, offset 1e-6)", sliver_sphere(3, 1.0, 1e-6)),
        ("half the faces split next to an edge (offset 1e-3)", sliver_sphere(3, 0.5, 1e-3)),
        ("half the faces split exactly on an edge (zero-area faces)", sliver_sphere(3, 0.5, on_chord=True)),
    ]
    print("| unit sphere | Laplacian | mean rel. error of eigenvalues 1-35 vs l(l+1) | negative weights |")
    print("|---|---|---|---|")
    for name, mesh in cases:
        for w in ("cotangent", "robust"):
            b = fc.compute_basis(mesh, 36, weights=w)
            faces = mesh.faces[~mesh.degenerate_faces()] if w == "cotangent" else mesh.faces
            L, _ = fc.laplacian(mesh.vertices, faces, weights=w)
            err = np.mean(np.abs(b.evals[1:] - want) / want)
            print(f"| {name} | {w} | {100 * err:.2f} % | {negative_weights(L)} |")
    m = fin()
    L, mass = fc.laplacian(m.vertices, m.faces, weights="robust")
    ev = np.linalg.eigvalsh(np.diag(mass ** -0.5) @ L.toarray() @ np.diag(mass ** -0.5))
    print(f"\nnon-manifold fin (3 sheets on one edge, a doubled face): min eigenvalue {ev.min():.1e}, "
          f"negative weights {negative_weights(L)}, all finite {np.all(np.isfinite(ev))}")
    print("\n| mesh | Laplacian | operator time | basis time (k=100) |")
    print("|---|---|---|---|")
    for rel in ("faust/tr_reg_000.off", "pyfm/camel_gallop/camel-gallop-01.off"):
        path = os.path.join(args.data, rel)
        if not os.path.exists(path):
            continue
        mesh = fc.Mesh.load(path)
        for w in ("cotangent", "robust"):
            t_op, t_b = [], []
            for _ in range(3):
                t = time.perf_counter()
                fc.laplacian(mesh.vertices, mesh.faces, weights=w)
                t_op.append(time.perf_counter() - t)
                t = time.perf_counter()
                fc.compute_basis(mesh, 100, weights=w)
                t_b.append(time.perf_counter() - t)
            print(f"| {mesh.name} ({mesh.n_vertices} v.) | {w} | {np.median(t_op):.3f} s | {np.median(t_b):.2f} s |")
    flip_rounds_vs_loop(args.data)


def flip_rounds_vs_loop(data, repeat=5):
    """Intrinsic Delaunay flips in numpy rounds vs the reference one-edge loop: time (median), flips and
    the largest difference of the robust Laplacians they give."""
    from fmaps_core.spectral import delaunay, robust
    rounds = robust.intrinsic_delaunay
    print("\n| mesh | flips (rounds / loop) | intrinsic_delaunay rounds / loop | robust_laplacian rounds / loop "
          "| max abs L difference |")
    print("|---|---|---|---|---|")
    for rel in [f"pyfm/camel_gallop/camel-gallop-0{i}.off" for i in (1, 2, 3)] + ["tosca/cat0.off"]:
        path = os.path.join(data, rel)
        if not os.path.exists(path):
            continue
        mesh = fc.Mesh.load(path)
        v, f = mesh.vertices, mesh.faces
        tris, twin = robust.tufted_cover(v, f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])])
        length = np.linalg.norm(v[tris[:, [1, 2, 0]]] - v[tris], axis=2).ravel()
        row = {}
        for name, flip in (("rounds", rounds), ("loop", delaunay.intrinsic_delaunay_loop)):
            robust.intrinsic_delaunay = flip
            try:
                t_id, t_L = [], []
                for _ in range(repeat):
                    t = time.perf_counter()
                    n_flips = flip(tris, twin, length)[2]
                    t_id.append(time.perf_counter() - t)
                    t = time.perf_counter()
                    L, _ = robust.robust_laplacian(v, f)
                    t_L.append(time.perf_counter() - t)
            finally:
                robust.intrinsic_delaunay = rounds
            row[name] = n_flips, np.median(t_id), np.median(t_L), L
        (fr, ir, lr, Lr), (fl, il, ll, Ll) = row["rounds"], row["loop"]
        print(f"| {mesh.name} ({mesh.n_vertices} v.) | {fr} / {fl} | {ir:.3f} / {il:.3f} s ({il / ir:.1f}x) | "
              f"{lr:.3f} / {ll:.3f} s ({ll / lr:.1f}x) | {abs(Lr - Ll).max():.1e} |")


if __name__ == "__main__":
    main()
