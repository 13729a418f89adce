"""Per-face differential geometry on triangle meshes: areas, normals, gradients, face averages."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["face_normals", "gradient_matrix", "face_average_matrix"]


def _corners(vertices, faces):
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    return v0, v1, v2


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Compute unit face normals and face areas.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
    faces : ndarray of int, shape (m, 3)
        Normals follow the winding (right-hand rule).

    Returns
    -------
    normals : ndarray, shape (m, 3)
        Zero for zero-area faces.
    areas : ndarray, shape (m,)
    """
    v0, v1, v2 = _corners(vertices, faces)
    cr = np.cross(v1 - v0, v2 - v0)
    dbl = np.linalg.norm(cr, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(dbl[:, None] > 0, cr / dbl[:, None], 0.0)
    return n, 0.5 * dbl


def gradient_matrix(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Build the per-face gradient operator of piecewise-linear vertex functions.

    On face t with unit normal N and area A, grad f = sum_i f_i (N x e_i) / (2A), e_i the edge
    opposite corner i taken counter-clockwise. Zero-area faces get a zero gradient.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
    faces : ndarray of int, shape (m, 3)

    Returns
    -------
    G : scipy.sparse.csr_matrix, shape (3m, n)
        ``(G @ f).reshape(3, m)`` holds the x, y and z components of the gradient on each face.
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


def face_average_matrix(n_vertices: int, faces: np.ndarray) -> sp.csr_matrix:
    """Build the matrix that averages the three corner values of each face.

    Parameters
    ----------
    n_vertices : int
    faces : ndarray of int, shape (m, 3)

    Returns
    -------
    scipy.sparse.csr_matrix, shape (m, n_vertices)
    """
    m = len(faces)
    rows = np.repeat(np.arange(m), 3)
    return sp.csr_matrix((np.full(3 * m, 1.0 / 3.0), (rows, faces.ravel())), shape=(m, n_vertices))
