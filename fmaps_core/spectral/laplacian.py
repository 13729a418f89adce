"""Discrete Laplace-Beltrami operators: cotangent stiffness with Voronoi or barycentric mass (§5.1)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import OptionError
from .cotangent import cotangent_weights, mass_vector
from .robust import robust_laplacian

__all__ = ["laplacian", "cotangent_weights", "mass_vector"]


def _uniform_weights(faces, n):
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    e = np.unique(e, axis=0)
    W = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return (W + W.T).tocsr()


def laplacian(vertices, faces, weights: str = "cotangent", mass: str = "voronoi", n_vertices=None):
    """Stiffness matrix L (sparse, symmetric positive semi-definite) and mass vector of the mesh.

    The Laplace-Beltrami eigenproblem is L phi = lambda M phi. ``weights="cotangent"`` is the standard
    FEM discretisation; ``weights="uniform"`` is the paper's unweighted (graph) variant of §5.1;
    ``weights="robust"`` is the intrinsic Delaunay Laplacian of the tufted cover (Sharp & Crane 2020,
    see :mod:`fmaps_core.spectral.robust`), well-defined on non-manifold and badly triangulated meshes.
    """
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    n = len(vertices) if n_vertices is None else n_vertices
    if weights == "robust":
        return robust_laplacian(vertices, faces, mass=mass, n_vertices=n)
    if weights == "cotangent":
        W = cotangent_weights(vertices, faces, n)
    elif weights == "uniform":
        W = _uniform_weights(faces, n)
    else:
        raise OptionError(f"weights must be 'cotangent', 'uniform' or 'robust', got {weights!r}.")
    L = sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W
    return L.tocsc(), mass_vector(vertices, faces, mass, n)
