"""Stage 5 of the direct pipeline: the chosen map refined to size k, and its point map (§6)."""

from __future__ import annotations

import numpy as np

from ..maps.pointwise import pointwise_from_fmap
from ..maps.refine import icp, zoomout
from .options import MatchOptions
from .sides import Sides

__all__ = ["grow", "padded", "refined"]


def grow(candidate, sides: Sides, options: MatchOptions, n_threads: int | None = None) -> tuple:
    """ZoomOut of a candidate's start to size k: (C of shape (k, k), target_to_source).

    The start is grown to k_orient one band at a time, then to k in steps of zoomout_step with
    n_samples vertices: finer than going on from the candidate's cheap k_select map. ``n_threads`` for the
    nearest-neighbour searches (default options.n_jobs); the result does not depend on it.
    """
    r = options.refine
    C = zoomout(candidate["C0"], sides.bs, sides.bt, k_final=sides.k_orient, n_samples=500, point_map=False)
    return zoomout(C, sides.bs, sides.bt, k_final=sides.k, step=r.zoomout_step, n_samples=r.n_samples,
                   n_threads=options.n_jobs if n_threads is None else n_threads)


def padded(C, k: int) -> np.ndarray:
    """C as the leading block of a (k, k) matrix, zeros elsewhere.

    The same point map (the extra target coordinates add the same distance to every source vertex) and the
    same transfer of the first functions.
    """
    out = np.zeros((k, k))
    out[: C.shape[0], : C.shape[1]] = C
    return out


def refined(candidate, sides: Sides, options: MatchOptions) -> tuple:
    """The chosen candidate's (C of shape (k, k), target_to_source) by ``options.refine.refine``.

    ZoomOut from its start, spectral ICP at size k from its point map, or ("none") its k_select map as it is.
    """
    r = options.refine
    if r.refine == "zoomout":
        return grow(candidate, sides, options)
    C = padded(candidate["C"], sides.k)
    if r.refine == "icp":
        return icp(C, sides.bs, sides.bt, n_iter=r.icp_iterations)
    return C, pointwise_from_fmap(C, sides.bs, sides.bt, n_threads=options.n_jobs)
