"""A denoised copy of a mesh for the operators (Taubin 1995 lambda|mu smoothing, the same faces and vertex order).

Noise at the scale of the edges (a scan, a sculpt, a careless export) barely moves the surface but bends the
cotangent weights, and with them every eigenfunction and descriptor: a fifth of an edge length of noise makes
the wave kernel signature of a body ten times less alike than a change of pose does. Two smoothing steps per
iteration, a shrinking one (lambda) and an inflating one (mu), damp those frequencies and keep the shape's
(no shrinkage of the low frequencies the map is built from).

By default (:func:`pair_steps`) both meshes of a pair are smoothed when either is noisy, and neither otherwise:
the two operators must describe the same kind of surface, and a smoothing of one side alone changes fine
features (a nose, fingers) on that side only.
"""

from __future__ import annotations

import numbers

import numpy as np
import scipy.sparse as sp

from ..errors import OptionError
from .differential import face_normals
from .mesh import Mesh

__all__ = ["AUTO_STEPS", "NOISE_AMPLITUDE", "TAUBIN_LAMBDA", "TAUBIN_MU", "denoised", "noise_amplitude", "pair_steps"]

# Taubin's pass band: k_pb = 1/lambda + 1/mu ~ 0.1 of the umbrella operator's spectrum, i.e. features wider than
# about three edges pass.
TAUBIN_LAMBDA = 0.5
TAUBIN_MU = -0.53
# A mesh is noisy when AUTO_STEPS steps move its vertices along the normal, less the mean move of their
# neighbours, by a median of more than NOISE_AMPLITUDE mean edge lengths. Curvature moves neighbours alike, noise
# does not: the 74 clean benchmark meshes (FAUST, FAUST-LPS, TOSCA, the camels, the lion and cat) measure
# 0.004-0.032, inflated, deflated, holed or with extra parts at most 0.033; Gaussian noise of 0.1 edge length gives
# 0.073-0.076, 0.2 gives 0.125-0.131, and on an inflated body with extra parts 0.064.
NOISE_AMPLITUDE = 0.05
AUTO_STEPS = 10


def _adjacency(mesh: Mesh) -> sp.csr_matrix:
    """The vertex adjacency over the faces' edges, each edge once (ones; no self-loops from degenerate faces)."""
    f = np.asarray(mesh.faces)
    a, b = f.ravel(), f[:, [1, 2, 0]].ravel()
    keep = a != b
    a, b = a[keep], b[keep]
    n = mesh.n_vertices
    A = sp.csr_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), shape=(n, n))  # duplicates summed
    A.data[:] = 1.0
    return A


def _smoothed(v, A, iterations: int) -> np.ndarray:
    """Positions after ``iterations`` lambda|mu steps of the uniform umbrella operator of adjacency ``A``."""
    v = np.array(v, float)
    degree = np.diff(A.indptr)
    W = sp.diags(1.0 / np.maximum(degree, 1.0)) @ A
    free = degree > 0
    for _ in range(int(iterations)):
        for step in (TAUBIN_LAMBDA, TAUBIN_MU):
            v[free] += step * (W @ v - v)[free]
    return v


def denoised(mesh: Mesh, iterations: int) -> Mesh:
    """``mesh`` with ``iterations`` lambda|mu smoothing steps of its vertex positions (uniform umbrella weights).

    Vertices in no face stay where they are. The mesh itself is not modified; ``iterations=0`` returns it.
    """
    if iterations <= 0:
        return mesh
    return Mesh(_smoothed(mesh.vertices, _adjacency(mesh), iterations), mesh.faces, name=mesh.name)


def noise_amplitude(mesh: Mesh) -> float:
    """How far smoothing moves vertices along the normal unlike their neighbours: a median, in mean edge lengths.

    Each vertex's move to its AUTO_STEPS-smoothed position, along the normal, less the mean move of its
    neighbours: the surface's curvature moves neighbours alike (a coarse sphere is not noisy), noise does not.
    Vertices in no face are left out. Free of scale and pose.
    """
    A = _adjacency(mesh)
    if not A.nnz:
        return 0.0
    v = np.asarray(mesh.vertices, float)
    rows = np.repeat(np.arange(mesh.n_vertices), np.diff(A.indptr))
    h = float(np.linalg.norm(v[rows] - v[A.indices], axis=1).mean())  # each edge twice: the mean over edges
    if h == 0.0:
        return 0.0
    smooth = _smoothed(v, A, AUTO_STEPS)
    normals, areas = face_normals(smooth, mesh.faces)
    weighted = normals * areas[:, None]
    corners = np.asarray(mesh.faces).T.ravel()
    n = np.stack([np.bincount(corners, np.tile(weighted[:, a], 3), mesh.n_vertices) for a in range(3)], axis=1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    degree = np.diff(A.indptr)
    used = degree > 0
    move = np.einsum("ij,ij->i", v - smooth, n)
    unlike = move - (A @ move) / np.maximum(degree, 1)
    return float(np.median(np.abs(unlike[used])) / h)


def pair_steps(source: Mesh, target: Mesh, denoise: int | None, bases_given: bool = False) -> int:
    """The smoothing steps both meshes' operators get: ``denoise`` when given, else AUTO_STEPS when either is noisy.

    Noisy: :func:`noise_amplitude` above NOISE_AMPLITUDE. With a basis given for either mesh (``bases_given``),
    None keeps both meshes as given: that basis is of its mesh as given, and both operators must be of one kind
    of surface. Raises OptionError unless ``denoise`` is None or a whole number of at least 0.
    """
    if denoise is not None:
        if isinstance(denoise, bool) or not isinstance(denoise, numbers.Integral) or denoise < 0:
            raise OptionError(f"denoise={denoise!r} is not allowed: denoise must be a whole number of at least 0 "
                              f"(or None: {AUTO_STEPS} on both meshes when either is noisy, else none).")
        return int(denoise)
    if bases_given:
        return 0
    return AUTO_STEPS if max(noise_amplitude(source), noise_amplitude(target)) > NOISE_AMPLITUDE else 0
