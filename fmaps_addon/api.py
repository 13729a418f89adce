"""Headless actions on Blender objects.

Compute, store, refine and preview a map; transfer vertex groups, coordinates and segments through it. The
transfers run the operators' own work (tasks.py: read, solve, write), so they skip locked groups, keep the group
order and refuse a map judged wrong just as the operators do.
"""

from __future__ import annotations

import warnings

from . import cache, maps, mesh_io, objects, preview, quality, store, tasks
from ._core import fc

weights = fc.maps.weights  # the weight maths (points on triangles, limits, blending) is the core's
HINT_PREFIX = objects.HINT_PREFIX  # vertex groups named alike on both meshes become region or landmark constraints
LANDMARK_MAX_VERTICES = objects.LANDMARK_MAX_VERTICES  # a hint group this small on both meshes is a landmark
MAP_KEY = store.MAP_KEY  # custom property on the target: the Match in fmaps_core's stored format
POINT_MAP_ATTRIBUTE = store.POINT_MAP_ATTRIBUTE
COORDINATES_ATTRIBUTE = objects.COORDINATES_ATTRIBUTE
SEGMENT_ATTRIBUTE = objects.SEGMENT_ATTRIBUTE
SEGMENT_COLOR_ATTRIBUTE = objects.SEGMENT_COLOR_ATTRIBUTE
AddonError = mesh_io.AddonError
AddonWarning = mesh_io.AddonWarning
limit_and_normalize = weights.limit_and_normalize
BASES_CACHE_ENV = cache.BASES_CACHE_ENV  # a folder for the bases on disk; "off" for none
basis_cache_dir = cache.basis_cache_dir  # where bases are cached on disk (fmaps_core's cache_dir), or None
prune_basis_cache = cache.prune_basis_cache
forget_bases = maps.forget_bases  # the bases kept in memory dropped, as in a new session
check_mesh_object = objects.check_mesh_object
as_core_mesh = objects.as_core_mesh
check_distinct = objects.check_distinct
map_status = objects.map_status
hint_constraints = objects.hint_constraints
select_groups = objects.select_groups
moved_weights = objects.moved_weights
segment_labels = objects.segment_labels
palette = objects.palette


def compute_map(source, target, *, k: int = fc.BasisOptions.k, orientation: str = fc.MatchOptions.orientation,
                evaluated: bool = False, meshes=None, proxy_vertices: int = fc.ProxyOptions.proxy_vertices,
                k_precise: int | None = fc.RefineOptions.k_precise):
    """Functional map source -> target, stored on the target (custom data + INT point attribute).

    Vertex groups named ``fmaps:...`` on both meshes are constraints the map must keep: regions (e.g.
    ``fmaps:hand.L`` painted over the hand, §5.3) or, when only a vertex or a few are painted, landmarks.
    Meshes above 50,000 vertices are matched on proxies of about ``proxy_vertices`` vertices (fewer: faster,
    coarser).
    ``k_precise`` [default None: off] adds fmaps_core's precision stage: the map refined again on every vertex in
    bases of that many functions (above ``k``; C is then k_precise x k_precise). Part borders land more exactly
    between different bodies of one kind (not between species), for about 2.3x the time at 150 on a 5k-vertex
    pair.
    With ``evaluated`` the meshes are taken with shape keys and deform modifiers applied. Everything is
    computed before anything is written, so a failure leaves the target as it was. ``meshes``: the two
    fmaps_core meshes if already read. Refuses meshes of fewer than 20 vertices or fewer than ``k`` (or
    ``k_precise``). Returns the Match, with fmaps_core's verdict in ``info["quality"]`` and the per-vertex
    ``confidence``.
    """
    quality.check_k_precise(k, k_precise)
    for obj in (source, target):
        quality.check_matchable(obj, k, k_precise)  # too few vertices: refused with a clear message
    src, tgt = meshes or (objects.as_core_mesh(source, evaluated), objects.as_core_mesh(target, evaluated))
    hints = objects.hint_constraints(source, target, src.vertices, tgt.vertices)
    result = maps.new_match(src, tgt, source.name, hints, k=k, orientation=orientation, evaluated=evaluated,
                            proxy_vertices=proxy_vertices, k_precise=k_precise, cache_dir=basis_cache_dir())
    store.write_match(target, result)
    return result


def stored_match(source, target, evaluated: bool = False, meshes=None, *, k_precise=maps.ANY_PRECISION):
    """The stored map as a ``fmaps_core.Match`` if it fits this source, else None.

    The Match has C, the point map and info (bases not set); it fits when made from this source, with both
    geometries, the evaluation setting and the hint groups unchanged (see :func:`map_status`) and, if
    ``k_precise`` is given (None: without), with that precision stage; by default ("any") with any.
    ``meshes``: the two fmaps_core meshes if already read. A stored map that cannot be read raises AddonError
    (compute the map again).
    """
    if store.read_match(target) is None:
        return None
    return objects.map_status(source, target, evaluated, meshes, k_precise=k_precise)[0]


def stored_point_map(source, target, evaluated: bool = False, *, k_precise=maps.ANY_PRECISION):
    """The stored target_to_source map (n_t,) if still valid (see :func:`stored_match`); None otherwise."""
    m = stored_match(source, target, evaluated, k_precise=k_precise)
    return None if m is None else m.target_to_source




def refine_map(source, target, *, method: str = "icp", k_start: int = 20, icp_iterations: int = 20,
               evaluated: bool = False):
    """Refine the stored map in place.

    Spectral ICP on the whole C (§6.2), or ZoomOut restarted from its leading ``k_start`` x ``k_start`` block and
    grown back to the full size (Melzi et al. 2019).

    Needs a valid stored map (compute one first). Updates C and the point map; returns (C, target_to_source).
    """
    if method not in ("icp", "zoomout"):
        raise AddonError(f"refine method must be 'icp' or 'zoomout', got {method!r}.")
    src, tgt = objects.as_core_mesh(source, evaluated), objects.as_core_mesh(target, evaluated)
    m = stored_match(source, target, evaluated, (src, tgt))
    if m is None:
        raise AddonError(f"{target.name}: no valid stored map from {source.name}; compute the map first.")
    bs, bt = maps.bases(m, src, tgt, basis_cache_dir())
    if method == "icp":
        C, T = fc.icp(m.C, bs, bt, n_iter=icp_iterations)
    else:
        k = min(m.C.shape)
        k0 = max(2, min(int(k_start), k - 1))
        C, T = fc.zoomout(m.C[:k0, :k0], bs, bt, k_final=k)
    made = m.info.get("blender", {})
    info = dict(m.info, blender=dict(made, refined=list(made.get("refined", [])) + [method]))
    # The bases stay those the map was made in, whatever shape ZoomOut gives C.
    store.write_match(target, fc.Match(C, T, bs, bt, timings=m.timings, info=info, basis_options=m.basis_options()))
    return C, T


def preview_map(target):
    """The stored C as a heat map of |C| (like the paper's figures).

    An image datablock ``fmaps C <target>``, one pixel per entry, row 0 of C at the top. Returns the image.
    """
    m = store.read_match(target)
    if m is None:
        raise AddonError(f"{target.name}: no stored map; compute the map first.")
    return preview.c_matrix_image(m.C, f"fmaps C {target.name}")


def _transfer(kind, source, target, options, allow_doubtful, allow_failed):
    """Run the operators' work on one target with the api's verdict rule; returns its result and the Work.

    The report's warnings (locked groups kept, a doubtful map written) come as AddonWarning.
    """
    refuse = () if allow_failed else ("failed",) if allow_doubtful else ("failed", "doubtful")
    anyway = {"failed": "pass allow_failed=True to write anyway", "doubtful": "pass allow_doubtful=True to write anyway"}
    options = dict(options, refuse=refuse, refuse_unreadable=True,
                   refusal={"source_name": source.name, "written": "nothing was written", "anyway": anyway})
    lines, work, results = tasks.run(kind, source, [target], options)
    for level, text in lines:
        if level != "INFO":
            warnings.warn(text, AddonWarning, stacklevel=3)
    return results[0], work.jobs[0]


def transfer_vertex_groups(source, target, *, names=None, pattern=None, k: int = fc.BasisOptions.k,
                           orientation: str = fc.MatchOptions.orientation, max_influences: int = 4, normalize: bool = True,
                           method: str = "barycentric", mode: str = "replace", factor: float = 1.0, evaluated: bool = False,
                           proxy_vertices: int = fc.ProxyOptions.proxy_vertices, locked: str = "skip",
                           k_precise: int | None = fc.RefineOptions.k_precise, allow_doubtful: bool = False,
                           allow_failed: bool = False):
    """Move the source's vertex groups onto the target; returns the names written.

    Groups: ``names``, or those matching the glob ``pattern`` (e.g. "*.L"), or all; matched by name, so
    ``hand.L`` lands in ``hand.L`` and the orientation-preserving map keeps it on the left side.
    ``method``: "barycentric" [default] evaluates the source weights at each target vertex's point on a
    source triangle (its matched vertex's neighbourhood, see fmaps_core.maps.weights.barycentric_points); "nearest" copies
    the matched vertex's weights; "spectral" moves them through C and clips to [0, 1]. Barycentric is the
    default because it is a convex combination of source weights: values stay in [0, 1], weights that sum
    to 1 still do, borders stay as sharp as on the source, and a target denser than the source gets smooth
    weights rather than the patches of "nearest". "spectral" needs no point map but blurs borders and rings
    (k functions cannot hold a step), so it suits soft masks more than skin weights.
    Per target vertex the ``max_influences`` largest weights are kept (0: all) and, with ``normalize``,
    scaled to sum 1 over the transferred groups. ``mode`` "replace" [default] overwrites the groups, "mix"
    blends (1 - factor) old + factor new, "add" adds factor new (clipped to 1). Uses the stored map while
    valid and made with the same ``k_precise`` (the precision stage, see :func:`compute_map`; with it the
    barycentric points come from the precise C and bases), computes one otherwise. Only the transferred
    groups are touched; missing ones are created at the end of the list, replaced ones keep their place and lock.

    ``locked``: "skip" [default] leaves the target's locked groups as they are (an AddonWarning names them;
    with ``normalize`` the written groups share what they leave of each vertex's 1), "overwrite" replaces them
    too (they stay locked). The names returned are those written.

    A map whose verdict (``info["quality"]``) is "failed" or "doubtful" raises AddonError naming both objects
    and nothing is written (a new map is not stored either). ``allow_doubtful`` writes through a doubtful map,
    ``allow_failed`` through any (the panel's Write Anyway); the verdict's warning then comes as AddonWarning.
    """
    options = {"k": k, "orientation": orientation, "evaluated": evaluated, "proxy_vertices": proxy_vertices,
               "k_precise": k_precise, "group_names": None if names is None else list(names), "group_pattern": pattern,
               "transfer_method": method, "blend_mode": mode, "mix_factor": factor, "max_influences": max_influences,
               "normalize": normalize, "lock_handling": locked}
    _, job = _transfer("vertex_groups", source, target, options, allow_doubtful, allow_failed)
    return list(job.inputs["write"])


def transfer_coordinates(source, target, *, k: int = fc.BasisOptions.k, orientation: str = fc.MatchOptions.orientation,
                         evaluated: bool = False, proxy_vertices: int = fc.ProxyOptions.proxy_vertices,
                         k_precise: int | None = fc.RefineOptions.k_precise, allow_doubtful: bool = False,
                         allow_failed: bool = False):
    """The paper's Figure 7: source XYZ as colours, and their image on the target through C alone.

    Writes the FLOAT_COLOR point attribute ``fmaps_coordinates`` on both objects (source: its own
    coordinates scaled to [0, 1]; target: the same functions moved by C, no point map involved, clipped
    to [0, 1]; ``fmaps_core.transfer_coordinates``). Returns the target's colours (n_t, 3). A failed or
    doubtful map is refused as by :func:`transfer_vertex_groups` (``allow_doubtful``, ``allow_failed``);
    ``k_precise`` as there.
    """
    options = {"k": k, "orientation": orientation, "evaluated": evaluated, "proxy_vertices": proxy_vertices,
               "k_precise": k_precise}
    out, _ = _transfer("coordinates", source, target, options, allow_doubtful, allow_failed)
    return out["moved"]


def transfer_segmentation(source, target, *, attribute=None, groups_pattern=None, k: int = fc.BasisOptions.k,
                          orientation: str = fc.MatchOptions.orientation, evaluated: bool = False,
                          proxy_vertices: int = fc.ProxyOptions.proxy_vertices,
                          k_precise: int | None = fc.RefineOptions.k_precise, allow_doubtful: bool = False,
                          allow_failed: bool = False):
    """The paper's Figure 12: source segments as indicator functions through C, argmax on the target.

    Segments come from an INT point attribute of the source or, by default, from its vertex groups (the
    strongest group per vertex; -1 where a vertex is in none, a segment of its own). Writes ``fmaps_segment``
    (INT) and ``fmaps_segment_color`` (FLOAT_COLOR) on both objects. Returns the target labels (n_t,). A failed
    or doubtful map is refused as by :func:`transfer_vertex_groups` (``allow_doubtful``, ``allow_failed``);
    ``k_precise`` as there.
    """
    options = {"k": k, "orientation": orientation, "evaluated": evaluated, "proxy_vertices": proxy_vertices,
               "k_precise": k_precise, "segment_attribute": attribute, "group_pattern": groups_pattern}
    out, _ = _transfer("segmentation", source, target, options, allow_doubtful, allow_failed)
    return out["labels"]
