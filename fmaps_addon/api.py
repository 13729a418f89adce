"""Headless actions on Blender objects.

Compute, store, refine and preview a map; transfer vertex groups, coordinates and segments through it.
"""

from __future__ import annotations

import numpy as np

from . import cache, maps, mesh_io, preview, quality, store
from ._core import fc

weights = fc.maps.weights  # the weight maths (points on triangles, limits, blending) is the core's
HINT_PREFIX = "fmaps:"  # vertex groups named alike on both meshes become region or landmark constraints
LANDMARK_MAX_VERTICES = 3  # a hint group this small on both meshes is a point (landmark), not a region
MAP_KEY = store.MAP_KEY  # custom property on the target: the Match in fmaps_core's stored format
POINT_MAP_ATTRIBUTE = store.POINT_MAP_ATTRIBUTE
AddonError = mesh_io.AddonError
AddonWarning = mesh_io.AddonWarning
limit_and_normalize = weights.limit_and_normalize
BASES_CACHE_ENV = cache.BASES_CACHE_ENV  # a folder for the bases on disk; "off" for none
basis_cache_dir = cache.basis_cache_dir  # where bases are cached on disk (fmaps_core's cache_dir), or None
prune_basis_cache = cache.prune_basis_cache
forget_bases = maps.forget_bases  # the bases kept in memory dropped, as in a new session


def check_mesh_object(obj):
    """Raise AddonError unless ``obj`` is a mesh object with vertices and faces (cheap: reads no geometry)."""
    if obj is None or obj.type != "MESH":
        raise AddonError(f"{getattr(obj, 'name', obj)}: not a mesh object; select mesh objects.")
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    if len(obj.data.vertices) == 0:
        raise AddonError(f"{obj.name}: the mesh is empty.")
    if len(obj.data.polygons) == 0:
        raise AddonError(f"{obj.name}: the mesh has no faces; functional maps need a surface.")


def as_core_mesh(obj, evaluated=False):
    """The object's mesh as an fmaps_core Mesh, in object space with only the stretch of the transform (mesh_io.shape_matrix).

    Moving, turning or scaling an object keeps its geometry key, so its stored map and its cached bases.
    """
    check_mesh_object(obj)
    v, f = mesh_io.object_geometry(obj, evaluated, space="shape")
    return fc.Mesh(v, f, name=obj.name)


def check_distinct(source, target):
    """Raise AddonError when ``target`` is the source or shares its mesh data (a linked duplicate, Alt+D).

    Writing to it would change the source.
    """
    if target is source:
        raise AddonError(f"{target.name}: the source cannot be its own target.")
    if target.data is source.data:
        raise AddonError(f"{target.name}: shares its mesh data with the source {source.name} (a linked duplicate); "
                         "results written to it would change the source. Make it single-user first "
                         "(Object > Relations > Make Single User).")


def _world_keys(source, target, evaluated):
    """The geometry keys of maps stored before keys were taken in shape space (world coordinates)."""
    return tuple(maps.geometry_key(fc.Mesh(*mesh_io.object_geometry(obj, evaluated, space="world")))
                 for obj in (source, target))


def map_status(source, target, evaluated: bool = False, meshes=None, hints=None):
    """(Match, None) if the target's stored map from ``source`` can be used, else (None, why).

    The Match is as :func:`stored_match` gives it; ``why`` is the sentence a report gives for computing a new map.

    Checked in order: a stored map at all, that it can be read (a record of an earlier format too), its
    source object, the source's and the target's geometry (object space: moving, turning or scaling either
    keeps the map; a map keyed on world space by an earlier version says so), the Shape Keys & Modifiers
    setting and the ``fmaps:`` hint groups. ``meshes``: the two fmaps_core meshes if already read;
    ``hints``: :func:`hint_constraints` if already read.
    """
    if target.get(MAP_KEY) is None:
        return None, "no map was stored"
    if POINT_MAP_ATTRIBUTE not in target.data.attributes:
        return None, "the stored point map is missing"
    try:
        m = store.read_match(target)
    except AddonError:
        return None, "the stored map cannot be read"
    src, tgt = meshes or (as_core_mesh(source, evaluated), as_core_mesh(target, evaluated))
    if hints is None:
        hints = hint_constraints(source, target, src.vertices, tgt.vertices)
    why = maps.mismatch(m.info.get("blender", {}), source.name, src, tgt, evaluated, hints,
                        lambda: _world_keys(source, target, evaluated))
    return (None, why) if why else (m, None)


def _medoid(vertices, members):
    """The member vertex nearest the members' centroid: the point a few painted vertices stand for."""
    pts = vertices[members]
    return int(members[np.argmin(((pts - pts.mean(axis=0)) ** 2).sum(axis=1))])


def hint_constraints(source, target, source_vertices=None, target_vertices=None):
    """Constraints from vertex groups named ``fmaps:<anything>`` on both meshes (weight > 0.5 is inside).

    A group with at most LANDMARK_MAX_VERTICES (3) vertices on both meshes is a landmark: the pair of
    vertices nearest each side's painted centroid (a point constraint, §5.1); a larger one is a region
    (§5.3). Returns (names, regions as (source mask, target mask) pairs, landmarks as (L, 2) index pairs).
    """
    names = sorted(g.name for g in source.vertex_groups
                   if g.name.startswith(HINT_PREFIX) and g.name in target.vertex_groups)
    if not names:
        return [], [], np.zeros((0, 2), dtype=np.int64)
    ws = mesh_io.read_vertex_groups(source, names) > 0.5
    wt = mesh_io.read_vertex_groups(target, names) > 0.5
    empty = [n for j, n in enumerate(names) if not ws[:, j].any() or not wt[:, j].any()]
    if empty:
        raise AddonError(f"hint group {', '.join(empty)} is empty on {source.name} or {target.name}; paint it on both.")
    if source_vertices is None:
        source_vertices = mesh_io.object_geometry(source, space="shape")[0]
    if target_vertices is None:
        target_vertices = mesh_io.object_geometry(target, space="shape")[0]
    regions, landmarks = [], []
    for j in range(len(names)):
        s, t = np.flatnonzero(ws[:, j]), np.flatnonzero(wt[:, j])
        if len(s) <= LANDMARK_MAX_VERTICES and len(t) <= LANDMARK_MAX_VERTICES:
            landmarks.append((_medoid(source_vertices, s), _medoid(target_vertices, t)))
        else:
            regions.append((ws[:, j], wt[:, j]))
    return names, regions, np.array(landmarks, dtype=np.int64).reshape(-1, 2)


def compute_map(source, target, *, k: int = fc.BasisOptions.k, orientation: str = fc.MatchOptions.orientation,
                evaluated: bool = False, meshes=None, proxy_vertices: int = fc.ProxyOptions.proxy_vertices):
    """Functional map source -> target, stored on the target (custom data + INT point attribute).

    Vertex groups named ``fmaps:...`` on both meshes are constraints the map must keep: regions (e.g.
    ``fmaps:hand.L`` painted over the hand, §5.3) or, when only a vertex or a few are painted, landmarks.
    Meshes above 50,000 vertices are matched on proxies of about ``proxy_vertices`` vertices (fewer: faster,
    coarser).
    With ``evaluated`` the meshes are taken with shape keys and deform modifiers applied. Everything is
    computed before anything is written, so a failure leaves the target as it was. ``meshes``: the two
    fmaps_core meshes if already read. Refuses meshes of fewer than 20 vertices or fewer than ``k``. Returns
    the Match, with fmaps_core's verdict in ``info["quality"]`` and the per-vertex ``confidence``.
    """
    for obj in (source, target):
        quality.check_matchable(obj, k)  # too few vertices: refused with a clear message
    src, tgt = meshes or (as_core_mesh(source, evaluated), as_core_mesh(target, evaluated))
    hints = hint_constraints(source, target, src.vertices, tgt.vertices)
    result = maps.new_match(src, tgt, source.name, hints, k=k, orientation=orientation, evaluated=evaluated,
                            proxy_vertices=proxy_vertices, cache_dir=basis_cache_dir())
    store.write_match(target, result)
    return result


def stored_match(source, target, evaluated: bool = False, meshes=None):
    """The stored map as a ``fmaps_core.Match`` if it fits this source, else None.

    The Match has C, the point map and info (bases not set); it fits when made from this source, with both
    geometries, the evaluation setting and the hint groups unchanged (see :func:`map_status`). ``meshes``: the two
    fmaps_core meshes if already read. A stored map that cannot be read raises AddonError (compute the map again).
    """
    if store.read_match(target) is None:
        return None
    return map_status(source, target, evaluated, meshes)[0]


def stored_point_map(source, target, evaluated: bool = False):
    """The stored target_to_source map (n_t,) if still valid (see :func:`stored_match`); None otherwise."""
    m = stored_match(source, target, evaluated)
    return None if m is None else m.target_to_source


def _current_map(source, target, k, orientation, evaluated, proxy_vertices):
    """(Match, source mesh, target mesh).

    The stored map if still valid, a freshly computed (and stored) one otherwise. A stored map's bases are set
    when first needed (:func:`maps.bases`).
    """
    src, tgt = as_core_mesh(source, evaluated), as_core_mesh(target, evaluated)
    m = stored_match(source, target, evaluated, (src, tgt))
    if m is None:
        m = compute_map(source, target, k=k, orientation=orientation, evaluated=evaluated, meshes=(src, tgt),
                        proxy_vertices=proxy_vertices)
    return m, src, tgt


def select_groups(obj, names=None, pattern=None):
    """Group names to transfer.

    The given names, or those matching a glob ``pattern``, or all (hint groups ``fmaps:...`` are constraints, not
    weights, and are left out unless named).
    """
    import fnmatch

    if names is not None:
        return list(names)
    all_names = [g.name for g in obj.vertex_groups if not g.name.startswith(HINT_PREFIX)]
    return [n for n in all_names if fnmatch.fnmatchcase(n, pattern)] if pattern else all_names


def moved_weights(m, src, tgt, source_weights, method: str = "barycentric", cache_dir=None):
    """Source weights (n_s, d) moved onto the target (n_t, d) through the Match ``m``; no bpy involved.

    ``src``, ``tgt``: the core meshes; ``method``: one of weights.TRANSFER_METHODS (see
    :func:`transfer_vertex_groups`). Bases not set on ``m`` are rebuilt (:func:`maps.bases`, ``cache_dir`` the
    bases on disk).
    """
    if method == "nearest":
        return m.pull_back(np.asarray(source_weights, float))
    bs, bt = maps.bases(m, src, tgt, cache_dir)
    if method == "barycentric":
        corners, bary = weights.barycentric_points(m.C, bs, bt, m.target_to_source, src.faces)
        return weights.pull_back_barycentric(source_weights, corners, bary)
    if method == "spectral":
        return weights.clip_unit(m.transfer(source_weights))
    raise AddonError(f"transfer method must be one of {', '.join(weights.TRANSFER_METHODS)}, got {method!r}.")


def transfer_vertex_groups(source, target, *, names=None, pattern=None, k: int = fc.BasisOptions.k,
                           orientation: str = fc.MatchOptions.orientation, max_influences: int = 4, normalize: bool = True,
                           method: str = "barycentric", mode: str = "replace", factor: float = 1.0, evaluated: bool = False,
                           proxy_vertices: int = fc.ProxyOptions.proxy_vertices):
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
    valid, computes one otherwise. Only the transferred groups are touched; missing ones are created.
    """
    if method not in weights.TRANSFER_METHODS:
        raise AddonError(f"transfer method must be one of {', '.join(weights.TRANSFER_METHODS)}, got {method!r}.")
    if mode not in weights.BLEND_MODES or not 0.0 <= factor <= 1.0:
        raise AddonError(f"mode must be one of {', '.join(weights.BLEND_MODES)} and factor in [0, 1], "
                         f"got {mode!r}, {factor}.")
    names = select_groups(source, names, pattern)
    missing = [n for n in names if n not in source.vertex_groups]
    if missing:
        raise AddonError(f"{source.name}: no vertex group named {', '.join(missing)}.")
    if not names:
        raise AddonError(f"{source.name}: no vertex groups to transfer" + (f" match '{pattern}'." if pattern else "."))
    m, src, tgt = _current_map(source, target, k, orientation, evaluated, proxy_vertices)
    new = limit_and_normalize(moved_weights(m, src, tgt, mesh_io.read_vertex_groups(source, names), method,
                                            basis_cache_dir()), max_influences, normalize)
    if mode != "replace":
        present = [n for n in names if n in target.vertex_groups]
        old = np.zeros_like(new)
        if present:
            old[:, [names.index(n) for n in present]] = mesh_io.read_vertex_groups(target, present)
        new = weights.blend(old, new, mode, factor)
    mesh_io.write_vertex_groups(target, {name: new[:, j] for j, name in enumerate(names)})
    return names


def refine_map(source, target, *, method: str = "icp", k_start: int = 20, icp_iterations: int = 20,
               evaluated: bool = False):
    """Refine the stored map in place.

    Spectral ICP on the whole C (§6.2), or ZoomOut restarted from its leading ``k_start`` x ``k_start`` block and
    grown back to the full size (Melzi et al. 2019).

    Needs a valid stored map (compute one first). Updates C and the point map; returns (C, target_to_source).
    """
    if method not in ("icp", "zoomout"):
        raise AddonError(f"refine method must be 'icp' or 'zoomout', got {method!r}.")
    src, tgt = as_core_mesh(source, evaluated), as_core_mesh(target, evaluated)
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


COORDINATES_ATTRIBUTE = "fmaps_coordinates"


def transfer_coordinates(source, target, *, k: int = fc.BasisOptions.k, orientation: str = fc.MatchOptions.orientation,
                         evaluated: bool = False, proxy_vertices: int = fc.ProxyOptions.proxy_vertices):
    """The paper's Figure 7: source XYZ as colours, and their image on the target through C alone.

    Writes the FLOAT_COLOR point attribute ``fmaps_coordinates`` on both objects (source: its own
    coordinates scaled to [0, 1]; target: the same functions moved by C, no point map involved, clipped
    to [0, 1]; ``fmaps_core.transfer_coordinates``).
    """
    m, src, tgt = _current_map(source, target, k, orientation, evaluated, proxy_vertices)
    colours, moved = fc.transfer_coordinates(m.C, *maps.bases(m, src, tgt, basis_cache_dir()), src.vertices)
    mesh_io.write_color_attribute(source.data, COORDINATES_ATTRIBUTE, colours)
    mesh_io.write_color_attribute(target.data, COORDINATES_ATTRIBUTE, moved)
    return moved


SEGMENT_ATTRIBUTE = "fmaps_segment"
SEGMENT_COLOR_ATTRIBUTE = "fmaps_segment_color"


def segment_labels(obj, attribute=None, groups_pattern=None):
    """Per-vertex segment ids of the source: an INT point attribute, or the strongest vertex group."""
    if attribute:
        labels = mesh_io.read_int_attribute(obj.data, attribute)
        if labels is None:
            raise AddonError(f"{obj.name}: no INT point attribute named {attribute!r}.")
        return labels
    names = select_groups(obj, None, groups_pattern)
    if not names:
        raise AddonError(f"{obj.name}: no vertex groups to use as segments.")
    w = mesh_io.read_vertex_groups(obj, names)
    return np.where(w.max(axis=1) > 0, w.argmax(axis=1), -1)


def palette(labels):
    """A distinct colour per segment id (golden-ratio hues), grey for -1."""
    import colorsys

    out = np.full((len(labels), 3), 0.5)
    for s in np.unique(labels[labels >= 0]):
        out[labels == s] = colorsys.hsv_to_rgb((0.618034 * (s + 1)) % 1.0, 0.65, 0.95)
    return out


def transfer_segmentation(source, target, *, attribute=None, groups_pattern=None, k: int = fc.BasisOptions.k,
                          orientation: str = fc.MatchOptions.orientation, evaluated: bool = False,
                          proxy_vertices: int = fc.ProxyOptions.proxy_vertices):
    """The paper's Figure 12: source segments as indicator functions through C, argmax on the target.

    Segments come from an INT point attribute of the source or, by default, from its vertex groups (the
    strongest group per vertex; -1 where a vertex is in none). Writes ``fmaps_segment`` (INT) and
    ``fmaps_segment_color`` (FLOAT_COLOR) on both objects. Returns the target labels.
    """
    labels = segment_labels(source, attribute, groups_pattern)
    m, src, tgt = _current_map(source, target, k, orientation, evaluated, proxy_vertices)
    # -1 (in no group) is a segment of its own; no point map involved.
    target_labels = fc.transfer_segmentation(m.C, *maps.bases(m, src, tgt, basis_cache_dir()), labels).labels
    for obj, lab in ((source, labels), (target, target_labels)):
        mesh_io.write_int_attribute(obj.data, SEGMENT_ATTRIBUTE, lab)
        mesh_io.write_color_attribute(obj.data, SEGMENT_COLOR_ATTRIBUTE, palette(lab))
    return target_labels
