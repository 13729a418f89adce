"""Map inference (Algorithm 1, §6): one least-squares energy over the functional map C."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import OptionError

__all__ = ["laplacian_mask", "solve_linear", "solve_energy"]


def laplacian_mask(evals_source: ArrayLike, evals_target: ArrayLike) -> np.ndarray:
    """Weights of the Laplacian commutativity term: ||C Lambda_s - Lambda_t C||^2 = sum(mask * C**2).

    Eigenvalues are divided by the largest one of the pair so the weight does not depend on scale.

    Parameters
    ----------
    evals_source : array_like, shape (k_source,)
    evals_target : array_like, shape (k_target,)
        Laplace-Beltrami eigenvalues of the two bases.

    Returns
    -------
    mask : ndarray, shape (k_target, k_source)
        ``mask[i, j] = (lambda_t,i - lambda_s,j)**2`` after the common scaling.
    """
    scale = max(float(np.max(evals_source)), float(np.max(evals_target)), 1e-300)
    es = np.asarray(evals_source) / scale
    et = np.asarray(evals_target) / scale
    return (et[:, None] - es[None, :]) ** 2


def solve_linear(A: ArrayLike, B: ArrayLike, evals_source: ArrayLike, evals_target: ArrayLike,
                 w_lap: float = 1e-3) -> np.ndarray:
    """Solve the paper's plain energy ||C A - B||^2 + w_lap ||C Lambda_s - Lambda_t C||^2 exactly (§6).

    The Laplacian term is diagonal in the entries of C, so each row i of C solves its own
    k_s x k_s system (A A^T + w_lap diag(mask_i)) c_i = A b_i (see :func:`laplacian_mask`).

    Parameters
    ----------
    A : array_like, shape (k_source, d)
        Source spectral coefficients of d constraint functions (descriptors, landmarks, regions).
    B : array_like, shape (k_target, d)
        Target coefficients of the corresponding functions, column for column.
    evals_source : array_like, shape (k_source,)
    evals_target : array_like, shape (k_target,)
        Eigenvalues of the two bases.
    w_lap : float, optional
        Weight of the Laplacian commutativity term.

    Returns
    -------
    C : ndarray, shape (k_target, k_source)
        The minimiser; ``C @ A`` approximates ``B``.

    Raises
    ------
    OptionError
        If A and B hold different numbers of functions.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    if A.shape[1] != B.shape[1]:
        raise OptionError(f"source and target have {A.shape[1]} and {B.shape[1]} constraint functions; they must pair up.")
    mask = laplacian_mask(evals_source, evals_target)
    AAt = A @ A.T
    rhs = B @ A.T  # (k_t, k_s), row i = A b_i
    C = np.empty((B.shape[0], A.shape[0]))
    ridge = 1e-12 * max(np.trace(AAt), 1.0)
    for i in range(B.shape[0]):
        C[i] = np.linalg.solve(AAt + np.diag(w_lap * mask[i] + ridge), rhs[i])
    return C


def _commutator_normal(Ps, Pt):
    """Sum over f of K_f^T K_f with K_f vec(C) = vec(C P_s^f - P_t^f C) (column-major vec).

    vec(X C Y) = (Y^T kron X) vec(C), so K_f = P_s^T kron I - I kron P_t and
    K_f^T K_f = (P_s P_s^T) kron I - P_s kron P_t - P_s^T kron P_t^T + I kron (P_t^T P_t).
    """
    ks, kt = Ps.shape[1], Pt.shape[1]
    n = ks * kt
    H = np.kron(np.einsum("fij,fkj->ik", Ps, Ps), np.eye(kt)) + np.kron(np.eye(ks), np.einsum("fji,fjk->ik", Pt, Pt))
    # sum_f P_s[j,l] P_t[i,m] at (j*kt+i, l*kt+m): one matrix product over f, then the axes reordered.
    cross = (Ps.reshape(len(Ps), -1).T @ Pt.reshape(len(Pt), -1)).reshape(ks, ks, kt, kt).transpose(0, 2, 1, 3).reshape(n, n)
    return H - cross - cross.T


def solve_energy(
    A: ArrayLike,
    B: ArrayLike,
    evals_source: ArrayLike,
    evals_target: ArrayLike,
    *,
    dcomm_source: ArrayLike | None = None,
    dcomm_target: ArrayLike | None = None,
    orient_source: ArrayLike | None = None,
    orient_target: ArrayLike | None = None,
    w_descr: float = 1.0,
    w_lap: float = 1e-2,
    w_dcomm: float = 1e-1,
    w_orient: float = 0.0,
    orient_sign: float = 1.0,
) -> np.ndarray:
    """Minimise the full quadratic energy over C exactly, by its normal equations.

    The energy is w_descr ||C A - B||^2 + w_lap sum(mask * C^2) + w_dcomm sum_f ||C D_s^f - D_t^f C||^2
    + w_orient sum_f ||C O_s^f - s O_t^f C||^2, with s = ``orient_sign``: +1 for orientation-preserving
    maps (Ren et al. 2018), -1 for orientation-reversing ones; D are descriptor multiplication operators
    (Nogneng & Ovsjanikov 2017), O orientation operators. Every term is quadratic in C, so the minimiser
    solves one (k_t k_s)-square linear system: exact, and faster than an iterative solver for the map
    sizes used before refinement (k <= 40).

    Parameters
    ----------
    A : array_like, shape (k_source, d)
        Source spectral coefficients of d constraint functions.
    B : array_like, shape (k_target, d) or (m, k_target, d)
        Target coefficients of the corresponding functions, or a stack of m alternative targets for the
        same ``A`` (one factorisation, m maps).
    evals_source : array_like, shape (k_source,)
    evals_target : array_like, shape (k_target,)
        Eigenvalues of the two bases.
    dcomm_source : array_like, shape (p, k_source, k_source), optional
    dcomm_target : array_like, shape (p, k_target, k_target), optional
        Descriptor multiplication operators, pairwise corresponding
        (:func:`~fmaps_core.spectral.operators.multiplication_operators`).
    orient_source : array_like, shape (q, k_source, k_source), optional
    orient_target : array_like, shape (q, k_target, k_target), optional
        Orientation operators (:func:`~fmaps_core.spectral.operators.orientation_operators`).
    w_descr, w_lap, w_dcomm, w_orient : float, optional
        Weights of the descriptor, Laplacian, descriptor-commutativity and orientation terms; a term
        with weight 0 or no operators is left out.
    orient_sign : float, optional
        +1 for orientation-preserving maps, -1 for orientation-reversing ones.

    Returns
    -------
    C : ndarray, shape (k_target, k_source) or (m, k_target, k_source)
        The minimiser, one per target in a stacked ``B``.

    Raises
    ------
    OptionError
        If A and B hold different numbers of functions, k_target * k_source > 4000, or the energy has
        no finite minimiser.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    stack = B.ndim == 3
    Bs = B if stack else B[None]
    ks, kt = A.shape[0], Bs.shape[1]
    if A.shape[1] != Bs.shape[2]:
        raise OptionError(f"source and target have {A.shape[1]} and {B.shape[1]} constraint functions; they must pair up.")
    if ks * kt > 4000:
        raise OptionError(f"solve_energy is for small maps (k_t * k_s <= 4000), got {kt} x {ks}; refine up from a smaller one.")
    n = ks * kt
    mask = laplacian_mask(evals_source, evals_target)
    H = w_descr * np.kron(A @ A.T, np.eye(kt)) + np.diag(w_lap * mask.ravel(order="F"))
    if w_dcomm > 0 and dcomm_source is not None and len(dcomm_source):
        H += w_dcomm * _commutator_normal(np.asarray(dcomm_source), np.asarray(dcomm_target))
    if w_orient > 0 and orient_source is not None and len(orient_source):
        H += w_orient * _commutator_normal(np.asarray(orient_source), orient_sign * np.asarray(orient_target))
    rhs = np.stack([w_descr * (b @ A.T).ravel(order="F") for b in Bs], axis=1)
    H[np.diag_indices(n)] += 1e-10 * max(np.trace(H) / n, 1e-300)  # keeps unconstrained directions at 0
    x = np.linalg.solve(H, rhs)
    C = np.stack([x[:, i].reshape((kt, ks), order="F") for i in range(len(Bs))])
    if not np.all(np.isfinite(C)):
        raise OptionError("the map energy has no finite minimiser; check the descriptor and weight options.")
    return C if stack else C[0]
