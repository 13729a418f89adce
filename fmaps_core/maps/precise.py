"""Precise maps: a point map carried onto larger bases and refined there on every vertex.

The refinement's ZoomOut works on a fixed sample of vertices per shape, so the point maps its least
squares see are quantised to the sample spacing, and it stops at the basis size k. Between shapes that
are not isometric (two people, not two poses of one) most of what remains is a smooth sliding of whole
parts that finer bands of C can still correct. :func:`precise_map` continues ZoomOut on every vertex into
a larger basis (Melzi et al. 2019, "ZoomOut", §4: each step fits C to the point map of the step before),
then aligns the source with the target by a deformation and matches in 3-D as well
(:func:`fmaps_core.maps.deform.deformed_maps`): the ZoomOut fixed point is as far as intrinsic energies go.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import OptionError
from ..geometry.mesh import Mesh
from ..spectral.basis import Basis
from .deform import deformed_maps
from .pointwise import fmap_from_pointwise
from .refine import zoomout

__all__ = ["precise_map"]


def precise_map(target_to_source: ArrayLike, source_basis: Basis, target_basis: Basis, source: Mesh, target: Mesh,
                k_start: int, k_final: int, n_steps: int = 5, n_rounds: int = 5,
                n_threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """ZoomOut on every vertex from a point map's C at ``k_start`` to ``k_final`` functions, then deformation rounds.

    The point map is first projected to its functional map in the leading ``k_start`` functions of the
    given bases (C = Phi_t^T M_t Phi_s[T], §6.1), so the bases need not be those the point map came from;
    then each of ``n_steps`` bidirectional ZoomOut steps adds an equal share of the functions, and
    ``n_rounds`` rounds of :func:`~fmaps_core.maps.deform.deformed_maps` align the source with the target
    in 3-D (a smooth displacement in the source's first ``k_final`` functions, then one on every vertex) and
    match there.

    Parameters
    ----------
    target_to_source : array_like of int, shape (n_target,)
        The point map to refine.
    source_basis, target_basis : Basis
        Bases with at least ``k_final`` functions each (unit area, as in :func:`fmaps_core.match`).
    source, target : Mesh
        The meshes the bases belong to (their vertices and triangles; any scale and pose).
    k_start : int
        Size of the start map: where the point map is already reliable (the refinement's k).
    k_final : int
        Size of the result, above ``k_start``.
    n_steps : int, optional
        ZoomOut steps from ``k_start`` to ``k_final``, each one search over all vertices in both directions.
    n_rounds : int, optional
        Smooth deformation rounds after ZoomOut (three on every vertex follow), each two searches over all vertices.
    n_threads : int, optional
        Threads for the nearest-neighbour searches; the result does not depend on it.

    Returns
    -------
    C : ndarray, shape (k_final, k_final)
        The projection of the point map (C = Phi_t^T M_t Phi_s[T]).
    target_to_source : ndarray of int, shape (n_target,)

    Raises
    ------
    OptionError
        If the sizes are not 2 <= k_start < k_final <= the bases' sizes, ``n_steps < 1`` or ``n_rounds < 1``.
    MapError
        If the point map does not fit the bases.
    """
    k_max = min(source_basis.k, target_basis.k)
    if not 2 <= k_start < k_final <= k_max:
        raise OptionError(f"a precise map needs 2 <= k_start < k_final <= {k_max} (the bases' size), "
                          f"got k_start={k_start}, k_final={k_final}.")
    if n_steps < 1:
        raise OptionError(f"a precise map needs at least one step, got n_steps={n_steps}.")
    C = fmap_from_pointwise(target_to_source, source_basis, target_basis, k_start, k_start)
    step = max(1, -(-(k_final - k_start) // n_steps))  # ceil: at most n_steps searches
    C, T = zoomout(C, source_basis, target_basis, k_final=k_final, step=step, n_samples=None, n_threads=n_threads)
    return deformed_maps(C, T, source_basis, target_basis, source.vertices, source.faces, target.vertices,
                         target.faces, n_rounds=n_rounds, n_threads=n_threads)
