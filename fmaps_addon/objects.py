"""Blender objects as fmaps_core's input, shared by the headless api and the operators' work (tasks.py).

The checks of a selection, an object's mesh as an fmaps_core Mesh, the ``fmaps:`` hint groups, whether a stored
map still fits, which groups to transfer and how weights move, and the source's segments.
"""

from __future__ import annotations

import numpy as np

from . import maps, mesh_io, store
from ._core import fc

weights = fc.maps.weights  # the weight maths (points on triangles, limits, blending) is the core's
AddonError = mesh_io.AddonError
HINT_PREFIX = "fmaps:"  # vertex groups named alike on both meshes become region or landmark constraints
LANDMARK_MAX_VERTICES = 3  # a hint group this small on both meshes is a point (landmark), not a region
COORDINATES_ATTRIBUTE = "fmaps_coordinates"
SEGMENT_ATTRIBUTE = "fmaps_segment"
SEGMENT_COLOR_ATTRIBUTE = "fmaps_segment_color"
MAP_KEY = store.MAP_KEY  # custom property on the target: the Match in fmaps_core's stored format
POINT_MAP_ATTRIBUTE = store.POINT_MAP_ATTRIBUTE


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


def map_status(source, target, evaluated: bool = False, meshes=None, hints=None, *, k_precise=maps.ANY_PRECISION):
    """(Match, None) if the target's stored map from ``source`` can be used, else (None, why).

    The Match is as :func:`stored_match` gives it; ``why`` is the sentence a report gives for computing a new map.

    Checked in order: a stored map at all, that it can be read (a record of an earlier format too), its
    source object, the source's and the target's geometry (object space: moving, turning or scaling either
    keeps the map; a map keyed on world space by an earlier version says so), the Shape Keys & Modifiers
    setting, the ``fmaps:`` hint groups and, when ``k_precise`` is given, the precision stage (None: a map made
    without it; a record without the entry was). ``meshes``: the two fmaps_core meshes if already read;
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
                        lambda: _world_keys(source, target, evaluated), k_precise=k_precise)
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
    bases on disk) at C's size, so a precise map's points come from its k_precise functions.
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
