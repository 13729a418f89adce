"""Per-face differential geometry on triangle meshes: areas, normals, gradients, face averages."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["face_normals", "gradient_matrix", "face_average_matrix"]


def _corners(vertices, faces):
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    return v0, v1, v2


def face_normals(vertices, faces):
    """Unit face normals (m, 3) and face areas (m,); zero-area faces get a zero normal."""
    v0, v1, v2 = _corners(vertices, faces)
    cr = np.cross(v1 - v0, v2 - v0)
    dbl = np.linalg.norm(cr, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(dbl[:, None] > 0, cr / dbl[:, None], 0.0)
    return n, 0.5 * dbl


def gradient_matrix(vertices, faces):
    """Sparse (3m, n) matrix G with G @ f = per-face gradient of the piecewise-linear f, stacked x|y|z.

    On face t with unit normal N and area A, grad f = sum_i f_i (N x e_i) / (2A), e_i the edge
    opposite corner i taken counter-clockwise.
    """
    n_v = len(vertices)
    m = len(faces)
    normals, areas = face_normals(vertices, faces)
    v0, v1, v2 = _corners(vertices, faces)
    edges = (v2 - v1, v0 - v2, v1 - v0)  # opposite corners 0, 1, 2
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(areas > 0, 1.0 / (2.0 * areas), 0.0)
    rows, cols, vals = [], [], []
    for corner, e in enumerate(edges):
        g = np.cross(normals, e) * inv[:, None]  # (m, 3)
        for axis in range(3):
            rows.append(axis * m + np.arange(m))
            cols.append(faces[:, corner])
            vals.append(g[:, axis])
    return sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * m, n_v)
    )


def face_average_matrix(n_vertices, faces):
    """Sparse (m, n) matrix averaging the three corner values of each face."""
    m = len(faces)
    rows = np.repeat(np.arange(m), 3)
    return sp.csr_matrix((np.full(3 * m, 1.0 / 3.0), (rows, faces.ravel())), shape=(m, n_vertices))
