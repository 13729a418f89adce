"""The basis in slices against one shift-invert solve: the same eigenpairs, and how much time.

For each mesh (every 5th FAUST and FAUST-LPS body, the TOSCA cats, the camel gallop), the first k eigenpairs by
:func:`fmaps_core.compute_basis` (slices of about 50 pairs) and by one ARPACK solve for all k (the slices made to
fail), alternating, timed in this process. Prints per mesh the time of each, the largest eigenvalue difference
(relative to the largest eigenvalue), the orthonormality error and whether the slices fell back to one solve;
then the median time ratio.

    python benchmarks/eigensolver.py --data ../shared/data [--k 100] [--repeats 3]
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import fmaps_core as fc  # noqa: E402
from fmaps_core.spectral import eigensolver  # noqa: E402


def _one_solve(S, k, sigma, v0):
    raise eigensolver._Unsliced


def meshes(data: str) -> list:
    found = sorted(glob.glob(os.path.join(data, "faust", "*.off")))[::5]
    found += sorted(glob.glob(os.path.join(data, "faust_lps8k", "*.off")))[::5]
    found += sorted(glob.glob(os.path.join(data, "tosca", "cat*.off")))
    found += sorted(glob.glob(os.path.join(data, "pyfm", "camel_gallop", "*.off")))
    return found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(os.path.dirname(HERE), "..", "shared", "data"))
    ap.add_argument("--k", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3, help="timings per solver and mesh (median)")
    args = ap.parse_args()
    sliced = eigensolver._sliced
    fell = []

    def watched(S, k, sigma, v0):
        try:
            return sliced(S, k, sigma, v0)
        except eigensolver._Unsliced:
            fell.append(True)
            raise

    ratios = []
    for path in meshes(args.data):
        mesh = fc.Mesh.load(path)
        times = {"sliced": [], "one": []}
        fell.clear()
        for _ in range(args.repeats):
            for name, solver in (("sliced", watched), ("one", _one_solve)):
                eigensolver._sliced = solver
                t = time.perf_counter()
                b = fc.compute_basis(mesh, args.k)
                times[name].append(time.perf_counter() - t)
                if name == "sliced":
                    mine = b
                else:
                    ref = b
        eigensolver._sliced = sliced
        gram = mine.evecs.T @ (mine.mass[:, None] * mine.evecs)
        ratio = np.median(times["sliced"]) / np.median(times["one"])
        ratios.append(ratio)
        rel = np.abs(mine.evals - ref.evals).max() / ref.evals.max()
        print(f"{os.path.basename(os.path.dirname(path)):>12}/{os.path.basename(path):<22} {mesh.n_vertices:6d}  "
              f"sliced {np.median(times['sliced']):6.2f} s  one solve {np.median(times['one']):6.2f} s  ratio "
              f"{ratio:4.2f}  eigenvalues {rel:.1e}  orthonormality {np.abs(gram - np.eye(mine.k)).max():.1e}"
              + ("  (fell back to one solve)" if fell else ""), flush=True)
    print(f"{len(ratios)} meshes, k={args.k}: median time ratio sliced / one solve {np.median(ratios):.2f} "
          f"(range {min(ratios):.2f}-{max(ratios):.2f})")


if __name__ == "__main__":
    main()
