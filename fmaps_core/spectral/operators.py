"""Operators on functions, written in a reduced basis: the ingredients of the commutativity terms."""

from __future__ import annotations

import numpy as np

from .basis import Basis
from ..geometry.differential import face_average_matrix, face_normals, gradient_matrix

__all__ = ["multiplication_operators", "normalize_operators", "orientation_operators", "orientation_sign"]


def multiplication_operators(basis: Basis, functions, k: int) -> np.ndarray:
    """(d, k, k) matrices Phi^T M diag(f) Phi: descriptor commutativity (Nogneng & Ovsjanikov 2017)."""
    phi = basis.evecs[:, :k]
    mphi = basis.mass[:, None] * phi
    f = np.asarray(functions, float)
    return np.stack([(mphi * f[:, d, None]).T @ phi for d in range(f.shape[1])]) if f.shape[1] else np.zeros((0, k, k))


def orientation_sign(vertices, faces) -> float:
    """+1 when faces wind so that normals point outward (positive signed volume), else -1."""
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    c = vertices[np.unique(faces)].mean(axis=0)
    vol = np.einsum("ij,ij->i", v0 - c, np.cross(v1 - c, v2 - c)).sum()
    return 1.0 if vol >= 0 else -1.0


def orientation_operators(vertices, faces, basis: Basis, functions, k, normalize: bool = True) -> np.ndarray:
    """(d, k, k) orientation-aware operators of Ren et al. 2018, one per descriptor f.

    O_f(g) = <N x grad f, grad g>: the derivative of g along the rotated gradient of f. A reflection
    reverses N and so negates O_f, which lets the energy tell a map from its mirror image. Face
    normals are made outward first, so the term means the same on meshes wound either way. ``k`` may
    also give one size per function: operator d is then computed in the first k[d] eigenfunctions
    only (zero beyond), for callers that use only that block.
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
        # W[t, j] = <rot_f(t), grad phi_j(t)>;  O_d = avg_phi^T diag(area) W
        W = sum(rot[:, d, c, None] * grad_phi[c, :, :kd] for c in range(3))
        ops[d, :kd, :kd] = weighted_avg[:, :kd].T @ W
    return normalize_operators(ops) if normalize else ops


def normalize_operators(ops) -> np.ndarray:
    """Each operator scaled to unit Frobenius norm, so that every descriptor weighs alike."""
    ops = np.asarray(ops, float)
    scale = np.linalg.norm(ops, axis=(1, 2), keepdims=True)
    return ops / np.where(scale > 0, scale, 1.0)
