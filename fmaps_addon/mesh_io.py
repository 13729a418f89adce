"""Blender meshes in and out as numpy arrays, in bulk (foreach_get / foreach_set), world space."""

from __future__ import annotations

import warnings

import numpy as np

from ._core import fc


class AddonError(fc.FmapsError):
    """A selection or object that the add-on cannot work on."""


class AddonWarning(UserWarning):
    """Something the add-on worked around (e.g. modifiers it ignored); operators report it as a warning."""


def _evaluated_coordinates(obj, n):
    """Vertex coordinates with shape keys and modifiers applied, or None if they change the vertex count."""
    import bpy

    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    me = evaluated.to_mesh()
    try:
        if len(me.vertices) != n:
            warnings.warn(f"{obj.name}: its modifiers change the vertex count ({n} -> {len(me.vertices)}); they are "
                          "ignored and the base mesh (with no shape keys) is used.", AddonWarning, stacklevel=3)
            return None
        co = np.empty(n * 3, dtype=np.float32)
        me.vertices.foreach_get("co", co)
        return co
    finally:
        evaluated.to_mesh_clear()


def object_geometry(obj, evaluated: bool = False):
    """World-space vertices (n, 3) float64 and triangles (m, 3) int64 of a mesh object's base mesh.

    Vertex indices are those of ``obj.data``, so vertex groups and attributes line up; polygons are
    triangulated through Blender's own loop triangles. A mesh in Edit mode is synced first. With
    ``evaluated`` the coordinates are those the user sees (shape keys and deform modifiers applied) as long
    as the vertex count is unchanged; modifiers that change the topology are ignored with an AddonWarning.
    """
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    me = obj.data
    n = len(me.vertices)
    co = _evaluated_coordinates(obj, n) if evaluated and n else None
    if co is None:
        co = np.empty(n * 3, dtype=np.float32)
        me.vertices.foreach_get("co", co)
    me.calc_loop_triangles()
    tris = np.empty(len(me.loop_triangles) * 3, dtype=np.int32)
    me.loop_triangles.foreach_get("vertices", tris)
    mw = np.array(obj.matrix_world, dtype=np.float64)
    v = co.reshape(-1, 3).astype(np.float64) @ mw[:3, :3].T + mw[:3, 3]
    return v, tris.reshape(-1, 3).astype(np.int64)


_TEMP = "fmaps_tmp"  # prefix of the temporary datablocks and attributes below, removed before returning


def _read_tree(names):
    """A geometry-node tree that copies each named vertex group into a FLOAT point attribute."""
    import bpy

    tree = bpy.data.node_groups.new(_TEMP, "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    geometry = tree.nodes.new("NodeGroupInput").outputs[0]
    for j, name in enumerate(names):
        read = tree.nodes.new("GeometryNodeInputNamedAttribute")
        read.data_type = "FLOAT"
        read.inputs["Name"].default_value = name
        store = tree.nodes.new("GeometryNodeStoreNamedAttribute")
        store.data_type, store.domain = "FLOAT", "POINT"
        store.inputs["Name"].default_value = f"{_TEMP}_{j}"
        tree.links.new(geometry, store.inputs["Geometry"])
        tree.links.new(read.outputs["Attribute"], store.inputs["Value"])
        geometry = store.outputs["Geometry"]
    tree.links.new(geometry, tree.nodes.new("NodeGroupOutput").inputs[0])
    return tree


def read_vertex_groups(obj, names):
    """Weights (n, len(names)) of the named vertex groups (0 where a vertex is not in a group).

    Blender has no bulk read of group weights, so a temporary object sharing the mesh (and so its vertex
    groups, with none of the object's modifiers) evaluates a geometry-node tree that stores every group as
    a point attribute, which is then read with foreach_get. No Python loop over vertices.
    """
    import bpy

    n = len(obj.data.vertices)
    out = np.zeros((len(names), n), dtype=np.float32)
    names = list(names)
    if not names or not n:
        return out.T.astype(np.float64)
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    tree = _read_tree(names)
    reader = bpy.data.objects.new(_TEMP, obj.data)
    try:
        bpy.context.scene.collection.objects.link(reader)
        reader.modifiers.new(_TEMP, "NODES").node_group = tree
        evaluated = reader.evaluated_get(bpy.context.evaluated_depsgraph_get())
        me = evaluated.to_mesh()
        try:
            for j in range(len(names)):
                me.attributes[f"{_TEMP}_{j}"].data.foreach_get("value", out[j])
        finally:
            evaluated.to_mesh_clear()
    finally:
        bpy.data.objects.remove(reader)
        bpy.data.node_groups.remove(tree)
    return out.T.astype(np.float64)


def write_vertex_groups(obj, weights):
    """Create or replace vertex groups from ``{name: (n,) weights}``; vertices with weight 0 are not members.

    Bulk: each column goes into a temporary FLOAT point attribute that Blender converts into a vertex group
    (geometry.attribute_convert), which then takes the old group's place under its name. Groups not named
    keep their weights; a replaced group moves to the end of the list, the active group stays the same one.
    """
    import bpy

    me = obj.data
    active = obj.vertex_groups.active.name if obj.vertex_groups.active else None
    for name, w in weights.items():
        attr = me.attributes.new(_TEMP, "FLOAT", "POINT")
        attr.data.foreach_set("value", np.ascontiguousarray(w, dtype=np.float32))
        me.attributes.active = attr
        with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj], selected_editable_objects=[obj]):
            bpy.ops.geometry.attribute_convert(mode="VERTEX_GROUP")
        if _TEMP in me.attributes:  # the conversion did not happen: leave no trace and say so
            me.attributes.remove(me.attributes[_TEMP])
            raise RuntimeError(f"{obj.name}: Blender did not convert the weights of {name!r} into a vertex group.")
        old = obj.vertex_groups.get(name)
        if old is not None:
            obj.vertex_groups.remove(old)
        obj.vertex_groups[_TEMP].name = name
    if active is not None and active in obj.vertex_groups:
        obj.vertex_groups.active_index = obj.vertex_groups[active].index


def new_mesh_object(name, vertices, faces, location=(0.0, 0.0, 0.0)):
    """A mesh object from (n, 3) vertices and (m, 3) triangles, linked to the current scene."""
    import bpy

    me = bpy.data.meshes.new(name)
    me.from_pydata(np.asarray(vertices, dtype=np.float64).tolist(), [], np.asarray(faces, dtype=np.int64).tolist())
    me.update()
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = location
    return obj


def read_int_attribute(mesh, name):
    """Values (n,) int64 of an INT point attribute, or None if the mesh has no such attribute."""
    attr = mesh.attributes.get(name)
    if attr is None or attr.data_type != "INT" or attr.domain != "POINT":
        return None
    out = np.empty(len(mesh.vertices), dtype=np.int32)
    attr.data.foreach_get("value", out)
    return out.astype(np.int64)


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
