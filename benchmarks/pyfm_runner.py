#!/usr/bin/env python3
"""Reference runner: pyFM (PyPI ``pyfmaps``) on one pair of meshes.

Run it with the separate virtualenv that holds pyFM, never with the project's
own environment (this script must not, and does not, import ``fmaps_core``)::

    python3 -m venv .venv-pyfm
    .venv-pyfm/bin/pip install pyfmaps==1.3.1     # pulls numpy, scipy, potpourri3d,
                                                  # robust_laplacian, scikit-learn, tqdm
    .venv-pyfm/bin/python benchmarks/pyfm_runner.py SOURCE.off TARGET.off --out OUT.npz

pyFM is called only as an installed package; none of its code is copied here.

Version
-------
Written against and checked with **pyfmaps 1.3.1** (distribution metadata
and ``pyFM._version.__version__`` both say 1.3.1, commit id ``g1b07aac4b``;
``pyFM/__init__.py`` itself is empty, so there is no ``pyFM.__version__``).
The script refuses to run with another version unless
``--allow-other-version`` is given, because the pyFM API and its README
settings changed across releases (1.3 moved ``K`` from
``preprocess()`` to ``fit()``, dropped ``n_ev``, and normalises the fit
weights internally).

Settings: the Quickstart of the pyfmaps 1.3.1 README, verbatim
----------------------------------------------------------------
``mesh1`` is SOURCE, ``mesh2`` is TARGET::

    mesh1 = TriMesh.load(SOURCE, area_normalize=True, center=True)
    mesh2 = TriMesh.load(TARGET, area_normalize=True, center=True)
    model = FunctionalMapping(mesh1, mesh2)
    model.preprocess(descr_type="WKS", subsample_step=2)
    model.fit(K=30, w_descr=1e0, w_lap=1e-1, w_dcomm=1e0, w_orient=1e0)
    p2p_21 = model.get_p2p()                       # before refinement
    FM_zo = model.zoomout_refine(nit=16, step=5)   # 30x30 -> 110x110
    p2p_21_zo = model.get_p2p(FM_zo)               # the map that is saved

Everything the README leaves out is pyFM 1.3.1's default:
``preprocess``: n_descr=100 WKS energies (every 2nd kept -> 50 descriptors,
each L2-normalised with the mass matrix), k_process=200 Laplace-Beltrami
eigenpairs (cotangent stiffness, lumped diagonal mass), k_descr=128
eigenpairs for the WKS, no landmarks;
``fit``: orientation-preserving term, resolvent Laplacian mask
(gamma=0.5), optinit="zeros", L-BFGS-B factr=1e7, pgtol=1e-5,
normalize_weights=True;
``zoomout_refine``: no subsampling;
``get_p2p``: use_adj=False, nearest neighbours chosen by pyFM (n_jobs=None,
i.e. every core for a problem of this size).
The meshes are area-normalised and centred, as in the README; that only
scales and translates the vertices.

The older README values (``preprocess(n_ev=(35,35), n_descr=100,
subsample_step=5)``, ``fit(w_descr=1e0, w_lap=1e-2, w_dcomm=1e-1,
w_orient=0)``) belong to pyFM <= 1.0 and are NOT used: ``n_ev`` no longer
exists, and the 1.3.1 README warns that ``w_orient=0`` usually returns a
symmetry-flipped map.

Vertex order
------------
``TriMesh.load`` reads an OFF file line by line (``pyFM.mesh.file_utils.
read_off``): no vertex is merged, dropped or reordered, so vertex i of the
file is vertex i of the mesh.  The runner checks that the loaded meshes
have as many vertices as the file headers announce.

Direction of the map
--------------------
``FunctionalMapping.get_p2p`` returns ``p2p_21``: one entry per vertex of
mesh2 (TARGET) giving the index of a vertex of mesh1 (SOURCE).  In pyFM's
``spectral.FM_to_p2p`` the mesh1 embedding is the searched set and the mesh2
embedding the query set of the nearest-neighbour search.  The runner checks
the length (n_target) and range ([0, n_source)) of the result.

Output (``--out``, a NumPy .npz)
--------------------------------
target_to_source       int64 (n_target,): ZoomOut-refined p2p_21
target_to_source_init  int64 (n_target,): p2p_21 of the fitted 30x30 map
seconds                float: wall time of the whole pipeline (loading the
                       meshes to the final point map), imports excluded
stage_names, stage_seconds: the same time split by stage (load, init,
                       preprocess, fit, p2p_init, zoomout, p2p)
n_source, n_target     int
pyfm_version           str
settings_json          str: the exact settings above, as JSON
"""

import argparse
import json
import os
import sys
import time

import numpy as np

try:
    import pyFM
    from pyFM.functional import FunctionalMapping
    from pyFM.mesh import TriMesh
except ImportError as exc:  # pragma: no cover - depends on the environment
    sys.exit(
        f"pyfm_runner: cannot import pyFM ({exc}); run this script with the "
        "virtualenv that has `pyfmaps` installed, e.g. .venv-pyfm/bin/python"
    )

EXPECTED_PYFM_VERSION = "1.3.1"

# The pyfmaps 1.3.1 README Quickstart; anything missing is pyFM's default.
README_SETTINGS = {
    "load": {"area_normalize": True, "center": True},
    "preprocess": {"descr_type": "WKS", "subsample_step": 2},
    "fit": {"K": 30, "w_descr": 1e0, "w_lap": 1e-1, "w_dcomm": 1e0, "w_orient": 1e0},
    "zoomout_refine": {"nit": 16, "step": 5},
    "get_p2p": {},
}


def pyfm_version():
    """Installed pyFM version: the `pyfmaps` distribution's metadata."""
    try:
        from importlib.metadata import version

        return version("pyfmaps")
    except Exception:  # not installed as a distribution: fall back to the module
        try:
            from pyFM._version import __version__

            return __version__
        except ImportError:
            return getattr(pyFM, "__version__", "unknown")


def _off_vertex_count(path):
    """Vertex count announced by an OFF header (skipping comment lines)."""
    with open(path) as f:
        first = f.readline().split()
        rest = first[1:] if first and first[0] == "OFF" else None
        while not rest:
            line = f.readline()
            if not line:
                raise ValueError(f"{path}: no OFF header")
            line = line.split("#", 1)[0].split()
            rest = line or None
        return int(rest[0])


def run_pipeline(source, target, settings=README_SETTINGS, verbose=False):
    """Run the README pipeline; return (results dict, stage list)."""
    stages = []
    clock = time.perf_counter

    t = clock()
    mesh1 = TriMesh.load(source, **settings["load"])
    mesh2 = TriMesh.load(target, **settings["load"])
    stages.append(("load", clock() - t))

    for path, mesh in ((source, mesh1), (target, mesh2)):
        n_file = _off_vertex_count(path)
        if mesh.n_vertices != n_file:
            raise RuntimeError(
                f"{path}: pyFM loaded {mesh.n_vertices} vertices, the file has {n_file}"
            )

    t = clock()
    model = FunctionalMapping(mesh1, mesh2)
    stages.append(("init", clock() - t))

    t = clock()
    model.preprocess(**settings["preprocess"], verbose=verbose)
    stages.append(("preprocess", clock() - t))

    t = clock()
    model.fit(**settings["fit"], verbose=verbose)
    stages.append(("fit", clock() - t))

    t = clock()
    p2p_21_init = model.get_p2p(**settings["get_p2p"])
    stages.append(("p2p_init", clock() - t))

    t = clock()
    fm_zo = model.zoomout_refine(**settings["zoomout_refine"], verbose=verbose)
    stages.append(("zoomout", clock() - t))

    t = clock()
    p2p_21 = model.get_p2p(fm_zo, **settings["get_p2p"])
    stages.append(("p2p", clock() - t))

    n1, n2 = mesh1.n_vertices, mesh2.n_vertices
    for name, p2p in (("p2p_21", p2p_21), ("p2p_21_init", p2p_21_init)):
        p2p = np.asarray(p2p)
        if p2p.shape != (n2,):
            raise RuntimeError(f"{name} has shape {p2p.shape}, expected ({n2},)")
        if p2p.min() < 0 or p2p.max() >= n1:
            raise RuntimeError(f"{name} has indices outside [0, {n1})")

    results = {
        "target_to_source": np.asarray(p2p_21, dtype=np.int64),
        "target_to_source_init": np.asarray(p2p_21_init, dtype=np.int64),
        "n_source": n1,
        "n_target": n2,
        "fm_shape": np.asarray(fm_zo.shape, dtype=np.int64),
    }
    return results, stages


def main(argv=None):
    parser = argparse.ArgumentParser(
        description="Run pyFM's README pipeline (pyfmaps 1.3.1) on SOURCE -> TARGET "
        "and save the target-to-source vertex map."
    )
    parser.add_argument("source", help="source mesh (.off), pyFM's mesh1")
    parser.add_argument("target", help="target mesh (.off), pyFM's mesh2")
    parser.add_argument("--out", required=True, help="output .npz file")
    parser.add_argument("--verbose", action="store_true", help="pyFM's own progress output")
    parser.add_argument(
        "--allow-other-version",
        action="store_true",
        help=f"run even if pyFM is not version {EXPECTED_PYFM_VERSION}",
    )
    args = parser.parse_args(argv)

    version = pyfm_version()
    if version != EXPECTED_PYFM_VERSION and not args.allow_other_version:
        sys.exit(
            f"pyfm_runner: pyFM {version} is installed, this runner is written for "
            f"{EXPECTED_PYFM_VERSION} (pass --allow-other-version to run anyway)"
        )

    t0 = time.perf_counter()
    results, stages = run_pipeline(args.source, args.target, verbose=args.verbose)
    seconds = time.perf_counter() - t0

    out_dir = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(out_dir, exist_ok=True)
    np.savez(
        args.out,
        seconds=seconds,
        stage_names=np.array([name for name, _ in stages]),
        stage_seconds=np.array([sec for _, sec in stages]),
        pyfm_version=np.array(version),
        settings_json=np.array(json.dumps(README_SETTINGS, sort_keys=True)),
        **results,
    )

    stage_txt = ", ".join(f"{name} {sec:.2f}s" for name, sec in stages)
    print(
        f"pyFM {version}: {results['n_target']} target -> {results['n_source']} source "
        f"vertices, FM {'x'.join(str(int(k)) for k in results['fm_shape'])}, {seconds:.2f}s ({stage_txt}); "
        f"wrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
