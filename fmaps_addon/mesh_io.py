"""Blender meshes in and out as numpy arrays, in bulk (foreach_get / foreach_set).

In world space or in the object's own shape space (see :func:`shape_matrix`).
"""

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


def shape_matrix(matrix_world):
    """The part of an object transform that changes the shape.

    Its stretch (scale and shear, with a mirror as one flipped axis) without the rotation, translation or overall
    size. None when the transform is a similarity (moving, turning or scaling uniformly), so the shape is the
    object-space mesh itself.

    With L = U S V^T (singular values S), the stretch is V S V^T / |det L|^(1/3): turning the object (R L) leaves
    it unchanged. Rounded to 6 decimals so that the float noise of the decomposition does not change a geometry
    key.
    """
    L = np.array(matrix_world, dtype=np.float64)[:3, :3]
    _, s, vt = np.linalg.svd(L)
    det = float(np.linalg.det(L))
    if s.min() > 0 and s.max() / s.min() < 1 + 1e-6 and det > 0:
        return None
    stretch = vt.T @ np.diag(s) @ vt
    stretch /= abs(det) ** (1.0 / 3.0) if abs(det) > 1e-30 else max(s.max(), 1e-30)
    if det < 0:
        stretch[0] *= -1.0  # a mirror: the mirror image of the shape, up to a turn
    return np.round(stretch, 6)


def object_geometry(obj, evaluated: bool = False, space: str = "world"):
    """Vertices (n, 3) float64 and triangles (m, 3) int64 of a mesh object's base mesh.

    ``space`` "world" [default]: world coordinates; "shape": object coordinates with only the shape part
    of the object's transform applied (:func:`shape_matrix`), so moving, turning or uniformly scaling the
    object gives the same numbers (what stored maps and cached bases are keyed on).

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
    v = co.reshape(-1, 3).astype(np.float64)
    if space == "world":
        mw = np.array(obj.matrix_world, dtype=np.float64)
        v = v @ mw[:3, :3].T + mw[:3, 3]
    elif space == "shape":
        stretch = shape_matrix(obj.matrix_world)
        if stretch is not None:
            v = v @ stretch.T
    else:
        raise ValueError(f"space must be 'world' or 'shape', got {space!r}")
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
    keep their weights; a replaced group keeps its place in the list and its lock flag, new groups go at
    the end, the active group stays the same one.
    """
    import bpy

    me = obj.data
    groups = obj.vertex_groups
    active = groups.active.name if groups.active else None
    order = [g.name for g in groups]  # existing groups where they are, new ones appended
    locks = {g.name: g.lock_weight for g in groups}
    for name, w in weights.items():
        attr = me.attributes.new(_TEMP, "FLOAT", "POINT")
        attr.data.foreach_set("value", np.ascontiguousarray(w, dtype=np.float32))
        me.attributes.active = attr
        with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj], selected_editable_objects=[obj]):
            bpy.ops.geometry.attribute_convert(mode="VERTEX_GROUP")
        if _TEMP in me.attributes:  # the conversion did not happen: leave no trace and say so
            me.attributes.remove(me.attributes[_TEMP])
            raise RuntimeError(f"{obj.name}: Blender did not convert the weights of {name!r} into a vertex group.")
        old = groups.get(name)
        if old is not None:
            groups.remove(old)
        new = groups[_TEMP]
        new.name = name
        new.lock_weight = locks.get(name, False)
        if name not in order:
            order.append(name)
    if [g.name for g in groups] != order:
        _reorder_vertex_groups(obj, order)
    if active is not None and active in groups:
        groups.active_index = groups[active].index


def _reorder_vertex_groups(obj, order):
    """Put the vertex groups in the order of the names ``order``.

    Blender can only sort them by name, so each is renamed after its wanted place, sorted
    (object.vertex_group_sort, which remaps the weights), then given its name back. Modifiers name their groups by
    string and renaming does not touch them; the names come back unchanged.
    """
    import bpy

    groups = obj.vertex_groups
    current = [g.name for g in groups]
    rank = {name: r for r, name in enumerate(order)}
    for i, g in enumerate(groups):  # two passes, so no temporary name meets a real one
        g.name = f"{_TEMP}_a{i:06d}"
    for g, name in zip(groups, current, strict=True):
        g.name = f"{_TEMP}_b{rank[name]:06d}"
    with bpy.context.temp_override(object=obj, active_object=obj):
        bpy.ops.object.vertex_group_sort(sort_type="NAME")
    for g in groups:
        g.name = order[int(g.name[len(_TEMP) + 2:])]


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


# Blender's storage of each point attribute type read or written here: (foreach field, numpy dtype).
_STORAGE = {"INT": ("value", np.int32), "FLOAT": ("value", np.float32), "FLOAT_COLOR": ("color", np.float32)}


def read_point_attribute(mesh, name, data_type):
    """Values (n,) of a POINT attribute of ``data_type`` ("INT" as int64, "FLOAT" as float64), or None."""
    attr = mesh.attributes.get(name)
    if attr is None or attr.data_type != data_type or attr.domain != "POINT":
        return None
    field, dtype = _STORAGE[data_type]
    out = np.empty(len(mesh.vertices), dtype=dtype)
    attr.data.foreach_get(field, out)
    return out.astype(np.int64 if data_type == "INT" else np.float64)


def write_point_attribute(mesh, name, data_type, values):
    """Create or replace a POINT attribute of ``data_type`` from (n,) values ((n, 4) for "FLOAT_COLOR")."""
    remove_attribute(mesh, name)
    attr = mesh.attributes.new(name, data_type, "POINT")
    field, dtype = _STORAGE[data_type]
    attr.data.foreach_set(field, np.ascontiguousarray(values, dtype=dtype).ravel())
    return attr


def read_int_attribute(mesh, name):
    """Values (n,) int64 of an INT point attribute, or None if the mesh has no such attribute."""
    return read_point_attribute(mesh, name, "INT")


def write_int_attribute(mesh, name, values):
    """Create or replace an INT point attribute."""
    return write_point_attribute(mesh, name, "INT", values)


def write_color_attribute(mesh, name, rgb):
    """Create or replace a FLOAT_COLOR point attribute from (n, 3) values in [0, 1]."""
    rgba = np.ones((len(rgb), 4), dtype=np.float32)
    rgba[:, :3] = np.clip(rgb, 0.0, 1.0)
    return write_point_attribute(mesh, name, "FLOAT_COLOR", rgba)


def read_float_attribute(mesh, name):
    """Values (n,) float64 of a FLOAT point attribute, or None if the mesh has no such attribute."""
    return read_point_attribute(mesh, name, "FLOAT")


def write_float_attribute(mesh, name, values):
    """Create or replace a FLOAT point attribute."""
    return write_point_attribute(mesh, name, "FLOAT", values)


def remove_attribute(mesh, name):
    """Remove the attribute ``name`` if the mesh has it."""
    if name in mesh.attributes:
        mesh.attributes.remove(mesh.attributes[name])
