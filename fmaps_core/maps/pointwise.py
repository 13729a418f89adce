"""Point-to-point maps from functional maps and back (§6.1), never with an n x n matrix in memory."""

from __future__ import annotations

import numpy as np

from ..spectral.basis import Basis
from ..errors import MapError

from ..geometry.neighbors import nearest_neighbors

__all__ = ["pointwise_from_fmap", "fmap_from_pointwise"]

def pointwise_from_fmap(C, source_basis: Basis, target_basis: Basis, method: str = "auto", n_threads: int = 1) -> np.ndarray:
    """target_to_source point map of a functional map C (k_t x k_s), as in §6.1.

    The delta function at source vertex j has target coefficients C Phi_s[j]^T; target vertex i is
    matched to the source vertex whose image C Phi_s[j]^T is nearest to its own delta Phi_t[i]^T.
    """
    C = np.asarray(C, float)
    kt, ks = C.shape
    if kt > target_basis.k or ks > source_basis.k:
        raise MapError(f"C is {kt}x{ks} but the bases have {target_basis.k} (target) and {source_basis.k} (source) functions.")
    return nearest_neighbors(target_basis.evecs[:, :kt], source_basis.evecs[:, :ks] @ C.T, method, n_threads)


def fmap_from_pointwise(target_to_source, source_basis: Basis, target_basis: Basis, k_source=None, k_target=None) -> np.ndarray:
    """Functional map of a point map by projection: C = Phi_t^T M_t Phi_s[T] (k_t x k_s)."""
    T = np.asarray(target_to_source)
    if T.shape != (target_basis.n_vertices,):
        raise MapError(f"target_to_source must have one entry per target vertex ({target_basis.n_vertices}), got shape {T.shape}.")
    if T.min() < 0 or T.max() >= source_basis.n_vertices:
        raise MapError(f"target_to_source holds indices outside the source (0..{source_basis.n_vertices - 1}).")
    ks = source_basis.k if k_source is None else k_source
    kt = target_basis.k if k_target is None else k_target
    for nm, k in (("k_source", ks), ("k_target", kt)):
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise MapError(f"{nm} must be a positive whole number, got {k!r}.")
    if ks > source_basis.k or kt > target_basis.k:
        raise MapError(f"asked for a {kt}x{ks} map but the bases have {target_basis.k} (target) and {source_basis.k} (source) functions.")
    return target_basis.project(source_basis.evecs[T, :ks], kt)
