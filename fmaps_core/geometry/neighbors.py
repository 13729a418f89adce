"""Nearest neighbours between point sets in any dimension, in blocks (never an n x m matrix at once)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MapError

__all__ = ["nearest_neighbors"]

_BLOCK_ELEMENTS = 1 << 23  # distances held at once in the brute-force search (64 MiB of float64)
_BLOCK_ROWS = 1024  # queries per block at most, whatever n_threads, so that threads have blocks to share
# "auto" searches by clusters from this many points on (measured: one product is as fast at 7k points, the
# clusters 3x faster at 28k); CENTRES_PER_ROOT x sqrt(points) centres balance the centre distances against
# the searches within the clusters (4, 8 and 16 took 1.41, 1.18 and 2.05 s on 28k x 28k x 100).
_CLUSTER_POINTS = 16384
_CENTRES_PER_ROOT = 8
_QUERY_BLOCK = 4096  # queries whose centre distances and clusters are held at once in the clustered search


def nearest_neighbors(queries: ArrayLike, points: ArrayLike, method: str = "auto", n_threads: int = 1) -> np.ndarray:
    """Find the nearest row of ``points`` for every row of ``queries`` (Euclidean).

    The brute-force and clustered searches work in float32 blocks with one matrix product each (BLAS), so
    memory stays bounded whatever the sizes.

    Parameters
    ----------
    queries : array_like, shape (q, d)
    points : array_like, shape (p, d)
    method : {"auto", "brute", "clusters", "kdtree"}, optional
        "brute": blocks of matrix products; "clusters": the same products, only against the clusters of
        points that can hold a query's nearest (the same points up to float32 ties, see
        :func:`_clustered`); "kdtree": scipy's cKDTree; "auto": the tree in low dimension (d <= 8), where it
        wins, clusters from 16384 points on, blocks otherwise.
    n_threads : int, optional
        Threads for "brute" and "clusters" (the products release the GIL); the result is the same with any
        number.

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
        method = "kdtree" if X.shape[1] <= 8 else "clusters" if len(Y) >= _CLUSTER_POINTS else "brute"
    if method == "kdtree":
        from scipy.spatial import cKDTree  # imported here: slow to import, and only this branch needs it

        return cKDTree(Y).query(X, workers=-1)[1].astype(np.int64)
    if method == "clusters":
        return _clustered(X, Y, n_threads)
    if method != "brute":
        raise MapError(f"nearest-neighbour method must be 'auto', 'brute', 'clusters' or 'kdtree', got {method!r}.")
    Xa, Ya, _ = _float32_terms(X, Y)
    out = np.empty(len(X), dtype=np.int64)
    # The blocks never depend on n_threads: float32 products round differently with the row count of
    # the product (BLAS picks kernels by shape), and a near-tie could then pick another point.
    block = max(1, min(_BLOCK_ELEMENTS // max(len(Y), 1), _BLOCK_ROWS))
    _each(lambda s: _nearest_among(Xa, Ya, np.arange(s, min(s + block, len(X))), out), range(0, len(X), block),
          n_threads)
    return out


def _float32_terms(X, Y):
    """([X, 1], [-2 Y, |Y|^2], |Y|^2) in float32: one product of the first two is |x - y|^2 - |x|^2.

    |x|^2 is constant per query and drops out of the argmin; -2 is exact (a power of two); the column of
    ones carries |y|^2 into the product, so no pass over the distances adds it (10-20% of a search).
    """
    Yf = np.asarray(Y, dtype=np.float32)
    y2 = np.einsum("ij,ij->i", Yf, Yf)
    Ya = np.empty((len(Yf), Yf.shape[1] + 1), dtype=np.float32)
    np.multiply(Yf, -2.0, out=Ya[:, :-1])
    Ya[:, -1] = y2
    Xa = np.empty((len(X), Yf.shape[1] + 1), dtype=np.float32)
    Xa[:, :-1] = X
    Xa[:, -1] = 1.0
    return Xa, Ya, y2


def _nearest_among(Xa, Ya, rows, out, cand=None):
    """out[rows] = the nearest of the points ``cand`` (None: all) to those queries, one product per block of rows."""
    P = Ya if cand is None else Ya[cand]
    step = max(1, _BLOCK_ELEMENTS // max(len(P), 1))
    for s in range(0, len(rows), step):
        r = rows[s : s + step]
        best = np.argmin(Xa[r] @ P.T, axis=1)
        out[r] = best if cand is None else cand[best]


def _each(run, jobs, n_threads):
    """run(job) for every job, in n_threads threads (the products release the GIL)."""
    if n_threads > 1 and len(jobs) > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(n_threads) as pool:
            list(pool.map(run, jobs))
    else:
        for job in jobs:
            run(job)


def _centre_distances(P, p2, centres, c2):
    """Distances of the rows of P to every centre (float32, as the search's products); p2, c2: their |.|^2."""
    d = P @ (-2.0 * centres.T)
    d += c2
    d += p2[:, None]
    return np.sqrt(np.maximum(d, 0.0))


def _clustered(X, Y, n_threads):
    """The brute-force search restricted by the triangle inequality: the same nearest points, fewer products.

    Points are split into clusters around centres taken at evenly spaced rows of Y (each point joins its
    nearest centre; each centre its own cluster), of radius r. A query's nearest point is no farther than its
    nearest centre (itself a point), at distance u, so only clusters with |query - centre| - r <= u can hold it;
    the comparison allows for the float32 rounding of the three distances. Queries of one block of rows that
    share a nearest centre are searched together, among the union of their clusters. A block whose clusters
    would leave over half of the products is searched by the plain products. On a map's spectral embeddings
    (smooth on the surface) about 3% of the products remain at 28k points.
    """
    Xa, Ya, y2 = _float32_terms(X, Y)
    Xf = Xa[:, :-1]  # the queries and the points themselves, for the centres and radii
    Yf = np.asarray(Y, dtype=np.float32)
    out = np.empty(len(X), dtype=np.int64)
    if not len(X):
        return out
    n_centres = int(min(len(Y), _CENTRES_PER_ROOT * np.sqrt(len(Y))))
    at = np.linspace(0, len(Y) - 1, n_centres).astype(np.int64)
    centres = Yf[at]
    c2 = np.einsum("ij,ij->i", centres, centres)
    # float32 distances are off by up to about sqrt(d eps (|x|^2 + |y|^2)) (cancellation in the expansion).
    slack = np.float32(np.sqrt(8 * Yf.shape[1] * np.finfo(np.float32).eps))
    cluster = np.empty(len(Y), dtype=np.int64)
    # Each point joins its nearest centre: the argmin of |c|^2 - 2 y.c, one product of the points as queries
    # against the centres, no pass over the distances (any assignment is correct: the radii are measured).
    Pa, Ca, _ = _float32_terms(Yf, centres)
    for s in range(0, len(Y), _BLOCK_ROWS):
        cluster[s:s + _BLOCK_ROWS] = np.argmin(Pa[s:s + _BLOCK_ROWS] @ Ca.T, axis=1)
    cluster[at] = np.arange(n_centres)  # a duplicate row may round nearer to another copy: no cluster stays empty
    radius = np.zeros(n_centres, dtype=np.float32)
    np.maximum.at(radius, cluster, np.linalg.norm(Yf - centres[cluster], axis=1))
    radius += slack * np.sqrt(y2.max() + c2.max())
    order = np.argsort(cluster, kind="stable")
    bounds = np.searchsorted(cluster[order], np.arange(n_centres + 1))
    sizes = np.diff(bounds)

    def run_block(s):
        rows = np.arange(s, min(s + _QUERY_BLOCK, len(X)))
        x2 = np.einsum("ij,ij->i", Xf[rows], Xf[rows])
        d = _centre_distances(Xf[rows], x2, centres, c2)
        nearest = np.argmin(d, axis=1)
        margin = slack * np.sqrt(x2 + c2.max())
        reach = d[np.arange(len(rows)), nearest] + 2 * margin  # u, and the rounding of u and of |x - c|
        d -= radius  # lower bounds of the distance to any point of each cluster (radius with its rounding)
        may_hold = d <= reach[:, None]
        q_order = np.argsort(nearest, kind="stable")
        groups = np.split(q_order, np.flatnonzero(np.diff(nearest[q_order])) + 1)
        held = [np.flatnonzero(may_hold[g].any(axis=0)) for g in groups]
        if sum(len(g) * sizes[h].sum() for g, h in zip(groups, held, strict=True)) > 0.5 * len(rows) * len(Y):
            _nearest_among(Xa, Ya, rows, out)  # the bounds prune little here (points in no surface-like order)
            return
        for g, h in zip(groups, held, strict=True):
            _nearest_among(Xa, Ya, rows[g], out, np.concatenate([order[bounds[c] : bounds[c + 1]] for c in h]))

    _each(run_block, range(0, len(X), _QUERY_BLOCK), n_threads)
    return out
