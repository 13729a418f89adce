"""Large meshes: matched on geodesic-Voronoi proxies (see proxy.py) and the map lifted to every vertex."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..geometry.mesh import Mesh
from .holes import closed_match
from .options import MatchOptions
from .pipeline import match_direct
from .progress import StageProgress
from .proxy import lift_basis, lift_point_map, proxies
from .result import Match

__all__ = ["match_single", "match_proxy"]

# Shares of a proxy match taken by building the proxies and by lifting the map (measured at 110k-128k vertices).
PROXY_SHARE = 0.25
LIFT_SHARE = 0.1


def match_single(src: Mesh, tgt: Mesh, options: MatchOptions, landmarks=None, regions=None, source_basis=None,
                 target_basis=None, progress: StageProgress | None = None) -> Match:
    """Match two single-part meshes: through proxies when either is large, else directly.

    Large means more than ``options.proxy.proxy_above`` vertices; holes are closed for the match (holes.py).
    ``progress``: see :mod:`.progress`.
    """
    return closed_match(lambda s, t, lm, rg, bs, bt: _match_single(s, t, options, lm, rg, bs, bt, progress),
                        src, tgt, landmarks, regions, source_basis, target_basis)


def _match_single(src, tgt, options, landmarks, regions, source_basis, target_basis, progress) -> Match:
    above = options.proxy.proxy_above
    if above is not None and max(src.n_vertices, tgt.n_vertices) > above:
        return match_proxy(src, tgt, options, landmarks, regions, progress)
    return match_direct(src, tgt, options, landmarks, regions, source_basis, target_basis, progress)


def match_proxy(src: Mesh, tgt: Mesh, options: MatchOptions, landmarks=None, regions=None,
                progress: StageProgress | None = None) -> Match:
    """:func:`fmaps_core.match` through proxies for the meshes above ``options.proxy.proxy_above`` vertices.

    Landmarks and regions are carried to the proxies.
    """
    progress = progress or StageProgress()
    progress("proxy", 0.0)
    t0 = time.perf_counter()
    p = options.proxy
    above, size = p.proxy_above, p.proxy_vertices
    ps, pt, shared = proxies(src, tgt, size, above, p.proxy_shared, options.n_jobs)
    t_proxy = time.perf_counter() - t0
    inner_options = replace(options, proxy=replace(p, proxy_above=None))
    lm = landmarks
    if lm is not None and len(lm):
        lm = np.asarray(lm, dtype=np.int64)
        lm = np.column_stack([ps.cluster[lm[:, 0]] if ps else lm[:, 0], pt.cluster[lm[:, 1]] if pt else lm[:, 1]])
    if regions is not None and len(regions):
        regions = [(_region(rs, ps, src.n_vertices), _region(rt, pt, tgt.n_vertices)) for rs, rt in regions]
    inner = match_direct(ps.mesh if ps else src, pt.mesh if pt else tgt, inner_options, lm, regions,
                         progress=progress.within(PROXY_SHARE, 1.0 - LIFT_SHARE))
    progress("lift", 1.0 - LIFT_SHARE)
    t1 = time.perf_counter()
    T = lift_point_map(inner.target_to_source, src, ps, tgt, pt)
    bs = lift_basis(inner.source_basis, ps, src)
    bt = lift_basis(inner.target_basis, pt, tgt)
    info = dict(inner.info)
    info.update(
        source=src.name, target=tgt.name, source_vertices=src.n_vertices, target_vertices=tgt.n_vertices, proxy_above=above,
        proxy={"source_vertices": ps.mesh.n_vertices if ps else None, "target_vertices": pt.mesh.n_vertices if pt else None,
               "proxy_vertices": size, "proxy_above": above, "shared": shared,
               "note": f"matched on vertex-clustering proxies (meshes above {above} vertices"
                       + ("; one for both, as they share their connectivity" if shared else "") + "), lifted barycentrically"},
    )
    timings = dict(inner.timings, proxy=t_proxy, lift=time.perf_counter() - t1)
    timings["total"] = time.perf_counter() - t0
    return Match(inner.C, T, bs, bt, timings=timings, info=info)


def _region(r, proxy, n):
    mask = np.zeros(n, dtype=bool)
    mask[np.asarray(r)] = True
    if proxy is None:
        return mask
    share = np.bincount(proxy.cluster, mask, minlength=proxy.mesh.n_vertices) / np.maximum(
        np.bincount(proxy.cluster, minlength=proxy.mesh.n_vertices), 1)
    return share >= 0.5
