"""Map refinement: the paper's spectral ICP (§6.2) and ZoomOut (Melzi et al. 2019)."""

from __future__ import annotations

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from ..errors import OptionError
from ..geometry.neighbors import nearest_neighbors
from ..spectral.basis import Basis
from .pointwise import pointwise_from_fmap

__all__ = ["icp", "zoomout", "procrustes", "random_subset", "sampled_rows"]


def random_subset(rng: np.random.Generator, n: int, n_samples: int | None) -> np.ndarray:
    """Choose a sorted random subset of ``n_samples`` of the indices ``0..n-1``.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness (seed it for a fixed subset).
    n : int
        Number of indices to choose from.
    n_samples : int or None
        Subset size; None or ``n_samples >= n`` takes all indices.

    Returns
    -------
    indices : ndarray of int, shape (min(n_samples, n),)
        Distinct indices in ascending order.
    """
    if n_samples is None or n_samples >= n:
        return np.arange(n)
    return np.sort(rng.choice(n, size=n_samples, replace=False))


class _NestedLeastSquares:
    """min_X ||w (A[:, :k] X - B)|| for any k from one weighted QR of A = QR.

    The leading k columns factor as Q[:, :k] R[:k, :k], and the inverse of a leading block of an upper
    triangular matrix is the leading block of its inverse, so one inversion serves every k.
    """

    def __init__(self, A, mass):
        self.w = np.sqrt(mass / max(mass.sum(), 1e-300))[:, None]
        self.Q, R = np.linalg.qr(self.w * A)
        self.R_inv = scipy.linalg.solve_triangular(R, np.eye(R.shape[0]))

    def solve(self, B, k):
        """Least-squares X (k, d) for the leading k columns and right-hand sides B (n, d)."""
        return self.R_inv[:k, :k] @ (self.Q[:, :k].T @ (self.w * B))


def sampled_rows(basis: Basis, n_samples: int | None, k: int, seed: int) -> tuple:
    """Rows of a basis at a fixed random vertex subset, with their least-squares factor, cached on the basis.

    The subset depends only on ``(n_samples, seed)``, so repeated refinements of one shape reuse the
    same vertices and factorisation (deterministic results, one QR per shape).

    Parameters
    ----------
    basis : Basis
        Basis of one shape.
    n_samples : int or None
        Number of vertices (None: all).
    k : int
        Number of leading eigenfunctions kept.
    seed : int
        Seed of the subset.

    Returns
    -------
    phi : ndarray, shape (n_samples, k)
        ``basis.evecs`` at the subset.
    solver : _NestedLeastSquares
        Area-weighted least squares against ``phi[:, :k']`` for any ``k' <= k``, via ``solver.solve(B, k')``.
    """
    cache = basis._cache
    key = ("zoomout", n_samples, k, seed)
    if key not in cache:
        idx = random_subset(np.random.default_rng(seed), basis.n_vertices, n_samples)
        cache[key] = (basis.evecs[idx, :k], _NestedLeastSquares(basis.evecs[idx, :k], basis.mass[idx]))
    return cache[key]


def procrustes(W: ArrayLike) -> np.ndarray:
    """Nearest matrix with orthonormal rows or columns to W in the Frobenius norm (U V^T of its SVD).

    Parameters
    ----------
    W : array_like, shape (p, q)
        Any matrix; rectangular is allowed.

    Returns
    -------
    Q : ndarray, shape (p, q)
        Orthonormal columns if ``p >= q``, orthonormal rows otherwise.
    """
    U, _, Vt = np.linalg.svd(W, full_matrices=False)
    return U @ Vt


def icp(C: ArrayLike, source_basis: Basis, target_basis: Basis, n_iter: int = 20, tol: float = 1e-10,
        method: str = "auto", point_map: bool = True) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Spectral ICP (§6.2): alternate the point map of C and the best orthonormal C for that map.

    Each step takes the point map T of C (§6.1) and solves min_{C^T C = I} ||Phi_t C - Phi_s[T]||_M, a
    Procrustes problem; the orthonormality keeps C the map of a near-isometry. The loop stops after
    ``n_iter`` steps, when the point map repeats (a fixed point) or when C moves less than ``tol``.

    Parameters
    ----------
    C : array_like, shape (k_target, k_source)
        Functional map to start from.
    source_basis, target_basis : Basis
        Bases of the two shapes, with at least ``k_source`` and ``k_target`` functions.
    n_iter : int, optional
        Maximum number of steps.
    tol : float, optional
        Stop when ||C_new - C||_F falls below this.
    method : {"auto", "brute", "clusters", "kdtree"}, optional
        Nearest-neighbour search of the point maps.
    point_map : bool, optional
        Also return the point map of the final C.

    Returns
    -------
    C : ndarray, shape (k_target, k_source)
        Refined map, orthonormal columns or rows.
    target_to_source : ndarray of int, shape (n_target,)
        Point map of the final C; only with ``point_map=True``.
    """
    C = np.asarray(C, float)
    kt, ks = C.shape
    T = None
    for _ in range(n_iter):
        T_new = pointwise_from_fmap(C, source_basis, target_basis, method)
        if T is not None and np.array_equal(T, T_new):
            return (C, T_new) if point_map else C  # a fixed point: T_new is the point map of C
        T = T_new
        C_new = procrustes(target_basis.project(source_basis.evecs[T, :ks], kt))
        converged = np.linalg.norm(C_new - C) < tol
        C = C_new
        if converged:
            break
    if not point_map:
        return C
    return C, pointwise_from_fmap(C, source_basis, target_basis, method)


def zoomout(
    C: ArrayLike,
    source_basis: Basis,
    target_basis: Basis,
    k_final: int | None = None,
    step: int = 1,
    n_samples: int | None = 2000,
    bidirectional: bool = True,
    method: str = "auto",
    point_map: bool = True,
    n_threads: int = 1,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """ZoomOut (Melzi et al. 2019): grow C one spectral band at a time through the point maps it induces.

    From C (k x k), repeat: point map of C; C <- map of that point map with k + step functions. With
    ``bidirectional`` the source-to-target point map of C^T is used too and the two estimates averaged:
    C^T approximates the inverse of a near-isometric map, and one-sided updates can drift and collapse.
    ``n_samples`` vertices per mesh (a fixed random subset, as in Fast ZoomOut) are used inside the
    loop; the final point map covers all vertices.

    Parameters
    ----------
    C : array_like, shape (k0, k0)
        Functional map to start from (square).
    source_basis, target_basis : Basis
        Bases of the two shapes, with at least ``k_final`` functions each.
    k_final : int, optional
        Size of the final map (default: the smaller basis size).
    step : int, optional
        Functions added per iteration (at least 1).
    n_samples : int or None, optional
        Vertices per shape used inside the loop (None: all).
    bidirectional : bool, optional
        Average the target-to-source and source-to-target estimates of each step.
    method : {"auto", "brute", "clusters", "kdtree"}, optional
        Nearest-neighbour search of the point maps.
    point_map : bool, optional
        Also return the point map of the final C.
    n_threads : int, optional
        Threads for the nearest-neighbour searches; the result does not depend on it.

    Returns
    -------
    C : ndarray, shape (k_final, k_final)
    target_to_source : ndarray of int, shape (n_target,)
        Point map of the final C over all target vertices; only with ``point_map=True``.

    Raises
    ------
    OptionError
        If C is not square, ``k_final`` exceeds the bases or ``step < 1``.
    """
    C = np.asarray(C, float)
    if C.shape[0] != C.shape[1]:
        raise OptionError(f"zoomout starts from a square map, got {C.shape}.")
    k0 = C.shape[0]
    k_max = min(source_basis.k, target_basis.k)
    k_final = k_max if k_final is None else int(k_final)
    if k_final > k_max:
        raise OptionError(f"zoomout to k={k_final} needs that many eigenfunctions; the bases have {k_max}.")
    if step < 1:
        raise OptionError("zoomout step must be at least 1.")
    # Fixed subsets (deterministic refinement); least squares on them, rows weighted by the area
    # they stand for.
    phi_s, ls_s = sampled_rows(source_basis, n_samples, k_final, seed=0)
    phi_t, ls_t = sampled_rows(target_basis, n_samples, k_final, seed=1)
    sizes = (list(range(k0 + step, k_final, step)) + [k_final]) if k_final > k0 else []
    for k in sizes:
        kc = C.shape[0]
        # target -> source: Phi_t[i] against source deltas mapped by C (§6.1).
        T_ts = nearest_neighbors(phi_t[:, :kc], phi_s[:, :kc] @ C.T, method, n_threads)
        C_new = ls_t.solve(phi_s[T_ts, :k], k)
        if bidirectional:
            # source -> target with C^T as the inverse map; its functional map is transposed back.
            T_st = nearest_neighbors(phi_s[:, :kc], phi_t[:, :kc] @ C, method, n_threads)
            C_new = 0.5 * (C_new + ls_s.solve(phi_t[T_st, :k], k).T)
        C = C_new
    if not point_map:
        return C
    return C, pointwise_from_fmap(C, source_basis, target_basis, method, n_threads)
