"""Point maps refined by a deformation of the source onto the target (extrinsic alignment).

Between two people the intrinsic energies no longer single out the true map: at the precision stage's
basis size the ZoomOut fixed point has lower residual, orthogonality and Laplacian-commutativity energies
than the true map's neighbourhood (measured on FAUST-LPS -> FAUST pairs across subjects), so refining
those energies, alone or together (Ren et al. 2021), cannot move towards the truth. What they do not see
is the embedding: :func:`deformed_maps` alternates, in the manner of Smooth Shells (Eisenberger et al.
2020, §4: an alignment in the product of spectral and extrinsic coordinates), between

1. a displacement of the source fitted to both current point maps by least squares: first smooth,
   ``D = X_s + Phi_s tau`` with a Dirichlet penalty ``mu sum_l lambda_l |tau_l|^2`` (the displacement's
   ``int |grad u|^2``, since ``Phi_s`` is mass-orthonormal), then on every vertex with the same kind of
   penalty through the cotangent stiffness matrix, for the detail the basis cannot hold, and
2. both point maps as nearest neighbours in the product space of 3-D position, normal, relief and spectral
   embedding (target ``[X_t, w_n N_t, w_r H_t, w Phi_t]`` against source ``[D, w_n N_D, w_r H_s, w Phi_s C^T]``,
   and the reverse with ``C`` as the inverse), then ``C`` as the mean of both maps' projections.

Where the deformed source lies on the target, a vertex is matched by the surface itself: limbs slid
along their length and shifted joints, which the spectral embedding tolerates, cost distance here.
Position and normal alone still let a part slide where the surface is even (a torso, a thigh): a
deformation that slides fits the surface better than the true one. The relief ``H`` pins it: each
vertex's height above its own surface smoothed by heat diffusion at three scales (a mean-curvature-like
signature of bumps and folds, unchanged by a rigid motion of the part), which the source carries along.
Coordinates are taken at unit area, as the bases are.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.sparse.linalg import splu

from ..errors import OptionError
from ..geometry.differential import face_normals
from ..geometry.neighbors import nearest_neighbors
from ..spectral.basis import Basis
from ..spectral.descriptors import vertex_normals
from ..spectral.laplacian import laplacian
from .pointwise import fmap_from_pointwise

__all__ = ["deformed_maps"]

# Weights of the product space against unit-area coordinates, measured on FAUST-LPS -> FAUST pairs across
# subjects (docs/benchmarks.md): the spectral embedding at 0.01 (0.005 left one pair 12 % worse than the default match, 0.05 kept
# more of the start map), unit normals at 0.03 (they keep the two sides of a thin part apart; without them
# the rounds gained 2 % instead of 5 %), reliefs (each scale at unit spread over both shapes) at 0.035
# (0.02-0.04 gained 7-9 %; from 0.06 on, where two bodies' bumps differ, they outweigh position and pairs got
# worse), and the Dirichlet penalty mu on the displacement, relative to the mass-weighted fit (1e-3 cost 3 %).
SPECTRAL_WEIGHT = 0.01
NORMAL_WEIGHT = 0.03
RELIEF_WEIGHT = 0.035
SMOOTHNESS = 1e-5
# Heat-diffusion radii of the reliefs, fractions of sqrt(area): a fold, a muscle, a limb's girth.
RELIEF_RADII = (0.03, 0.06, 0.12)
# Below this spread (unit-area coordinates) a scale's relief is rounding, far below any bump a mesh can show.
RELIEF_FLOOR = 1e-9
# Rounds on every vertex after the smooth ones, and their stiffness against the mass-weighted fit (1e-3
# and 1e-5 gained less): 3 rounds gained 4 % more, 5 no more than 3.
FINE_ROUNDS = 3
FINE_STIFFNESS = 1e-4


def _projection(target_to_source, source_basis, target_basis, k):
    return fmap_from_pointwise(target_to_source, source_basis, target_basis, k, k)


def _unit_area(vertices, faces):
    """Vertices scaled to unit surface area, as the bases are."""
    v = np.asarray(vertices, float)
    return v / np.sqrt(face_normals(v, np.asarray(faces))[1].sum())


def _reliefs(x, normals, basis: Basis) -> np.ndarray:
    """(n, len(RELIEF_RADII)): each vertex's height along its normal above the heat-smoothed surface.

    Unit-area coordinates and basis; diffusion for t = r^2 / 4 smooths out bumps narrower than about r.
    """
    return np.stack([np.einsum("ij,ij->i", normals, x - basis.diffused(x, r * r / 4.0)) for r in RELIEF_RADII], 1)


def deformed_maps(C: ArrayLike, target_to_source: ArrayLike, source_basis: Basis, target_basis: Basis,
                  source_vertices: ArrayLike, source_faces: ArrayLike, target_vertices: ArrayLike,
                  target_faces: ArrayLike, n_rounds: int = 5, n_threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Alternate a deformation of the source onto the target and both point maps in 3-D.

    Parameters
    ----------
    C : array_like, shape (k, k)
        The functional map to start from, in the leading k functions of both bases.
    target_to_source : array_like of int, shape (n_target,)
        Its point map.
    source_basis, target_basis : Basis
        Unit-area bases with at least k functions; the smooth deformation lives in the source's first k.
    source_vertices, source_faces, target_vertices, target_faces : array_like
        The meshes the bases belong to (vertex rows in the bases' order).
    n_rounds : int, optional
        Rounds of (smooth deformation, point maps); each is two searches over every vertex in 3 + 3 + 3 + k
        dimensions. FINE_ROUNDS rounds on every vertex follow.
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
    # One shift for both (their placement is kept): float32 searches lose the digits of coordinates far from 0.
    centre = Xs.mean(axis=0)
    Xs, Xt = Xs - centre, Xt - centre
    Nt = vertex_normals(Xt, target_faces)
    Hs, Ht = _reliefs(Xs, vertex_normals(Xs, source_faces), bs), _reliefs(Xt, Nt, bt)
    spread = np.sqrt(0.5 * (Hs.var(axis=0) + Ht.var(axis=0)))
    # A flat mesh, in any pose, has only rounding for relief (~1e-16 at unit area): nothing to match there.
    flat = spread <= RELIEF_FLOOR
    Hs[:, flat], Ht[:, flat], spread[flat] = 0.0, 0.0, 1.0
    Hs, Ht = RELIEF_WEIGHT * Hs / spread, RELIEF_WEIGHT * Ht / spread
    target_side = np.hstack([Xt, NORMAL_WEIGHT * Nt, Ht])
    S = nearest_neighbors(Ps, Pt @ C, "auto", n_threads)  # source -> target, C as the inverse map
    ws, wt = np.sqrt(bs.mass)[:, None], np.sqrt(bt.mass)[:, None]
    penalty = SMOOTHNESS * np.diag(bs.evals[:k])
    stiffness = None
    for round_ in range(n_rounds + FINE_ROUNDS):
        if round_ < n_rounds:
            # 1. Displacement tau (k, 3): min sum_i m_t |Phi_s[T_i] tau - (X_t,i - X_s,T_i)|^2
            #    + sum_j m_s |Phi_s[j] tau - (X_t,S_j - X_s,j)|^2 + mu sum_l lambda_l |tau_l|^2.
            A = np.vstack([wt * Ps[T], ws * Ps])
            R = np.vstack([wt * (Xt - Xs[T]), ws * (Xt[S] - Xs)])
            D = Xs + Ps @ np.linalg.solve(A.T @ A + penalty, A.T @ R)
        else:
            # 1'. The same fit for a displacement u on every vertex, with u^T L u (L the cotangent
            #     stiffness matrix, int |grad u|^2) in place of the spectral penalty: a sparse SPD system.
            if stiffness is None:
                stiffness = FINE_STIFFNESS * laplacian(Xs, source_faces)[0]
            D = Xs + _fine_displacement(T, S, bs.mass, bt.mass, Xs, Xt, stiffness)
        # 2. Both point maps in the product space of position, normal, relief and spectral embedding.
        source_side = np.hstack([D, NORMAL_WEIGHT * vertex_normals(D, source_faces), Hs])
        T = nearest_neighbors(np.hstack([target_side, SPECTRAL_WEIGHT * Pt]),
                              np.hstack([source_side, SPECTRAL_WEIGHT * (Ps @ C.T)]), "auto", n_threads)
        S = nearest_neighbors(np.hstack([source_side, SPECTRAL_WEIGHT * Ps]),
                              np.hstack([target_side, SPECTRAL_WEIGHT * (Pt @ C)]), "auto", n_threads)
        C_T = _projection(T, bs, bt, k)
        C = 0.5 * (C_T + _projection(S, bt, bs, k).T)
    return C_T, T


def _fine_displacement(T, S, mass_s, mass_t, Xs, Xt, stiffness) -> np.ndarray:
    """The displacement u (n_s, 3) of the fine rounds: the least-squares fit to both point maps.

    Minimises sum_i m_t |u[T_i] - (X_t,i - X_s,T_i)|^2 + sum_j m_s |u_j - (X_t,S_j - X_s,j)|^2 + u^T L u.
    """
    n = len(Xs)
    weight = mass_s + np.bincount(T, mass_t, n)
    rhs = mass_s[:, None] * (Xt[S] - Xs)
    for c in range(3):
        rhs[:, c] += np.bincount(T, mass_t * (Xt[:, c] - Xs[T, c]), n)
    # A vertex in no face and matched by no target vertex has neither fit nor stiffness: it stays put.
    weight = weight + 1e-12 * weight.max()
    return splu(sp.csc_matrix(sp.diags(weight) + stiffness)).solve(rhs)
