"""Matching meshes in several parts (a body with separate eyes, teeth, nails, clothes).

Spectral matching sees each connected part as a separate shape, so it runs on what it can match: the
main (largest) parts, and other large parts paired by size and position. Every other target part is
placed on the source through the body map: a similarity transform fitted to the body vertices around the
part and their images on the source body (Umeyama 1991) carries the part over, where it is paired with
a source part by position and size and each vertex takes the nearest vertex of that source part.
"""

from __future__ import annotations

import numpy as np

from ..errors import MapError
from ..geometry.align import similarity_transform
from ..geometry.components import split_parts
from ..geometry.mesh import Mesh
from ..geometry.neighbors import nearest_neighbors
from ..spectral.basis import extend_basis
from .large import match_single
from .loose import renumbered_inputs
from .options import MatchOptions
from .progress import StageProgress
from .result import Match

__all__ = ["match_parts"]

MAJOR_SHARE = 0.2  # a part with at least this share of the main part's area (and MAJOR_VERTICES) is matched spectrally
MAJOR_VERTICES = 200
MAIN_SHARE_RATIO = 2.0  # the main parts' shares of their meshes' areas may differ by this factor at most
PAIR_COST = 1.0  # largest accepted pairing cost: distance / sqrt(body area) + |log area ratio|
MAIN_SHARE = 0.8  # share of the progress reported for the main parts' match; the other parts share the rest


def _part_transform(part_points, body_t_points, body_tree, body_t_to_s, source_vertices):
    """Carry target points near the body to the source: similarity fitted on the nearby body vertices."""
    pick = part_points[:: max(1, len(part_points) // 300)]
    kk = min(8, len(body_t_points))
    _, near = body_tree.query(pick, k=kk)
    anchors = np.unique(np.asarray(near).ravel())
    X, Y = body_t_points[anchors], source_vertices[body_t_to_s[anchors]]
    fit = similarity_transform(X, Y)
    # One robust pass: drop anchors the body map sends far off (symmetric flips, seams), refit.
    res = np.linalg.norm(fit(X) - Y, axis=1)
    keep = res <= 2.0 * np.median(res) + 1e-12
    if 3 <= keep.sum() < len(keep):
        fit = similarity_transform(X[keep], Y[keep])
    return fit


def _part_inputs(landmarks, regions, src, tgt, ps, pt):
    """(landmarks, regions) restricted to a pair of parts, in the parts' vertex indices; those off the parts dropped."""
    lm, kept, rg = renumbered_inputs(landmarks, regions, ps.vertices, pt.vertices, src.n_vertices, tgt.n_vertices)
    if kept is not None and not kept.any():
        lm = None
    if rg is not None and len(rg):
        rg = [(ms, mt) for ms, mt in rg if ms.any() and mt.any()] or None
    return lm, rg


def match_parts(src: Mesh, tgt: Mesh, options: MatchOptions, landmarks=None, regions=None, parts=None,
                progress: StageProgress | None = None):
    """:func:`fmaps_core.match` for meshes in several parts; ``info["parts"]`` says how each target part was mapped.

    Whole-mesh bases are not used: each pair of parts gets its own. ``progress``: see :mod:`.progress`.
    """
    progress = progress or StageProgress()
    src_parts, tgt_parts = parts if parts is not None else (split_parts(src), split_parts(tgt))
    a_s = sum(p.area for p in src_parts)
    a_t = sum(p.area for p in tgt_parts)
    ms, mt = src_parts[0], tgt_parts[0]
    share_s, share_t = ms.area / a_s, mt.area / a_t
    if max(share_s, share_t) > MAIN_SHARE_RATIO * min(share_s, share_t):
        raise MapError(
            f"{src.name} and {tgt.name}: the parts cannot be paired: the largest part holds {100 * share_s:.0f}% of "
            f"{src.name}'s area ({len(src_parts)} parts) but {100 * share_t:.0f}% of {tgt.name}'s ({len(tgt_parts)} parts). "
            "Join the parts that belong together (or separate the same ones on both meshes), or match the parts one by one."
        )
    sub_s, sub_t = ms.submesh(src, "part0"), mt.submesh(tgt, "part0")
    main = match_single(sub_s, sub_t, options, *_part_inputs(landmarks, regions, src, tgt, ms, mt),
                        progress=progress.within(0.0, MAIN_SHARE))
    progress("parts", MAIN_SHARE)
    T = np.full(tgt.n_vertices, -1, dtype=np.int64)
    T[mt.vertices] = ms.vertices[main.target_to_source]
    report = [{"part": 0, "vertices": len(mt.vertices), "area_share": share_t, "source_part": 0,
               "treatment": "spectral (main part)"}]

    body_t = tgt.vertices[mt.vertices]
    from scipy.spatial import cKDTree  # imported here: it adds 50 ms to every start-up

    tree = cKDTree(body_t)
    body_map = ms.vertices[main.target_to_source]
    fits = [None] + [_part_transform(tgt.vertices[p.vertices], body_t, tree, body_map, src.vertices) for p in tgt_parts[1:]]
    scale = np.sqrt(ms.area)

    def is_major(p, m):
        return p.area >= MAJOR_SHARE * m.area and len(p.vertices) >= MAJOR_VERTICES

    def pair(t_idx, s_idx):
        """Hungarian pairing of target parts with source parts by carried-over position and size."""
        from scipy.optimize import linear_sum_assignment

        if not t_idx or not s_idx:
            return {}
        area_ratio = ms.area / mt.area  # target areas in source units, by the bodies
        cost = np.empty((len(t_idx), len(s_idx)))
        for a, i in enumerate(t_idx):
            c = fits[i](tgt_parts[i].centroid[None])[0]
            for b, j in enumerate(s_idx):
                d = np.linalg.norm(c - src_parts[j].centroid) / scale
                cost[a, b] = d + abs(np.log(max(src_parts[j].area, 1e-300) / max(tgt_parts[i].area * area_ratio, 1e-300)))
        rows, cols = linear_sum_assignment(cost)
        return {t_idx[r]: s_idx[c] for r, c in zip(rows, cols, strict=True) if cost[r, c] <= PAIR_COST}

    s_rest = list(range(1, len(src_parts)))
    t_major = [i for i in range(1, len(tgt_parts)) if is_major(tgt_parts[i], mt)]
    s_major = [j for j in s_rest if is_major(src_parts[j], ms)]
    spectral = pair(t_major, s_major)
    for n, (i, j) in enumerate(spectral.items()):
        ps, pt = src_parts[j], tgt_parts[i]
        share = (1.0 - MAIN_SHARE) / len(spectral)
        try:
            m = match_single(ps.submesh(src, f"part{j}"), pt.submesh(tgt, f"part{i}"), options,
                             *_part_inputs(landmarks, regions, src, tgt, ps, pt),
                             progress=progress.within(MAIN_SHARE + n * share, MAIN_SHARE + (n + 1) * share))
        except MapError:
            continue  # could not be matched spectrally: carried over with the others below
        T[pt.vertices] = ps.vertices[m.target_to_source]
        report.append({"part": i, "vertices": len(pt.vertices), "area_share": pt.area / a_t, "source_part": j,
                       "treatment": "spectral (paired by size and position)"})
    done = {r["part"] for r in report}
    rest_t = [i for i in range(1, len(tgt_parts)) if i not in done]
    rest_s = [j for j in s_rest if j not in {r["source_part"] for r in report}]
    carried = pair(rest_t, rest_s)
    surface = np.concatenate([p.vertices for p in src_parts])  # every source vertex on a part
    for i in rest_t:
        pt = tgt_parts[i]
        moved = fits[i](tgt.vertices[pt.vertices])
        if i in carried:
            ps = src_parts[carried[i]]
            near = nearest_neighbors(moved, src.vertices[ps.vertices], "kdtree")
            T[pt.vertices] = ps.vertices[near]
            how = "carried by the body map, nearest vertex of the paired source part"
        else:
            T[pt.vertices] = surface[nearest_neighbors(moved, src.vertices[surface], "kdtree")]
            how = "no source counterpart: carried by the body map to the nearest source vertex"
        report.append({"part": i, "vertices": len(pt.vertices), "area_share": pt.area / a_t,
                       "source_part": carried.get(i), "treatment": how})
    report.sort(key=lambda r: r["part"])
    info = dict(main.info)
    info.update(
        source=src.name, target=tgt.name, source_vertices=src.n_vertices, target_vertices=tgt.n_vertices,
        parts=report, source_parts=len(src_parts), target_parts=len(tgt_parts),
        parts_note="C and the bases are those of the main parts (zero off them); the point map covers every vertex.",
    )
    bs = extend_basis(main.source_basis, ms.vertices, src.n_vertices)
    bt = extend_basis(main.target_basis, mt.vertices, tgt.n_vertices)
    return Match(main.C, T, bs, bt, timings=main.timings, info=info)
