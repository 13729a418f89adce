"""Point maps refined by a smooth deformation of the source onto the target (extrinsic alignment).

Between two people the intrinsic energies no longer single out the true map: at the precision stage's
basis size the ZoomOut fixed point has lower residual, orthogonality and Laplacian-commutativity energies
than the true map's neighbourhood (measured on FAUST-LPS -> FAUST pairs across subjects), so refining
those energies, alone or together (Ren et al. 2021), cannot move towards the truth. What they do not see
is the embedding: :func:`deformed_maps` alternates, in the manner of Smooth Shells (Eisenberger et al.
2020, §4: an alignment in the product of spectral and extrinsic coordinates), between

1. a smooth displacement of the source, ``D = X_s + Phi_s tau``, fitted to both current point maps by
   least squares with a Dirichlet penalty ``mu sum_l lambda_l |tau_l|^2`` (the displacement's
   ``int |grad u|^2``, since ``Phi_s`` is mass-orthonormal), and
2. both point maps as nearest neighbours in the product space of 3-D position, normal and spectral
   embedding (target ``[X_t, w_n N_t, w Phi_t]`` against source ``[D, w_n N_D, w Phi_s C^T]``, and the
   reverse with ``C`` as the inverse), then ``C`` as the mean of both maps' projections.

Where the deformed source lies on the target, a vertex is matched by the surface itself: limbs slid
along their length and shifted joints, which the spectral embedding tolerates, cost distance here.
Coordinates are taken at unit area, as the bases are.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import OptionError
from ..geometry.differential import face_normals
from ..geometry.neighbors import nearest_neighbors
from ..spectral.basis import Basis
from ..spectral.descriptors import vertex_normals
from .pointwise import fmap_from_pointwise

__all__ = ["deformed_maps"]

# Weights of the product space against unit-area coordinates, measured on FAUST-LPS -> FAUST pairs across
# subjects (docs/benchmarks.md): the spectral embedding at 0.01 (0.005 left one pair 12 % worse than the default match, 0.05 kept
# more of the start map), unit normals at 0.03 (they keep the two sides of a thin part apart; without them
# the rounds gained 2 % instead of 5 %), and the Dirichlet penalty mu on the displacement, relative to the
# mass-weighted fit (1e-3 cost 3 %).
SPECTRAL_WEIGHT = 0.01
NORMAL_WEIGHT = 0.03
SMOOTHNESS = 1e-5


def _projection(target_to_source, source_basis, target_basis, k):
    return fmap_from_pointwise(target_to_source, source_basis, target_basis, k, k)


def _unit_area(vertices, faces):
    """Vertices scaled to unit surface area, as the bases are."""
    v = np.asarray(vertices, float)
    return v / np.sqrt(face_normals(v, np.asarray(faces))[1].sum())


def deformed_maps(C: ArrayLike, target_to_source: ArrayLike, source_basis: Basis, target_basis: Basis,
                  source_vertices: ArrayLike, source_faces: ArrayLike, target_vertices: ArrayLike,
                  target_faces: ArrayLike, n_rounds: int = 5, n_threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Alternate a smooth deformation of the source onto the target and both point maps in 3-D.

    Parameters
    ----------
    C : array_like, shape (k, k)
        The functional map to start from, in the leading k functions of both bases.
    target_to_source : array_like of int, shape (n_target,)
        Its point map.
    source_basis, target_basis : Basis
        Unit-area bases with at least k functions; the deformation lives in the source's first k.
    source_vertices, source_faces, target_vertices, target_faces : array_like
        The meshes the bases belong to (vertex rows in the bases' order).
    n_rounds : int, optional
        Rounds of (deformation, point maps); each is two searches over every vertex in 3 + 3 + k dimensions.
    n_threads : int, optional
        Threads for the nearest-neighbour searches; the result does not depend on it.

    Returns
    -------
    C : ndarray, shape (k, k)
        The projection of the final point map (C = Phi_t^T M_t Phi_s[T], §6.1).
    target_to_source : ndarray of int, shape (n_target,)

    Raises
    ------
    OptionError
        If ``n_rounds < 1``.
    """
    if n_rounds < 1:
        raise OptionError(f"a deformed map needs at least one round, got n_rounds={n_rounds}.")
    C = np.asarray(C, float)
    k = C.shape[0]
    T = np.asarray(target_to_source, np.int64)
    bs, bt = source_basis, target_basis
    Ps, Pt = bs.evecs[:, :k], bt.evecs[:, :k]
    Xs, Xt = _unit_area(source_vertices, source_faces), _unit_area(target_vertices, target_faces)
    Nt = NORMAL_WEIGHT * vertex_normals(Xt, target_faces)
    S = nearest_neighbors(Ps, Pt @ C, "auto", n_threads)  # source -> target, C as the inverse map
    ws, wt = np.sqrt(bs.mass)[:, None], np.sqrt(bt.mass)[:, None]
    penalty = SMOOTHNESS * np.diag(bs.evals[:k])
    for _ in range(n_rounds):
        # 1. Displacement tau (k, 3): min sum_i m_t |Phi_s[T_i] tau - (X_t,i - X_s,T_i)|^2
        #    + sum_j m_s |Phi_s[j] tau - (X_t,S_j - X_s,j)|^2 + mu sum_l lambda_l |tau_l|^2.
        A = np.vstack([wt * Ps[T], ws * Ps])
        R = np.vstack([wt * (Xt - Xs[T]), ws * (Xt[S] - Xs)])
        tau = np.linalg.solve(A.T @ A + penalty, A.T @ R)
        D = Xs + Ps @ tau
        Nd = NORMAL_WEIGHT * vertex_normals(D, source_faces)
        # 2. Both point maps in the product space of position, normal and spectral embedding.
        T = nearest_neighbors(np.hstack([Xt, Nt, SPECTRAL_WEIGHT * Pt]),
                              np.hstack([D, Nd, SPECTRAL_WEIGHT * (Ps @ C.T)]), "auto", n_threads)
        S = nearest_neighbors(np.hstack([D, Nd, SPECTRAL_WEIGHT * Ps]),
                              np.hstack([Xt, Nt, SPECTRAL_WEIGHT * (Pt @ C)]), "auto", n_threads)
        C_T = _projection(T, bs, bt, k)
        C = 0.5 * (C_T + _projection(S, bt, bs, k).T)
    return C_T, T
