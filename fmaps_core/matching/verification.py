"""Stage 4 of the direct pipeline: distinct alternatives to the pick refined to k and judged by heights and tears.

A front/back turn of a body can score as well as the truth at k_select; refined, the turned map sends a
face to the back of a head and toes to heels, which fine extrinsic heights see. Heights cannot tell a map
from its mirror or a leg from the other leg, so they only rule out maps that differ from a better one
almost everywhere; the score (with its orientation penalty) chooses among the rest. A swapped limb is
judged by continuity instead: it is torn off at its root.
"""

from __future__ import annotations

import numpy as np

from ..geometry.mesh import Mesh
from ..parallel import fork_map, n_processes
from ..spectral.descriptors import height_functions
from .options import MatchOptions
from .refinement import grow
from .sides import Sides

__all__ = ["PART_SHARE", "SEAM_MARGIN", "SEAM_RADIUS", "SEAM_RATIO", "TURN_SHARE", "VERIFY_MARGIN", "VERIFY_PROBES",
           "VERIFY_QUERIES", "VERIFY_RADII", "VERIFY_WINDOW", "apart", "coarse_resolution", "contenders", "height_misfit",
           "seam", "unsettled", "verdict", "verified_maps", "verify_reason"]

# The heights that judge the refined contenders: ball radii (fractions of sqrt(area)) finer than the
# descriptors' (0.04, 0.08, 0.16), to see noses and toes, and dense sampling, so that sampling noise in a
# ball of radius 0.02 does not make a wrong map look better than the truth: every vertex of the bodies the
# margin below was measured on (FAUST, 6890-8830 vertices with damage) is a probe; on larger meshes more probes
# only cost time and memory (the pairs grow with them).
VERIFY_RADII = (0.02, 0.04, 0.08)
VERIFY_QUERIES = 4000
VERIFY_PROBES = 10000
# The heights veto, the score decides, and only between maps that differ on most of the surface: the chosen
# map stays unless such a map has a height misfit this much lower (relatively); then the best-scoring map
# that no such map rules out is taken. A swapped leg changes the heights as a pose does, either way, so
# heights do not judge partial differences.
VERIFY_MARGIN = 0.15
TURN_SHARE = 0.5  # "most of the surface": the share of the target's area two maps send apart
# Partial differences are judged by continuity. A map that differs from the pick on part of the surface
# (more than PART_SHARE of it) replaces the pick when the pick's seam is over SEAM_RATIO times its seam plus
# SEAM_MARGIN. The seam is the summed length of the target edges whose ends land more than SEAM_RADIUS
# apart, in units of sqrt(area): about 2.5x the length of the tear on a regular triangulation (edges across
# it and diagonals), so it compares maps of one pair, not meshes; right maps tear a little at the fingers
# too, hence the clear margin.
PART_SHARE = 0.02
SEAM_RADIUS = 0.1
SEAM_RATIO = 2.0
SEAM_MARGIN = 0.2
# The best turned alternative to the pick (apart on most of the samples) is always refined beside it (in the
# second process), whatever its coarse score: a coarse score ranks a turned body below the truth by 0.36 on a
# noisy target and by 0.57 on an inflated, noisy remeshed one, and only the refined maps tell. Further
# contenders only when close: a coarse score at most VERIFY_WINDOW above the lowest (scores are in units of
# relative descriptor misfit, so the window is absolute).
VERIFY_WINDOW = 0.3


def contenders(chosen, candidates, n: int, radius: float, wanted: float, resolution: float,
               window: float = VERIFY_WINDOW) -> list:
    """The chosen candidate and the best-scoring ones that reach other maps, at most n in all.

    First, whatever its score, the best candidate that sends most of the samples (over TURN_SHARE of them)
    more than ``resolution`` from the pick's images: a turned body, the case the fine heights judge, which the
    coarse score can rank far below the truth; without one, the best distinct candidate. ``resolution`` is what
    the candidates' coarse maps resolve (half the wavelength of their last eigenfunction, :func:`coarse_resolution`):
    two of them reaching one map differ by about that much, on a large share of the samples on a damaged pair.
    Then the next best distinct ones (mean sample image distance at least ``radius`` from all taken) at most
    ``window`` above the lowest score. With an orientation wanted, only candidates on its side of the
    orientation residual's midpoint 1 (0: commutes, 2: anticommutes with the orientation operators), since
    heights cannot tell a map from its mirror. The chosen one alone if it is not.
    """
    def right_way(c):
        return wanted == 0 or (c["orientation_residual"] - 1.0) * wanted < 0

    if not right_way(chosen):
        return [chosen]
    limit = min(c["score"] for c in candidates) + window
    ranked = [c for c in sorted(candidates, key=lambda c: c["score"]) if right_way(c) and c is not chosen]
    taken = [chosen]
    if n > 1:
        far = max(resolution, radius)  # and never a map one with the pick
        turn = next((c for c in ranked if np.mean(_image_distances(c, chosen) > far) > TURN_SHARE), None)
        if turn is not None:
            taken.append(turn)
    for c in ranked:
        if len(taken) >= n or (len(taken) > 1 and c["score"] > limit):
            break
        if all(c is not t and _image_distances(c, t).mean() >= radius for t in taken):
            taken.append(c)
    return taken


def coarse_resolution(evals, k: int) -> float:
    """Half the wavelength of the k-th eigenfunction, pi / sqrt(lambda_k), of unit-area eigenvalues ``evals``.

    The detail a map of k eigenfunctions resolves, in units of sqrt(area) (a plane wave of eigenvalue lambda has
    wavelength 2 pi / sqrt(lambda)).
    """
    return float(np.pi / np.sqrt(max(float(evals[k - 1]), 1e-300)))


def _image_distances(a, b) -> np.ndarray:
    """Per sample, how far apart two candidates send it (units of sqrt(area))."""
    return np.linalg.norm(a["images"] - b["images"], axis=1)


def _area_weights(mass) -> np.ndarray:
    """Lumped masses as weights summing to 1."""
    return np.asarray(mass, float) / max(float(np.sum(mass)), 1e-300)


def height_misfit(heights_source, heights_target, target_to_source, target_mass) -> float:
    """How badly a point map preserves functions (0 exact, about 1 or more for an unrelated map).

    The mass-weighted squared misfit of each pulled-back function relative to its variance on the target,
    averaged over the functions.
    """
    w = _area_weights(target_mass)
    Ht = np.asarray(heights_target, float)
    diff = Ht - np.asarray(heights_source, float)[target_to_source]
    var = (w[:, None] * (Ht - w @ Ht) ** 2).sum(axis=0)
    return float(np.mean((w[:, None] * diff**2).sum(axis=0) / np.maximum(var, 1e-300)))


def _clearly_better(misfit, other) -> bool:
    """A height misfit more than VERIFY_MARGIN lower (relatively) than another."""
    return misfit < (1.0 - VERIFY_MARGIN) * other


def verdict(misfits, scores, shares, seams) -> tuple:
    """(index of the refined map to return, why: "kept", "heights" or "seam").

    0 is the score's pick; a map is ruled out when one that differs from it on most of the surface
    (``shares[i][j]``, the share of the area sent apart) has a height misfit more than VERIFY_MARGIN lower,
    and the best-scoring map left is taken; then a map left that differs from it on part of the surface and
    has a clearly shorter seam wins.
    A misfit is read only for a pair that differs on most of the surface (None elsewhere will do).
    """
    n = len(misfits)
    ruled_out = [any(shares[i][j] > TURN_SHARE and _clearly_better(misfits[j], misfits[i]) for j in range(n))
                 for i in range(n)]
    pick, why = 0, "kept"
    if ruled_out[0]:
        pick, why = min((i for i in range(n) if not ruled_out[i]), key=lambda i: scores[i]), "heights"
    intact = [j for j in range(n) if not ruled_out[j] and PART_SHARE < shares[pick][j] <= TURN_SHARE
              and seams[pick] > SEAM_RATIO * seams[j] + SEAM_MARGIN]
    if intact:
        pick, why = min(intact, key=lambda j: seams[j]), "seam"
    return pick, why


def unsettled(index: int, misfits, shares) -> list:
    """The refined maps that differ from map ``index`` on most of the surface and that it is not clearly better than.

    Clearly better is what lets :func:`verdict` rule a map out (:func:`_clearly_better`); when it is not, the
    choice between two maps that send most of the surface to different places (a body turned front to back)
    rested on the coarse score alone, and the quality judge weighs them (:meth:`~.quality.Judge.rival`).
    Their indices, lowest misfit first.
    """
    if misfits[index] is None:
        return []
    close = [j for j in range(len(misfits)) if j != index and shares[index][j] > TURN_SHARE
             and not _clearly_better(misfits[index], misfits[j])]
    return sorted(close, key=lambda j: misfits[j])


def apart(point_maps, source_points, target_mass, radius: float) -> list:
    """shares[i][j]: the share of the target's area that refined point maps i and j send apart.

    Apart means more than ``radius`` (over TURN_SHARE of the area: a turn of the whole body; less: a swapped
    limb, say).
    """
    w = _area_weights(target_mass)
    images = [source_points[T] for T in point_maps]
    return [[float(w @ (np.linalg.norm(a - b, axis=1) > radius)) for b in images] for a in images]


def seam(point_map, source_points, target_points, target_edges) -> float:
    """How much the map tears: the summed length of the target edges whose ends it sends far apart.

    Far is more than SEAM_RADIUS; points are in units of sqrt(area), so the length is too.
    """
    a, b = target_edges[:, 0], target_edges[:, 1]
    torn = np.linalg.norm(source_points[point_map[a]] - source_points[point_map[b]], axis=1) > SEAM_RADIUS
    return float(np.linalg.norm(target_points[a[torn]] - target_points[b[torn]], axis=1).sum())


def verified_maps(src: Mesh, tgt: Mesh, sides: Sides, contenders_, options: MatchOptions) -> dict:
    """Refine each contender to k (:func:`grow`) and judge them (:func:`verdict`).

    Returns {"index": the winner's index in ``contenders_``, "why", "maps": [(height misfit, candidate, C,
    target_to_source)], "apart": shares between the maps, "seams", "unsettled": :func:`unsettled` of the
    winner}; the misfits are None when no two maps differ on most of the surface (the heights would not be
    consulted).
    """
    bs, bt = sides.bs, sides.bt
    # The grown maps are independent jobs, and so are the two meshes' heights: with n_jobs=2, two processes
    # (each single-threaded then; the results do not depend on it).
    threads = 1 if n_processes(options.n_jobs, len(contenders_)) > 1 else options.n_jobs
    grown = fork_map(lambda cand: grow(cand, sides, options, n_threads=threads), contenders_, options.n_jobs)
    unit_src = src.vertices / np.sqrt(max(src.area, 1e-300))
    shares = apart([T for _, T in grown], unit_src, bt.mass, options.verification.apart_radius)
    edges = tgt.edges()[0]
    unit_tgt = tgt.vertices / np.sqrt(max(tgt.area, 1e-300))
    seams = [seam(T, unit_src, unit_tgt, edges) for _, T in grown]
    # The heights judge only maps that differ on most of the surface: computed only when two maps do.
    misfits = [None] * len(grown)
    if any(share > TURN_SHARE for row in shares for share in row):
        heights = dict(radii=VERIFY_RADII, k=sides.k, n_queries=VERIFY_QUERIES, n_probes=VERIFY_PROBES)
        # On the surfaces the operators saw (denoised, a layer put on), as the descriptors' heights are.
        Hs, Ht = fork_map(lambda side: height_functions(side[0].vertices, side[0].faces, side[1], **heights),
                          [(sides.source_op, bs), (sides.target_op, bt)], options.n_jobs)
        misfits = [height_misfit(Hs, Ht, T, bt.mass) for _, T in grown]
    maps = [(m, cand, C, T) for m, cand, (C, T) in zip(misfits, contenders_, grown, strict=True)]
    index, why = verdict(misfits, [v[1]["score"] for v in maps], shares, seams)
    return {"index": index, "why": why, "maps": maps, "apart": shares, "seams": seams,
            "unsettled": unsettled(index, misfits, shares)}


def verify_reason(why: str, maps, seams) -> str:
    """The clause of info["reason"] on the verification: which map won and the misfits (and seams) compared."""
    if not maps:
        return ""
    text = {
        "kept": "it stays: no other preserves the fine extrinsic heights clearly better or tears clearly less",
        "heights": "the score's pick preserves the fine extrinsic heights clearly worse than another: the "
                   "best-scoring of those that do not is taken",
        "seam": "a map that differs from the heights' choice on part of the surface tears clearly less (a "
                "swapped limb is torn off): it is taken",
    }[why]
    figures = ("height misfit: " + ", ".join(f"{v[1]['start']} {v[0]:.3f}" for v in maps) + "; "
               if maps[0][0] is not None else "")
    torn = ", ".join(f"{v[1]['start']} {s:.2f}" for v, s in zip(maps, seams, strict=True))
    return f"; refined with distinct alternatives, {text} ({figures}seam: {torn})"
