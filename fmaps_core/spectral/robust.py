"""A Laplacian for non-manifold and badly triangulated meshes (Sharp & Crane 2020), in numpy/scipy.

"A Laplacian for Nonmanifold Triangle Meshes": the cotangent Laplacian of the intrinsic Delaunay
triangulation of the mesh's tufted cover.

1. Tufted cover (§4.1): every face gets a front and a back copy; around each edge the copies are glued in
   the angular order of the faces about that edge, so every edge has exactly two sides. A manifold mesh
   becomes two copies of itself (open boundaries glued front to back, i.e. natural Neumann conditions).
2. Mollification (§4.5): all edge lengths grow by the smallest epsilon that makes every triangle satisfy
   the triangle inequality with margin delta, so zero-area faces get a well-defined geometry.
3. Intrinsic Delaunay (§3.2, §4.2): edge flips on the edge-length mesh until every edge is Delaunay
   (opposite angles sum to at most pi); the cotangent weights are then all non-negative (Bobenko &
   Springborn 2007), so the operator is a positive semi-definite M-matrix.
Both copies contribute, so the stiffness and mass are halved at the end.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .cotangent import mass_from_corners, weights_from_cotangents
from .delaunay import corner_cotangents, intrinsic_delaunay

__all__ = ["robust_laplacian", "tufted_cover", "intrinsic_delaunay"]

_BACK_CORNER = (2, 1, 0)  # back copy (v0, v2, v1): the halfedge of front corner c is back corner 2 - c


def tufted_cover(vertices: ArrayLike, faces: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Build the halfedge connectivity of the tufted cover (§4.1).

    Copy 2f of face f is (v0, v1, v2), copy 2f+1 is (v0, v2, v1); halfedge 3t + c of copy t runs from
    corner c to corner c+1. Around an edge {a, b} (a < b) the faces are sorted by angle about a->b; the
    side of face f_i facing f_{i+1} (its copy running a->b) is glued to the side of f_{i+1} facing f_i
    (its copy running b->a), which keeps the cover consistently oriented.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like of int, shape (m, 3)
        Faces without a repeated vertex.

    Returns
    -------
    tris : ndarray of int, shape (2m, 3)
        Vertices of the cover's triangles.
    twin : ndarray of int, shape (6m,)
        ``twin[h]`` is the halfedge glued to halfedge h (an involution).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    m = len(f)
    tris = np.empty((2 * m, 3), np.int64)
    tris[0::2] = f
    tris[1::2] = f[:, [0, 2, 1]]
    corner = np.tile(np.arange(3), m)
    face = np.repeat(np.arange(m), 3)
    src = f[face, corner]
    dst = f[face, (corner + 1) % 3]
    opp = f[face, (corner + 2) % 3]
    h_front = 6 * face + corner
    h_back = 6 * face + 3 + np.take(_BACK_CORNER, corner)
    forward = src < dst  # the front copy runs a->b
    a, b = np.minimum(src, dst), np.maximum(src, dst)
    h_ab = np.where(forward, h_front, h_back)
    h_ba = np.where(forward, h_back, h_front)
    key = a * (int(b.max()) + 1) + b
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    new_edge = np.r_[True, key_s[1:] != key_s[:-1]]
    start = np.flatnonzero(new_edge)
    group = np.cumsum(new_edge) - 1
    size = np.diff(np.r_[start, len(order)])
    # Order the faces of each edge by angle about it, in a frame fixed per edge by its first face. One or
    # two faces glue the same way in any order, so only non-manifold edges need the angles.
    many = np.flatnonzero(size[group] > 2)
    if many.size:
        fm, g = order[many], group[many]
        e = v[b[fm]] - v[a[fm]]
        e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-300)
        u = v[opp[fm]] - v[a[fm]]
        u -= (u * e).sum(1, keepdims=True) * e
        first = np.searchsorted(many, start[g])  # the edge's first face, within this subset
        x = u[first]
        y = np.cross(e, x)
        angle = np.arctan2((u * y).sum(1), (u * x).sum(1))
        order[many] = fm[np.lexsort((angle, g))]  # by edge, then by angle about it
    pos = np.arange(len(order)) - start[group]
    nxt = start[group] + (pos + 1) % size[group]
    twin = np.empty(6 * m, np.int64)
    twin[h_ab[order]] = h_ba[order[nxt]]
    twin[h_ba[order[nxt]]] = h_ab[order]
    return tris, twin


def robust_laplacian(vertices: ArrayLike, faces: ArrayLike, mass: str = "voronoi", n_vertices: int | None = None,
                     mollify: float = 1e-5, return_info: bool = False) -> tuple:
    """Stiffness (sparse, PSD, non-negative edge weights) and lumped mass of the tufted intrinsic Delaunay mesh.

    Faces with a repeated vertex are dropped (they have no area); zero-area faces with three distinct
    vertices are kept and mollified. Both copies of the cover contribute, so stiffness and mass are
    halved; the mass sums to the (mollified) area of the mesh.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like of int, shape (m, 3)
    mass : {"voronoi", "barycentric"}, optional
        Lumped mass of the intrinsic triangles.
    n_vertices : int, optional
        Size of the operator (default ``len(vertices)``).
    mollify : float, optional
        Mollification margin delta relative to the mean edge length (§4.5).
    return_info : bool, optional
        Also return a dict with the number of flips, the mollification epsilon and the cover size.

    Returns
    -------
    L : scipy.sparse.csc_matrix, shape (n_vertices, n_vertices)
    mass : ndarray, shape (n_vertices,)
    info : dict
        Only with ``return_info=True``: keys "flips", "mollify_epsilon", "cover_triangles".
    """
    import scipy.sparse as sp

    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n = len(v) if n_vertices is None else n_vertices
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    tris, twin = tufted_cover(v, f)
    side = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2)  # side c of a face: corner c -> c+1
    h_len = np.empty((2 * len(f), 3))  # halfedge 3t + c of the cover; the back copy runs v0->v2->v1
    h_len[0::2], h_len[1::2] = side, side[:, ::-1]
    # Mollification: smallest eps with l_a + l_b - l_c >= delta in every triangle after l += eps.
    delta = mollify * float(h_len.mean()) if h_len.size else 0.0
    slack = h_len.sum(axis=1, keepdims=True) - 2.0 * h_len  # l_a + l_b - l_c for each side c
    eps = max(0.0, float((delta - slack).max())) if slack.size else 0.0
    h_len = (h_len + eps).ravel()
    tris, h_len, flips, twin = intrinsic_delaunay(tris, twin, h_len)
    H = h_len.reshape(-1, 3)
    # Side c runs corner c -> c+1, so it is opposite corner c+2; reorder to "opposite corner i".
    opp = H[:, [1, 2, 0]]
    cot, area = corner_cotangents(opp[:, 0], opp[:, 1], opp[:, 2])
    W = weights_from_cotangents(tris, cot, n)
    L = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W) * 0.5
    m = 0.5 * mass_from_corners(tris, cot, opp**2, area, mass, n)
    if return_info:
        return L.tocsc(), m, {"flips": flips, "mollify_epsilon": eps, "cover_triangles": len(tris)}
    return L.tocsc(), m
