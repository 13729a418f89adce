"""Operators on functions, written in a reduced basis: the ingredients of the commutativity terms."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..geometry.differential import face_average_matrix, face_normals, gradient_matrix
from .basis import Basis

__all__ = ["multiplication_operators", "normalize_operators", "orientation_operators", "orientation_sign"]

_BLOCK_ELEMENTS = 1 << 21  # entries of a block's (faces, d, k) products in the orientation operators (16 MB)


def multiplication_operators(basis: Basis, functions: ArrayLike, k: int) -> np.ndarray:
    """Multiplication by each descriptor in the reduced basis, for descriptor commutativity.

    The operator of f is Phi^T M diag(f) Phi (Nogneng & Ovsjanikov 2017): a map that preserves f
    commutes with it, C D_s^f = D_t^f C.

    Parameters
    ----------
    basis : Basis
    functions : array_like, shape (n_vertices, d)
        Descriptor functions.
    k : int
        Number of leading eigenfunctions.

    Returns
    -------
    ndarray, shape (d, k, k)
    """
    phi = basis.evecs[:, :k]
    mphi = basis.mass[:, None] * phi
    f = np.asarray(functions, float)
    return np.stack([(mphi * f[:, d, None]).T @ phi for d in range(f.shape[1])]) if f.shape[1] else np.zeros((0, k, k))


def orientation_sign(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Tell whether faces wind so that their normals point outward.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
    faces : ndarray of int, shape (m, 3)

    Returns
    -------
    float
        +1.0 when the signed volume about the centroid of the used vertices is non-negative, else -1.0.
    """
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    used = np.zeros(len(vertices), dtype=bool)
    used[faces] = True  # the vertices in faces, in order, without np.unique's sort
    c = vertices[used].mean(axis=0)
    vol = np.einsum("ij,ij->i", v0 - c, np.cross(v1 - c, v2 - c)).sum()
    return 1.0 if vol >= 0 else -1.0


def orientation_operators(vertices: ArrayLike, faces: ArrayLike, basis: Basis, functions: ArrayLike,
                          k: int | ArrayLike, normalize: bool = True) -> np.ndarray:
    """Orientation-aware operators of Ren et al. 2018, one per descriptor f.

    O_f(g) = <N x grad f, grad g>: the derivative of g along the rotated gradient of f. A reflection
    reverses N and so negates O_f, which lets the energy tell a map from its mirror image. Face
    normals are made outward first, so the term means the same on meshes wound either way. ``k`` may
    also give one size per function: operator d is then computed in the first k[d] eigenfunctions
    only (zero beyond), for callers that use only that block.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like of int, shape (m, 3)
    basis : Basis
        Basis of the same mesh.
    functions : array_like, shape (n, d)
        Descriptor functions.
    k : int or array_like of int, shape (d,)
        Number of eigenfunctions, for all operators or one per function.
    normalize : bool, optional
        Scale each operator to unit Frobenius norm (:func:`normalize_operators`).

    Returns
    -------
    ndarray, shape (d, max(k), max(k))
    """
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    f = np.asarray(functions, float)
    sizes = np.broadcast_to(np.asarray(k, dtype=np.int64), (f.shape[1],))
    k = int(sizes.max()) if len(sizes) else int(np.max(k))
    normals, areas = face_normals(vertices, faces)
    normals = normals * orientation_sign(vertices, faces)
    G = gradient_matrix(vertices, faces)
    m = len(faces)
    phi = basis.evecs[:, :k]
    grad_phi = np.ascontiguousarray((G @ phi).reshape(3, m, k).transpose(1, 0, 2))  # (m, 3, k)
    weighted_avg = (face_average_matrix(len(vertices), faces) @ phi) * areas[:, None]  # (m, k)
    grad_f = (G @ f).reshape(3, m, -1)  # (3, m, d)
    groups = [(int(kd), np.flatnonzero(sizes == kd)) for kd in np.unique(sizes)]
    acc = [np.zeros((kd, len(same) * kd)) for kd, same in groups]
    # O_d = avg_phi^T diag(area) W_d with W_d[t, j] = <N x unit grad f_d, grad phi_j> on face t: all d at once,
    # over blocks of faces: their temporaries stay small
    block = max(64, _BLOCK_ELEMENTS // max(f.shape[1] * k, 1))  # ~2000 faces for the pipeline's 29 x 30
    for s in range(0, m, block):
        e = min(s + block, m)
        gx, gy, gz = grad_f[:, s:e]
        norm = np.sqrt(gx * gx + gy * gy + gz * gz)
        inv = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 0)
        nx, ny, nz = (normals[s:e, i, None] * inv for i in range(3))
        rot = np.stack([ny * gz - nz * gy, nz * gx - nx * gz, nx * gy - ny * gx], axis=2)  # (faces, d, 3)
        for (kd, same), total in zip(groups, acc, strict=True):
            W = np.matmul(rot[:, same], grad_phi[s:e, :, :kd])  # (faces, len(same), kd)
            total += weighted_avg[s:e, :kd].T @ W.reshape(e - s, -1)
    ops = np.zeros((f.shape[1], k, k))
    for (kd, same), total in zip(groups, acc, strict=True):
        ops[same, :kd, :kd] = total.reshape(kd, len(same), kd).transpose(1, 0, 2)
    return normalize_operators(ops) if normalize else ops


def normalize_operators(ops: ArrayLike) -> np.ndarray:
    """Scale each operator to unit Frobenius norm, so that every descriptor weighs alike.

    Parameters
    ----------
    ops : array_like, shape (d, k, k)

    Returns
    -------
    ndarray, shape (d, k, k)
        Zero operators stay zero.
    """
    ops = np.asarray(ops, float)
    scale = np.linalg.norm(ops, axis=(1, 2), keepdims=True)
    return ops / np.where(scale > 0, scale, 1.0)
