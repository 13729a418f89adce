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

__all__ = ["AUTO_STEPS", "NOISE_RATIO", "TAUBIN_LAMBDA", "TAUBIN_MU", "denoise_steps", "denoised", "operator_copy",
           "roughness"]

# Taubin's pass band: k_pb = 1/lambda + 1/mu ~ 0.1 of the umbrella operator's spectrum, i.e. features wider than
# about three edges pass.
TAUBIN_LAMBDA = 0.5
TAUBIN_MU = -0.53
# denoise=0 smooths a mesh only when it is noisy: when AUTO_STEPS steps lower its roughness by more than this
# factor. Smoothing barely changes a clean surface's (its curvature): 0.89-1.09 on FAUST, FAUST-LPS, TOSCA, the
# camels and generated characters; Gaussian noise of a tenth of an edge length gives about 1.5, a fifth 2.1.
NOISE_RATIO = 1.25
AUTO_STEPS = 10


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


def roughness(mesh: Mesh) -> float:
    """Median normal part of the umbrella vector over the squared mean edge length, x sqrt(area).

    On a smooth surface this is about its curvature (free of the meshing's resolution); noise of amplitude s on
    edges of length h adds about s / h^2.
    """
    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces)
    n = len(v)
    e, _ = mesh.edges()
    A = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    degree = np.asarray(A.sum(axis=1)).ravel()
    umbrella = (A @ v) / np.maximum(degree, 1.0)[:, None] - v
    weighted = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # face normals x twice the area
    normals = np.stack([np.bincount(f.T.ravel(), np.tile(weighted[:, a], 3), n) for a in range(3)], axis=1)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    h = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean() if len(e) else 0.0
    if h == 0.0:
        return 0.0
    k = np.abs(np.einsum("ij,ij->i", umbrella, normals))[degree > 0]
    return float(np.median(k) / h**2 * np.sqrt(max(mesh.area, 1e-300)))


def denoise_steps(mesh: Mesh, denoise: int) -> int:
    """The smoothing steps a mesh's operators get: ``denoise`` if positive, else AUTO_STEPS when it is noisy."""
    if denoise > 0:
        return int(denoise)
    rough = roughness(mesh)
    return AUTO_STEPS if rough > NOISE_RATIO * roughness(denoised(mesh, AUTO_STEPS)) else 0


def operator_copy(mesh: Mesh, denoise: int) -> Mesh:
    """What the operators of ``mesh`` are built on for the option ``denoise`` (:func:`denoise_steps` steps)."""
    return denoised(mesh, denoise_steps(mesh, denoise))
