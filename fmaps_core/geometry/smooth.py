"""A denoised copy of a mesh for the operators (Taubin 1995 lambda|mu smoothing, the same faces and vertex order).

Noise at the scale of the edges (a scan, a sculpt, a careless export) barely moves the surface but bends the
cotangent weights, and with them every eigenfunction and descriptor: a fifth of an edge length of noise makes
the wave kernel signature of a body ten times less alike than a change of pose does. Two smoothing steps per
iteration, a shrinking one (lambda) and an inflating one (mu), damp those frequencies and keep the shape's
(no shrinkage of the low frequencies the map is built from).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh import Mesh

__all__ = ["TAUBIN_LAMBDA", "TAUBIN_MU", "denoised"]

# Taubin's pass band: k_pb = 1/lambda + 1/mu ~ 0.1 of the umbrella operator's spectrum, i.e. features wider than
# about three edges pass.
TAUBIN_LAMBDA = 0.5
TAUBIN_MU = -0.53


def denoised(mesh: Mesh, iterations: int) -> Mesh:
    """``mesh`` with ``iterations`` lambda|mu smoothing steps of its vertex positions (uniform umbrella weights).

    Vertices in no face stay where they are. The mesh itself is not modified; ``iterations=0`` returns it.
    """
    if iterations <= 0:
        return mesh
    v = np.array(mesh.vertices, float)
    n = len(v)
    e, _ = mesh.edges()  # each edge once, however many faces share it
    A = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    degree = np.asarray(A.sum(axis=1)).ravel()
    W = sp.diags(1.0 / np.maximum(degree, 1.0)) @ A
    free = degree > 0
    for _ in range(int(iterations)):
        for step in (TAUBIN_LAMBDA, TAUBIN_MU):
            v[free] += step * (W @ v - v)[free]
    return Mesh(v, mesh.faces, name=mesh.name)
