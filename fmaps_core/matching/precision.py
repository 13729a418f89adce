"""The precision stage of the direct pipeline: the refined map continued on every vertex into larger bases.

Off by default (``k_precise=None``). With ``k_precise`` set, both meshes get a basis of that many
functions (one more eigenproblem per mesh, the stage's main cost; reused from ``cache_dir`` when cached),
and the refined point map is refined again by ZoomOut on every vertex from k to k_precise, then by
rounds of a deformation of the source onto the target with matching in 3-D
(:func:`fmaps_core.maps.precise.precise_map`). The match's C (the projection of its point map) and bases
are then of size k_precise.
"""

from __future__ import annotations

import dataclasses
import time

from ..geometry.mesh import Mesh
from ..maps.precise import precise_map
from ..parallel import fork_map
from ..spectral.basis import unit_basis
from .options import MatchOptions
from .sides import Sides

__all__ = ["precision_stage"]


def precision_stage(src: Mesh, tgt: Mesh, sides: Sides, options: MatchOptions, C, T, timings: dict) -> tuple:
    """(C, target_to_source, sides) after the precision stage; the inputs unchanged when it is off.

    ``C``, ``T``: the refined map at size k and its point map. The returned ``sides`` carries the larger
    bases (the other fields are those of the stages before). ``timings["precise"]`` gets the stage's time.
    """
    k_precise = options.refine.k_precise
    if k_precise is None:
        return C, T, sides
    t = time.perf_counter()
    bs, bt = sides.bs, sides.bt
    b = options.basis
    # The same copies (denoised, a layer put on) as the sides' bases (and match_bases, which rebuilds these); the
    # deformation rounds align these copies too.
    src_op, tgt_op = sides.source_op, sides.target_op
    if min(bs.k, bt.k) < k_precise:
        jobs = [(src_op, None, k_precise, b.laplacian_weights, b.cache_dir, "source"),
                (tgt_op, None, k_precise, b.laplacian_weights, b.cache_dir, "target")]
        bs, bt = fork_map(lambda job: unit_basis(*job), jobs, options.n_jobs)
    # A part of a multi-part mesh may have fewer vertices than k_precise (the whole meshes are checked before
    # the match): its bases hold what it has, and a part with no more functions than k keeps its refined map.
    k_final = min(k_precise, bs.k, bt.k)
    if k_final > C.shape[0]:
        C, T = precise_map(T, bs, bt, src_op, tgt_op, k_start=C.shape[0], k_final=k_final, n_threads=options.n_jobs)
    else:
        bs, bt = sides.bs, sides.bt
    timings["precise"] = time.perf_counter() - t
    return C, T, dataclasses.replace(sides, bs=bs, bt=bt)
