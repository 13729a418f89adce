"""Consistent functional maps in a shape collection (§8.2): 3-cycle scores, ICSM and map diffusion.

Pure matrix work on dictionaries ``maps[(i, j)] = C_ij``, the map from shape i (source) to shape j
(target), shape (k_j, k_i), so ``C_jl @ C_ij`` maps i to l. No point maps, no meshes.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import connected_components, csgraph_from_dense, shortest_path

from ..errors import MapError, OptionError
from ..maps.refine import procrustes

__all__ = ["cycle_scores", "icsm", "confidences", "diffuse_maps"]


def _check_maps(maps, n):
    for (i, j), C in maps.items():
        if not (0 <= i < n and 0 <= j < n) or i == j:
            raise MapError(f"map key {(i, j)} is not a pair of different shapes among 0..{n - 1}.")
        if np.ndim(C) != 2 or not np.all(np.isfinite(C)):
            raise MapError(f"map {(i, j)} is not a finite 2-d matrix.")


def cycle_scores(maps: dict, n: int, *, k_cycle: int | None = 30) -> dict:
    """Inconsistency of every map from the 3-cycles it closes (Nguyen et al. 2011, on functional maps).

    The cycle i -> j -> l -> i of map (i, j) is ``P = C_li C_jl C_ij`` (k_i x k_i), the identity for
    consistent maps. Its residual is ``||P[:m, :m] - I||_F / sqrt(m)`` over the leading m = k_cycle
    functions (the coarse part, where truncation loses little); a map's score is the median residual
    over all l, so one bad neighbour does not condemn a good map. A map in no complete cycle scores NaN.
    """
    _check_maps(maps, n)
    out = {}
    for (i, j), C_ij in maps.items():
        res = []
        for third in range(n):  # l in the docstring
            if third in (i, j) or (j, third) not in maps or (third, i) not in maps:
                continue
            P = maps[(third, i)] @ (maps[(j, third)] @ C_ij)
            m = min(P.shape) if k_cycle is None else min(k_cycle, *P.shape)
            res.append(np.linalg.norm(P[:m, :m] - np.eye(m)) / np.sqrt(m))
        out[(i, j)] = float(np.median(res)) if res else float("nan")
    return out


def icsm(maps: dict, scores: dict, n: int):
    """ICSM step (Nguyen et al. 2011; paper §8.2): replace each map by the composition along the cheapest path.

    The shape graph has an edge i -> j for each map, weighted by its cycle score (maps without a score
    weigh twice the worst known score). Every pair (i, j) joined by a path gets ``C = C_{p_{m-1} j} ...
    C_{i p_1}`` along the shortest path (Dijkstra, scipy.sparse.csgraph); a good map is its own
    shortest path and is kept, a bad one is bypassed, and a missing one is filled in.
    Returns (maps, paths, costs), keyed by pair; paths are shape-index lists from i to j.
    """
    _check_maps(maps, n)
    known = [s for s in scores.values() if np.isfinite(s)]
    fallback = 2.0 * max(known) if known else 1.0
    W = np.full((n, n), np.inf)
    for (i, j) in maps:
        s = scores.get((i, j), np.nan)
        # A tiny floor keeps zero-score maps as edges (csgraph drops zero weights).
        W[i, j] = max(s if np.isfinite(s) else fallback, 1e-12)
    dist, pred = shortest_path(csgraph_from_dense(W, null_value=np.inf), directed=True, return_predecessors=True)
    new, paths, costs = {}, {}, {}
    for i in range(n):
        for j in range(n):
            if i == j or not np.isfinite(dist[i, j]):
                continue
            path = [j]
            while path[-1] != i:
                path.append(int(pred[i, path[-1]]))
            path.reverse()
            C = maps[(path[0], path[1])]
            for a, b in zip(path[1:-1], path[2:], strict=True):
                C = maps[(a, b)] @ C
            new[(i, j)], paths[(i, j)], costs[(i, j)] = C, path, float(dist[i, j])
    return new, paths, costs


def confidences(costs: dict, scale: float | None = None) -> dict:
    """ICSM confidence of each map, exp(-cost / scale); scale [None]: the median cost (a typical good map)."""
    vals = np.array([c for c in costs.values() if np.isfinite(c)])
    if scale is None:
        scale = float(np.median(vals)) if len(vals) else 1.0
    scale = max(scale, 1e-12)
    return {p: float(np.exp(-c / scale)) for p, c in costs.items()}


def diffuse_maps(maps: dict, weights: dict, n: int, *, steps: int | None = None, k: int | None = None) -> dict:
    """Map diffusion on the "SuperMap" block matrix of all maps (paper §8.2).

    W is (n k) x (n k) with block (j, i) = w_ij C_ij and identity blocks on the diagonal, symmetrised
    with the inverse maps (C_ji^T approximates C_ij for near-isometries). Consistent orthonormal maps
    C_ij = Y_j Y_i^T make W = Y diag(w) Y^T of rank k, so with ``steps=None`` (default) the maps are read
    from W's top-k eigenvectors U: C_ij = polar(U_j) polar(U_i)^T (the limit of the normalised powers
    of W: spectral synchronisation, Singer 2011; Kim et al. 2012; Huang & Guibas 2013). With an
    integer ``steps`` = t, block (j, i) of W^t divided by the total weight of its paths (the same
    power of the weight matrix) is used instead: an average over all compositions of t maps.
    Maps are cut to a common size k [None: the smallest]; each connected group of shapes is diffused
    on its own. Returns maps for every pair within a group.
    """
    _check_maps(maps, n)
    if steps is not None and (int(steps) != steps or steps < 1):
        raise OptionError(f"diffusion steps must be a positive whole number or None, got {steps!r}.")
    if not maps:
        return {}
    k_min = min(min(C.shape) for C in maps.values())
    k = k_min if k is None else int(k)
    if not 1 <= k <= k_min:
        raise OptionError(f"diffusion size k must be in 1..{k_min} (the smallest map), got {k}.")
    w = np.zeros((n, n))
    for (i, j) in maps:
        w[j, i] = max(float(weights.get((i, j), 0.0)), 0.0)
    adj = (w + w.T) > 0
    n_groups, group = connected_components(adj, directed=False)
    out = {}
    for g in range(n_groups):
        members = np.flatnonzero(group == g)
        if len(members) < 2:
            continue
        m = len(members)
        S = np.zeros((m * k, m * k))
        ws = np.eye(m)
        for a, i in enumerate(members):
            S[a * k:(a + 1) * k, a * k:(a + 1) * k] = np.eye(k)
            for b, j in enumerate(members):
                if (i, j) in maps and w[j, i] > 0:
                    block = w[j, i] * maps[(i, j)][:k, :k]
                    S[b * k:(b + 1) * k, a * k:(a + 1) * k] += 0.5 * block
                    S[a * k:(a + 1) * k, b * k:(b + 1) * k] += 0.5 * block.T
                    ws[b, a] += 0.5 * w[j, i]
                    ws[a, b] += 0.5 * w[j, i]
        if steps is None:
            _, vecs = np.linalg.eigh(S)
            U = vecs[:, -k:]
            Y = [procrustes(U[a * k:(a + 1) * k]) for a in range(m)]
            for a, i in enumerate(members):
                for b, j in enumerate(members):
                    if a != b:
                        out[(int(i), int(j))] = Y[b] @ Y[a].T
        else:
            P = np.linalg.matrix_power(S, int(steps))
            Pw = np.linalg.matrix_power(ws, int(steps))
            for a, i in enumerate(members):
                for b, j in enumerate(members):
                    if a != b and Pw[b, a] > 0:
                        out[(int(i), int(j))] = P[b * k:(b + 1) * k, a * k:(a + 1) * k] / Pw[b, a]
    return out
