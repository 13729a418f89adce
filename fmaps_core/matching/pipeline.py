"""The default pipeline: mesh pair in, functional map and point map out (Algorithm 1 and §6)."""

from __future__ import annotations

import time

import numpy as np

from ..spectral.basis import unit_basis
from ..parallel import fork_map, n_processes
from ..spectral.descriptors import height_functions, hks, landmark_functions, normalize_functions, region_functions, wks
from ..errors import OptionError
from ..geometry.mesh import Mesh
from ..spectral.operators import multiplication_operators, normalize_operators, orientation_operators
from .result import Match
from ..geometry.neighbors import nearest_neighbors
from ..maps.pointwise import pointwise_from_fmap
from ..maps.refine import icp, zoomout
from ..geometry.align import rigid_alignments, unit_rms
from ..geometry.rigidity import PatchRigidity
from ..maps.solve import solve_energy

__all__ = ["match_direct", "landmark_pairs"]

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
    basis = unit_basis(mesh, basis, spec["k"], spec["laplacian_weights"], spec["cache_dir"], role)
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


def landmark_pairs(landmarks, n_source, n_target):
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


def match_direct(src: Mesh, tgt: Mesh, *, k, k_init, descriptors, n_descriptors, descriptor_step, extrinsic, landmarks, landmark_radius, regions, w_descr, w_lap, w_dcomm, w_orient, orientation, sign_modes, sign_candidates, w_pin, k_select, w_rigid, rigid_starts, w_coords, w_orient_select, rigid_radius, consensus_margin, consensus_radius, n_verify, refine, zoomout_step, icp_iterations, n_samples, laplacian_weights, cache_dir, n_jobs, proxy_vertices, proxy_above, proxy_shared, method, source_basis=None, target_basis=None) -> Match:
    """The pipeline on two single-part meshes matched directly: bases, descriptors, candidate starts,
    scoring and selection, verification, refinement and the point map (see :func:`fmaps_core.match`)."""
    t_start = time.perf_counter()
    timings = {}
    k_inits = sorted({int(x) for x in np.atleast_1d(k_init)})
    lm = landmark_pairs(landmarks, src.n_vertices, tgt.n_vertices)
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
