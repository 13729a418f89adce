"""Per-vertex weights (skin weights, masks) from source to target.

They go through the point map, at each target vertex's point on a source triangle or at its matched
vertex, or through C; then they are limited, normalised and blended with the weights already on the target.
"""

from __future__ import annotations

import numpy as np

from ..errors import OptionError
from ..geometry.triangles import closest_on_triangles, incident_faces

__all__ = ["BLEND_MODES", "TRANSFER_METHODS", "barycentric_points", "blend", "clip_unit", "limit_and_normalize",
           "pull_back_barycentric"]

TRANSFER_METHODS = ("barycentric", "nearest", "spectral")
BLEND_MODES = ("replace", "mix", "add")


def barycentric_points(C, source_basis, target_basis, target_to_source, source_faces, block: int = 20000):
    """Each target vertex as a point on the source surface: a source triangle and barycentric coordinates.

    The point map takes for target vertex i the source vertex j whose mapped delta function Phi_s[j] C^T
    is nearest to Phi_t[i] (§6.1). Here that search continues onto the surface: over the triangles around
    j, the point whose linearly interpolated embedding is nearest to Phi_t[i] (the vertex-to-point idea of
    Ezuz and Ben-Chen 2017, "Deblurring and denoising of maps between shapes"). The corner j is always a
    candidate, so the point is never worse in the embedding than the vertex match; a j in no triangle
    stays the vertex itself.

    Parameters
    ----------
    C : (k_t, k_s) array
        The functional map, source coefficients to target coefficients.
    source_basis, target_basis : Basis
        The bases C is expressed in (n_s and n_t vertices).
    target_to_source : (n_t,) integer array
        The point map.
    source_faces : (m_s, 3) integer array
    block : int
        (target vertex, source triangle) pairs evaluated at once (memory).

    Returns
    -------
    corners : (n_t, 3) integer array
        Source vertices of the triangle each target vertex lands on.
    bary : (n_t, 3) array
        Barycentric coordinates on it (non-negative, rows sum to 1).
    """
    C = np.asarray(C, float)
    kt, ks = C.shape
    faces = np.asarray(source_faces, dtype=np.int64)
    T = np.asarray(target_to_source, dtype=np.int64)
    emb_s = source_basis.evecs[:, :ks] @ C.T  # source vertices in the target's spectral coordinates
    emb_t = target_basis.evecs[:, :kt]
    offsets, face_ids = incident_faces(faces, source_basis.n_vertices)
    counts = offsets[T + 1] - offsets[T]
    owner = np.repeat(np.arange(len(T)), counts)  # one (target vertex, incident source face) pair per row
    local = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
    pair_face = face_ids[offsets[T][owner] + local]
    best_d = np.full(len(T), np.inf)
    corners = np.repeat(T[:, None], 3, axis=1)
    bary = np.zeros((len(T), 3))
    bary[:, 0] = 1.0
    for s in range(0, len(owner), block):
        o, tri = owner[s : s + block], faces[pair_face[s : s + block]]
        b, d = closest_on_triangles(emb_t[o], emb_s[tri[:, 0]], emb_s[tri[:, 1]], emb_s[tri[:, 2]])
        # The best triangle per target vertex: sort the block's pairs by (owner, distance), take each first.
        order = np.lexsort((d, o))
        first = order[np.r_[True, o[order][1:] != o[order][:-1]]]
        win = first[d[first] < best_d[o[first]]]
        best_d[o[win]], corners[o[win]], bary[o[win]] = d[win], tri[win], b[win]
    return corners, bary


def pull_back_barycentric(weights, corners, bary):
    """Source vertex functions at the target's points on the source (see :func:`barycentric_points`).

    A convex combination of three source rows per target vertex, so values stay in the source's range
    and rows summing to 1 still do.

    Parameters
    ----------
    weights : (n_s, d) array
    corners : (n_t, 3) integer array
    bary : (n_t, 3) array

    Returns
    -------
    (n_t, d) array
    """
    return np.einsum("ic,icd->id", bary, np.asarray(weights, float)[corners])


def clip_unit(moved):
    """Weights moved through C (§8.3) clipped to [0, 1], any shape.

    Smooth but low-pass: k functions cannot hold a sharp border, so values ring around it and a little
    past the source's range.
    """
    return np.clip(moved, 0.0, 1.0)


def limit_and_normalize(weights, max_influences: int = 4, normalize: bool = True):
    """Keep the ``max_influences`` largest weights per vertex (0: all) and scale each row to sum 1.

    Parameters
    ----------
    weights : (n, d) array
    max_influences : int
    normalize : bool
        Rows that are all zero stay zero.

    Returns
    -------
    (n, d) array, a new one
    """
    w = np.array(weights, dtype=np.float64)
    if max_influences and w.shape[1] > max_influences:
        drop = np.argsort(-w, axis=1)[:, max_influences:]
        np.put_along_axis(w, drop, 0.0, axis=1)
    if normalize:
        total = w.sum(axis=1, keepdims=True)
        w = np.divide(w, total, out=np.zeros_like(w), where=total > 0)
    return w


def blend(existing, transferred, mode: str = "replace", factor: float = 1.0):
    """New weights from the target's ``existing`` ones and the ``transferred`` ones.

    "replace": the transferred weights; "mix": (1 - factor) existing + factor transferred (rows summing to
    1 keep summing to 1); "add": existing + factor transferred, clipped to 1.

    Parameters
    ----------
    existing, transferred : (n, d) arrays
    mode : {"replace", "mix", "add"}
    factor : float in [0, 1]

    Returns
    -------
    (n, d) array
    """
    if mode not in BLEND_MODES:
        raise OptionError(f"mode must be one of {', '.join(BLEND_MODES)}, got {mode!r}.")
    if not 0.0 <= factor <= 1.0:
        raise OptionError(f"the mix factor must be in [0, 1], got {factor}.")
    if mode == "replace":
        return np.asarray(transferred, float)
    if mode == "mix":
        return (1.0 - factor) * np.asarray(existing, float) + factor * np.asarray(transferred, float)
    return np.minimum(np.asarray(existing, float) + factor * np.asarray(transferred, float), 1.0)
