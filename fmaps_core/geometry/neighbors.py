"""Nearest neighbours between point sets in any dimension, in blocks (never an n x m matrix at once)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MapError

__all__ = ["nearest_neighbors"]

_BLOCK_ELEMENTS = 1 << 23  # distances held at once in the brute-force search (64 MiB of float64)
_BLOCK_ROWS = 1024  # queries per block at most, whatever n_threads, so that threads have blocks to share


def nearest_neighbors(queries: ArrayLike, points: ArrayLike, method: str = "auto", n_threads: int = 1) -> np.ndarray:
    """Find the nearest row of ``points`` for every row of ``queries`` (Euclidean).

    The brute-force search works in float32 blocks with one matrix product each (BLAS), so memory stays
    bounded whatever the sizes.

    Parameters
    ----------
    queries : array_like, shape (q, d)
    points : array_like, shape (p, d)
    method : {"auto", "brute", "kdtree"}, optional
        "brute": blocks of matrix products; "kdtree": scipy's cKDTree; "auto": the tree in low
        dimension (d <= 8), where it wins, blocks otherwise.
    n_threads : int, optional
        Threads for "brute" (the products release the GIL); the result is the same with any number.

    Returns
    -------
    ndarray of int, shape (q,)
        Row of ``points`` nearest to each query.

    Raises
    ------
    MapError
        If the dimensions differ or ``method`` is unknown.
    """
    X = np.asarray(queries)
    Y = np.asarray(points)
    if X.shape[1] != Y.shape[1]:
        raise MapError(f"queries have dimension {X.shape[1]}, points {Y.shape[1]}.")
    if method == "auto":
        method = "kdtree" if X.shape[1] <= 8 else "brute"
    if method == "kdtree":
        from scipy.spatial import cKDTree  # imported here: slow to import, and only this branch needs it

        return cKDTree(Y).query(X, workers=-1)[1].astype(np.int64)
    if method != "brute":
        raise MapError(f"nearest-neighbour method must be 'auto', 'brute' or 'kdtree', got {method!r}.")
    Yf = Y.astype(np.float32)
    y2 = np.einsum("ij,ij->i", Yf, Yf)
    Yf *= -2.0  # exact (a power of two), and one pass over the distances fewer
    out = np.empty(len(X), dtype=np.int64)
    # The blocks never depend on n_threads: float32 products round differently with the row count of
    # the product (BLAS picks kernels by shape), and a near-tie could then pick another point.
    block = max(1, min(_BLOCK_ELEMENTS // max(len(Y), 1), _BLOCK_ROWS))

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
