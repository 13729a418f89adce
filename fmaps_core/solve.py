"""Map inference (Algorithm 1, §6): one least-squares energy over the functional map C."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from .errors import OptionError

__all__ = ["laplacian_mask", "solve_linear", "solve_energy", "energy_terms"]


def laplacian_mask(evals_source, evals_target) -> np.ndarray:
    """(k_t, k_s) weights (lambda_t,i - lambda_s,j)^2: ||C Lambda_s - Lambda_t C||^2 = sum mask * C^2.

    Eigenvalues are divided by the largest one of the pair so the weight does not depend on scale.
    """
    scale = max(float(np.max(evals_source)), float(np.max(evals_target)), 1e-300)
    es = np.asarray(evals_source) / scale
    et = np.asarray(evals_target) / scale
    return (et[:, None] - es[None, :]) ** 2


def solve_linear(A, B, evals_source, evals_target, w_lap: float = 1e-3) -> np.ndarray:
    """The paper's plain energy ||C A - B||^2 + w_lap ||C Lambda_s - Lambda_t C||^2, solved exactly.

    A (k_s, d) and B (k_t, d) are spectral coefficients of corresponding functions. The Laplacian term
    is diagonal in the entries of C, so each row i of C solves its own k_s x k_s system
    (A A^T + w_lap diag(mask_i)) c_i = A b_i.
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


def energy_terms(C, A, B, mask, dcomm_s, dcomm_t, orient_s, orient_t, orient_sign=1.0):
    """Values of the four energy terms at C (for reporting and candidate scoring)."""
    out = {
        "descriptors": float(np.sum((C @ A - B) ** 2)),
        "laplacian": float(np.sum(mask * C**2)),
    }
    if dcomm_s is not None and len(dcomm_s):
        out["descriptor_commutativity"] = float(np.sum((C @ dcomm_s - dcomm_t @ C) ** 2))
    if orient_s is not None and len(orient_s):
        out["orientation"] = float(np.sum((C @ orient_s - orient_sign * orient_t @ C) ** 2))
    return out


def solve_energy(
    A,
    B,
    evals_source,
    evals_target,
    *,
    dcomm_source=None,
    dcomm_target=None,
    orient_source=None,
    orient_target=None,
    w_descr: float = 1.0,
    w_lap: float = 1e-2,
    w_dcomm: float = 1e-1,
    w_orient: float = 0.0,
    orient_sign: float = 1.0,
    C0=None,
    max_iter: int = 300,
) -> np.ndarray:
    """Minimise the full energy over C (k_t x k_s) with L-BFGS and analytic gradients.

    w_descr ||C A - B||^2 + w_lap sum mask C^2 + w_dcomm sum_f ||C D_s^f - D_t^f C||^2
    + w_orient sum_f ||C O_s^f - s O_t^f C||^2, with s = +1 for orientation-preserving maps
    (Ren et al. 2018) and -1 for orientation-reversing ones. Terms are halved in the code; that
    scales the energy and not its minimiser.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    ks, kt = A.shape[0], B.shape[0]
    mask = laplacian_mask(evals_source, evals_target)
    use_dcomm = w_dcomm > 0 and dcomm_source is not None and len(dcomm_source) > 0
    use_orient = w_orient > 0 and orient_source is not None and len(orient_source) > 0
    Ds = np.asarray(dcomm_source) if use_dcomm else None
    Dt = np.asarray(dcomm_target) if use_dcomm else None
    Os = np.asarray(orient_source) if use_orient else None
    Ot = orient_sign * np.asarray(orient_target) if use_orient else None

    def fun(x):
        C = x.reshape(kt, ks)
        R = C @ A - B
        e = 0.5 * w_descr * np.sum(R * R) + 0.5 * w_lap * np.sum(mask * C * C)
        g = w_descr * (R @ A.T) + w_lap * mask * C
        if use_dcomm:
            Rd = C @ Ds - Dt @ C  # (d, kt, ks)
            e += 0.5 * w_dcomm * np.sum(Rd * Rd)
            g += w_dcomm * (np.einsum("dij,dkj->ik", Rd, Ds) - np.einsum("dki,dkj->ij", Dt, Rd))
        if use_orient:
            Ro = C @ Os - Ot @ C
            e += 0.5 * w_orient * np.sum(Ro * Ro)
            g += w_orient * (np.einsum("dij,dkj->ik", Ro, Os) - np.einsum("dki,dkj->ij", Ot, Ro))
        return e, g.ravel()

    if C0 is None:
        C0 = np.zeros((kt, ks))
        C0[0, 0] = 1.0  # constants map to constants
    res = minimize(fun, np.asarray(C0, float).ravel(), jac=True, method="L-BFGS-B",
                   options={"maxiter": max_iter, "maxcor": 20})
    C = res.x.reshape(kt, ks)
    if not np.all(np.isfinite(C)):
        raise OptionError("the map energy diverged (non-finite C); check the descriptor and weight options.")
    return C
