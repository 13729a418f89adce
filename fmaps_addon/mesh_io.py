"""Blender meshes in and out as numpy arrays, in bulk (foreach_get / foreach_set), world space."""

from __future__ import annotations

import numpy as np


def object_geometry(obj):
    """World-space vertices (n, 3) float64 and triangles (m, 3) int64 of a mesh object's base mesh.

    Vertex indices are those of ``obj.data``, so vertex groups and attributes line up; polygons are
    triangulated through Blender's own loop triangles. A mesh in Edit mode is synced first.
    """
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    me = obj.data
    n = len(me.vertices)
    co = np.empty(n * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    me.calc_loop_triangles()
    tris = np.empty(len(me.loop_triangles) * 3, dtype=np.int32)
    me.loop_triangles.foreach_get("vertices", tris)
    mw = np.array(obj.matrix_world, dtype=np.float64)
    v = co.reshape(-1, 3).astype(np.float64) @ mw[:3, :3].T + mw[:3, 3]
    return v, tris.reshape(-1, 3).astype(np.int64)


def read_vertex_groups(obj, names):
    """Weights (n, len(names)) of the named vertex groups (0 where a vertex is not in a group)."""
    n = len(obj.data.vertices)
    out = np.zeros((n, len(names)), dtype=np.float64)
    col = {obj.vertex_groups[name].index: j for j, name in enumerate(names)}
    # Blender has no bulk read of group weights: one pass over the vertices' group entries.
    for v in obj.data.vertices:
        for g in v.groups:
            j = col.get(g.group)
            if j is not None:
                out[v.index, j] = g.weight
    return out


def write_int_attribute(mesh, name, values):
    """Create or replace an INT point attribute."""
    if name in mesh.attributes:
        mesh.attributes.remove(mesh.attributes[name])
    attr = mesh.attributes.new(name, "INT", "POINT")
    attr.data.foreach_set("value", np.ascontiguousarray(values, dtype=np.int32))
    return attr


def write_color_attribute(mesh, name, rgb):
    """Create or replace a FLOAT_COLOR point attribute from (n, 3) values in [0, 1]."""
    if name in mesh.attributes:
        mesh.attributes.remove(mesh.attributes[name])
    attr = mesh.attributes.new(name, "FLOAT_COLOR", "POINT")
    rgba = np.ones((len(rgb), 4), dtype=np.float32)
    rgba[:, :3] = np.clip(rgb, 0.0, 1.0)
    attr.data.foreach_set("color", rgba.ravel())
    return attr
