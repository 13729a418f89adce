"""Generate the demo pair: an asymmetric bumpy creature and a bent, differently meshed copy.

Both are star-shaped surfaces r(p) over the unit sphere with the same bumps; the target is sampled on
another point set (a different triangulation, another vertex count) and bent, so the map is not the
identity and not a rigid motion. The true map comes from the shared sphere parameter. Reproducible:
no randomness beyond a fixed seed.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from fmaps_core import Mesh  # noqa: E402

# Bumps: (direction, height, width). Distinct sizes make the shape free of symmetries.
_BUMPS = [
    ((0.0, 0.0, 1.0), 0.55, 0.35),   # head
    ((0.0, 0.0, -1.0), 0.35, 0.5),   # tail end
    ((1.0, 0.2, 0.3), 0.45, 0.25),   # right arm
    ((-1.0, 0.1, 0.2), 0.30, 0.30),  # left arm, smaller
    ((0.2, 1.0, 0.6), 0.25, 0.2),    # nose
    ((0.5, -0.8, -0.5), 0.2, 0.25),  # back fin
]


def sphere_points(n, seed=0):
    """n near-uniform points on the unit sphere (Fibonacci spiral, randomly rotated)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    p = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    return p @ q.T


def creature(params, bend=0.0):
    """Surface points of the creature for sphere parameters (n, 3); ``bend`` in radians over its height."""
    r = np.ones(len(params))
    for d, h, w in _BUMPS:
        d = np.asarray(d) / np.linalg.norm(d)
        r += h * np.exp(-(1 - params @ d) / (w * w))
    x = params * r[:, None] * np.array([0.8, 0.6, 1.4])
    if bend:
        # Bend about the y axis: rotate each point by an angle growing with its height.
        ang = bend * x[:, 2] / np.abs(x[:, 2]).max()
        c, s = np.cos(ang), np.sin(ang)
        x = np.column_stack([c * x[:, 0] + s * x[:, 2], x[:, 1], -s * x[:, 0] + c * x[:, 2]])
    return x


def sphere_mesh(n, seed):
    p = sphere_points(n, seed)
    faces = ConvexHull(p).simplices
    # Outward winding: the normal of each hull face should point away from the origin.
    v0, v1, v2 = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(v1 - v0, v2 - v0), v0) < 0
    faces[flip] = faces[flip][:, ::-1]
    return p, faces


def make_pair(n_source=3000, n_target=3400, bend=0.2):
    ps, fs = sphere_mesh(n_source, seed=1)
    pt, ft = sphere_mesh(n_target, seed=2)
    source = Mesh(creature(ps), fs, name="creature_source")
    target = Mesh(creature(pt, bend=bend), ft, name="creature_target")
    truth = cKDTree(ps).query(pt)[1]  # target vertex -> source vertex with the nearest parameter
    return source, target, truth


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="demo_out")
    ap.add_argument("--n-source", type=int, default=3000)
    ap.add_argument("--n-target", type=int, default=3400)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    source, target, truth = make_pair(args.n_source, args.n_target)
    source.save(os.path.join(args.out, "source.off"))
    target.save(os.path.join(args.out, "target.off"))
    np.savetxt(os.path.join(args.out, "target_to_source_truth.txt"), truth, fmt="%d")
    print(f"wrote {args.out}/source.off ({source.n_vertices} vertices), target.off ({target.n_vertices}), true map")


if __name__ == "__main__":
    main()
