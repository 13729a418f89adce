"""Cotangent weights and lumped masses of a triangle mesh: the pieces of the discrete Laplacian (§5.1)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import OptionError

__all__ = ["cotangent_weights", "weights_from_cotangents", "mass_vector", "mass_from_corners", "half_cotangents"]


def half_cotangents(vertices: np.ndarray, faces: np.ndarray) -> tuple:
    """Cotangents of the three corner angles of every face, with doubled areas and edge vectors.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
    faces : ndarray of int, shape (m, 3)

    Returns
    -------
    cot : ndarray, shape (m, 3)
        Cotangent of the angle at corner i; 0 on zero-area faces.
    doubled_area : ndarray, shape (m,)
    edges : tuple of three ndarray, shape (m, 3)
        Edge vectors opposite corners 0, 1, 2.
    """
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    e0, e1, e2 = v2 - v1, v0 - v2, v1 - v0  # edge opposite corner i
    dbl = np.linalg.norm(np.cross(e1, e2), axis=1)
    safe = np.where(dbl > 0, dbl, 1.0)
    cot = np.stack(
        [-(e1 * e2).sum(1) / safe, -(e2 * e0).sum(1) / safe, -(e0 * e1).sum(1) / safe], axis=1
    )
    cot[dbl <= 0] = 0.0
    return cot, dbl, (e0, e1, e2)


def cotangent_weights(vertices: np.ndarray, faces: np.ndarray, n_vertices: int | None = None) -> sp.csr_matrix:
    """Symmetric sparse matrix of cotangent edge weights w_ij = (cot a_ij + cot b_ij) / 2 (§5.1).

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
    faces : ndarray of int, shape (m, 3)
    n_vertices : int, optional
        Size of the matrix (default ``len(vertices)``).

    Returns
    -------
    W : scipy.sparse.csr_matrix, shape (n_vertices, n_vertices)
        a_ij, b_ij are the angles opposite edge ij; a boundary edge has one.
    """
    n = len(vertices) if n_vertices is None else n_vertices
    cot, _, _ = half_cotangents(vertices, faces)
    return weights_from_cotangents(faces, cot, n)


def weights_from_cotangents(faces: np.ndarray, cot: np.ndarray, n: int) -> sp.csr_matrix:
    """Build the symmetric edge weight matrix from per-corner cotangents.

    Parameters
    ----------
    faces : ndarray of int, shape (m, 3)
    cot : ndarray, shape (m, 3)
        Cotangent at each corner; corner i weighs the edge opposite it by half its cotangent.
    n : int
        Number of vertices.

    Returns
    -------
    W : scipy.sparse.csr_matrix, shape (n, n)
    """
    i, j, k = faces[:, 0], faces[:, 1], faces[:, 2]
    rows = np.concatenate([j, k, i])
    cols = np.concatenate([k, i, j])
    w = 0.5 * np.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    W = sp.coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    return (W + W.T).tocsr()


def mass_vector(vertices: np.ndarray, faces: np.ndarray, kind: str = "voronoi",
                n_vertices: int | None = None) -> np.ndarray:
    """Lumped mass per vertex: mixed Voronoi areas (Meyer et al. 2002) or a third of the adjacent areas.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
    faces : ndarray of int, shape (m, 3)
    kind : {"voronoi", "barycentric"}, optional
    n_vertices : int, optional
        Length of the result (default ``len(vertices)``).

    Returns
    -------
    mass : ndarray, shape (n_vertices,)
        Sums to the mesh area; zero at vertices in no face.
    """
    n = len(vertices) if n_vertices is None else n_vertices
    cot, dbl, edges = half_cotangents(vertices, faces)
    sq = np.stack([(e * e).sum(1) for e in edges], axis=1)  # squared length of edge opposite corner i
    return mass_from_corners(faces, cot, sq, 0.5 * dbl, kind, n)


def mass_from_corners(faces: np.ndarray, cot: np.ndarray, sq: np.ndarray, area: np.ndarray, kind: str,
                      n: int) -> np.ndarray:
    """Lumped vertex mass from per-corner quantities, for extrinsic and intrinsic (edge-length) meshes.

    Parameters
    ----------
    faces : ndarray of int, shape (m, 3)
    cot : ndarray, shape (m, 3)
        Cotangent at each corner.
    sq : ndarray, shape (m, 3)
        Squared length of the edge opposite each corner.
    area : ndarray, shape (m,)
        Face areas.
    kind : {"voronoi", "barycentric"}
        Mixed Voronoi areas (obtuse faces split 1/2, 1/4, 1/4; Meyer et al. 2002) or thirds of faces.
    n : int
        Number of vertices.

    Returns
    -------
    mass : ndarray, shape (n,)

    Raises
    ------
    OptionError
        For an unknown ``kind``.
    """
    if kind == "barycentric":
        return np.bincount(faces.ravel(), np.repeat(area / 3.0, 3), minlength=n)
    if kind != "voronoi":
        raise OptionError(f"mass must be 'voronoi' or 'barycentric', got {kind!r}.")
    # Voronoi share of corner i: (|e_j|^2 cot_j + |e_k|^2 cot_k) / 8 for the two edges meeting at i.
    vor = np.stack(
        [
            (sq[:, 1] * cot[:, 1] + sq[:, 2] * cot[:, 2]) / 8.0,
            (sq[:, 2] * cot[:, 2] + sq[:, 0] * cot[:, 0]) / 8.0,
            (sq[:, 0] * cot[:, 0] + sq[:, 1] * cot[:, 1]) / 8.0,
        ],
        axis=1,
    )
    obtuse = cot < 0  # angle > 90 degrees at that corner
    any_obtuse = obtuse.any(axis=1)
    mixed = np.where(any_obtuse[:, None], np.where(obtuse, area[:, None] / 2, area[:, None] / 4), vor)
    return np.bincount(faces.ravel(), mixed.ravel(), minlength=n)
