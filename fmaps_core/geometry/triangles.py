"""Points on triangles: the closest point of a triangle to a point, and the faces around each vertex."""

from __future__ import annotations

import numpy as np

__all__ = ["closest_on_triangles", "incident_faces"]


def _dot(x, y):
    return (x * y).sum(axis=-1)


def closest_on_triangles(points, a, b, c):
    """The point of each triangle abc closest to a point, as barycentric coordinates.

    Only dot products are used, so the points may live in any dimension (3-D positions or spectral
    embeddings). The problem is convex: the optimum is the interior critical point of
    ``|a + s (b - a) + t (c - a) - p|^2`` when it lies in the triangle, else the best clamped point of
    the three edges. A degenerate triangle (collinear or coincident corners) has no interior point and
    is handled by its edges.

    Parameters
    ----------
    points : (..., d) array
        The query points.
    a, b, c : (..., d) arrays
        The triangles' corners; broadcast against ``points``.

    Returns
    -------
    barycentric : (..., 3) array
        Weights of a, b, c: non-negative, summing to 1.
    squared_distance : (...,) array
        Squared distance from each point to its closest point.
    """
    p, a, b, c = (np.asarray(x, dtype=float) for x in (points, a, b, c))
    e1, e2, d = b - a, c - a, p - a
    g11, g22, g12 = _dot(e1, e1), _dot(e2, e2), _dot(e1, e2)
    r1, r2, dd = _dot(e1, d), _dot(e2, d), _dot(d, d)

    def dist(s, t):
        return dd - 2 * (s * r1 + t * r2) + s * s * g11 + 2 * s * t * g12 + t * t * g22

    det = g11 * g22 - g12 * g12
    ok = det > 1e-12 * np.maximum(g11 * g22, 1e-300)
    safe = np.where(ok, det, 1.0)
    s_in, t_in = (g22 * r1 - g12 * r2) / safe, (g11 * r2 - g12 * r1) / safe
    inside = ok & (s_in >= 0) & (t_in >= 0) & (s_in + t_in <= 1)
    zero = np.zeros(np.broadcast(r1, r2).shape)
    tau = np.clip((r2 - r1 - g12 + g11) / np.maximum(g11 - 2 * g12 + g22, 1e-300), 0, 1)  # edge bc: b + tau (c - b)
    cands = [(np.where(inside, s_in, 0.0) + zero, np.where(inside, t_in, 0.0) + zero),
             (np.clip(r1 / np.maximum(g11, 1e-300), 0, 1) + zero, zero),  # edge ab
             (zero, np.clip(r2 / np.maximum(g22, 1e-300), 0, 1) + zero),  # edge ac
             (1 - tau + zero, tau + zero)]
    dists = np.stack([np.where(inside, dist(*cands[0]), np.inf)] + [dist(s, t) for s, t in cands[1:]])
    best = np.argmin(dists, axis=0)
    s = np.choose(best, [q[0] for q in cands])
    t = np.choose(best, [q[1] for q in cands])
    # The weight of a is 0 on edge bc exactly; elsewhere rounding can leave weights or the distance a hair
    # below zero, which callers that want a convex combination should not see.
    u = np.where(best == 3, 0.0, 1 - s - t)
    bary = np.maximum(np.stack([u, s, t], axis=-1), 0.0)
    return bary / bary.sum(axis=-1, keepdims=True), np.maximum(np.choose(best, dists), 0.0)


def incident_faces(faces, n_vertices: int):
    """The faces around each vertex, in compressed rows.

    Parameters
    ----------
    faces : (m, 3) integer array
    n_vertices : int

    Returns
    -------
    offsets : (n_vertices + 1,) integer array
        The faces of vertex v are ``face_ids[offsets[v]:offsets[v + 1]]``.
    face_ids : (3 m,) integer array
    """
    corner_vertex = np.asarray(faces, dtype=np.int64).ravel()
    order = np.argsort(corner_vertex, kind="stable")
    offsets = np.zeros(n_vertices + 1, dtype=np.int64)
    np.cumsum(np.bincount(corner_vertex, minlength=n_vertices), out=offsets[1:])
    return offsets, order // 3
