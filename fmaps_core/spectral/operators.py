"""Operators on functions, written in a reduced basis: the ingredients of the commutativity terms."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..geometry.differential import face_average_matrix, face_normals, gradient_matrix
from .basis import Basis

__all__ = ["multiplication_operators", "normalize_operators", "orientation_operators", "orientation_sign"]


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
    grad_phi = (G @ phi).reshape(3, m, k)
    avg_phi = face_average_matrix(len(vertices), faces) @ phi  # (m, k)
    grad_f = (G @ f).reshape(3, m, -1).transpose(1, 2, 0)  # (m, d, 3)
    norm = np.linalg.norm(grad_f, axis=2, keepdims=True)
    grad_f = np.where(norm > 0, grad_f / np.where(norm > 0, norm, 1.0), 0.0)
    rot = np.cross(normals[:, None, :], grad_f)  # (m, d, 3)
    weighted_avg = avg_phi * areas[:, None]
    ops = np.zeros((f.shape[1], k, k))
    for d, kd in enumerate(sizes):
        # W[t, j] = <rot_f(t), grad phi_j(t)>;  O_d = avg_phi^T diag(area) W (summed in place: half the time)
        W = rot[:, d, 0, None] * grad_phi[0, :, :kd]
        W += rot[:, d, 1, None] * grad_phi[1, :, :kd]
        W += rot[:, d, 2, None] * grad_phi[2, :, :kd]
        ops[d, :kd, :kd] = weighted_avg[:, :kd].T @ W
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
