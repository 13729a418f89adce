"""Point-to-point maps from functional maps and back (§6.1), never with an n x n matrix in memory."""

from __future__ import annotations

import numpy as np

from .basis import Basis
from .errors import MapError

__all__ = ["nearest_neighbors", "pointwise_from_fmap", "fmap_from_pointwise"]

_BLOCK_ELEMENTS = 1 << 23  # distances held at once in the brute-force search (64 MiB of float64)


def nearest_neighbors(queries, points, method: str = "auto", n_threads: int = 1) -> np.ndarray:
    """Index of the nearest row of ``points`` for every row of ``queries`` (Euclidean).

    "brute" works in blocks with one matrix product each (BLAS), "kdtree" uses scipy's cKDTree;
    "auto" takes the tree in low dimension, where it wins, and blocks otherwise. ``n_threads`` > 1
    spreads the blocks over threads (the products release the GIL); the result is the same.
    """
    X = np.asarray(queries)
    Y = np.asarray(points)
    if X.shape[1] != Y.shape[1]:
        raise MapError(f"queries have dimension {X.shape[1]}, points {Y.shape[1]}.")
    if method == "auto":
        method = "kdtree" if X.shape[1] <= 8 else "brute"
    if method == "kdtree":
        from scipy.spatial import cKDTree  # imported here: it adds 50 ms to every start-up

        return cKDTree(Y).query(X, workers=-1)[1].astype(np.int64)
    if method != "brute":
        raise MapError(f"nearest-neighbour method must be 'auto', 'brute' or 'kdtree', got {method!r}.")
    Yf = Y.astype(np.float32)
    y2 = np.einsum("ij,ij->i", Yf, Yf)
    Yf *= -2.0  # exact (a power of two), and one pass over the distances fewer
    out = np.empty(len(X), dtype=np.int64)
    block = max(1, _BLOCK_ELEMENTS // max(len(Y), 1))
    if n_threads > 1 and len(X) > 256:
        block = min(block, -(-len(X) // n_threads))

    def run(s):
        # |x - y|^2 = |x|^2 - 2 x.y + |y|^2; |x|^2 is constant per row and drops out of the argmin.
        d = X[s : s + block].astype(np.float32) @ Yf.T
        d += y2
        out[s : s + block] = np.argmin(d, axis=1)

    starts = range(0, len(X), block)
    if n_threads > 1 and len(starts) > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(n_threads) as pool:
            list(pool.map(run, starts))
    else:
        for s in starts:
            run(s)
    return out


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
