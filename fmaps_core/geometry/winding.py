"""Generalized winding numbers (Jacobson, Kavan and Sorkine-Hornung 2013): which side of a surface a point is on.

For a closed, outward-wound surface the winding number is 1 inside and 0 outside; where the surface has been
pushed through itself (a finger deflated past its axis) it is inside out, and just outside it along its own
normals the winding number is -1. It is the sum over faces of each triangle's signed solid angle / 4 pi.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .differential import face_normals
from .grid import radius_pairs, runs

__all__ = ["winding_numbers", "fast_winding_numbers"]

_PAIRS_PER_CHUNK = 1 << 20  # point-triangle pairs per block: about 100 MB of temporaries
# Groups of faces count as one dipole from beyond FAR_RADII of their radius: the dipole's error is then under
# about half of the group's solid angle, which is under 0.8 sr from that far (within 0.05 of the exact winding
# number in all on FAUST bodies, a TOSCA cat and a deflated body: far below the half that tells a side).
FAR_RADII = 2.0


def winding_numbers(vertices: ArrayLike, faces: ArrayLike, points: ArrayLike) -> np.ndarray:
    """Winding number of the triangle mesh (vertices, faces) at each of ``points`` (q, 3).

    Each triangle's solid angle by van Oosterom and Strackee (1983), summed; exact for any point off the
    surface, whatever the mesh's holes or parts (an open surface gives fractions).
    """
    # float32: each solid angle to about 1e-6 of a sphere, far below the half that tells a side; twice as fast.
    f = np.asarray(faces, np.int64)
    v, p = (x.astype(np.float32) for x in _unit_frame(vertices, points))
    out = np.zeros(len(p))
    if not len(f) or not len(p):
        return out
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    step = max(1, _PAIRS_PER_CHUNK // len(f))
    for i in range(0, len(p), step):
        out[i:i + step] = _solid_angles(a[None], b[None], c[None], p[i:i + step, None, :]).sum(axis=1, dtype=np.float64)
    return out / (4 * np.pi)


def _unit_frame(vertices, points) -> tuple:
    """(vertices, points) as float64, centred on the vertices and scaled to a largest extent of 1.

    Winding numbers do not change under translation and scaling, and float32 then neither overflows (1e60) nor
    flushes to zero (1e-60).
    """
    v = np.asarray(vertices, float)
    p = np.asarray(points, float).reshape(-1, 3)
    if not len(v):
        return v.reshape(-1, 3), p
    centre = v.mean(axis=0)
    scale = float(np.abs(v - centre).max())
    scale = scale if np.isfinite(scale) and scale > 0 else 1.0
    return (v - centre) / scale, (p - centre) / scale


def _solid_angles(a, b, c, q):
    """Signed solid angles of triangles (a, b, c) seen from q, broadcast over the leading axes."""
    x, y, z = a - q, b - q, c - q
    lx, ly, lz = (np.sqrt(np.einsum("...k,...k->...", w, w)) for w in (x, y, z))
    # det [x y z], written out (np.cross allocates and is slower)
    det = (x[..., 0] * (y[..., 1] * z[..., 2] - y[..., 2] * z[..., 1])
           + x[..., 1] * (y[..., 2] * z[..., 0] - y[..., 0] * z[..., 2])
           + x[..., 2] * (y[..., 0] * z[..., 1] - y[..., 1] * z[..., 0]))
    den = (lx * ly * lz + np.einsum("...k,...k->...", x, y) * lz + np.einsum("...k,...k->...", y, z) * lx
           + np.einsum("...k,...k->...", z, x) * ly)
    return 2.0 * np.arctan2(det, den)


def fast_winding_numbers(vertices: ArrayLike, faces: ArrayLike, points: ArrayLike) -> np.ndarray:
    """:func:`winding_numbers` to within about 0.05, far faster on large meshes (Barill et al. 2018).

    Faces are grouped in grid cells of about sqrt(m) / FAR_RADII faces each; a group farther than FAR_RADII of
    its radius from a point counts as one dipole, its area vector at its area-weighted centre (the solid angle's
    first term); nearer groups' faces are summed exactly. Enough to tell inside (1), outside (0) and inside out
    (-1) apart at points off the surface.
    """
    v, p = _unit_frame(vertices, points)
    f = np.asarray(faces, np.int64)
    out = np.zeros(len(p))
    normals, areas = face_normals(v, f) if len(f) else (None, np.zeros(0))
    if not len(p) or not areas.sum() > 0:
        return out  # no surface: every solid angle is 0
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    centres = (a + b + c) / 3.0
    # Cells of about `per` faces each on a surface ((area / side^2) cells of m / per faces). A point's exact sum
    # covers about FAR_RADII^2 groups of `per` faces, its dipoles m / per groups: the least work at this size.
    # At most 2^20 cells per axis, so that a cell's key fits int64 (slivers: a small area in a large extent).
    per = max(1.0, np.sqrt(len(f)) / FAR_RADII)
    low = centres.min(axis=0)
    side = max(float(np.sqrt(areas.sum() * per / len(f))), float(np.ptp(centres, axis=0).max()) / (1 << 20), 1e-300)
    cell = np.minimum(np.floor((centres - low) / side).astype(np.int64), 1 << 20)
    span = cell.max(axis=0) + 1
    _, group = np.unique((cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2], return_inverse=True)
    n_groups = int(group.max()) + 1
    weight = np.bincount(group, areas, n_groups)
    mid = np.stack([np.bincount(group, areas * centres[:, d], n_groups) for d in range(3)], axis=1)
    mid /= np.maximum(weight, 1e-300)[:, None]
    plain = weight <= 0  # groups of zero-area faces only: their centre is their faces' mean
    counts = np.bincount(group, minlength=n_groups)
    mid[plain] = np.stack([np.bincount(group, centres[:, d], n_groups) for d in range(3)], axis=1)[plain] / counts[plain, None]
    N = np.stack([np.bincount(group, areas * normals[:, d], n_groups) for d in range(3)], axis=1)
    reach = np.zeros(n_groups)
    for corner in (a, b, c):
        np.maximum.at(reach, group, np.linalg.norm(corner - mid[group], axis=1))
    reach *= FAR_RADII
    order = np.argsort(group, kind="stable")
    bounds = np.searchsorted(group[order], np.arange(n_groups + 1))
    a32, b32, c32 = (x.astype(np.float32) for x in (a, b, c))  # as in winding_numbers: twice as fast

    def dipoles(q, g):
        """Each point's summed dipole terms of the groups g (one group per point, or all groups per point)."""
        d = mid[g] - q
        return np.einsum("...k,...k->...", d, N[g]) / np.maximum(np.linalg.norm(d, axis=-1), 1e-300) ** 3

    # Points a block at a time, so that the near (point, face) pairs stay bounded whatever their number.
    step = max(1, _PAIRS_PER_CHUNK // max(n_groups, int(FAR_RADII**2 * per * 8)))
    for s in range(0, len(p), step):
        q = p[s:s + step]
        w = dipoles(q[:, None], np.arange(n_groups)[None]).sum(axis=1)  # every group as a dipole
        rows, cols, dist = radius_pairs(q, mid, float(reach.max()))
        near = dist <= reach[cols]  # these groups' faces instead of their dipoles
        rows, cols = rows[near], cols[near]
        w -= np.bincount(rows, dipoles(q[rows], cols), len(q))
        pair_rows, at = runs(rows, bounds[cols], bounds[cols + 1] - bounds[cols])
        fi = order[at]
        w += np.bincount(pair_rows, _solid_angles(a32[fi], b32[fi], c32[fi], q[pair_rows].astype(np.float32)), len(q))
        out[s:s + step] = w
    return out / (4 * np.pi)
