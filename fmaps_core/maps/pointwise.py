"""Point-to-point maps from functional maps and back (§6.1), never with an n x n matrix in memory."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MapError
from ..geometry.neighbors import nearest_neighbors
from ..spectral.basis import Basis

__all__ = ["pointwise_from_fmap", "fmap_from_pointwise"]

def pointwise_from_fmap(C: ArrayLike, source_basis: Basis, target_basis: Basis, method: str = "auto",
                        n_threads: int = 1) -> np.ndarray:
    """Convert a functional map to a point map: nearest neighbours in the spectral embedding (§6.1).

    The delta function at source vertex j has target coefficients C Phi_s[j]^T; target vertex i is
    matched to the source vertex whose image C Phi_s[j]^T is nearest to its own delta Phi_t[i]^T.
    Only the leading ``k_source`` and ``k_target`` eigenfunctions of the bases are used.

    Parameters
    ----------
    C : array_like, shape (k_target, k_source)
        Functional map; target coefficients are ``C @ a`` for source coefficients ``a``.
    source_basis, target_basis : Basis
        Bases of the two shapes, with at least ``k_source`` and ``k_target`` functions.
    method : {"auto", "brute", "clusters", "kdtree"}, optional
        Nearest-neighbour search, see :func:`~fmaps_core.geometry.neighbors.nearest_neighbors`.
    n_threads : int, optional
        Threads for the products of the search; the result does not depend on it.

    Returns
    -------
    target_to_source : ndarray of int, shape (n_target,)
        ``target_to_source[i]`` is the source vertex matched to target vertex i; a source function
        ``f`` pulls back to the target as ``f[target_to_source]``.

    Raises
    ------
    MapError
        If C is larger than the bases.
    """
    C = np.asarray(C, float)
    kt, ks = C.shape
    if kt > target_basis.k or ks > source_basis.k:
        raise MapError(f"C is {kt}x{ks} but the bases have {target_basis.k} (target) and {source_basis.k} (source) functions.")
    return nearest_neighbors(target_basis.evecs[:, :kt], source_basis.evecs[:, :ks] @ C.T, method, n_threads)


def fmap_from_pointwise(target_to_source: ArrayLike, source_basis: Basis, target_basis: Basis,
                        k_source: int | None = None, k_target: int | None = None) -> np.ndarray:
    """Convert a point map to a functional map by projection: C = Phi_t^T M_t Phi_s[T].

    Each source eigenfunction is pulled back to the target through the point map and projected onto
    the target basis (mass-weighted least squares), which is the functional map the point map induces.

    Parameters
    ----------
    target_to_source : array_like of int, shape (n_target,)
        ``target_to_source[i]`` is the source vertex matched to target vertex i.
    source_basis, target_basis : Basis
        Bases of the two shapes.
    k_source, k_target : int, optional
        Number of source and target functions (default: all of each basis).

    Returns
    -------
    C : ndarray, shape (k_target, k_source)
        Functional map with target coefficients ``C @ a`` for source coefficients ``a``.

    Raises
    ------
    MapError
        If the point map has the wrong length or indices outside the source, or a size is invalid.
    """
    T = np.asarray(target_to_source)
    if T.shape != (target_basis.n_vertices,):
        raise MapError(f"target_to_source must have one entry per target vertex ({target_basis.n_vertices}), "
                       f"got shape {T.shape}.")
    if T.min() < 0 or T.max() >= source_basis.n_vertices:
        raise MapError(f"target_to_source holds indices outside the source (0..{source_basis.n_vertices - 1}).")
    ks = source_basis.k if k_source is None else k_source
    kt = target_basis.k if k_target is None else k_target
    for nm, k in (("k_source", ks), ("k_target", kt)):
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise MapError(f"{nm} must be a positive whole number, got {k!r}.")
    if ks > source_basis.k or kt > target_basis.k:
        raise MapError(f"asked for a {kt}x{ks} map but the bases have {target_basis.k} (target) "
                       f"and {source_basis.k} (source) functions.")
    return target_basis.project(source_basis.evecs[T, :ks], kt)
