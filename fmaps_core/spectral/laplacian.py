"""Discrete Laplace-Beltrami operators: cotangent stiffness with Voronoi or barycentric mass (§5.1)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from ..errors import OptionError
from .cotangent import cotangent_weights, mass_vector
from .robust import robust_laplacian

__all__ = ["laplacian", "cotangent_weights", "mass_vector"]


def _uniform_weights(faces, n):
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    e = np.unique(e, axis=0)
    W = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return (W + W.T).tocsr()


def laplacian(vertices: ArrayLike, faces: ArrayLike, weights: str = "cotangent", mass: str = "voronoi",
              n_vertices: int | None = None) -> tuple[sp.csc_matrix, np.ndarray]:
    """Stiffness matrix L (sparse, symmetric positive semi-definite) and lumped mass of a mesh (§5.1).

    The Laplace-Beltrami eigenproblem is L phi = lambda M phi with M = diag(mass).

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like of int, shape (m, 3)
    weights : {"cotangent", "uniform", "robust"}, optional
        "cotangent": the standard FEM discretisation; "uniform": the paper's unweighted (graph) variant
        of §5.1; "robust": the intrinsic Delaunay Laplacian of the tufted cover (Sharp & Crane 2020, see
        :mod:`fmaps_core.spectral.robust`), well-defined on non-manifold and badly triangulated meshes.
    mass : {"voronoi", "barycentric"}, optional
        Lumped mass, see :func:`~fmaps_core.spectral.cotangent.mass_vector`.
    n_vertices : int, optional
        Size of the operator (default ``len(vertices)``).

    Returns
    -------
    L : scipy.sparse.csc_matrix, shape (n_vertices, n_vertices)
    mass : ndarray, shape (n_vertices,)
        Zero at vertices in no face.

    Raises
    ------
    OptionError
        For an unknown ``weights`` or ``mass``.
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
