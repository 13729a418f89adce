"""``fmaps_core.match``: options checked once, then the route for the meshes: the paper's 2012 pipeline,
multi-part meshes part by part, large meshes on proxies, or the direct pipeline."""

from __future__ import annotations

import numpy as np

from ..errors import OptionError
from ..geometry.components import several_parts
from ..geometry.mesh import as_mesh
from ..spectral.basis import Basis
from .large import match_single
from .multipart import match_parts
from .paper2012 import match as match_paper2012
from .pipeline import landmark_pairs
from .proxy import DEFAULT_ABOVE, DEFAULT_VERTICES, check_proxy
from .quality import attach as attach_quality
from .result import Match

__all__ = ["match"]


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
    or zero-area faces); meshes in several parts are matched part by part (see multipart.py); cache_dir [None] for bases on disk; n_jobs [1] processes for the two
    meshes' bases and descriptors and for scoring the candidates (forked, on Linux only; keep 1 inside Blender),
    and threads for the refinement's nearest-neighbour searches; precomputed source_basis /
    target_basis may be passed (they are scaled to unit area internally). A mesh with more than
    proxy_above [50000] vertices (None: never) is matched on a geodesic-Voronoi proxy of about
    proxy_vertices [24000] vertices and the map lifted back to every vertex (see proxy.py); with proxy_shared
    [True], two meshes of the same connectivity (same faces, same vertex order) get one proxy, moved to
    each (the same sampling, as their full meshes have). method ["default"] or
    "paper2012", the paper's segment-based pipeline (:func:`fmaps_core.matching.paper2012.match`; it uses k,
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
        return match_paper2012(source, target, k=k, n_descriptors=n_descriptors, descriptor_step=descriptor_step,
                               icp_iterations=icp_iterations, laplacian_weights=laplacian_weights, cache_dir=cache_dir,
                               n_jobs=n_jobs, source_basis=source_basis, target_basis=target_basis)
    opts = {key: value for key, value in locals().items() if key not in ("source", "target")}
    src = as_mesh(source, "source")
    tgt = as_mesh(target, "target")
    check_proxy(proxy_vertices, proxy_above, proxy_shared)
    if orientation not in ("preserving", "reversing", "any"):
        raise OptionError(f"orientation must be 'preserving', 'reversing' or 'any', got {orientation!r}.")
    if refine not in ("zoomout", "icp", "none"):
        raise OptionError(f"refine must be 'zoomout', 'icp' or 'none', got {refine!r}.")
    if isinstance(n_verify, bool) or not isinstance(n_verify, (int, np.integer)) or n_verify < 1:
        raise OptionError(f"n_verify must be a whole number of at least 1, got {n_verify!r}.")
    k_inits = sorted({int(x) for x in np.atleast_1d(k_init)})
    if k_inits[0] < 2 or int(k) < k_inits[-1]:
        raise OptionError(f"need 2 <= k_init <= k, got k_init={k_init}, k={k}.")
    landmark_pairs(landmarks, src.n_vertices, tgt.n_vertices)  # checked here, before any route
    several = several_parts(src, tgt)  # separate eyes, teeth, clothes: see multipart.py
    result = match_parts(src, tgt, opts, several) if several is not None else match_single(src, tgt, opts)
    return attach_quality(result, src, tgt, orientation)  # info["quality"] and confidence: see quality.py
