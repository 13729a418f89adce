"""How far a point map is from moving every small patch of the surface rigidly (a candidate score).

A near-isometric deformation of an articulated body (a person or an animal changing pose) moves each
small patch by nearly a rotation plus a translation. A map that mixes up a body's front and back is
orientation-preserving and fits the intrinsic descriptors almost as well as the true map, yet it sends
a patch of a foot or a face onto a patch of another shape, which no rotation aligns; a left/right
mirror fails the same test, since a proper rotation cannot undo a reflection of a curved patch. The
residual is that of the best proper rotation per patch (Kabsch 1976 with the determinant fixed), so
it is unchanged by a rigid motion of either shape.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import OptionError
from .grid import radius_pairs

__all__ = ["PatchRigidity", "patch_rigidity"]


class PatchRigidity:
    """Patches of target points (every point within ``radius`` of a centre), set up once per target.

    Calling it with the source points that a map sends the target points to returns, per patch, the
    mean squared distance left after the best rotation and translation, divided by radius^2. The
    target side of every patch is fixed, so scoring many maps costs one batched SVD each.

    Parameters
    ----------
    target_points : array_like, shape (m, 3)
        Target points, in the same length unit as the matched points of the calls.
    radius : float
        Patch radius, positive.
    centers : array_like of int, shape (c,), optional
        Points used as patch centres (default: all).

    Raises
    ------
    OptionError
        If the points are not (m, 3) or the radius is not positive.
    """

    def __init__(self, target_points: ArrayLike, radius: float, centers: ArrayLike | None = None) -> None:
        p = np.asarray(target_points, float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise OptionError(f"patch rigidity needs (m, 3) points, got shape {p.shape}.")
        if not radius > 0:
            raise OptionError(f"patch radius must be positive, got {radius}.")
        centers = np.arange(len(p)) if centers is None else np.asarray(centers, dtype=np.int64)
        rows, self.cols, _ = radius_pairs(p[centers], p, radius)  # rows ascending: patch by patch
        self.n = np.bincount(rows, minlength=len(centers))
        self.safe_n = np.maximum(self.n, 1).astype(float)  # divisor for the means (empty patches: 1)
        self.starts = np.concatenate([[0], np.cumsum(self.n)[:-1]]).astype(np.int64)
        self.radius = float(radius)
        self.n_points = len(p)
        # Target side, fixed: each patch's points about their mean, and their spread.
        members = p[self.cols]
        self.p_centred = members - (self._sums(members) / self.safe_n[:, None])[rows]
        self.p_spread = self._sums(np.sum(self.p_centred**2, axis=1)[:, None])[:, 0]

    def _sums(self, values):
        """Per-patch sums of the rows of ``values`` (rows grouped by patch, in order)."""
        if len(self.cols) == 0:
            return np.zeros((len(self.n), values.shape[1]))
        out = np.add.reduceat(values, np.minimum(self.starts, len(values) - 1), axis=0)
        return np.where(self.n[:, None] > 0, out, 0.0)

    def __call__(self, matched_points: ArrayLike, handedness: int = 1) -> np.ndarray:
        """Score a map: the residual of the best rigid motion per patch.

        Parameters
        ----------
        matched_points : array_like, shape (m, 3)
            Source point that the map sends each target point to.
        handedness : {1, -1, 0}, optional
            +1 proper rotations only, -1 reflections only (for maps meant to mirror), 0 either.

        Returns
        -------
        ndarray, shape (c,)
            Mean squared residual / radius^2 per patch, 0 for rigid; NaN for patches of fewer than 4
            points.
        """
        q_all = np.asarray(matched_points, float)
        if q_all.shape != (self.n_points, 3):
            raise OptionError(f"patch rigidity: expected ({self.n_points}, 3) matched points, got {q_all.shape}.")
        q = q_all[self.cols]
        safe = self.safe_n
        q_sum = self._sums(q)
        # H = sum (p - p_mean)(q - q_mean)^T = sum (p - p_mean) q^T, since the centred p sum to zero.
        H = self._sums((self.p_centred[:, :, None] * q[:, None, :]).reshape(-1, 9)).reshape(-1, 3, 3)
        q_spread = self._sums(np.sum(q**2, axis=1)[:, None])[:, 0] - np.sum(q_sum**2, axis=1) / safe
        U, S, Vt = np.linalg.svd(H)
        # max tr(R H) over rotations R is s1 + s2 + det(U V^T) s3 (Kabsch), over reflections the same
        # with -det(U V^T), over both s1 + s2 + s3.
        d = np.where(np.linalg.det(U @ Vt) < 0, -1.0, 1.0)
        fit = S[:, 0] + S[:, 1] + (d * np.sign(handedness) if handedness else 1.0) * S[:, 2]
        out = np.maximum(self.p_spread + q_spread - 2.0 * fit, 0.0) / safe / self.radius**2
        return np.where(self.n >= 4, out, np.nan)


def patch_rigidity(target_points: ArrayLike, matched_points: ArrayLike, radius: float,
                   centers: ArrayLike | None = None, handedness: int = 1) -> np.ndarray:
    """Per patch of target points, the residual of the best rigid motion onto the matched points / radius^2.

    See :class:`PatchRigidity`, which sets the patches up once for many maps.

    Parameters
    ----------
    target_points : array_like, shape (m, 3)
        Points of the target.
    matched_points : array_like, shape (m, 3)
        Source points the map sends them to, in the same length unit (e.g. divided by sqrt(area)).
    radius : float
        Patch radius.
    centers : array_like of int, shape (c,), optional
        Points used as patch centres (default: all).
    handedness : {1, -1, 0}, optional
        +1 proper rotations only, -1 reflections only, 0 either.

    Returns
    -------
    ndarray, shape (c,)
        0 means rigid; NaN for patches of fewer than 4 points.
    """
    p = np.asarray(target_points, float)
    if np.shape(matched_points) != p.shape:
        raise OptionError(f"patch_rigidity needs two point arrays of one shape, got {p.shape} and {np.shape(matched_points)}.")
    return PatchRigidity(p, radius, centers)(matched_points, handedness)
