"""``fmaps_core.match``: options checked once (options.py), then the route for the meshes.

The routes: the paper's 2012 pipeline, multi-part meshes part by part, large meshes on proxies, or the
direct pipeline.
"""

from __future__ import annotations

from dataclasses import replace

from ..errors import OptionError
from ..geometry.components import several_parts
from ..geometry.mesh import as_mesh
from ..geometry.smooth import pair_steps
from ..spectral.basis import Basis
from .large import match_single
from .loose import in_faces, on_surface, restricted_basis, restricted_inputs, with_loose
from .multipart import match_parts
from .options import BasisOptions as _B
from .options import CandidateOptions as _C
from .options import DescriptorOptions as _D
from .options import EnergyOptions as _E
from .options import MatchOptions
from .options import ProxyOptions as _P
from .options import RefineOptions as _R
from .options import SelectionOptions as _S
from .options import VerificationOptions as _V
from .paper2012 import match as match_paper2012
from .progress import StageProgress
from .quality import attach as attach_quality
from .result import Match
from .sides import landmark_pairs

__all__ = ["match"]


def match(
    source,
    target,
    *,
    k: int = _B.k,
    k_init=_C.k_init,
    descriptors: str = _D.descriptors,
    n_descriptors: int = _D.n_descriptors,
    descriptor_step: int = _D.descriptor_step,
    extrinsic: bool = _D.extrinsic,
    landmarks=None,
    landmark_radius: float = _D.landmark_radius,
    regions=None,
    w_descr: float = _E.w_descr,
    w_lap: float = _E.w_lap,
    w_dcomm: float = _E.w_dcomm,
    w_orient: float = _E.w_orient,
    orientation: str = MatchOptions.orientation,
    sign_modes: int = _C.sign_modes,
    sign_candidates: int = _C.sign_candidates,
    w_pin: float = _C.w_pin,
    k_select: int = _S.k_select,
    w_rigid: float = _S.w_rigid,
    rigid_starts: int = _C.rigid_starts,
    w_coords: float = _C.w_coords,
    w_orient_select: float = _S.w_orient_select,
    rigid_radius: float = _S.rigid_radius,
    n_verify: int = _V.n_verify,
    apart_radius: float = _V.apart_radius,
    refine: str = _R.refine,
    zoomout_step: int = _R.zoomout_step,
    icp_iterations: int = _R.icp_iterations,
    n_samples: int | None = _R.n_samples,
    k_precise: int | None = _R.k_precise,
    laplacian_weights: str = _B.laplacian_weights,
    denoise: int | None = _B.denoise,
    cache_dir=_B.cache_dir,
    n_jobs: int = MatchOptions.n_jobs,
    source_basis: Basis | None = None,
    target_basis: Basis | None = None,
    proxy_vertices: int = _P.proxy_vertices,
    proxy_above: int | None = _P.proxy_above,
    proxy_shared: bool = _P.proxy_shared,
    method: str = MatchOptions.method,
    options: MatchOptions | None = None,
    progress=None,
) -> Match:
    """Functional map from ``source`` to ``target``, and the target-to-source point map.

    The energy of §5 is solved from several starts; every candidate is refined cheaply and scored; the
    best few distinct maps are refined to size k and judged by fine surface heights and continuity
    (see pipeline.py for the stages). Every option below is declared, with its allowed values, in
    :mod:`fmaps_core.matching.options`; a value outside them raises :class:`fmaps_core.OptionError`.

    Parameters
    ----------
    source, target : Mesh, path or (vertices, faces)
        The meshes; meshes in several parts are matched part by part (multipart.py), meshes above
        ``proxy_above`` vertices on proxies (proxy.py).

    Bases (:class:`~fmaps_core.matching.options.BasisOptions`)

    k : int, default 100
        Laplace-Beltrami eigenfunctions per shape, at most each mesh's vertex count; C is (k, k).
    laplacian_weights : {"auto", "cotangent", "uniform", "robust"}, default "auto"
        "robust" is Sharp & Crane 2020; "auto" uses it on non-manifold or zero-area faces.
    denoise : int or None, default None
        Taubin smoothing steps on a copy of each mesh before its Laplacian, descriptors and operators, so that
        vertex noise does not bend them (geometry/smooth.py); the input is not changed. None: 10 on both
        meshes when either is noisy (smoothing moves its vertices off the surface by a median of over 5% of
        an edge length), none otherwise; 0: the meshes as given.
    cache_dir : str or None, default None
        Folder to keep bases in.
    source_basis, target_basis : Basis or None, default None
        Precomputed bases of the meshes (scaled to unit area internally).

    Descriptors and constraints (:class:`~fmaps_core.matching.options.DescriptorOptions`)

    descriptors : {"wks", "hks", "both"}, default "wks"
    n_descriptors : int, default 100
        Scales of the descriptors; every ``descriptor_step``-th (default 5) is used.
    extrinsic : bool, default True
        Add local surface heights (rigid- and scale-invariant integral invariants), which tell a body's
        front from its back where the intrinsic spectrum cannot; they also enable the verification.
    landmarks : (L, 2) int array-like or None, default None
        (source_index, target_index) pairs, preserved as functions of radius ``landmark_radius``
        (default 0.05, fraction of sqrt(area)).
    regions : list of (source_vertices, target_vertices) or None, default None
        Corresponding segments (index lists or boolean masks), preserved as indicator functions (§5.3).

    Energy (:class:`~fmaps_core.matching.options.EnergyOptions`)

    w_descr, w_lap, w_dcomm, w_orient : float, defaults 1, 1e-2, 1e-1, 1
        Weights of descriptor preservation, Laplacian commutativity, descriptor-operator commutativity
        (§5.3) and orientation (Ren et al. 2018).

    Candidate starts (:class:`~fmaps_core.matching.options.CandidateOptions`)

    k_init : int or list of int, default 20
        Size(s) of the maps solved from the energy, 2 <= k_init <= k.
    sign_modes, sign_candidates : int, defaults 6, 8
        The best ``sign_candidates`` sign-flip maps over the first ``sign_modes`` eigenfunctions (0: none),
        each solved with those eigenfunctions pinned by weight ``w_pin`` (default 3; 0: the bare diagonal).
    rigid_starts : int, default 2
        Starts from the best rigid alignments of the shapes, the aligned coordinates solved with the
        descriptors at weight ``w_coords`` (default 3); 0: none.

    Selection (:class:`~fmaps_core.matching.options.SelectionOptions`)

    k_select : int, default 50
        Size at which the candidates are compared.
    w_orient_select, w_rigid : float, defaults 0.5, 5
        Weights of the orientation residual and of patch rigidity (patches of radius ``rigid_radius``,
        default 0.2 of sqrt(area); 0: skip) in the score. The lowest score is the pick.

    Verification (:class:`~fmaps_core.matching.options.VerificationOptions`)

    n_verify : int, default 4
        With refine "zoomout" and extrinsic heights, this many distinct maps on the wanted orientation's side
        are refined to k: the pick, the best-scoring map that differs from it on most of the surface (a turned
        body, read at the coarse maps' resolution; else the best distinct one), and the next best within 0.3 of
        the lowest score (with 2, no partial alternative is checked when a turned one exists). With n_jobs=2
        they are refined two at a time, so a fourth costs no wall time beside a third. One that preserves fine heights clearly
        better than a map differing from it on most of the surface, or that tears clearly less than one
        differing on part of it, replaces the score's pick (1: the pick only).
    apart_radius : float, default 0.03
        Two refined maps send a point apart when its images lie further apart than this (fraction of
        sqrt(area)); "differing on most of the surface" is apart on more than half of it. Candidates closer on
        average than this are one map and are not both refined.

    Refinement (:class:`~fmaps_core.matching.options.RefineOptions`)

    refine : {"zoomout", "icp", "none"}, default "zoomout"
        ZoomOut from the chosen start, spectral ICP at size k (§6.2), or the chosen candidate's k_select
        map as the leading block of a (k, k) C.
    zoomout_step : int, default 4
    icp_iterations : int, default 20
    n_samples : int or None, default 2000
        Vertices per shape in ZoomOut's inner loop (None: all).
    k_precise : int or None, default None
        With a size above k, the precision stage: both meshes get a basis of k_precise functions and the
        refined map is refined again by ZoomOut on every vertex from k to k_precise, then by rounds of a
        deformation of the source onto the target with matching in 3-D (C, the projection of the point
        map, and the bases are then k_precise). For shapes of one kind: between species it makes maps worse.
        k_precise=150 takes about 2.3x the time of the match (6.5 s for 2.7 s on a 5k pair, whole process;
        about 3x in-process on 8k / 6.9k FAUST pairs); None: no precision stage.

    Proxies (:class:`~fmaps_core.matching.options.ProxyOptions`)

    proxy_vertices : int, default 24000
        Proxy size for large meshes: fewer is faster, more is finer.
    proxy_above : int or None, default 50000
        Meshes above this many vertices are matched on geodesic-Voronoi proxies and the map lifted to
        every vertex (None: never).
    proxy_shared : bool, default True
        Two meshes of the same connectivity (same faces, same vertex order) get one proxy, moved to each.

    The whole match (:class:`~fmaps_core.matching.options.MatchOptions`)

    orientation : {"preserving", "reversing", "any"}, default "preserving"
        Keep left and right, ask for the mirror map, or drop the orientation criteria.
    n_jobs : int, default 1
        Processes for the two meshes' bases and descriptors and for scoring the candidates (forked, on
        Linux only; keep 1 inside Blender), and threads for the refinement's nearest-neighbour searches.
    method : {"default", "paper2012"}, default "default"
        "paper2012": the paper's segment-based pipeline (:func:`fmaps_core.matching.paper2012.match`; it
        uses k, n_descriptors, descriptor_step, icp_iterations, laplacian_weights, cache_dir, n_jobs and
        the bases).
    options : MatchOptions or None, default None
        All the options above in one object, instead of the keywords (which must then stay at their
        defaults).

    Progress (:mod:`fmaps_core.matching.progress`)

    progress : callable or None, default None
        Called as ``progress(stage, fraction)`` when the match enters a stage ("proxy", "sides", "candidates",
        "selection", "refinement", "parts", "lift", "quality"; a route skips those it has no use for), with
        the fraction of the match done, non-decreasing in [0, 1]. It is called in this process only, never
        in a forked worker. An exception it raises ends the match and propagates: nothing is returned (how a
        user interface cancels). method="paper2012" reports its start only.

    Returns
    -------
    Match
        ``C`` of shape (k_target, k_source), ``target_to_source`` of shape (n_target,), the bases C is
        expressed in, ``timings`` per stage and ``info``: the candidates with their scores, which was
        chosen and why.
    """
    keywords = {key: value for key, value in locals().items() if key not in _INPUTS}
    report = StageProgress(progress)
    if options is None:
        options = MatchOptions.from_keywords(**keywords)
    elif not isinstance(options, MatchOptions):
        raise OptionError(f"options={options!r} is not allowed: options must be a MatchOptions or None.")
    else:
        changed = [key for key, value in keywords.items() if not _is_default(key, value)]
        if changed:
            raise OptionError(f"{changed[0]}={keywords[changed[0]]!r} and options= given together: set it in options "
                              f"instead (options.with_keywords({changed[0]}=...)).")
    if options.method == "paper2012":
        if landmarks is not None or regions is not None:
            raise OptionError("method='paper2012' finds its own segment constraints; "
                              "landmarks and regions are for method='default'.")
    src = as_mesh(source, "source")
    tgt = as_mesh(target, "target")
    for mesh in (src, tgt):
        if options.basis.k > mesh.n_vertices:
            raise OptionError(f"k={options.basis.k} but mesh {mesh.name} has only {mesh.n_vertices} vertices: "
                              f"k can be at most {mesh.n_vertices}.")
        if options.refine.k_precise is not None and options.refine.k_precise > mesh.n_vertices:
            raise OptionError(f"k_precise={options.refine.k_precise} but mesh {mesh.name} has only "
                              f"{mesh.n_vertices} vertices: k_precise can be at most {mesh.n_vertices}.")
    if options.method == "paper2012":
        b = options.basis
        report("sides", 0.0)
        return match_paper2012(src, tgt, k=b.k, n_descriptors=options.descriptors.n_descriptors,
                               descriptor_step=options.descriptors.descriptor_step,
                               icp_iterations=options.refine.icp_iterations, laplacian_weights=b.laplacian_weights,
                               cache_dir=b.cache_dir, n_jobs=options.n_jobs, source_basis=source_basis,
                               target_basis=target_basis)
    landmark_pairs(landmarks, src.n_vertices, tgt.n_vertices)  # checked here, before any route
    # Whether the operators see smoothed copies is decided once, for both meshes, on the input (smooth.py);
    # info["denoise"] records the steps, so that match_bases rebuilds the same bases.
    steps = pair_steps(src, tgt, options.basis.denoise, source_basis is not None or target_basis is not None)
    options = replace(options, basis=replace(options.basis, denoise=steps))
    route = report.within(0.0, QUALITY_AT)
    used_s, used_t = in_faces(src), in_faces(tgt)
    if used_s.all() and used_t.all():
        result = _routed(src, tgt, options, landmarks, regions, source_basis, target_basis, route)
    else:  # vertices in no face are left out and mapped afterwards (loose.py)
        lm, rg = restricted_inputs(landmarks, regions, used_s, used_t)
        inner = _routed(on_surface(src, used_s), on_surface(tgt, used_t), options, lm, rg,
                        restricted_basis(source_basis, used_s, "source"), restricted_basis(target_basis, used_t, "target"),
                        route)
        result = with_loose(inner, src, tgt, used_s, used_t)
    result.info["denoise"] = options.basis.denoise  # on every route (parts and proxies keep their own records)
    report("quality", QUALITY_AT)
    return attach_quality(result, src, tgt, options.orientation, options.n_jobs)  # info["quality"] and confidence: see quality.py


def _routed(src, tgt, options, landmarks, regions, source_basis, target_basis, progress):
    """The match of two meshes whose vertices are all in faces: part by part, through proxies or directly."""
    several = several_parts(src, tgt)  # separate eyes, teeth, clothes: see multipart.py
    if several is not None:
        return match_parts(src, tgt, options, landmarks, regions, several, progress=progress)
    return match_single(src, tgt, options, landmarks, regions, source_basis, target_basis, progress=progress)


_INPUTS = ("source", "target", "landmarks", "regions", "source_basis", "target_basis", "options", "progress")
QUALITY_AT = 0.95  # share of a match done when the verdict is made (it takes about 5% of a direct match)


def _is_default(key, value) -> bool:
    default = match.__kwdefaults__[key]
    return value is default or (type(value) is type(default) and value == default)
