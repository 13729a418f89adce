"""Generalized winding numbers (Jacobson, Kavan and Sorkine-Hornung 2013): which side of a surface a point is on.

For a closed, outward-wound surface the winding number is 1 inside and 0 outside; where the surface has been
pushed through itself (a finger deflated past its axis) it is inside out, and just outside it along its own
normals the winding number is -1. It is the sum over faces of each triangle's signed solid angle / 4 pi.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["winding_numbers"]

_PAIRS_PER_CHUNK = 1 << 20  # point-triangle pairs per block: about 100 MB of temporaries


def winding_numbers(vertices: ArrayLike, faces: ArrayLike, points: ArrayLike) -> np.ndarray:
    """Winding number of the triangle mesh (vertices, faces) at each of ``points`` (q, 3).

    Each triangle's solid angle by van Oosterom and Strackee (1983), summed; exact for any point off the
    surface, whatever the mesh's holes or parts (an open surface gives fractions).
    """
    # float32: each solid angle to about 1e-6 of a sphere, far below the half that tells a side; twice as fast.
    v = np.asarray(vertices, np.float32)
    f = np.asarray(faces, np.int64)
    p = np.asarray(points, np.float32)
    out = np.zeros(len(p))
    if not len(f) or not len(p):
        return out
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    step = max(1, _PAIRS_PER_CHUNK // len(f))
    for i in range(0, len(p), step):
        q = p[i:i + step, None, :]
        x, y, z = a[None] - q, b[None] - q, c[None] - q
        lx, ly, lz = (np.sqrt(np.einsum("ijk,ijk->ij", w, w)) for w in (x, y, z))
        # det [x y z], written out (np.cross allocates and is slower)
        det = (x[..., 0] * (y[..., 1] * z[..., 2] - y[..., 2] * z[..., 1])
               + x[..., 1] * (y[..., 2] * z[..., 0] - y[..., 0] * z[..., 2])
               + x[..., 2] * (y[..., 0] * z[..., 1] - y[..., 1] * z[..., 0]))
        den = (lx * ly * lz + np.einsum("ijk,ijk->ij", x, y) * lz + np.einsum("ijk,ijk->ij", y, z) * lx
               + np.einsum("ijk,ijk->ij", z, x) * ly)
        out[i:i + step] = np.arctan2(det, den).sum(axis=1, dtype=np.float64) / (2 * np.pi)
    return out
