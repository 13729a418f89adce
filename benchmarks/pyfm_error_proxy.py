#!/usr/bin/env python3
"""Quick error proxy for a map saved by ``pyfm_runner.py``.

For a pair whose ground truth is the identity on the first N vertices
(target vertex i <-> source vertex i, e.g. FAUST registrations, or a
``faust_lps8k`` target whose first 6890 vertices are the FAUST ones)::

    err_i = || X_src[target_to_source[i]] - X_src[i] || / sqrt(area(source))

over i < N (N = min(n_source, n_target) unless --n-gt is given).  It is a
Euclidean, not a geodesic, error, measured on the source mesh as loaded from
the file (vertex order kept: ``trimesh.load(..., process=False)``).

    .venv/bin/python benchmarks/pyfm_error_proxy.py SOURCE.off OUT.npz
"""

import argparse
import sys

import numpy as np
import trimesh


def error_proxy(source_path, target_to_source, n_gt=None):
    mesh = trimesh.load(source_path, process=False, force="mesh")
    verts = np.asarray(mesh.vertices)
    t2s = np.asarray(target_to_source)
    if n_gt is None:
        n_gt = min(len(verts), len(t2s))
    err = np.linalg.norm(verts[t2s[:n_gt]] - verts[:n_gt], axis=1) / np.sqrt(mesh.area)
    return err


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("source", help="source mesh (.off) given to pyfm_runner.py")
    parser.add_argument("result", help=".npz written by pyfm_runner.py")
    parser.add_argument("--n-gt", type=int, default=None, help="vertices with ground truth")
    args = parser.parse_args(argv)

    res = np.load(args.result)
    for key in ("target_to_source_init", "target_to_source"):
        if key not in res:
            continue
        err = error_proxy(args.source, res[key], args.n_gt)
        print(
            f"{key}: mean {err.mean():.4f}  median {np.median(err):.4f}  "
            f"exact {np.mean(err == 0):.1%}  (over {len(err)} vertices, / sqrt(source area))"
        )
    stages = ", ".join(f"{n} {s:.2f}s" for n, s in zip(res["stage_names"], res["stage_seconds"]))
    print(f"seconds {float(res['seconds']):.2f} ({stages}); pyFM {res['pyfm_version']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
