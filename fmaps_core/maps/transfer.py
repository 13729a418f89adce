"""Function transfer through a functional map alone, no point map (§8.3, Figures 7 and 12).

Scalar or vector functions move as b = C a; a segmentation moves as its indicator functions, and each
target vertex takes the segment whose transferred indicator is largest; coordinates move as colours.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import MapError
from ..spectral.basis import Basis
from .fmap import FunctionalMap, same_basis

__all__ = ["SegmentTransfer", "as_fmap", "coordinate_colors", "transfer_coordinates", "transfer_function",
           "transfer_segmentation"]


def as_fmap(C, source_basis: Basis | None = None, target_basis: Basis | None = None) -> FunctionalMap:
    """A FunctionalMap from C and two bases, or the given FunctionalMap (bases, if given, must be its own)."""
    if isinstance(C, FunctionalMap):
        for given, own, nm in ((source_basis, C.source_basis, "source"), (target_basis, C.target_basis, "target")):
            k = C.k_source if nm == "source" else C.k_target
            if given is not None and not same_basis(given, own, k):
                raise MapError(f"the {nm} basis given is not the {nm} basis of the FunctionalMap.")
        return C
    if source_basis is None or target_basis is None:
        raise MapError("a C matrix needs its source and target bases (or pass a FunctionalMap).")
    return FunctionalMap(C, source_basis, target_basis)


def transfer_function(C, source_basis: Basis | None, target_basis: Basis | None, functions) -> np.ndarray:
    """Source vertex functions (n_s,) or (n_s, d) on the target through C: Phi_t C Phi_s^T M_s f (§8.3).

    ``C`` is a (k_t, k_s) matrix with its bases, or a FunctionalMap (then the bases may be None).
    """
    return as_fmap(C, source_basis, target_basis).transfer(functions)


class SegmentTransfer(NamedTuple):
    """Result of :func:`transfer_segmentation`."""

    labels: np.ndarray  # (n_t,) segment id of each target vertex (argmax of ``soft``)
    soft: np.ndarray  # (n_t, n_segments) transferred indicator functions, columns in the order of ``ids``
    ids: np.ndarray  # (n_segments,) the distinct source labels, sorted


def transfer_segmentation(C, source_basis: Basis | None, target_basis: Basis | None, labels) -> SegmentTransfer:
    """Source segment ids (n_s,) on the target: indicator functions through C, argmax per vertex (Figure 12).

    Any integer ids work (e.g. -1 for "in no segment", which is then a segment of its own).
    """
    fm = as_fmap(C, source_basis, target_basis)
    labels = np.asarray(labels)
    n = fm.source_basis.n_vertices
    if labels.shape != (n,) or not (np.issubdtype(labels.dtype, np.integer) or labels.dtype == bool):
        raise MapError(f"segment labels must be whole numbers, one per source vertex ({n}), got {labels.dtype} {labels.shape}.")
    ids = np.unique(labels)
    soft = fm.transfer((labels[:, None] == ids[None, :]).astype(np.float64))
    return SegmentTransfer(ids[np.argmax(soft, axis=1)], soft, ids)


def coordinate_colors(vertices) -> np.ndarray:
    """XYZ as colours, the paper's Figure 7: each axis scaled to [0, 1] over the bounding box.

    Parameters
    ----------
    vertices : (n, 3) array

    Returns
    -------
    (n, 3) array in [0, 1]; an axis along which the mesh is flat gives 0.
    """
    v = np.asarray(vertices, dtype=float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return (v - lo) / np.where(hi > lo, hi - lo, 1.0)


def transfer_coordinates(C, source_basis: Basis | None, target_basis: Basis | None, source_vertices):
    """The paper's Figure 7: source XYZ as colours in [0, 1] and their image on the target through C.

    Returns (source_colours (n_s, 3), target_colours (n_t, 3)); the target's are clipped to [0, 1]
    (the truncated basis rings slightly past the source's range).
    """
    fm = as_fmap(C, source_basis, target_basis)
    v = np.asarray(source_vertices, dtype=float)
    if v.shape != (fm.source_basis.n_vertices, 3):
        raise MapError(f"source_vertices must have shape ({fm.source_basis.n_vertices}, 3), got {v.shape}.")
    colors = coordinate_colors(v)
    return colors, np.clip(fm.transfer(colors), 0.0, 1.0)
