"""Stage 1 of the direct pipeline: each mesh's unit-area basis, its descriptors and their operators."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import OptionError
from ..geometry.mesh import Mesh
from ..geometry.smooth import denoised, pair_steps
from ..parallel import fork_map, n_processes
from ..spectral.basis import Basis, unit_basis
from ..spectral.descriptors import height_functions, hks, landmark_functions, normalize_functions, region_functions, wks
from ..spectral.layer import inside_out, layer_of, offset_copy
from ..spectral.operators import multiplication_operators, normalize_operators, orientation_operators
from .options import MatchOptions

__all__ = ["Sides", "descriptor_functions", "landmark_pairs", "region_pairs", "sides", "sizes"]


def descriptor_functions(basis: Basis, kind: str, n_descriptors: int, step: int) -> np.ndarray:
    """(n_vertices, m) spectral descriptors of one mesh (WKS, HKS or both), every ``step``-th scale."""
    if kind == "wks":
        d = wks(basis, n_descriptors)
    elif kind == "hks":
        d = hks(basis, n_descriptors)
    elif kind == "both":
        d = np.hstack([wks(basis, n_descriptors), hks(basis, n_descriptors)])
    else:
        raise OptionError(f"descriptors must be 'wks', 'hks' or 'both', got {kind!r}.")
    return d[:, ::step]


def sizes(k: int, k_inits, k_select: int) -> tuple:
    """The sizes of the stages for k eigenfunctions.

    The k_init values (at most k), the largest of them (k_top), the candidate comparison's k_select and the
    orientation score's k_orient (smooth, cheap operators).
    """
    k_inits = sorted({min(x, k) for x in k_inits})
    k_top = k_inits[-1]
    k_select = max(min(k_select, k), k_top)
    return k_inits, k_top, k_select, max(min(k_select, 30), k_top)


def landmark_pairs(landmarks, n_source: int, n_target: int):
    """Landmarks as an (L, 2) int64 array of (source_index, target_index), checked; None for none."""
    if landmarks is None or len(landmarks) == 0:
        return None
    lm = np.asarray(landmarks)
    if lm.ndim != 2 or lm.shape[1] != 2 or not np.issubdtype(lm.dtype, np.integer):
        raise OptionError("landmarks must be pairs of vertex indices (source_index, target_index), shape (L, 2).")
    if lm[:, 0].min() < 0 or lm[:, 0].max() >= n_source:
        raise OptionError(f"a landmark's source index is outside 0..{n_source - 1}.")
    if lm[:, 1].min() < 0 or lm[:, 1].max() >= n_target:
        raise OptionError(f"a landmark's target index is outside 0..{n_target - 1}.")
    return lm.astype(np.int64)


def region_pairs(regions):
    """(source regions, target regions) of (source_vertices, target_vertices) pairs; (None, None) for none."""
    if regions is None or not len(regions):
        return None, None
    try:
        rs, rt = zip(*regions, strict=True)
    except (TypeError, ValueError):
        raise OptionError("regions must be (source_vertices, target_vertices) pairs.") from None
    return rs, rt


@dataclass
class Sides:
    """Both meshes' bases, descriptors and operators, cut to the stage sizes (see :func:`sizes`).

    ``A``, ``B``: (k_top, m) descriptor coefficients; ``dcomm_*``: (m, k_top, k_top) multiplication
    operators; ``orient_*``: (m, k_top, k_top) descriptor orientation operators, unnormalised;
    ``score_*``: (h, k_orient, k_orient) normalised orientation operators of smooth functions for the score.
    """

    bs: Basis
    bt: Basis
    Ds: np.ndarray
    Dt: np.ndarray
    n_plain: int  # descriptors before the landmark and region functions
    A: np.ndarray
    B: np.ndarray
    dcomm_s: np.ndarray
    dcomm_t: np.ndarray
    orient_s: np.ndarray
    orient_t: np.ndarray
    score_s: np.ndarray
    score_t: np.ndarray
    k: int
    k_inits: list
    k_top: int
    k_select: int
    k_orient: int
    seconds_basis: float  # wall time of the bases
    source_op: Mesh  # the copies the operators were built on (denoised, a layer put on): the maps are the inputs'
    target_op: Mesh
    layer: tuple | None  # ("source" | "target", thickness in sqrt(area), < 0 inward) of that mesh's offset, or None


def _side_job(args):
    """One mesh's share (of its operator copy): its unit-area basis, descriptors and their operators."""
    mesh, basis, spec, role = args
    t = time.perf_counter()
    basis = unit_basis(mesh, basis, spec["k"], spec["laplacian_weights"], spec["cache_dir"], role)
    seconds_basis = time.perf_counter() - t
    k_top, k_orient = min(spec["k_top"], basis.k), min(spec["k_orient"], basis.k)
    D = descriptor_functions(basis, spec["descriptors"], spec["n_descriptors"], spec["descriptor_step"])
    if spec["extrinsic"]:
        D = np.hstack([D, height_functions(mesh.vertices, mesh.faces, basis)])
    n_plain = D.shape[1]
    if spec["landmarks"] is not None:
        D = np.hstack([D, landmark_functions(basis, spec["landmarks"], spec["landmark_radius"])])
    if spec["regions"] is not None:
        D = np.hstack([D, region_functions(mesh.n_vertices, spec["regions"])])
    D = normalize_functions(D, basis.mass)
    # Orientation operators (Ren et al. 2018) of the descriptors for the solve, and of smooth functions
    # (HKS at long times) for scoring candidates: their gradients are reliable, so the true map
    # commutes with them well and its mirror anticommutes. An operator's leading block in a smaller
    # basis is the operator in that basis.
    H = normalize_functions(hks(basis, 10)[:, 4:], basis.mass)
    return basis, {
        "D": D, "n_plain": n_plain, "A": basis.project(D, k_top), "dcomm": multiplication_operators(basis, D, k_top),
        # The descriptors' operators serve the solve, at most k_top; the smooth ones the score, at k_orient.
        "ops": orientation_operators(mesh.vertices, mesh.faces, basis, np.hstack([D, H]),
                                     [k_top] * D.shape[1] + [k_orient] * H.shape[1], normalize=False),
        "seconds_basis": seconds_basis,
        # for the layer search, which tests the thinner mesh of the two: here both, side by side
        "inside_out": inside_out(mesh) if spec["inside_out"] else None,
    }


def sides(src: Mesh, tgt: Mesh, options: MatchOptions, landmarks=None, regions=None, source_basis=None,
          target_basis=None) -> Sides:
    """Bases, descriptors (with landmark and region functions) and operators of both meshes (§5.1-5.3).

    ``landmarks``: checked (L, 2) pairs (:func:`landmark_pairs`) or None; ``regions``: (source_vertices,
    target_vertices) pairs or None. The two meshes are independent: one job each (two processes with n_jobs=2).
    """
    b, d = options.basis, options.descriptors
    # None (a caller of this stage itself) is decided as match decides it
    denoise = pair_steps(src, tgt, b.denoise, source_basis is not None or target_basis is not None)
    rs, rt = region_pairs(regions)
    k_inits = list(options.candidates.k_init)
    _, k_top, _, k_orient = sizes(b.k, k_inits, options.selection.k_select)
    spec = dict(k=b.k, k_top=k_top, k_orient=k_orient, descriptors=d.descriptors, n_descriptors=d.n_descriptors,
                descriptor_step=d.descriptor_step, extrinsic=d.extrinsic, landmark_radius=d.landmark_radius,
                laplacian_weights=b.laplacian_weights, cache_dir=b.cache_dir)
    # What the operators see; the maps are of the inputs' vertices.
    copies = [denoised(src, denoise), denoised(tgt, denoise)]
    search = source_basis is None and target_basis is None  # a given basis is of its mesh as given
    # Both meshes' inside-out tests in the side jobs when they run side by side; one after, only when needed.
    spec["inside_out"] = search and n_processes(options.n_jobs, 2) > 1
    jobs = [(copies[0], source_basis, dict(spec, landmarks=None if landmarks is None else landmarks[:, 0], regions=rs),
             "source"),
            (copies[1], target_basis, dict(spec, landmarks=None if landmarks is None else landmarks[:, 1], regions=rt),
             "target")]
    (bs, side_s), (bt, side_t) = fork_map(_side_job, jobs, options.n_jobs)
    seconds = (side_s["seconds_basis"], side_t["seconds_basis"])
    t = time.perf_counter()
    layer = None
    if search:
        layer = layer_of(bs, bt, copies[0], copies[1], b.laplacian_weights, b.cache_dir,
                         (side_s["inside_out"], side_t["inside_out"]) if spec["inside_out"] else None)
    if layer is not None:  # that mesh's side again, on its offset copy
        i = 0 if layer[0] == "source" else 1
        copies[i] = offset_copy(copies[i], layer[1])
        thin = _side_job((copies[i], jobs[i][1], dict(jobs[i][2], inside_out=False), jobs[i][3]))
        (bs, side_s), (bt, side_t) = (thin, (bt, side_t)) if i == 0 else ((bs, side_s), thin)
    searched = time.perf_counter() - t  # counted with the bases
    k = min(b.k, bs.k, bt.k)  # a given basis may have fewer functions
    k_inits, k_top, k_select, k_orient = sizes(k, k_inits, options.selection.k_select)
    Ds = side_s["D"]
    nd = Ds.shape[1]
    # Everything is computed once at the largest size: the leading block of a projection or operator in a
    # basis is the same thing in the smaller basis.
    ops_s, ops_t = side_s["ops"][:, :k_orient, :k_orient], side_t["ops"][:, :k_orient, :k_orient]
    return Sides(
        bs=bs, bt=bt, Ds=Ds, Dt=side_t["D"], n_plain=side_s["n_plain"],
        A=side_s["A"][:k_top], B=side_t["A"][:k_top],
        dcomm_s=side_s["dcomm"][:, :k_top, :k_top], dcomm_t=side_t["dcomm"][:, :k_top, :k_top],
        orient_s=ops_s[:nd], orient_t=ops_t[:nd],
        score_s=normalize_operators(ops_s[nd:]), score_t=normalize_operators(ops_t[nd:]),
        k=k, k_inits=k_inits, k_top=k_top, k_select=k_select, k_orient=k_orient,
        # Wall time: the two bases side by side when they ran in two processes.
        seconds_basis=(max(seconds) if n_processes(options.n_jobs, 2) > 1 else sum(seconds)) + searched,
        source_op=copies[0], target_op=copies[1], layer=layer,
    )
