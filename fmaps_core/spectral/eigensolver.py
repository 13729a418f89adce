"""The first k eigenpairs of a Laplacian: shift-invert Lanczos (ARPACK) in slices of the spectrum, checked by inertia."""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..errors import BasisError

__all__ = ["eigenpairs"]

_SLICE = 50  # eigenpairs per shift-invert solve (see _sliced)
_OVERLAP = 10  # pairs below its predecessor's top that a slice aims to reach
_SPARE = 5  # pairs a slice asks beyond those it needs: the spacing it is placed by is a guess within ~20 %


def eigenpairs(L, mass, k: int, name: str) -> tuple:
    """(eigenvalues ascending, M-orthonormal eigenvectors) of the k smallest pairs of L x = lambda M x, M = diag(mass).

    Dense for small meshes; otherwise shift-invert Lanczos in slices (:func:`_sliced`). Raises BasisError, naming
    the mesh ``name``, when the solver fails.
    """
    n = L.shape[0]
    if n <= max(3 * k, 400):
        # Small meshes: dense generalized symmetric solve, all pairs at once.
        try:
            w, v = scipy.linalg.eigh(L.toarray(), np.diag(mass))
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise BasisError(f"{name}: the Laplace-Beltrami eigenproblem failed ({exc}); clean the mesh and retry.") from None
        return w[:k], v[:, :k]
    area = mass.sum()
    # Shift-invert around a small negative shift: L + s M is positive definite even with several
    # components (several zero eigenvalues), and the smallest eigenvalues converge first.
    sigma = -1e-3 / area
    v0 = np.random.default_rng(0).standard_normal(n)  # fixed start vector: deterministic result
    # The mass is diagonal, so L x = lambda M x is the standard problem (D L D) y = lambda y with
    # D = M^(-1/2), x = D y: ARPACK then needs no M products and M-inner products (10% faster).
    d = 1.0 / np.sqrt(mass)
    D = sp.diags(d)
    S = (D @ L @ D).tocsc()
    try:
        try:
            w, y = _sliced(S, k, sigma, v0)
        except _Unsliced:  # the slices did not meet: the whole range in one solve
            w, y = _shift_invert(S, sigma, k, v0)
        v = d[:, None] * y
    except (sla.ArpackNoConvergence, sla.ArpackError, RuntimeError) as exc:
        raise BasisError(
            f"{name}: the Laplace-Beltrami eigensolver did not converge for k={k} ({exc}); "
            "try a smaller k or clean the mesh (degenerate or duplicate faces)."
        ) from None
    return w, v


class _Unsliced(Exception):
    """Two slices of the spectrum did not overlap as they must; solved in one piece instead."""


def _shift_invert(S, sigma: float, k: int, v0):
    """The k eigenpairs of S nearest sigma, ascending, by ARPACK in shift-invert mode.

    The shifted matrix comes from a symmetric-mode LU (minimum degree on S + S^T): its factors are a third
    sparser than with scipy's default column ordering. Below the spectrum it is positive definite and
    diagonal pivots are safe; inside it, pivots are checked (a threshold of 0.1).
    """
    n = S.shape[0]
    lu = _shifted_lu(S, sigma, 0.0 if sigma < 0 else 0.1)
    OPinv = sla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    w, y = sla.eigsh(S, k=k, sigma=sigma, which="LM", v0=v0, tol=1e-9, OPinv=OPinv)
    order = np.argsort(w)
    return w[order], y[:, order]


def _shifted_lu(S, x: float, pivot_threshold: float):
    """Symmetric-mode SuperLU of S - x I: minimum degree on S + S^T, diagonal pivots unless below the threshold."""
    return sla.splu((S - x * sp.identity(S.shape[0], format="csc")).tocsc(), permc_spec="MMD_AT_PLUS_A",
                    diag_pivot_thresh=pivot_threshold, options={"SymmetricMode": True})


def _sliced(S, k: int, sigma: float, v0):
    """The k smallest eigenpairs of S, ascending, in slices of about _SLICE eigenpairs.

    ARPACK's own work (orthogonalising and restarting its ~2k Lanczos vectors) grows as k^2 and is most of a
    solve's time, so two solves of 50 pairs take 10-20 % less than one of 100. A solve near a shift finds the
    eigenvalues between its lowest and highest, so a slice that reaches below its predecessor's top joins it.
    Each is centred where the eigenvalue spacing met so far (Weyl's law: lambda_i grows about linearly with i on
    a surface) puts its lowest pair _OVERLAP below that top; when it does not reach that far, it is solved once
    more about the spacing it found. The slices are joined at the widest gap among the pairs both hold, so
    that no cluster of close eigenvalues is split between two solves (their eigenvectors would not be
    orthogonal). A solve can miss copies of a repeated eigenvalue (a symmetric shape, several parts), so the
    result is checked by counting the eigenvalues below a gap above the k-th (:func:`_count_below`).
    """
    if k <= _SLICE + _OVERLAP:
        return _shift_invert(S, sigma, k, v0)
    w, y = _shift_invert(S, sigma, _SLICE, v0)
    while len(w) < k:
        top, count = w[-1], len(w)
        want = max(min(_SLICE, k - count), _OVERLAP) + _OVERLAP + _SPARE
        spacing = max(top, 1e-300) / count
        for _ in range(2):
            try:
                w2, y2 = _shift_invert(S, top + (want / 2 - _OVERLAP) * spacing, want, v0)
            except (sla.ArpackNoConvergence, sla.ArpackError, RuntimeError):  # a shift on an eigenvalue, say
                raise _Unsliced from None
            # Joints between known pairs j and j+1 at a real gap, with the new slice reaching pair j.
            joints = [j for j in range(max(count - 1 - 2 * _OVERLAP, 0), count - 1)
                      if w2[0] <= w[j] + _tolerance(w2) and _real_gap(w, j)]
            if joints:
                break
            spacing = (w2[-1] - w2[0]) / max(len(w2) - 1, 1)  # the density it met, for the second try
        else:
            raise _Unsliced
        j = max(joints, key=lambda i: (w[i + 1] - w[i]) / abs(w[i + 1]))
        new = w2 > 0.5 * (w[j] + w[j + 1])
        shared = count - 1 - j  # known pairs above the joint: the new slice's first ones must be those
        if new.sum() <= shared or not np.allclose(w2[new][:shared], w[j + 1:], rtol=1e-6, atol=_tolerance(w2)):
            raise _Unsliced
        w, y = np.concatenate([w[:j + 1], w2[new]]), np.hstack([y[:, :j + 1], y2[:, new]])
    # Complete up to a gap at or above the k-th pair when as many eigenvalues lie below it as were found.
    gaps = [i for i in range(k - 1, len(w) - 1) if _real_gap(w, i)]
    if not gaps or _count_below(S, 0.5 * (w[gaps[0]] + w[gaps[0] + 1])) != gaps[0] + 1:
        raise _Unsliced
    return w[:k], y[:, :k]


def _tolerance(w) -> float:
    return 1e-9 * max(abs(w[-1]), 1e-300)


def _real_gap(w, i: int) -> bool:
    """Whether eigenvalues i and i + 1 are apart by more than a cluster's spread (1e-6 relative)."""
    return w[i + 1] - w[i] > 1e-6 * max(abs(w[i + 1]), 1e-300)


def _count_below(S, x: float) -> int | None:
    """The number of eigenvalues of S below x, by Sylvester's law of inertia, or None.

    S - x I = P^T L D L^T P from a symmetric-mode LU with diagonal pivots (U = D L^T): as many eigenvalues lie
    below x as D has negative entries. None when the factorisation had to pivot off the diagonal.
    """
    try:
        lu = _shifted_lu(S, x, 0.0)
    except RuntimeError:  # exactly singular: x is an eigenvalue
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    return int(np.count_nonzero(lu.U.diagonal() < 0))
