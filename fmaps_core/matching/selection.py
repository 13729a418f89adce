"""Stage 3 of the direct pipeline: every start refined cheaply, scored, and the lowest score chosen.

The score adds how well a candidate's point map preserves the descriptors, how well it commutes with the
orientation operators (Ren et al. 2018) and how rigidly it moves small surface patches (which tells a
body's front from its back where the first two cannot).
"""

from __future__ import annotations

import numpy as np

from ..geometry.mesh import Mesh
from ..geometry.neighbors import nearest_neighbors
from ..geometry.rigidity import PatchRigidity
from ..maps.refine import zoomout
from ..parallel import fork_map
from .candidates import WANTED
from .options import MatchOptions
from .sides import Sides

__all__ = ["orientation_penalty", "orientation_residual", "score_candidates", "scored_candidates"]


def orientation_residual(C, Os, Ot) -> float:
    """||C O_s - O_t C||^2 relative to its scale: ~0 for an orientation-preserving map, ~2 for a mirror."""
    num = np.sum((C @ Os - Ot @ C) ** 2)
    den = np.sum((C @ Os) ** 2) + np.sum((Ot @ C) ** 2)
    return float(num / max(den, 1e-300))


def orientation_penalty(candidate, wanted: float, weight: float) -> float:
    """Weight x the orientation residual (x (2 - residual) when the mirror is wanted; 0 for any orientation)."""
    ori = candidate["orientation_residual"]
    return 0.0 if wanted == 0 else weight * (ori if wanted > 0 else 2.0 - ori)


def score_candidates(ctx: dict, starts) -> list:
    """Refine each start cheaply and measure it: descriptor fit, orientation residual, patch rigidity.

    Returns one dict per start: its label, C0, the (k_select, k_select) C, the measures and the sample
    images (source sample positions of the target samples, units of sqrt(area)) that
    :func:`~.verification.contenders` compares.
    """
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
        ori = orientation_residual(C[:ko, :ko], ctx["score_s"], ctx["score_t"])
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


def scored_candidates(src: Mesh, tgt: Mesh, sides: Sides, starts, options: MatchOptions, samples) -> list:
    """All starts refined to k_select and measured (:func:`score_candidates`), each with its "score".

    The score is the relative descriptor misfit + orientation penalty + w_rigid x patch rigidity (lower is better).
    """
    sel = options.selection
    ss, st = samples
    Ds = sides.Ds
    wanted = WANTED[options.orientation]
    # In the score, the user's landmark and region functions weigh as much as all descriptors together:
    # they are what tells the wanted map from a symmetric one.
    n_user = Ds.shape[1] - sides.n_plain
    col_w = np.ones(Ds.shape[1])
    if n_user:
        col_w[sides.n_plain:] = sides.n_plain / n_user
    # Vertex positions in units of sqrt(area): the patch radius, the residual and the apart radius are
    # scale-free.
    xs = (src.vertices[ss] - src.vertices[ss].mean(axis=0)) / np.sqrt(max(src.area, 1e-300))
    patches = None
    if sel.w_rigid:
        xt = (tgt.vertices[st] - tgt.vertices[st].mean(axis=0)) / np.sqrt(max(tgt.area, 1e-300))
        patches = PatchRigidity(xt, sel.rigid_radius, centers=np.arange(0, len(st), 3))  # a third as centres
    context = dict(bs=sides.bs, bt=sides.bt, ss=ss, st=st, Ds=Ds, Dt=sides.Dt, col_w=col_w, k_select=sides.k_select,
                   k_orient=sides.k_orient, score_s=sides.score_s, score_t=sides.score_t, wanted=wanted, xs=xs,
                   patches=patches)
    # The candidates are independent: with n_jobs=2 each half is scored in its own process (a fork sees
    # the context in memory; only the results travel back).
    half = (len(starts) + 1) // 2
    chunks = [starts[:half], starts[half:]] if options.n_jobs > 1 and len(starts) > 1 else [starts]
    candidates = [c for chunk in fork_map(lambda chunk: score_candidates(context, chunk), chunks, options.n_jobs)
                  for c in chunk]
    best_fit = min(c["descriptor_fit"] for c in candidates)
    for c in candidates:
        penalty = orientation_penalty(c, wanted, sel.w_orient_select)
        c["score"] = (c["descriptor_fit"] / max(best_fit, 1e-300) - 1.0 + penalty
                      + sel.w_rigid * c.get("patch_rigidity", 0.0))
    return candidates
