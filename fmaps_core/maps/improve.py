"""Improving a given point map (§8.1): point map -> C in the first k eigenfunctions -> ICP -> point map.

Works for a map from any outside method. The exact nearest-neighbour search of §6.1 costs
n_t x n_s x k operations per point map, too slow at tens of thousands of vertices, so the ICP runs on
fixed vertex samples of both shapes (as Fast ZoomOut does), and the final, full point map goes through
:class:`_CellIndex`: nearest of a fixed set of source centres first, then exactly among the source
vertices of the neighbouring cells.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MapError, OptionError
from ..geometry.neighbors import nearest_neighbors
from ..spectral.basis import Basis
from .pointwise import fmap_from_pointwise
from .refine import procrustes, random_subset, sampled_rows

__all__ = ["improve_point_map"]


class _CellIndex:
    """Approximate nearest neighbours among mapped spectral points, for queries of the other shape.

    The points ``P`` (n, k) are the source's spectral coordinates; ``n_centres`` of them are fixed
    centres and every point belongs to the cell of its nearest centre. A query looks up its nearest
    centre among the mapped centres, then searches exactly among the points of that centre's
    ``n_near`` nearest cells (itself included). Centres must be denser than the shortest wavelength of
    the basis (about ten per eigenfunction), or the nearest centre is a matter of chance. Cells depend
    on the source only, so one index serves every C of an ICP; distances are taken between the mapped
    points, so a non-orthonormal C only makes the cells a little less tight.
    """

    def __init__(self, P, n_centres: int = 1000, n_near: int = 8, seed: int = 0, cell_dims: int = 30):
        n = len(P)
        self.exact = n <= 4 * n_centres  # small: one exact search is as cheap
        if self.exact:
            return
        self.centres = random_subset(np.random.default_rng(seed), n, n_centres)
        # Cells only group nearby points, so the leading ``cell_dims`` coordinates suffice and are much
        # cheaper; the search inside them uses all coordinates.
        d = min(cell_dims, P.shape[1])
        cell = nearest_neighbors(P[:, :d], P[self.centres, :d], "brute")
        Pc = P[self.centres].astype(np.float32)
        sq = np.einsum("ij,ij->i", Pc, Pc)
        D = sq[:, None] - 2.0 * (Pc @ Pc.T) + sq[None, :]
        near = np.argpartition(D, n_near - 1, axis=1)[:, :n_near]
        order = np.argsort(cell, kind="stable")
        bounds = np.searchsorted(cell[order], np.arange(len(self.centres) + 1))
        members = [order[bounds[c] : bounds[c + 1]] for c in range(len(self.centres))]
        self.candidates = [np.concatenate([members[j] for j in near[c]]) for c in range(len(self.centres))]

    def query(self, X, Y) -> np.ndarray:
        """Index of the (approximately) nearest row of Y (n, k), the mapped points, for every row of X."""
        if self.exact:
            return nearest_neighbors(X, Y, "brute")
        Y = np.asarray(Y, dtype=np.float32)
        X = np.asarray(X, dtype=np.float32)
        coarse = nearest_neighbors(X, Y[self.centres], "brute")
        y2 = np.einsum("ij,ij->i", Y, Y)
        out = np.empty(len(X), dtype=np.int64)
        order = np.argsort(coarse, kind="stable")
        for group in np.split(order, np.flatnonzero(np.diff(coarse[order])) + 1):
            cand = self.candidates[coarse[group[0]]]
            d = X[group] @ Y[cand].T  # |x - y|^2 = |x|^2 - 2 x.y + |y|^2, |x|^2 drops out of the argmin
            d *= -2.0
            d += y2[cand]
            out[group] = cand[np.argmin(d, axis=1)]
        return out


def improve_point_map(
    source_basis: Basis,
    target_basis: Basis,
    target_to_source: ArrayLike,
    k: int = 100,
    n_iter: int = 20,
    *,
    orthonormal: bool = False,
    n_samples: int = 1500,
    n_centres: int = 1000,
    n_near: int = 8,
) -> np.ndarray:
    """Improve a target_to_source point map of any origin through its functional map (the paper's §8.1).

    The point map becomes its functional map in the first ``k`` eigenfunctions (projection), then
    ``n_iter`` ICP steps alternate the point map of C and the C of that point map, and the last C gives
    the returned point map. The C step is the least-squares fit of the point map in both directions,
    averaged, or its nearest orthonormal matrix (the paper's §6.2 step), which keeps C a near-isometry
    and so loses accuracy between shapes that are not isometric (different people). Bases are used at
    unit area. The ICP runs on fixed vertex samples and the final map uses a cell index, so the cost
    grows slowly with the mesh size; subsets are fixed, so the result is deterministic.

    Parameters
    ----------
    source_basis, target_basis : Basis
        Bases of the two shapes.
    target_to_source : array_like of int, shape (n_target,)
        Map to improve: ``target_to_source[i]`` is the source vertex matched to target vertex i.
    k : int, optional
        Number of eigenfunctions, capped at the bases' size.
    n_iter : int, optional
        Maximum number of ICP steps (0: project and convert back only).
    orthonormal : bool, optional
        Replace each C by its nearest orthonormal matrix (§6.2).
    n_samples : int, optional
        Vertices per shape used inside the ICP.
    n_centres : int, optional
        Source centres of the cell index of the final point map.
    n_near : int, optional
        Nearest cells searched per query; the search is exact when the source has at most
        ``4 * n_centres`` vertices.

    Returns
    -------
    target_to_source : ndarray of int, shape (n_target,)
        The improved point map.

    Raises
    ------
    OptionError
        If a basis is not a Basis or an option is not a whole number in range.
    MapError
        If the point map is not integer, has the wrong length or indices outside the source.
    """
    for nm, b in (("source_basis", source_basis), ("target_basis", target_basis)):
        if not isinstance(b, Basis):
            raise OptionError(f"{nm} must be a fmaps_core.Basis, got {type(b).__name__}.")
    T = np.asarray(target_to_source)
    if T.size and not np.issubdtype(T.dtype, np.integer):
        raise MapError(f"target_to_source must hold whole vertex indices, got {T.dtype}.")
    for nm, v, lo in (("k", k, 1), ("n_iter", n_iter, 0), ("n_samples", n_samples, 1),
                      ("n_centres", n_centres, 1), ("n_near", n_near, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise OptionError(f"{nm} must be a whole number >= {lo}, got {v!r}.")
    k = int(min(k, source_basis.k, target_basis.k))
    bs = source_basis.truncate(k).scaled_to_unit_area()
    bt = target_basis.truncate(k).scaled_to_unit_area()
    C = fmap_from_pointwise(T, bs, bt)  # checks the map's length and index range

    # ICP (§6.2) on fixed vertex samples of both shapes, least squares weighted by the area each sample
    # stands for. Both directions, averaged, as in ZoomOut (Melzi et al. 2019): C^T approximates the
    # inverse of a near-isometric map, and one-sided updates drift.
    phi_s, ls_s = sampled_rows(bs, n_samples, k, seed=0)
    phi_t, ls_t = sampled_rows(bt, n_samples, k, seed=1)
    previous = None
    for _ in range(n_iter):
        T_ts = nearest_neighbors(phi_t, phi_s @ C.T, "brute")
        T_st = nearest_neighbors(phi_s, phi_t @ C, "brute")
        if previous is not None and np.array_equal(T_ts, previous[0]) and np.array_equal(T_st, previous[1]):
            break  # a fixed point: C would not change
        previous = (T_ts, T_st)
        C = 0.5 * (ls_t.solve(phi_s[T_ts], k) + ls_s.solve(phi_t[T_st], k).T)
        if orthonormal:
            C = procrustes(C)

    # The full point map: every target vertex against every source vertex.
    Y = bs.evecs.astype(np.float32) @ C.T.astype(np.float32)
    return _CellIndex(bs.evecs, n_centres, n_near, seed=4).query(bt.evecs, Y)
