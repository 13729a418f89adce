"""Building and reading Blender objects in the add-on tests (small meshes only: some reads loop in Python)."""

import bpy
import numpy as np


def new_object(name, mesh):
    from fmaps_addon import mesh_io

    return mesh_io.new_mesh_object(name, mesh.vertices, mesh.faces)


def copy_object(obj, name):
    """A linked-in copy of ``obj`` with its own copy of the mesh data (and so of a stored map)."""
    new = obj.copy()
    new.data = obj.data.copy()
    new.name = name
    bpy.context.scene.collection.objects.link(new)
    return new


def select(active, *others):
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    for o in (active, *others):
        o.select_set(True)
    bpy.context.view_layer.objects.active = active


def point_attribute(obj, name, data_type, field, width=1):
    """Values of a POINT attribute of the given type, read in bulk."""
    attr = obj.data.attributes[name]
    assert attr.data_type == data_type and attr.domain == "POINT"
    out = np.empty(len(obj.data.vertices) * width, dtype=np.int32 if data_type == "INT" else np.float32)
    attr.data.foreach_get(field, out)
    return out.reshape(-1, width) if width > 1 else out


def group_weights(obj, name):
    """One vertex group's weights, read vertex by vertex through Blender's own API (the reference the
    add-on's bulk reader is checked against)."""
    out = np.zeros(len(obj.data.vertices))
    gi = obj.vertex_groups[name].index
    for v in obj.data.vertices:
        for g in v.groups:
            if g.group == gi:
                out[v.index] = g.weight
    return out


SKIN_GROUPS = ["head", "side.L", "side.R"]


def skin_weights(x, ref=None):
    """Smooth skin-like weights at points x: a head group and one per side (x > 0, x < 0), scaled to ref's extent."""
    ref = x if ref is None else ref
    z = (x[:, 2] - ref[:, 2].min()) / np.ptp(ref[:, 2])
    side = x[:, 0] / np.abs(ref[:, 0]).max() * 2
    return {"head": np.clip((z - 0.7) / 0.3, 0, 1), "side.L": np.clip(side, 0, 1), "side.R": np.clip(-side, 0, 1)}


def paint_skin(obj, vertices):
    """The SKIN_GROUPS of :func:`skin_weights` painted on obj."""
    for name, w in skin_weights(vertices).items():
        paint(obj, name, w)


def paint(obj, name, w):
    """Create the group ``name`` with weights ``w`` (vertices with weight 0 left out)."""
    vg = obj.vertex_groups.new(name=name)
    for i in np.flatnonzero(w > 0):
        vg.add([int(i)], float(w[i]), "REPLACE")
    return vg


_FIELDS = {"FLOAT": ("value", 1), "INT": ("value", 1), "BOOLEAN": ("value", 1), "FLOAT_VECTOR": ("vector", 3),
           "FLOAT2": ("vector", 2), "FLOAT_COLOR": ("color", 4), "BYTE_COLOR": ("color", 4)}


def snapshot(obj):
    """What an artist has on an object, as plain values to compare: its custom properties, its vertex groups
    (order, locks, weights, the active one) and every attribute (name, domain, type, values)."""
    me = obj.data
    attrs = []
    for a in me.attributes:
        if a.name.startswith("."):  # Blender's internal layers (selection, edges' flags)
            continue
        field, width = _FIELDS.get(a.data_type, (None, 0))
        values = None
        if field is not None:
            values = np.empty(len(a.data) * width, dtype=np.float64 if a.data_type != "BOOLEAN" else bool)
            a.data.foreach_get(field, values)
            values = values.tolist()
        attrs.append((a.name, a.domain, a.data_type, values))
    groups = [(g.name, g.lock_weight, group_weights(obj, g.name).tolist()) for g in obj.vertex_groups]
    props = {k: str(obj[k]) for k in obj.keys()}
    return {"name": obj.name, "props": props, "groups": groups, "active_group": obj.vertex_groups.active_index,
            "attributes": attrs, "mesh_props": {k: str(me[k]) for k in me.keys()}}
