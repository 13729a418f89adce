"""Cotangent weights and lumped masses of a triangle mesh: the pieces of the discrete Laplacian (§5.1)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import OptionError

__all__ = ["cotangent_weights", "weights_from_cotangents", "mass_vector", "mass_from_corners", "half_cotangents"]


def half_cotangents(vertices, faces):
    """Per-face cotangents of the three corner angles (m, 3) and doubled areas (m,)."""
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    e0, e1, e2 = v2 - v1, v0 - v2, v1 - v0  # edge opposite corner i
    dbl = np.linalg.norm(np.cross(e1, e2), axis=1)
    safe = np.where(dbl > 0, dbl, 1.0)
    cot = np.stack(
        [-(e1 * e2).sum(1) / safe, -(e2 * e0).sum(1) / safe, -(e0 * e1).sum(1) / safe], axis=1
    )
    cot[dbl <= 0] = 0.0
    return cot, dbl, (e0, e1, e2)


def cotangent_weights(vertices, faces, n_vertices=None):
    """Symmetric sparse matrix of edge weights w_ij = (cot a_ij + cot b_ij) / 2."""
    n = len(vertices) if n_vertices is None else n_vertices
    cot, _, _ = half_cotangents(vertices, faces)
    return weights_from_cotangents(faces, cot, n)


def weights_from_cotangents(faces, cot, n):
    """Edge weight matrix from per-corner cotangents (m, 3); corner i weighs the edge opposite it."""
    i, j, k = faces[:, 0], faces[:, 1], faces[:, 2]
    rows = np.concatenate([j, k, i])
    cols = np.concatenate([k, i, j])
    w = 0.5 * np.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    W = sp.coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    return (W + W.T).tocsr()


def mass_vector(vertices, faces, kind: str = "voronoi", n_vertices=None):
    """Lumped mass per vertex: mixed Voronoi areas (Meyer et al. 2002) or a third of the adjacent areas."""
    n = len(vertices) if n_vertices is None else n_vertices
    cot, dbl, edges = half_cotangents(vertices, faces)
    sq = np.stack([(e * e).sum(1) for e in edges], axis=1)  # squared length of edge opposite corner i
    return mass_from_corners(faces, cot, sq, 0.5 * dbl, kind, n)


def mass_from_corners(faces, cot, sq, area, kind, n):
    """Lumped mass from per-corner cotangents, squared opposite edge lengths (m, 3) and face areas (m,)."""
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
