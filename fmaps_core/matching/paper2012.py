"""The paper's own matching pipeline (§7.1): segments, segment pairs, one linear solve, ICP.

Both shapes are segmented by the persistence of their WKS at one energy (:mod:`fmaps_core.spectral.segment`);
each segment gets a descriptor (the area integral of the WKS over it); segments with similar
descriptors pair up; each pair gives heat kernel maps of the two segments and of their seed points
(Ovsjanikov et al. 2010) as corresponding functions; with the WKS they form the constraints of the
plain energy ||C A - B||^2 + w_lap ||C Lambda_s - Lambda_t C||^2, solved in closed form
(:func:`fmaps_core.solve_linear`); the map is refined by the spectral ICP (§6.2) and converted to a
point map (§6.1). Exposed as ``match(..., method="paper2012")``.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from ..errors import OptionError
from ..geometry.mesh import as_mesh
from ..geometry.neighbors import nearest_neighbors
from ..maps.refine import icp
from ..maps.solve import solve_linear
from ..spectral.basis import Basis, unit_bases
from ..spectral.descriptors import landmark_functions, normalize_functions, region_functions, wks
from ..spectral.segment import Segmentation, segment
from .result import Match

__all__ = ["match", "segment_descriptors", "segment_pairs", "segment_functions"]


def segment_descriptors(segmentation: Segmentation, basis: Basis, n_energies: int = 100, kind: str = "mean") -> np.ndarray:
    """(n_segments, n_energies) WKS of each segment: its area integral ("sum", §7.1) or area mean ("mean").

    With the basis at unit area each WKS energy integrates to 1 over the shape (the eigenfunctions
    have unit norm), so a "sum" entry is the share of that energy's band lying in the segment and
    compares across shapes as it is. The "mean" (sum / segment area) changes less when the flat body
    between the protrusions is shared out differently among the segments, as bending does, so means pair
    segments of bent shapes more reliably.
    """
    if kind not in ("sum", "mean"):
        raise OptionError(f"segment descriptor kind must be 'sum' or 'mean', got {kind!r}.")
    b = basis.scaled_to_unit_area()
    R = region_functions(b.n_vertices, segmentation.masks())  # (n, S) indicators
    d = R.T @ (b.mass[:, None] * wks(b, n_energies))
    if kind == "mean":
        d /= np.maximum(R.T @ b.mass, 1e-300)[:, None]
    return d


def segment_pairs(desc_source, desc_target, ratio: float = 0.5):
    """Candidate segment pairs (i, j, distance): consistent pairs of similar descriptors.

    Descriptors are compared in log scale (WKS values span orders of magnitude across energies).

    Pair (i, j) is a candidate when its descriptor distance is within (1 + ratio) times the best one
    of source segment i and within (1 + ratio) times the best one of target segment j: mutual nearest
    neighbours always are; near-ties (a left and a right hand) are kept as alternatives, to be told
    apart by :func:`match`. Sorted by distance.
    """
    ls = np.log(np.maximum(np.asarray(desc_source, float), 1e-300))
    lt = np.log(np.maximum(np.asarray(desc_target, float), 1e-300))
    d = np.linalg.norm(ls[:, None, :] - lt[None, :, :], axis=2)
    tol = 1.0 + ratio
    ok = (d <= tol * d.min(axis=1, keepdims=True) + 1e-12) & (d <= tol * d.min(axis=0, keepdims=True) + 1e-12)
    pairs = [(int(i), int(j), float(d[i, j])) for i, j in zip(*np.nonzero(ok), strict=True)]
    return sorted(pairs, key=lambda p: p[2])


def _assignments(pairs, n_source, max_assignments):
    """One-to-one choices among candidate pairs, one pair for every source segment that has one.

    Best first by total descriptor distance; at most ``max_assignments``. Each segment's three nearest
    candidates are considered (at most 3^7 combinations for 7 segments).
    """
    options = [[p for p in pairs if p[0] == i][:3] for i in range(n_source)]  # pairs are sorted by distance
    options = [o for o in options if o]
    out = []
    for combo in itertools.product(*options):
        targets = [p[1] for p in combo]
        if len(set(targets)) == len(targets):
            out.append(combo)
    if not out:  # no one-to-one choice covers every segment: take pairs greedily by distance
        used_s, used_t, greedy = set(), set(), []
        for p in pairs:
            if p[0] not in used_s and p[1] not in used_t:
                greedy.append(p)
                used_s.add(p[0])
                used_t.add(p[1])
        out = [tuple(greedy)]
    out.sort(key=lambda c: sum(p[2] for p in c))
    return out[:max_assignments]


def segment_functions(basis: Basis, segmentation: Segmentation, segments, times=(1e-3, 1e-2), seed_radius=0.1):
    """Heat kernel maps of the given segments, (n, len(segments) * (len(times) + 1)).

    For each segment: its indicator diffused by heat for each time (unit-area time units;
    exp(-lambda t) on its spectral coefficients, Ovsjanikov et al. 2010) and the heat kernel map of
    its seed vertex (:func:`landmark_functions` with confidence radius ``seed_radius``).
    """
    b = basis.scaled_to_unit_area()
    R = region_functions(b.n_vertices, [segmentation.labels == s for s in segments])
    coef = b.project(R)
    out = [b.reconstruct(np.exp(-b.evals * t)[:, None] * coef) for t in times]
    out.append(landmark_functions(b, segmentation.seeds[list(segments)], seed_radius))
    return np.hstack(out)


def match(
    source,
    target,
    *,
    k: int = 100,
    energy: int = 5,
    persistence: float = 0.06,
    n_descriptors: int = 100,
    descriptor_step: int = 5,
    descriptor: str = "mean",
    pair_ratio: float = 0.5,
    max_assignments: int = 16,
    w_segments: float = 1.0,
    w_lap: float = 1e-1,
    heat_times=(1e-3, 1e-2),
    seed_radius: float = 0.1,
    k_solve: int = 20,
    icp_iterations: int = 20,
    laplacian_weights: str = "cotangent",
    cache_dir=None,
    n_jobs: int = 1,
    source_basis: Basis | None = None,
    target_basis: Basis | None = None,
) -> Match:
    """The paper's pipeline (§7.1) from ``source`` to ``target`` (Meshes, paths or (vertices, faces)).

    Options (defaults in brackets): k [100] eigenfunctions, the size of C; energy [5] and persistence
    [0.06] of the segmentation (see :func:`fmaps_core.segment`); n_descriptors [100] WKS energies, every
    descriptor_step-th [5] a constraint; descriptor ["mean"] segment descriptor, or the paper's "sum"
    (:func:`segment_descriptors`); pair_ratio [0.5] how near a tie a second candidate segment
    pair may be (:func:`segment_pairs`); max_assignments [16] one-to-one choices of segment pairs
    tried; w_segments [1] weight of the segment functions against the WKS (both unit-normalised);
    w_lap [1e-1] Laplacian commutativity weight of :func:`solve_linear`; heat_times [(1e-3, 1e-2)]
    and seed_radius [0.1] of the heat kernel maps (:func:`segment_functions`); k_solve [20] size of
    the solved map, at which the choices are compared; icp_iterations [20] at k_solve and again at k
    (from the zero-padded map); laplacian_weights, cache_dir, n_jobs,
    source_basis, target_basis as in :func:`fmaps_core.match`.

    Left and right limbs have near-equal descriptors, so every one-to-one choice among the candidate
    pairs is solved, and the one whose point map (at k_solve, on 1000 vertex samples) best preserves
    the WKS is refined. Being intrinsic, this cannot tell a map from its
    mirror image on a bilateral shape; ``match(method="default")`` can.
    """
    t_start = time.perf_counter()
    timings = {}
    src = as_mesh(source, "source")
    tgt = as_mesh(target, "target")
    if int(k) != k or k < 2:
        raise OptionError(f"k must be a whole number of at least 2, got {k!r}.")
    if not 0 <= pair_ratio:
        raise OptionError(f"pair_ratio must be >= 0, got {pair_ratio!r}.")
    if max_assignments < 1:
        raise OptionError(f"max_assignments must be at least 1, got {max_assignments!r}.")
    timings["load"] = time.perf_counter() - t_start

    t = time.perf_counter()
    bs, bt = unit_bases(src, tgt, int(k), source_basis, target_basis, n_jobs, laplacian_weights, cache_dir)
    k = min(int(k), bs.k, bt.k)
    bs, bt = bs.truncate(k), bt.truncate(k)
    k_solve = max(2, min(k_solve, k))
    timings["basis"] = time.perf_counter() - t

    t = time.perf_counter()
    seg_s = segment(src, energy, basis=bs, n_energies=n_descriptors, persistence=persistence)
    seg_t = segment(tgt, energy, basis=bt, n_energies=n_descriptors, persistence=persistence)
    desc_s = segment_descriptors(seg_s, bs, n_descriptors, descriptor)
    desc_t = segment_descriptors(seg_t, bt, n_descriptors, descriptor)
    pairs = segment_pairs(desc_s, desc_t, pair_ratio)
    choices = _assignments(pairs, seg_s.n_segments, max_assignments)
    timings["segments"] = time.perf_counter() - t

    t = time.perf_counter()
    Ws = normalize_functions(wks(bs, n_descriptors)[:, ::descriptor_step], bs.mass)
    Wt = normalize_functions(wks(bt, n_descriptors)[:, ::descriptor_step], bt.mass)
    A_w, B_w = bs.project(Ws, k_solve), bt.project(Wt, k_solve)
    rng = np.random.default_rng(1)
    ss = np.sort(rng.choice(bs.n_vertices, min(bs.n_vertices, 1000), replace=False))
    st = np.sort(rng.choice(bt.n_vertices, min(bt.n_vertices, 1000), replace=False))
    tried = []
    for choice in choices:
        if choice:
            Fs = w_segments * normalize_functions(
                segment_functions(bs, seg_s, [p[0] for p in choice], heat_times, seed_radius), bs.mass)
            Ft = w_segments * normalize_functions(
                segment_functions(bt, seg_t, [p[1] for p in choice], heat_times, seed_radius), bt.mass)
        else:
            Fs, Ft = np.zeros((bs.n_vertices, 0)), np.zeros((bt.n_vertices, 0))
        A = np.hstack([A_w, bs.project(Fs, k_solve)])
        B = np.hstack([B_w, bt.project(Ft, k_solve)])
        C = solve_linear(A, B, bs.evals[:k_solve], bt.evals[:k_solve], w_lap=w_lap)
        # How well the choice's point map at k_solve preserves the WKS, on vertex samples. Only the
        # WKS: each choice's own segment functions would favour the choice that made them.
        T_sub = nearest_neighbors(bt.evecs[st, :k_solve], bs.evecs[ss, :k_solve] @ C.T)
        misfit = float(np.sum(bt.mass[st, None] * (Wt[st] - Ws[ss][T_sub]) ** 2) / bt.mass[st].sum())
        tried.append({"pairs": [(p[0], p[1]) for p in choice], "misfit": misfit, "C": C})
    best = min(tried, key=lambda c: c["misfit"])
    timings["solve"] = time.perf_counter() - t

    t = time.perf_counter()
    if k > k_solve:
        # Grow to k: the zero-padded map has the same point map; ICP then fits all k functions.
        C_pad = np.zeros((k, k))
        C_pad[:k_solve, :k_solve] = icp(best["C"], bs, bt, n_iter=icp_iterations, point_map=False)
        C, T = icp(C_pad, bs, bt, n_iter=icp_iterations)
    else:
        C, T = icp(best["C"], bs, bt, n_iter=icp_iterations)
    timings["refine"] = time.perf_counter() - t
    info = {
        "method": "paper2012", "source": src.name, "target": tgt.name,
        "source_vertices": src.n_vertices, "target_vertices": tgt.n_vertices, "k": k, "refine": "icp",
        "source_segments": seg_s.n_segments, "target_segments": seg_t.n_segments,
        "source_seeds": seg_s.seeds.tolist(), "target_seeds": seg_t.seeds.tolist(),
        "candidate_pairs": [{"source": i, "target": j, "distance": d} for i, j, d in pairs],
        "segment_pairs": best["pairs"],
        "chosen": f"segment pairs {best['pairs']}",
        "reason": (f"lowest WKS misfit {best['misfit']:.4g} of the point map among {len(tried)} "
                   "one-to-one choices of candidate segment pairs"),
        "candidates": [{"pairs": c["pairs"], "misfit": c["misfit"]} for c in tried],
    }
    timings["total"] = time.perf_counter() - t_start
    return Match(C, T, bs, bt, timings=timings, info=info)
