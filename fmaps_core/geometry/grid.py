"""Fixed-radius neighbour pairs of 3D points on a uniform grid, in numpy alone.

The default pipeline needs these pairs in three places (welding coincident vertices, the height
descriptors' balls, the patches of the rigidity score). scipy's kd-tree answers the same questions,
but importing ``scipy.spatial`` costs 0.13 s of every run's start-up, a tenth of a 5k-vertex match.
"""

from __future__ import annotations

import numpy as np

__all__ = ["radius_pairs", "close_pairs", "runs"]

_MAX_CANDIDATES = 1 << 22  # candidate pairs examined at once, per grid offset
_CUBES = 1 << 20  # cubes per axis at most
_BRUTE_PAIRS = 1 << 22  # up to this many query-point pairs, all distances are computed


def radius_pairs(queries, points, radius: float):
    """All (i, j, d) with d = |queries[i] - points[j]| <= radius, as three arrays (i, then j, ascending).

    Points are binned in cubes of side at least ``radius``; a query's neighbours lie in its own cube
    or the 26 around it. At most 2^20 cubes per axis, so that a cube's key fits int64 whatever the
    radius (the welding tolerance is 1e-9 of the extent).
    """
    q = np.asarray(queries, float).reshape(-1, 3)
    p = np.asarray(points, float).reshape(-1, 3)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if len(q) == 0 or len(p) == 0 or not radius >= 0:
        return empty
    if len(q) * len(p) <= _BRUTE_PAIRS:
        # Few points (the descriptors' and the rigidity score's samples): all distances at once.
        q2, p2 = np.sum(q**2, axis=1), np.sum(p**2, axis=1)
        d2 = q @ (-2.0 * p.T)
        d2 += p2
        # |q|^2 moved to the right-hand side, with slack for cancellation; the exact test is below.
        i, j = np.nonzero(d2 <= (radius**2 + 1e-12 * (q2.max() + p2.max())) - q2[:, None])
        d = np.sqrt(np.sum((q[i] - p[j]) ** 2, axis=1))
        near = d <= radius
        return i[near], j[near], d[near]
    origin = np.minimum(q.min(axis=0), p.min(axis=0))
    extent = float(max(np.ptp(q, axis=0).max(), np.ptp(p, axis=0).max()))
    cube = max(float(radius), extent / _CUBES, np.finfo(float).tiny)
    side = _CUBES + 3  # cube coordinates run 0.._CUBES, shifted by one so that neighbours stay >= 0

    def cubes(x):
        return np.minimum(np.floor((x - origin) / cube).astype(np.int64), _CUBES) + 1

    def keys(c):
        return (c[:, 0] * side + c[:, 1]) * side + c[:, 2]

    key_p = keys(cubes(p))
    order = np.argsort(key_p, kind="stable")
    key_sorted = key_p[order]
    cq = cubes(q)
    key_q = keys(cq)
    # Which queries can reach the cube below / above on each axis: those within radius of that face
    # (with a radius far below the cube, the welding case, almost none).
    # A little slack for rounding: it only adds cubes to look in.
    offset_in_cube = (q - origin) - (cq - 1) * cube
    slack = float(radius) + 1e-9 * cube
    reach = {-1: offset_in_cube <= slack, 0: np.ones(q.shape, bool), 1: cube - offset_in_cube <= slack}
    with np.errstate(over="ignore"):  # inf for radii past 1e154: every candidate passes, as the exact test does
        slack_sq = np.float64(radius) ** 2 * (1 + 1e-9) + np.finfo(float).tiny
    out_i, out_j, out_d = [], [], []
    for dx, dy, dz in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T:
        qi = np.flatnonzero(reach[dx][:, 0] & reach[dy][:, 1] & reach[dz][:, 2])
        key = key_q[qi] + (dx * side + dy) * side + dz
        lo = np.searchsorted(key_sorted, key, "left")
        count = np.searchsorted(key_sorted, key, "right") - lo
        qi, lo, count = qi[count > 0], lo[count > 0], count[count > 0]
        # Each query's run of points, expanded a chunk of queries at a time to bound the memory.
        ends = np.cumsum(count)
        start = 0
        while start < len(qi):
            stop = max(int(np.searchsorted(ends, (ends[start - 1] if start else 0) + _MAX_CANDIDATES, "right")), start + 1)
            rows, at = runs(qi[start:stop], lo[start:stop], count[start:stop])
            cols = order[at]
            diff = q[rows] - p[cols]
            # Squared distances rule out most candidates without a square root; the few near the sphere are
            # then tested as the brute-force path tests them, so both keep the same pairs and distances.
            near = np.einsum("ij,ij->i", diff, diff) <= slack_sq
            rows, cols = rows[near], cols[near]
            d = np.sqrt(np.sum(diff[near] ** 2, axis=1))
            near = d <= radius
            out_i.append(rows[near])
            out_j.append(cols[near])
            out_d.append(d[near])
            start = stop
    if not out_i:
        return empty
    i, j, d = np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_d)
    s = np.argsort(i * len(p) + j)  # i, then j: one key (the pairs are distinct), faster than a lexsort
    return i[s], j[s], d[s]


def runs(owners, starts, counts) -> tuple:
    """Runs of consecutive indices laid end to end: (the owner of each element, its index).

    Run i is starts[i], starts[i] + 1, ..., starts[i] + counts[i] - 1, owned by owners[i].
    """
    counts = np.asarray(counts, np.int64)
    rows = np.repeat(owners, counts)
    within = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
    return rows, np.repeat(starts, counts) + within


def close_pairs(points, radius: float) -> np.ndarray:
    """(m, 2) index pairs i < j of points within ``radius`` of each other."""
    i, j, _ = radius_pairs(points, points, radius)
    keep = i < j
    return np.stack([i[keep], j[keep]], axis=1)
