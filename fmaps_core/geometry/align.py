"""Rigid-alignment starts: where the shapes stand in space as a hint for the map, next to the spectral starts.

Spectral starts (the energy solve, sign flips of the first eigenfunctions) all come from intrinsic
quantities, and for a near-symmetric body every one of them may be turned front to back; then no
refinement finds the way back. Two scans of bodies are usually posed alike enough that the best
rotation between them puts the torso roughly on the torso: its nearest-neighbour point map is a start
on the right side. The rotations tried are those between the two principal frames (mass-weighted
covariance axes, each up to sign and, for near-equal spreads, order), each polished by a few rigid
ICP steps; the candidate scoring of :func:`fmaps_core.match` decides whether one is better than the
spectral starts.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from .neighbors import nearest_neighbors

__all__ = ["rigid_alignments", "unit_rms", "similarity_transform"]


def _frame(x, w):
    """Principal axes (columns, largest spread first) of points x with weights w."""
    c = (x * w[:, None]).T @ x / max(w.sum(), 1e-300)
    _, vecs = np.linalg.eigh(c)
    return vecs[:, ::-1]


def unit_rms(points: np.ndarray, weights: ArrayLike) -> np.ndarray:
    """Centre points at their weighted mean and scale them to unit weighted RMS distance from it.

    Parameters
    ----------
    points : ndarray, shape (n, d)
    weights : array_like, shape (n,)
        Non-negative weights, e.g. vertex masses.

    Returns
    -------
    ndarray, shape (n, d)
    """
    w = np.asarray(weights, float)
    x = points - (points * w[:, None]).sum(axis=0) / max(w.sum(), 1e-300)
    return x / max(np.sqrt((w * np.sum(x**2, axis=1)).sum() / max(w.sum(), 1e-300)), 1e-300)


def _kabsch(p, q, w, handedness):
    """Best rotation R (det +1 or, with handedness -1, a reflection) with R p_i ~ q_i, weighted, about the weighted means."""
    H = (p * w[:, None]).T @ q
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) * (1 if handedness >= 0 else -1)
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def rigid_alignments(source_points: ArrayLike, target_points: ArrayLike, source_weights: ArrayLike | None = None,
                     target_weights: ArrayLike | None = None, *, handedness: int = 1, n_keep: int = 2,
                     n_icp: int = 8, n_points: int = 300) -> list[tuple[float, np.ndarray]]:
    """Find the best rigid alignments of two point sets, best first.

    Points are centred at their weighted means and scaled to unit RMS radius first, so only the
    rotation is searched. Starts: every rotation, reflection or either that takes the source's
    principal axes onto the target's, up to sign and order; the best are refined by ``n_icp`` rigid
    ICP steps (nearest neighbours, then Kabsch) on at most ``n_points`` evenly spread points per set,
    and the ``n_keep`` with the lowest mean squared nearest-neighbour distance whose point maps differ
    (on more than 10% of the points) are returned.

    Parameters
    ----------
    source_points : array_like, shape (n_source, 3)
    target_points : array_like, shape (n_target, 3)
    source_weights : array_like, shape (n_source,), optional
    target_weights : array_like, shape (n_target,), optional
        Point weights, e.g. vertex masses (default: equal).
    handedness : {1, -1, 0}, optional
        Search proper rotations (+1), reflections (-1) or either (0).
    n_keep : int, optional
        Number of distinct alignments returned (at most).
    n_icp : int, optional
        Rigid ICP steps per start.
    n_points : int, optional
        Points per set used in the search.

    Returns
    -------
    list of (float, ndarray of shape (3, 3))
        (residual, R) pairs, lowest residual first; R takes centred, scaled source points onto the
        target's: ``x_target ~ R @ x_source``.
    """
    xs = np.asarray(source_points, float)
    xt = np.asarray(target_points, float)
    ws = np.ones(len(xs)) if source_weights is None else np.asarray(source_weights, float)
    wt = np.ones(len(xt)) if target_weights is None else np.asarray(target_weights, float)

    xs, xt = unit_rms(xs, ws), unit_rms(xt, wt)
    Fs, Ft = _frame(xs, ws), _frame(xt, wt)
    # The search runs on a subset: the rotation is a coarse, global quantity.
    keep_s = np.unique(np.linspace(0, len(xs) - 1, min(n_points, len(xs))).astype(np.int64))
    keep_t = np.unique(np.linspace(0, len(xt) - 1, min(n_points, len(xt))).astype(np.int64))
    xs, ws, xt, wt = xs[keep_s], ws[keep_s], xt[keep_t], wt[keep_t]
    def fit(R):
        T = nearest_neighbors(xt, xs @ R.T, method="brute")
        return float((wt * np.sum((xt - xs[T] @ R.T) ** 2, axis=1)).sum() / max(wt.sum(), 1e-300)), R, T

    # The 24 rotations (or reflections) between the principal frames, each scored as it stands;
    # the best few are then polished by ICP.
    frames = [Ft[:, list(perm)] @ np.diag(signs) @ Fs.T
              for perm in itertools.permutations(range(3)) for signs in itertools.product((1.0, -1.0), repeat=3)]
    frames = [R for R in frames if not handedness or np.sign(np.linalg.det(R)) == np.sign(handedness)]
    results = []
    for _, R, T in sorted((fit(R) for R in frames), key=lambda r: r[0])[: max(2 * n_keep, 4)]:
        det = np.sign(np.linalg.det(R))
        for _ in range(n_icp):
            # R maps source to target: fit R xs[T] ~ xt over the target points.
            R_new = _kabsch(xs[T], xt, wt, handedness if handedness else det)
            if np.allclose(R_new, R, atol=1e-9):
                break
            R = R_new
            T = nearest_neighbors(xt, xs @ R.T, method="brute")
        results.append(fit(R))
    results.sort(key=lambda r: r[0])
    kept = []
    for r in results:
        # Several starts converge to one alignment: keep distinct ones only.
        if all(np.mean(r[2] != k[2]) > 0.1 for k in kept):
            kept.append(r)
        if len(kept) == n_keep:
            break
    return [(r[0], r[1]) for r in kept]


def similarity_transform(X: np.ndarray, Y: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Fit the similarity x -> s R x + t that takes the points X closest to Y (Umeyama 1991).

    Least squares over scale s, proper rotation R and translation t; with fewer than 3 points or no
    spread, only the translation of the means.

    Parameters
    ----------
    X, Y : ndarray, shape (p, 3)
        Corresponding points.

    Returns
    -------
    callable
        Applies the fitted transform to points of shape (q, 3).
    """
    mx, my = X.mean(0), Y.mean(0)
    Xc, Yc = X - mx, Y - my
    var = (Xc**2).sum() / len(X)
    if len(X) < 3 or var <= 0:
        return lambda P: P - mx + my
    U, S, Vt = np.linalg.svd(Yc.T @ Xc / len(X))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / var)
    return lambda P: s * (P - mx) @ R.T + my
