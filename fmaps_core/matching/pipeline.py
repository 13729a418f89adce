"""The direct pipeline: mesh pair in, functional map and point map out (Algorithm 1 and §6), in stages.

1. sides: bases, descriptors and operators of both meshes (sides.py);
2. candidates: energy solves from several starts (candidates.py);
3. selection: each start refined cheaply, scored, one chosen (selection.py);
4. verification: the pick, its best turned alternative and close distinct maps refined to k and judged by
   heights and seams (verification.py);
5. refinement and point map of the chosen map (refinement.py);
6. precision, with k_precise only: ZoomOut on every vertex into larger bases, then rounds of a
   deformation of the source onto the target (precision.py); then the info record.
"""

from __future__ import annotations

import time
from dataclasses import replace

from ..geometry.mesh import Mesh
from ..geometry.smooth import pair_steps
from .candidates import WANTED, candidate_starts, sample_vertices
from .options import MatchOptions
from .precision import precision_stage
from .progress import StageProgress
from .quality import Judge
from .refinement import refined
from .result import Match
from .selection import scored_candidates
from .sides import landmark_pairs
from .sides import sides as side_stage
from .verification import TURN_SHARE, coarse_resolution, contenders, verified_maps, verify_reason

__all__ = ["match_direct"]


def match_direct(src: Mesh, tgt: Mesh, options: MatchOptions, landmarks=None, regions=None, source_basis=None,
                 target_basis=None, progress: StageProgress | None = None) -> Match:
    """The pipeline on two single-part meshes matched directly (see :func:`fmaps_core.match`)."""
    report = progress or StageProgress()  # called here only, between the stages: never in a forked worker
    if options.basis.denoise is None:  # a caller of the pipeline itself: decided once, as match decides it
        steps = pair_steps(src, tgt, None, source_basis is not None or target_basis is not None)
        options = replace(options, basis=replace(options.basis, denoise=steps))
    t_start = time.perf_counter()
    timings = {}
    lm = landmark_pairs(landmarks, src.n_vertices, tgt.n_vertices)
    timings["load"] = time.perf_counter() - t_start

    report("sides", 0.0)  # each stage's fraction: the share of a direct match's time before it (3k vertices)
    t = time.perf_counter()
    sd = side_stage(src, tgt, options, lm, regions, source_basis, target_basis)
    timings["basis"] = sd.seconds_basis
    timings["descriptors"] = time.perf_counter() - t - timings["basis"]

    report("candidates", 0.45)
    t = time.perf_counter()
    samples = sample_vertices(sd.bs, sd.bt)
    starts = candidate_starts(src, tgt, sd, options, samples)
    timings["solve"] = time.perf_counter() - t

    report("selection", 0.48)
    t = time.perf_counter()
    candidates = scored_candidates(src, tgt, sd, starts, options, samples)
    chosen = min(candidates, key=lambda c: c["score"])
    timings["select"] = time.perf_counter() - t

    report("refinement", 0.68)  # with the verification of the distinct alternatives
    t = time.perf_counter()
    verification = None
    if options.refine.refine == "zoomout":
        n = options.verification.n_verify if options.descriptors.extrinsic else 1
        taken = contenders(chosen, candidates, n, options.verification.apart_radius, WANTED[options.orientation],
                           coarse_resolution(sd.bs.evals, sd.k_select))  # the images are on the source
        if len(taken) > 1:
            verification = verified_maps(src, tgt, sd, taken, options)
            _, chosen, C, T = verification["maps"][verification["index"]]
    if verification is None:
        C, T = refined(chosen, sd, options)
    rival = _rival(src, tgt, sd, options, verification)
    timings["refine"] = time.perf_counter() - t
    C, T, sd = precision_stage(src, tgt, sd, options, C, T, timings)  # with k_precise only
    info = _info(src, tgt, sd, options, candidates, chosen, verification, rival)
    timings["total"] = time.perf_counter() - t_start
    return Match(C, T, sd.bs, sd.bt, timings=timings, info=info)


def _rival(src, tgt, sd, options, verification):
    """The returned map's rival among the turned maps the verification's heights left unsettled, or None.

    Judged by the quality's figures (:meth:`~.quality.Judge.rival`), the maps as refined to k, on this stage's
    meshes and bases: those a plain match returns, whose per-mesh functions the quality then reuses.
    """
    if verification is None or not verification["unsettled"]:
        return None
    judge = Judge(src, tgt, sd.bs, sd.bt, options.orientation, options.n_jobs)
    if judge.empty:
        return None
    maps = verification["maps"]
    _, _, C, T = maps[verification["index"]]
    return judge.rival((C, T), [(maps[j][1]["start"], maps[j][2], maps[j][3]) for j in verification["unsettled"]])


def _info(src, tgt, sd, options, candidates, chosen, verification, rival) -> dict:
    """The record of a match: sizes, options, the candidates' scores, which was chosen and why."""
    sel = options.selection
    best_fit = min(c["descriptor_fit"] for c in candidates)
    best_score = min(c["score"] for c in candidates)
    maps, shares, seams = ([], [], []) if verification is None else (
        verification["maps"], verification["apart"], verification["seams"])
    why = "kept" if verification is None else verification["why"]
    return {
        "source": src.name, "target": tgt.name,
        "source_vertices": src.n_vertices, "target_vertices": tgt.n_vertices,
        "k": sd.k, "denoise": options.basis.denoise,
        "layer": None if sd.layer is None else {"mesh": sd.layer[0], "thickness": sd.layer[1]},
        "proxy_above": options.proxy.proxy_above, "k_init": sd.k_inits,
        "k_select": sd.k_select,
        "descriptors": options.descriptors.descriptors, "refine": options.refine.refine,
        "k_precise": options.refine.k_precise,
        "orientation": options.orientation, "chosen": chosen["start"],
        "reason": (("lowest " if chosen["score"] <= best_score else "")
                   + f"score {chosen['score']:.3f} = relative descriptor misfit "
                   f"{chosen['descriptor_fit'] / max(best_fit, 1e-300) - 1.0:.3f} + {sel.w_orient_select:g} x "
                   "orientation penalty "
                   f"(residual {chosen['orientation_residual']:.2f})"
                   + (f" + {sel.w_rigid:g} x patch rigidity {chosen['patch_rigidity']:.3f}" if sel.w_rigid else "")
                   + f" among {len(candidates)} candidates"
                   + verify_reason(why, maps, seams)),
        "verified": [{"start": v[1]["start"], "height_misfit": v[0], "score": v[1]["score"], "seam": seams[i],
                      "share_apart_from_pick": shares[0][i], "differs_from_pick": shares[0][i] > TURN_SHARE}
                     for i, v in enumerate(maps)],
        "candidates": [{kk: v for kk, v in c.items() if kk not in ("C0", "C", "images")} for c in candidates],
        "rival": rival,
    }
