"""The default pipeline: mesh pair in, functional map and point map out (Algorithm 1 and §6)."""

from __future__ import annotations

import os
import time

import numpy as np

from .basis import Basis, compute_basis
from .parallel import fork_map, n_processes
from .descriptors import height_functions, hks, landmark_functions, normalize_functions, region_functions, wks
from .errors import MapError, OptionError
from .fmap import FunctionalMap
from .mesh import Mesh
from .parts import match_parts, parts_summary, several_parts
from .operators import multiplication_operators, normalize_operators, orientation_operators
from .proxy import DEFAULT_ABOVE, DEFAULT_VERTICES, LEGACY_VERTICES, match_proxy
from .pointwise import nearest_neighbors, pointwise_from_fmap
from .refine import icp, zoomout
from .align import rigid_alignments, unit_rms
from .rigidity import PatchRigidity
from .solve import solve_energy

__all__ = ["Match", "match", "match_bases", "as_mesh"]

_FORMAT_VERSION = 1


def as_mesh(obj, name: str) -> Mesh:
    """Accept a Mesh, a file path, or a (vertices, faces) pair."""
    if isinstance(obj, Mesh):
        return obj
    if isinstance(obj, (str, os.PathLike)):
        return Mesh.load(obj)
    if isinstance(obj, (tuple, list)) and len(obj) == 2:
        return Mesh(obj[0], obj[1], name=name)
    raise OptionError(f"{name}: expected a Mesh, a file path or (vertices, faces), got {type(obj).__name__}.")


class Match:
    """Result of :func:`match`: the functional map and the point map, with what produced them.

    ``C`` (k_t, k_s) maps spectral coefficients of source functions to target coefficients in
    ``source_basis`` / ``target_basis`` (the Laplace-Beltrami bases of the two meshes scaled to unit
    area). ``target_to_source[i]`` is the source vertex matched to target vertex i, so a source function
    ``f`` pulls back to the target as ``f[target_to_source]``.
    """

    def __init__(self, C, target_to_source, source_basis=None, target_basis=None, timings=None, info=None):
        self.C = np.asarray(C, float)
        self.target_to_source = np.asarray(target_to_source, dtype=np.int64)
        self.source_basis = source_basis
        self.target_basis = target_basis
        self.timings = dict(timings or {})
        self.info = dict(info or {})

    @property
    def fmap(self) -> FunctionalMap:
        """C with its two bases as a :class:`FunctionalMap` (map algebra, inverse, transfer)."""
        if self.source_basis is None or self.target_basis is None:
            raise MapError("this Match has no bases (loaded without them); use pull_back or recompute the bases.")
        return FunctionalMap(self.C, self.source_basis, self.target_basis)

    def transfer(self, functions) -> np.ndarray:
        """Move source vertex functions (n_s,) or (n_s, d) to the target through C, no point map (§8.3)."""
        return self.fmap.transfer(functions)

    def pull_back(self, functions) -> np.ndarray:
        """Source vertex functions composed with the point map: f[target_to_source]."""
        return np.asarray(functions)[self.target_to_source]

    def summary(self) -> str:
        kt, ks = self.C.shape
        C = self.C
        sq = min(kt, ks)
        ortho = np.linalg.norm(C[:sq, :sq].T @ C[:sq, :sq] - np.eye(sq)) / np.sqrt(sq)
        n_t = len(self.target_to_source)
        n_hit = len(np.unique(self.target_to_source))
        coverage = n_hit / max(self.info.get("source_vertices", n_t), 1)
        lines = [
            f"C: {kt} x {ks}, orthonormality error {ortho:.3f}, diagonal share {np.sum(np.diag(C)**2) / max(np.sum(C**2), 1e-300):.2f}",
            f"point map: {n_t} target vertices -> {n_hit} distinct source vertices ({100 * coverage:.0f}% of the source)",
        ]
        if "chosen" in self.info:
            lines.append(f"candidate chosen: {self.info['chosen']} ({self.info.get('reason', '')})")
        proxy = self.info.get("proxy")
        if proxy:
            sizes = " / ".join("none" if n is None else f"{n:,}" for n in (proxy["source_vertices"], proxy["target_vertices"]))
            lines.append(f"matched on proxies of {sizes} vertices (source / target)"
                         + (", one proxy for both: the meshes have the same faces" if proxy.get("shared") else ""))
        if "parts" in self.info:
            lines.append(parts_summary(self.info))
        return "\n".join(lines)

    def save(self, path) -> None:
        """Write an npz with C, target_to_source, the eigenvalues and the options (bases not included)."""
        import json

        extra = {}
        if self.source_basis is not None:
            extra["source_evals"] = self.source_basis.evals
        if self.target_basis is not None:
            extra["target_evals"] = self.target_basis.evals
        np.savez_compressed(
            path,
            C=self.C,
            target_to_source=self.target_to_source,
            info=np.array(json.dumps(_jsonable(self.info))),
            timings=np.array(json.dumps(self.timings)),
            format_version=_FORMAT_VERSION,
            **extra,
        )

    @classmethod
    def load(cls, path) -> "Match":
        """A saved Match without its bases; :func:`match_bases` rebuilds the ones C is expressed in."""
        import json

        import zipfile

        path = os.fspath(path)
        if not os.path.exists(path) and os.path.exists(path + ".npz"):
            path += ".npz"  # numpy adds the extension on save
        try:
            with np.load(path) as d:
                C, T = d["C"], d["target_to_source"]
                info = json.loads(str(d["info"])) if "info" in d else {}
                timings = json.loads(str(d["timings"])) if "timings" in d else {}
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            raise MapError(f"{path}: not a fmaps match file ({exc}).") from None
        return cls(C, T, timings=timings, info=info)

    def rebuild_bases(self, source, target, **options):
        """Set and return the bases C is expressed in, e.g. after :meth:`load`: :func:`match_bases` with
        k = max(C.shape) and the proxy size, threshold and sharing this match recorded (a proxy match saved
        before they were recorded used 12000 and 50000, and no shared proxy). ``options``: laplacian_weights,
        cache_dir, n_jobs."""
        proxy = self.info.get("proxy") or {}
        size = proxy.get("proxy_vertices", LEGACY_VERTICES if proxy else DEFAULT_VERTICES)
        above = proxy.get("proxy_above", self.info.get("proxy_above", DEFAULT_ABOVE))
        self.source_basis, self.target_basis = match_bases(source, target, max(self.C.shape), proxy_vertices=size,
                                                           proxy_above=above, proxy_shared=proxy.get("shared", False),
                                                           **options)
        return self.source_basis, self.target_basis

    def __repr__(self) -> str:
        return f"Match(C={self.C.shape}, target_vertices={len(self.target_to_source)})"


def _unit_basis(mesh, basis, k, weights, cache_dir, role):
    """A mesh's basis scaled to unit area: the one given (checked against the mesh) or a new one."""
    if basis is None:
        basis = compute_basis(mesh, k, weights=weights, cache_dir=cache_dir)
    elif basis.n_vertices != mesh.n_vertices:
        raise OptionError(f"{role} basis has {basis.n_vertices} vertices, the {role} mesh {mesh.n_vertices}.")
    return basis.scaled_to_unit_area()


def unit_bases(src, tgt, k, source_basis=None, target_basis=None, n_jobs=1, laplacian_weights="cotangent", cache_dir=None):
    """Bases of both meshes scaled to unit area, computing those not given (in n_jobs processes)."""
    both = source_basis is None and target_basis is None  # a process only pays for two eigenproblems
    return tuple(fork_map(lambda job: _unit_basis(*job), [(src, source_basis, k, laplacian_weights, cache_dir, "source"),
                                            (tgt, target_basis, k, laplacian_weights, cache_dir, "target")],
                          n_jobs if both else 1))


def match_bases(source, target, k: int = 100, *, laplacian_weights: str = "auto", proxy_vertices: int = DEFAULT_VERTICES,
                proxy_above: int | None = DEFAULT_ABOVE, proxy_shared: bool = True, source_basis: Basis | None = None,
                target_basis: Basis | None = None, cache_dir=None, n_jobs: int = 1):
    """The two bases that :func:`match` with these options expresses C in, on every input vertex.

    Usually the unit-area bases of the meshes; for meshes in several parts those of the main parts
    (zero off them), for meshes above ``proxy_above`` vertices those of their proxies, interpolated to
    every vertex. Deterministic, so a loaded Match's C can be used again:
    ``fmaps_core.transfer_function(m.C, *match_bases(source, target, max(m.C.shape)), f)``, with the options
    the match had (:meth:`Match.rebuild_bases` reads the proxy's from ``m.info``).
    ``source_basis`` / ``target_basis``: precomputed bases of the meshes, used (as by match) only when
    neither the parts nor the proxy path applies.
    """
    from .parts import _extended
    from .proxy import _lift_basis, proxies

    _check_proxy(proxy_vertices, proxy_above, proxy_shared)

    src, tgt = as_mesh(source, "source"), as_mesh(target, "target")
    common = dict(laplacian_weights=laplacian_weights, proxy_vertices=proxy_vertices, proxy_shared=proxy_shared,
                  cache_dir=cache_dir, n_jobs=n_jobs)
    several = several_parts(src, tgt)
    if several is not None:  # as match_parts: the main parts' bases, zero elsewhere
        ms, mt = several[0][0], several[1][0]
        bs, bt = match_bases(ms.submesh(src, "part0"), mt.submesh(tgt, "part0"), k, proxy_above=proxy_above, **common)
        return _extended(bs, ms.vertices, src.n_vertices), _extended(bt, mt.vertices, tgt.n_vertices)
    if proxy_above is not None and max(src.n_vertices, tgt.n_vertices) > proxy_above:  # as match_proxy
        ps, pt, _ = proxies(src, tgt, proxy_vertices, proxy_above, proxy_shared)
        bs, bt = match_bases(ps.mesh if ps else src, pt.mesh if pt else tgt, k, proxy_above=None, **common)
        return _lift_basis(bs, ps, src), _lift_basis(bt, pt, tgt)
    return unit_bases(src, tgt, k, source_basis, target_basis, n_jobs, laplacian_weights, cache_dir)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def _descriptor_functions(basis, kind, n_descriptors, step):
    if kind == "wks":
        d = wks(basis, n_descriptors)
    elif kind == "hks":
        d = hks(basis, n_descriptors)
    elif kind == "both":
        d = np.hstack([wks(basis, n_descriptors), hks(basis, n_descriptors)])
    else:
        raise OptionError(f"descriptors must be 'wks', 'hks' or 'both', got {kind!r}.")
    return d[:, ::step]


def _sizes(k, k_inits, k_select):
    """The sizes of the stages for k eigenfunctions: k_init values (at most k), the largest of them, the
    candidate comparison's k_select and the orientation score's k_orient (smooth, cheap operators)."""
    k_inits = sorted({min(x, k) for x in k_inits})
    k_top = k_inits[-1]
    k_select = max(min(k_select, k), k_top)
    return k_inits, k_top, k_select, max(min(k_select, 30), k_top)


def _side_job(args):
    """One mesh's share of :func:`match`: its unit-area basis, descriptors and their operators."""
    mesh, basis, spec, role = args
    t = time.perf_counter()
    basis = _unit_basis(mesh, basis, spec["k"], spec["laplacian_weights"], spec["cache_dir"], role)
    seconds_basis = time.perf_counter() - t
    k_top, k_orient = min(spec["k_top"], basis.k), min(spec["k_orient"], basis.k)
    D = _descriptor_functions(basis, spec["descriptors"], spec["n_descriptors"], spec["descriptor_step"])
    if spec["extrinsic"]:
        D = np.hstack([D, height_functions(mesh.vertices, mesh.faces, basis)])
    n_plain = D.shape[1]
    if spec["landmarks"] is not None:
        D = np.hstack([D, landmark_functions(basis, spec["landmarks"], spec["landmark_radius"])])
    if spec["regions"] is not None:
        D = np.hstack([D, region_functions(mesh.n_vertices, spec["regions"])])
    D = normalize_functions(D, basis.mass)
    # Orientation operators (Ren et al. 2018) of the descriptors for the solve, and of smooth functions
    # (HKS at long times) for scoring candidates: their gradients are reliable, so the true map
    # commutes with them well and its mirror anticommutes. An operator's leading block in a smaller
    # basis is the operator in that basis.
    H = normalize_functions(hks(basis, 10)[:, 4:], basis.mass)
    return basis, {
        "D": D, "n_plain": n_plain, "A": basis.project(D, k_top), "dcomm": multiplication_operators(basis, D, k_top),
        # The descriptors' operators serve the solve, at most k_top; the smooth ones the score, at k_orient.
        "ops": orientation_operators(mesh.vertices, mesh.faces, basis, np.hstack([D, H]),
                                     [k_top] * D.shape[1] + [k_orient] * H.shape[1], normalize=False),
        "seconds_basis": seconds_basis,
    }


def _score_candidates(ctx, starts):
    """Refine each start cheaply and score it: descriptor fit, orientation residual, patch rigidity."""
    bs, bt, ss, st, k_select = ctx["bs"], ctx["bt"], ctx["ss"], ctx["st"], ctx["k_select"]
    out = []
    for label, C0 in starts:
        # Cheap ZoomOut to k_select in steps of 2: a point map sharp enough to show wrong patches.
        C = zoomout(C0, bs, bt, k_final=k_select, step=2, n_samples=500, point_map=False)
        # Descriptor preservation of the candidate's point map, on vertex samples.
        T_sub = nearest_neighbors(bt.evecs[st, :k_select], bs.evecs[ss, :k_select] @ C.T)
        fit = float(np.sum(bt.mass[st, None] * ctx["col_w"] * (ctx["Dt"][st] - ctx["Ds"][ss][T_sub]) ** 2)
                    / bt.mass[st].sum())
        ko = ctx["k_orient"]
        ori = _orientation_residual(C[:ko, :ko], ctx["score_s"], ctx["score_t"])
        cand = {"start": label, "C0": C0, "C": C, "descriptor_fit": fit, "orientation_residual": ori,
                "images": ctx["xs"][T_sub]}
        if ctx["patches"] is not None:
            # Median over patches: a front/back mix-up misplaces most patches a little (and a mirror
            # all of them), a good map with a few wrong spots only those.
            residuals = ctx["patches"](ctx["xs"][T_sub], handedness=int(ctx["wanted"]))
            residuals = residuals[np.isfinite(residuals)]
            cand["patch_rigidity"] = float(np.median(residuals)) if residuals.size else 0.0
        out.append(cand)
    return out


def _check_proxy(proxy_vertices, proxy_above, proxy_shared):
    """One clear error for a proxy size, threshold or sharing that cannot work (a proxy needs some vertices)."""
    def whole(value, low):
        return not isinstance(value, bool) and isinstance(value, (int, np.integer)) and value >= low

    if not whole(proxy_vertices, 100):
        raise OptionError(f"proxy_vertices must be a whole number of at least 100, got {proxy_vertices!r}.")
    if proxy_above is not None and not whole(proxy_above, 0):
        raise OptionError("proxy_above must be a whole number of at least 0 (or None: never use a proxy), "
                          f"got {proxy_above!r}.")
    if not isinstance(proxy_shared, (bool, np.bool_)):
        raise OptionError(f"proxy_shared must be True or False, got {proxy_shared!r}.")


def _select(candidates, margin: float, radius: float):
    """The lowest score, unless three or more candidates tie with it (score within ``margin`` of it,
    relative, at least margin x 0.05): then the tied candidates are grouped by the map they reach (linked
    where the mean distance of their sample images is below ``radius``) and the lowest score wins among the
    members of the largest group that are close to at least half of the others in it. Returns (chosen,
    names of its group's other members when that overrode a lower score, else []).

    A map with one limb swapped can fit the descriptors a little better than the right one (proxy meshes,
    FAUST 012 -> 025 at 110k vertices: 0.301 against 0.335 and 0.337), and a swap is locally rigid; but
    starts that converge to one map from different sides are evidence for it, and the swaps seen were
    reached once. Groups, not votes: a map that is half wrong lies near several right ones and would
    collect their votes; and only members close to most of their group, as links chain: a wrong map near
    a half-wrong one near the right ones is in their group but not close to them.
    """
    from scipy.sparse.csgraph import connected_components

    best = min(candidates, key=lambda c: c["score"])
    limit = best["score"] + margin * max(abs(best["score"]), 0.05)
    tied = [c for c in candidates if c["score"] <= limit] if margin > 0 else [best]
    if len(tied) < 3:
        return best, []
    images = np.stack([c["images"] for c in tied])  # (m, n_samples, 3), units of sqrt(area)
    dist = np.linalg.norm(images[:, None] - images[None, :], axis=3).mean(axis=2)  # (m, m)
    close = (dist < radius) & ~np.eye(len(tied), dtype=bool)
    _, group = connected_components(close, directed=False)
    size = np.bincount(group)
    winners = []
    for g in np.flatnonzero(size == size.max()):
        members = np.flatnonzero(group == g)
        central = [i for i in members if 2 * close[i, members].sum() >= len(members) - 1]
        winners.append(min(central, key=lambda i: tied[i]["score"]))
    i = min(winners, key=lambda i: tied[i]["score"])
    if tied[i]["score"] <= best["score"]:
        return tied[i], []
    return tied[i], [tied[j]["start"] for j in np.flatnonzero(group == group[i]) if j != i]


# The heights that judge the refined contenders: ball radii (fractions of sqrt(area)) finer than the
# descriptors' (0.04, 0.08, 0.16), to see noses and toes, and dense sampling: with the descriptors' 1000
# probes a ball of radius 0.02 holds about one, and the noise alone gave the truth a misfit of 0.5-0.9 (with
# 20000 on a 24k proxy: 0.17), enough for a wrong map to look 18% better (FAUST-LPS 021 -> 028 at 128k vertices).
_VERIFY_RADII = (0.02, 0.04, 0.08)
_VERIFY_QUERIES = 4000
_VERIFY_PROBES = 20000
# The heights veto, the score decides, and only between maps that differ on most of the surface: the chosen
# map stays unless such a map has a height misfit this much lower (relatively); then the best-scoring map
# that no such map rules out is taken. The truth against a turn: 21-50% lower (FAUST 006 -> 017: 0.61
# against 0.77). A swapped leg changes the heights as a pose does, either way: 23% below the truth on FAUST
# 000 -> 005 at 441k vertices, 44% above it on 018 -> 020, so heights do not judge partial differences.
_VERIFY_MARGIN = 0.15
_TURN_SHARE = 0.5  # "most of the surface": the share of the target's area two maps send apart
# Partial differences are judged by continuity: a swapped limb is torn off at its root, where neighbouring
# target points jump to far-apart source points. A map that differs from the pick on part of the surface
# (more than _PART_SHARE of it) replaces the pick when the pick's seam is over _SEAM_RATIO times its seam
# plus _SEAM_MARGIN. The seam is the summed length of the target edges whose ends land more than
# _SEAM_RADIUS apart, in units of sqrt(area): about 2.5x the length of the tear on a regular triangulation
# (edges across it and diagonals), so it compares maps of one pair, not meshes. FAUST 021 -> 028 on one proxy
# at 441k vertices: the pick, both arms swapped (8.5% of the area), seam 1.02; the truth 0.00. On 199 other
# verified cases (FAUST, FAUST-LPS, 6890 vertices to 441k; seams estimated from torn-edge counts) no pick's
# seam came within 0.05 of that bar against a partly different map: right maps tear at the fingers too.
_PART_SHARE = 0.02
_SEAM_RADIUS = 0.1
_SEAM_RATIO = 2.0
_SEAM_MARGIN = 0.2


def _orientation_penalty(candidate, wanted, weight):
    """weight x the orientation residual (x (2 - residual) when the mirror is wanted; 0 for any orientation)."""
    ori = candidate["orientation_residual"]
    return 0.0 if wanted == 0 else weight * (ori if wanted > 0 else 2.0 - ori)


def _contenders(chosen, candidates, n, radius, wanted):
    """The chosen candidate and the next best-scoring ones whose maps differ from all taken (mean sample
    image distance at least ``radius``), at most n in all; with an orientation wanted, only candidates on
    its side of the orientation residual's midpoint 1 (0: commutes, 2: anticommutes with the orientation
    operators), since heights cannot tell a map from its mirror. The chosen one alone if it is not."""
    def right_way(c):
        return wanted == 0 or (c["orientation_residual"] - 1.0) * wanted < 0

    if not right_way(chosen):
        return [chosen]
    taken = [chosen]
    for c in sorted(candidates, key=lambda c: c["score"]):
        if len(taken) >= n:
            break
        if right_way(c) and all(np.linalg.norm(c["images"] - t["images"], axis=1).mean() >= radius for t in taken):
            taken.append(c)
    return taken


def _area_weights(mass) -> np.ndarray:
    """Lumped masses as weights summing to 1."""
    return np.asarray(mass, float) / max(float(np.sum(mass)), 1e-300)


def _height_misfit(heights_source, heights_target, target_to_source, target_mass) -> float:
    """How badly a point map preserves functions: mass-weighted squared misfit of each pulled-back
    function relative to its variance on the target (0 exact, about 1 or more for an unrelated map),
    averaged over the functions."""
    w = _area_weights(target_mass)
    Ht = np.asarray(heights_target, float)
    diff = Ht - np.asarray(heights_source, float)[target_to_source]
    var = (w[:, None] * (Ht - w @ Ht) ** 2).sum(axis=0)
    return float(np.mean((w[:, None] * diff**2).sum(axis=0) / np.maximum(var, 1e-300)))


def _verdict(misfits, scores, shares, seams) -> tuple:
    """(index of the refined map to return, why: "kept", "heights" or "seam"). 0 is the score's pick; a map
    is ruled out when one that differs from it on most of the surface (``shares[i][j]``, the share of the
    area sent apart) has a height misfit more than _VERIFY_MARGIN lower, and the best-scoring map left is
    taken; then a map left that differs from it on part of the surface and has a clearly shorter seam wins."""
    n = len(misfits)
    ruled_out = [any(shares[i][j] > _TURN_SHARE and misfits[j] < (1.0 - _VERIFY_MARGIN) * misfits[i] for j in range(n))
                 for i in range(n)]
    pick, why = 0, "kept"
    if ruled_out[0]:
        pick, why = min((i for i in range(n) if not ruled_out[i]), key=lambda i: scores[i]), "heights"
    intact = [j for j in range(n) if not ruled_out[j] and _PART_SHARE < shares[pick][j] <= _TURN_SHARE
              and seams[pick] > _SEAM_RATIO * seams[j] + _SEAM_MARGIN]
    if intact:
        pick, why = min(intact, key=lambda j: seams[j]), "seam"
    return pick, why


def _apart(point_maps, source_points, target_mass, radius) -> list:
    """shares[i][j]: the share of the target's area that refined point maps i and j send more than
    ``radius`` apart (over _TURN_SHARE: a turn of the whole body; less: a swapped limb, say)."""
    w = _area_weights(target_mass)
    images = [source_points[T] for T in point_maps]
    return [[float(w @ (np.linalg.norm(a - b, axis=1) > radius)) for b in images] for a in images]


def _seam(point_map, source_points, target_points, target_edges) -> float:
    """Summed length of the target edges whose ends the point map sends more than _SEAM_RADIUS apart: how
    much the map tears (points in units of sqrt(area), so the length is too)."""
    a, b = target_edges[:, 0], target_edges[:, 1]
    torn = np.linalg.norm(source_points[point_map[a]] - source_points[point_map[b]], axis=1) > _SEAM_RADIUS
    return float(np.linalg.norm(target_points[a[torn]] - target_points[b[torn]], axis=1).sum())


def _verify_reason(why, verified, seams) -> str:
    """The clause of info["reason"] on the verification: which map won and the misfits (and seams) compared."""
    if not verified:
        return ""
    verdict = {
        "kept": "it stays: no other preserves the fine extrinsic heights clearly better or tears clearly less",
        "heights": "the score's pick preserves the fine extrinsic heights clearly worse than another: the "
                   "best-scoring of those that do not is taken",
        "seam": "a map that differs from the heights' choice on part of the surface tears clearly less (a "
                "swapped limb is torn off): it is taken",
    }[why]
    figures = ", ".join(f"{v[1]['start']} {v[0]:.3f}" for v in verified)
    torn = ", ".join(f"{v[1]['start']} {seam:.2f}" for v, seam in zip(verified, seams))
    return f"; refined with the next best distinct maps, {verdict} (height misfit: {figures}; seam: {torn})"


def _landmark_pairs(landmarks, n_source, n_target):
    if landmarks is None or len(landmarks) == 0:
        return None
    lm = np.asarray(landmarks)
    if lm.ndim != 2 or lm.shape[1] != 2 or not np.issubdtype(lm.dtype, np.integer):
        raise OptionError("landmarks must be pairs of vertex indices (source_index, target_index), shape (L, 2).")
    if lm[:, 0].min() < 0 or lm[:, 0].max() >= n_source:
        raise OptionError(f"a landmark's source index is outside 0..{n_source - 1}.")
    if lm[:, 1].min() < 0 or lm[:, 1].max() >= n_target:
        raise OptionError(f"a landmark's target index is outside 0..{n_target - 1}.")
    return lm.astype(np.int64)


def _orientation_residual(C, Os, Ot):
    """||C O_s - O_t C||^2 relative to its scale: ~0 for an orientation-preserving map, ~2 for a mirror."""
    num = np.sum((C @ Os - Ot @ C) ** 2)
    den = np.sum((C @ Os) ** 2) + np.sum((Ot @ C) ** 2)
    return float(num / max(den, 1e-300))


def _sign_candidates(A, B, n_modes, n_keep):
    """Diagonal maps diag(1, s) over the first eigenfunctions, best ``n_keep`` by descriptor fit.

    Between near-isometric shapes the first eigenfunctions map to themselves up to sign (their
    eigenvalues are well apart), so these 2^(n_modes-1) maps cover the coarse solutions, the mirror
    one included. Descriptor fit cannot tell a map from its mirror; the orientation score does later.
    """
    import itertools

    out = []
    for signs in itertools.product((1.0, -1.0), repeat=n_modes - 1):
        c = np.array((1.0,) + signs)
        out.append((float(np.sum((c[:, None] * A[:n_modes] - B[:n_modes]) ** 2)), np.diag(c)))
    out.sort(key=lambda x: x[0])
    return [C for _, C in out[:n_keep]]


def match(
    source,
    target,
    *,
    k: int = 100,
    k_init=20,
    descriptors: str = "wks",
    n_descriptors: int = 100,
    descriptor_step: int = 5,
    extrinsic: bool = True,
    landmarks=None,
    landmark_radius: float = 0.05,
    regions=None,
    w_descr: float = 1.0,
    w_lap: float = 1e-2,
    w_dcomm: float = 1e-1,
    w_orient: float = 1.0,
    orientation: str = "preserving",
    sign_modes: int = 6,
    sign_candidates: int = 8,
    w_pin: float = 3.0,
    k_select: int = 50,
    w_rigid: float = 5.0,
    rigid_starts: int = 2,
    w_coords: float = 3.0,
    w_orient_select: float = 0.5,
    rigid_radius: float = 0.2,
    consensus_margin: float = 0.2,
    consensus_radius: float = 0.03,
    n_verify: int = 3,
    refine: str = "zoomout",
    zoomout_step: int = 4,
    icp_iterations: int = 20,
    n_samples: int | None = 2000,
    laplacian_weights: str = "auto",
    cache_dir=None,
    n_jobs: int = 1,
    source_basis: Basis | None = None,
    target_basis: Basis | None = None,
    proxy_vertices: int = DEFAULT_VERTICES,
    proxy_above: int | None = DEFAULT_ABOVE,
    proxy_shared: bool = True,
    method: str = "default",
) -> Match:
    """Functional map from ``source`` to ``target`` (Meshes, paths, or (vertices, faces) pairs).

    Options (defaults in brackets):
    k [100] eigenfunctions per shape; k_init [20] size of the map solved before refinement;
    descriptors ["wks"] ("wks", "hks" or "both"), n_descriptors [100] scales, every descriptor_step-th [5]
    used; landmarks [None] as (source_index, target_index) pairs with landmark_radius [0.05, fraction of
    sqrt(area)]; regions [None] as (source_vertices, target_vertices) pairs of corresponding segments
    (index lists or boolean masks), preserved as indicator functions (§5.3); energy weights w_descr [1], w_lap [1e-2], w_dcomm [1e-1], w_orient [1];
    orientation ["preserving"]: "preserving" keeps left and right, "reversing" asks for the mirror map,
    "any" drops the orientation criteria; sign_modes [6] and sign_candidates [8]: coarse sign-flip
    candidates over the first eigenfunctions (0 to skip), each solved with those eigenfunctions pinned
    by weight w_pin [3] (0: the bare sign-flip diagonal); rigid_starts [2]: starts from the best rigid
    alignments of the two shapes (align.py), the aligned coordinates solved with the descriptors at
    weight w_coords [3] (rigid_starts=0 skips them; they fix FAUST 001 -> 019, where every spectral
    start is turned front to back); extrinsic [True] adds local surface heights
    (rigid- and scale-invariant integral invariants) to the descriptors, which tell a body's front from
    its back where the intrinsic spectrum cannot; k_select [50] size at which candidates are
    compared; in that comparison w_orient_select [0.5] weighs the orientation residual and w_rigid [5]
    how far the candidate's point map is from moving each surface patch of radius rigid_radius [0.2,
    fraction of sqrt(area)] rigidly (see rigidity.py; 0 to skip); candidates scoring within consensus_margin
    [0.2, relative] of the best are a near tie, and among three or more of them the lowest score of the
    largest group that reach one map (mean distance below consensus_radius [0.03, fraction of sqrt(area)]) is
    chosen (0: the lowest score alone; see _select); n_verify [3]: with refine "zoomout" and extrinsic
    heights, that many of the best-scoring distinct maps (on the wanted orientation's side) are refined to
    k; if the chosen one's point map preserves fine surface heights clearly worse (misfit over 15% higher)
    than one that differs from it on most of the surface, the best-scoring of the maps not so ruled out is
    returned, and a map that differs from that one on part of the surface and tears clearly less (a swapped
    limb is torn off at its root) replaces it (1: the chosen one only); refine ["zoomout"], "icp" or "none";
    zoomout_step [4]; icp_iterations [20]; n_samples [2000] vertices per shape in the refinement's
    inner loop (None: all; on 25 FAUST pairs 2000 samples and steps of 4 give a median error of 1.45
    against 1.63 with 1000 and 2, for 40% more refinement time); laplacian_weights
    ["auto"]: "cotangent", "uniform", "robust" (Sharp & Crane 2020) or "auto" (robust on non-manifold
    or zero-area faces); meshes in several parts are matched part by part (see parts.py); cache_dir [None] for bases on disk; n_jobs [1] processes for the two
    meshes' bases and descriptors and for scoring the candidates (forked, on Linux only; keep 1 inside Blender),
    and threads for the refinement's nearest-neighbour searches; precomputed source_basis /
    target_basis may be passed (they are scaled to unit area internally). A mesh with more than
    proxy_above [50000] vertices (None: never) is matched on a geodesic-Voronoi proxy of about
    proxy_vertices [24000] vertices and the map lifted back to every vertex (see proxy.py); with proxy_shared
    [True], two meshes of the same connectivity (same faces, same vertex order) get one proxy, moved to
    each (the same sampling, as their full meshes have). method ["default"] or
    "paper2012", the paper's segment-based pipeline (:func:`fmaps_core.paper2012.match`; it uses k,
    n_descriptors, descriptor_step, icp_iterations, laplacian_weights, cache_dir, n_jobs and the bases).

    One unlucky initialisation must not decide the result: the energy is solved for both
    orientations and the coarse sign-flip maps are added; every candidate is refined cheaply to
    k_select and scored by how well its point map preserves the descriptors, how well it commutes
    with the orientation operators (Ren et al. 2018) and how rigidly it moves small surface patches
    (which tells a body's front from its back where the first two cannot). The best few distinct maps
    are refined to k; fine surface heights rule out the ones that turn a body front to back, the score
    picks among the rest, and a clearly shorter seam beats a map with a limb torn off and swapped.
    ``info`` lists the candidates with their scores and says which was chosen and why.
    """
    if method != "default":
        if method != "paper2012":
            raise OptionError(f"method must be one of 'default', 'paper2012', got {method!r}.")
        if landmarks is not None or regions is not None:
            raise OptionError("method='paper2012' finds its own segment constraints; landmarks and regions are for method='default'.")
        from .paper2012 import match as match_paper2012

        return match_paper2012(source, target, k=k, n_descriptors=n_descriptors, descriptor_step=descriptor_step,
                               icp_iterations=icp_iterations, laplacian_weights=laplacian_weights, cache_dir=cache_dir,
                               n_jobs=n_jobs, source_basis=source_basis, target_basis=target_basis)
    opts = {key: value for key, value in locals().items() if key not in ("source", "target")}
    t_start = time.perf_counter()
    timings = {}
    src = as_mesh(source, "source")
    tgt = as_mesh(target, "target")
    _check_proxy(proxy_vertices, proxy_above, proxy_shared)
    if orientation not in ("preserving", "reversing", "any"):
        raise OptionError(f"orientation must be 'preserving', 'reversing' or 'any', got {orientation!r}.")
    if refine not in ("zoomout", "icp", "none"):
        raise OptionError(f"refine must be 'zoomout', 'icp' or 'none', got {refine!r}.")
    if isinstance(n_verify, bool) or not isinstance(n_verify, (int, np.integer)) or n_verify < 1:
        raise OptionError(f"n_verify must be a whole number of at least 1, got {n_verify!r}.")
    k_inits = sorted({int(x) for x in np.atleast_1d(k_init)})
    if k_inits[0] < 2 or int(k) < k_inits[-1]:
        raise OptionError(f"need 2 <= k_init <= k, got k_init={k_init}, k={k}.")
    lm = _landmark_pairs(landmarks, src.n_vertices, tgt.n_vertices)
    several = several_parts(src, tgt)  # separate eyes, teeth, clothes: see parts.py
    if several is not None:
        return match_parts(src, tgt, match, opts, several)
    if proxy_above is not None and max(src.n_vertices, tgt.n_vertices) > proxy_above:
        return match_proxy(src, tgt, match, opts)
    timings["load"] = time.perf_counter() - t_start

    t = time.perf_counter()
    if regions is not None and len(regions):
        try:
            rs, rt = zip(*regions)
        except (TypeError, ValueError):
            raise OptionError("regions must be (source_vertices, target_vertices) pairs.") from None
    else:
        rs = rt = None
    _, k_top, _, k_orient = _sizes(k, k_inits, k_select)
    spec = dict(k=k, k_top=k_top, k_orient=k_orient, descriptors=descriptors,
                n_descriptors=n_descriptors, descriptor_step=descriptor_step, extrinsic=extrinsic,
                landmark_radius=landmark_radius, laplacian_weights=laplacian_weights, cache_dir=cache_dir)
    # Each mesh's basis and descriptors are independent of the other's: one job per mesh (two processes
    # with n_jobs=2).
    (bs, side_s), (bt, side_t) = fork_map(_side_job, [
        (src, source_basis, dict(spec, landmarks=None if lm is None else lm[:, 0], regions=rs), "source"),
        (tgt, target_basis, dict(spec, landmarks=None if lm is None else lm[:, 1], regions=rt), "target"),
    ], n_jobs)
    k = min(k, bs.k, bt.k)
    k_inits, k_top, k_select, k_orient = _sizes(k, k_inits, k_select)
    # Wall time: the two bases side by side when they ran in two processes.
    seconds = (side_s["seconds_basis"], side_t["seconds_basis"])
    timings["basis"] = max(seconds) if n_processes(n_jobs, 2) > 1 else sum(seconds)
    Ds, Dt = side_s["D"], side_t["D"]
    n_plain = side_s["n_plain"]
    # Everything below is computed once at the largest size: the leading block of a projection or
    # operator in a basis is the same thing in the smaller basis.
    A, B = side_s["A"][:k_top], side_t["A"][:k_top]
    dcomm_s, dcomm_t = side_s["dcomm"][:, :k_top, :k_top], side_t["dcomm"][:, :k_top, :k_top]
    ops_s, ops_t = side_s["ops"][:, :k_orient, :k_orient], side_t["ops"][:, :k_orient, :k_orient]
    nd = Ds.shape[1]
    score_s = normalize_operators(ops_s[nd:])
    score_t = normalize_operators(ops_t[nd:])
    timings["descriptors"] = time.perf_counter() - t - timings["basis"]

    t = time.perf_counter()
    wanted = {"preserving": 1.0, "reversing": -1.0, "any": 0.0}[orientation]
    starts = []
    orient = {}  # k -> the descriptor orientation operators in the first k eigenfunctions, normalised
    for ki in k_inits:  # k_top is the largest
        orient[ki] = (normalize_operators(ops_s[:nd, :ki, :ki]), normalize_operators(ops_t[:nd, :ki, :ki]))

    def solve(A_, B_, ki, sign):
        """The energy with constraint functions A_ -> B_ (rows: the first ki eigenfunctions)."""
        return solve_energy(
            A_, B_, bs.evals[:ki], bt.evals[:ki],
            dcomm_source=dcomm_s[:, :ki, :ki], dcomm_target=dcomm_t[:, :ki, :ki],
            orient_source=orient[ki][0], orient_target=orient[ki][1],
            w_descr=w_descr, w_lap=w_lap, w_dcomm=w_dcomm,
            w_orient=w_orient if sign != 0 else 0.0, orient_sign=sign if sign != 0 else 1.0,
        )

    for ki in k_inits:
        for sign in ([1.0, -1.0] if wanted != 0 else [0.0]):
            starts.append((f"energy solve k={ki}" + (f", orientation {sign:+.0f}" if sign else ""),
                           solve(A[:ki], B[:ki], ki, sign)))
    if sign_modes and sign_candidates:
        # Sign-flip starts: the energy solved again with the first eigenfunctions pinned to +-themselves
        # (extra constraint pairs w_pin e_i -> w_pin s_i e_i), so that the descriptors, the extrinsic ones
        # among them, decide the rest of the map instead of the refinement alone: what tells a body's
        # front from its back is beyond the first eigenfunctions.
        signs = _sign_candidates(A, B, min(sign_modes, k_top), sign_candidates)
        if w_pin > 0 and signs:
            E = np.zeros((k_top, len(signs[0])))
            E[np.arange(E.shape[1]), np.arange(E.shape[1])] = w_pin
            signs = solve(np.hstack([A, E]), np.stack([np.hstack([B, E @ D]) for D in signs]), k_top, wanted)
        for i, C0 in enumerate(signs):
            starts.append((f"sign-flip start {i}", C0))
    rng = np.random.default_rng(1)
    ss = np.sort(rng.choice(bs.n_vertices, min(bs.n_vertices, 1000), replace=False))
    st = np.sort(rng.choice(bt.n_vertices, min(bt.n_vertices, 1000), replace=False))
    if rigid_starts:
        # Extrinsic starts: the best rigid alignments of the two shapes (align.py); the aligned vertex
        # coordinates join the descriptors as three more corresponding functions, and the energy is
        # solved again: the rest of the map stays intrinsic, the coordinates pick the side.
        # Centred, and scaled together (not axis by axis, which would depend on how the shape is turned)
        # to the descriptors' unit norm per function on average (the unit-area mass sums to 1).
        xs_u, xt_u = np.sqrt(3.0) * unit_rms(src.vertices, bs.mass), np.sqrt(3.0) * unit_rms(tgt.vertices, bt.mass)
        Bc = w_coords * bt.project(xt_u, k_top)
        for i, (_, R) in enumerate(rigid_alignments(xs_u[ss], xt_u[st], bs.mass[ss], bt.mass[st],
                                                    handedness=int(wanted), n_keep=rigid_starts)):
            Ac = w_coords * bs.project(xs_u @ R.T, k_top)
            starts.append((f"rigid alignment {i}", solve(np.hstack([A, Ac]), np.hstack([B, Bc]), k_top, wanted)))
    timings["solve"] = time.perf_counter() - t

    t = time.perf_counter()
    # In the score, the user's landmark and region functions weigh as much as all descriptors together:
    # they are what tells the wanted map from a symmetric one.
    n_user = Ds.shape[1] - n_plain
    col_w = np.ones(Ds.shape[1])
    if n_user:
        col_w[n_plain:] = n_plain / n_user
    # Vertex positions in units of sqrt(area): the patch radius, the residual and the consensus radius are
    # scale-free.
    xs = (src.vertices[ss] - src.vertices[ss].mean(axis=0)) / np.sqrt(max(src.area, 1e-300))
    if w_rigid:
        xt = (tgt.vertices[st] - tgt.vertices[st].mean(axis=0)) / np.sqrt(max(tgt.area, 1e-300))
        patches = PatchRigidity(xt, rigid_radius, centers=np.arange(0, len(st), 3))  # a third as centres
    context = dict(bs=bs, bt=bt, ss=ss, st=st, Ds=Ds, Dt=Dt, col_w=col_w, k_select=k_select, k_orient=k_orient,
                   score_s=score_s, score_t=score_t, wanted=wanted,
                   xs=xs, patches=patches if w_rigid else None)
    # The candidates are independent: with n_jobs=2 each half is scored in its own process (a fork sees
    # the context in memory; only the results travel back).
    half = (len(starts) + 1) // 2
    chunks = [starts[:half], starts[half:]] if n_jobs > 1 and len(starts) > 1 else [starts]
    candidates = [c for chunk in fork_map(lambda chunk: _score_candidates(context, chunk), chunks, n_jobs) for c in chunk]
    best_fit = min(c["descriptor_fit"] for c in candidates)
    for c in candidates:
        penalty = _orientation_penalty(c, wanted, w_orient_select)
        c["score"] = c["descriptor_fit"] / max(best_fit, 1e-300) - 1.0 + penalty + w_rigid * c.get("patch_rigidity", 0.0)
    chosen, agreeing = _select(candidates, consensus_margin, consensus_radius)
    best_score = min(c["score"] for c in candidates)
    timings["select"] = time.perf_counter() - t

    t = time.perf_counter()
    verified, apart, seams, why = [], [], [], "kept"
    if refine == "zoomout":
        def grow(cand):
            # The start grown to k_orient one band at a time, then to k with more samples than the
            # comparison's: finer than going on from its k_select map (at k=50 that skips refining: 2.8 -> 2.2).
            C_ = zoomout(cand["C0"], bs, bt, k_final=k_orient, n_samples=500, point_map=False)
            return zoomout(C_, bs, bt, k_final=k, step=zoomout_step, n_samples=n_samples, n_threads=n_jobs)

        contenders = _contenders(chosen, candidates, n_verify if extrinsic else 1, consensus_radius, wanted)
        if len(contenders) == 1:
            C, T = grow(chosen)
        else:
            # A front/back turn of a body can score as well as the truth at k_select (FAUST 016 -> 002,
            # 003 -> 012, 014 -> 003: error 55-59 against 2.4-2.8 for a start scored 2-40% worse); refined,
            # the turned map sends a face to the back of a head and toes to heels, which fine extrinsic
            # heights see. Heights cannot tell a map from its mirror or a leg from the other leg, so they
            # only rule out maps that differ from a better one almost everywhere; the score (with its
            # orientation penalty) chooses among the rest.
            heights = dict(radii=_VERIFY_RADII, k=k, n_queries=_VERIFY_QUERIES, n_probes=_VERIFY_PROBES)
            Hs = height_functions(src.vertices, src.faces, bs, **heights)
            Ht = height_functions(tgt.vertices, tgt.faces, bt, **heights)
            for cand in contenders:
                C_, T_ = grow(cand)
                verified.append((_height_misfit(Hs, Ht, T_, bt.mass), cand, C_, T_))
            unit_src = src.vertices / np.sqrt(max(src.area, 1e-300))
            apart = _apart([v[3] for v in verified], unit_src, bt.mass, consensus_radius)
            edges = tgt.edges()[0]
            unit_tgt = tgt.vertices / np.sqrt(max(tgt.area, 1e-300))
            seams = [_seam(v[3], unit_src, unit_tgt, edges) for v in verified]
            index, why = _verdict([v[0] for v in verified], [v[1]["score"] for v in verified], apart, seams)
            _, chosen, C, T = verified[index]
            if chosen is not verified[0][1]:
                agreeing = []  # a near tie's consensus, if any, went to the map the verification replaced
    elif refine == "icp":
        C, T = icp(chosen["C"], bs, bt, n_iter=icp_iterations)
    else:
        C, T = chosen["C"], pointwise_from_fmap(chosen["C"], bs, bt, n_threads=n_jobs)
    timings["refine"] = time.perf_counter() - t
    info = {
        "source": src.name, "target": tgt.name,
        "source_vertices": src.n_vertices, "target_vertices": tgt.n_vertices,
        "k": k, "proxy_above": proxy_above, "k_init": k_inits, "k_select": k_select, "descriptors": descriptors, "refine": refine,
        "orientation": orientation, "chosen": chosen["start"],
        "reason": (("lowest " if chosen["score"] <= best_score else "") + f"score {chosen['score']:.3f} = relative descriptor misfit "
                   f"{chosen['descriptor_fit'] / max(best_fit, 1e-300) - 1.0:.3f} + {w_orient_select:g} x orientation penalty "
                   f"(residual {chosen['orientation_residual']:.2f})"
                   + (f" + {w_rigid:g} x patch rigidity {chosen['patch_rigidity']:.3f}" if w_rigid else "")
                   + f" among {len(candidates)} candidates"
                   + (f"; chosen over the lowest score {best_score:.3f} in a near tie: its map is also reached "
                      f"from {', '.join(agreeing)}" if agreeing else "")
                   + _verify_reason(why, verified, seams)),
        "verified": [{"start": v[1]["start"], "height_misfit": v[0], "score": v[1]["score"], "seam": seams[i],
                      "share_apart_from_pick": apart[0][i], "differs_from_pick": apart[0][i] > _TURN_SHARE}
                     for i, v in enumerate(verified)],
        "candidates": [{kk: v for kk, v in c.items() if kk not in ("C0", "C", "images")} for c in candidates],
    }
    timings["total"] = time.perf_counter() - t_start
    return Match(C, T, bs, bt, timings=timings, info=info)
