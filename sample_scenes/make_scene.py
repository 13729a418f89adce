"""Write the sample scene (a .blend) with bpy: three generated characters to transfer skin weights between.

Side by side along X, standing on the floor (z = 0).

- ``Body_A`` (source): average proportions, rest pose, 3000 vertices, rigged: an armature ``Rig_A`` with
  bones spine, head, arm.L/R, leg.L/R, an Armature modifier, vertex groups named like the bones (skin
  weights from the distance to each bone segment, smooth falloff, at most 4 per vertex) and the
  segmentation as the INT point attribute ``body_part`` (index into BONES: the strongest bone).
- ``Body_B``: lanky proportions (taller, longer arms and legs, slimmer), "wave" pose, 4000 vertices.
- ``Body_C``: stocky proportions (broad, short limbs), "crouch" pose (a stride, leaning forward), 3500 vertices.
Targets carry no weights; their INT attribute ``true_source_vertex`` is the known correspondence (for
tests and benchmarks). Same file every run: no randomness beyond fixed seeds.

    python sample_scenes/make_scene.py --out demo_out/scene.blend
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))

from characters import _PARENT, BONES, make_character, true_map  # noqa: E402

SEGMENT_ATTRIBUTE = "body_part"
TRUTH_ATTRIBUTE = "true_source_vertex"
CHARACTERS = {  # name: (vertices, proportions, pose, seed, x offset)
    "Body_A": (3000, "average", "rest", 1, 0.0),
    "Body_B": (4000, "lanky", "wave", 2, 3.2),
    "Body_C": (3500, "stocky", "crouch", 3, 6.4),
}
SOURCE = "Body_A"


def _armature(bpy, name, segments, location):
    arm = bpy.data.armatures.new(name)
    rig = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(rig)
    rig.location = location
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    for b in BONES:
        eb = arm.edit_bones.new(b)
        eb.head, eb.tail = segments[b][0].tolist(), segments[b][1].tolist()
    for b in BONES:
        if _PARENT[b]:
            arm.edit_bones[b].parent = arm.edit_bones[_PARENT[b]]
    bpy.ops.object.mode_set(mode="OBJECT")
    return rig


def build_scene():
    """Populate the current (empty) bpy scene; returns {name: object}."""
    import bpy

    from fmaps_addon import mesh_io

    objects, params = {}, {}
    for name, (n, props, pose, seed, x) in CHARACTERS.items():
        v, f, p, segments, w = make_character(n, props, pose, seed)
        z = -float(v[:, 2].min())  # standing on the floor (z = 0), side by side along X
        obj = mesh_io.new_mesh_object(name, v, f, (x, 0.0, z))
        objects[name], params[name] = obj, p
        if name == SOURCE:
            mesh_io.write_vertex_groups(obj, {b: w[:, j] for j, b in enumerate(BONES)})
            mesh_io.write_int_attribute(obj.data, SEGMENT_ATTRIBUTE, np.argmax(w, axis=1))
            rig = _armature(bpy, "Rig_A", segments, (x, 0.0, z))
            obj.parent = rig
            obj.location = (0.0, 0.0, 0.0)
            obj.modifiers.new("Armature", "ARMATURE").object = rig
    for name, obj in objects.items():
        if name != SOURCE:
            mesh_io.write_int_attribute(obj.data, TRUTH_ATTRIBUTE, true_map(params[name], params[SOURCE]))
    bpy.context.view_layer.update()
    return objects


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="demo_out/scene.blend")
    args = ap.parse_args(argv)
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    objects = build_scene()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(args.out))
    sizes = ", ".join(f"{n} ({len(o.data.vertices)} vertices)" for n, o in objects.items())
    print(f"wrote {args.out}: {sizes}; {SOURCE} rigged with {len(BONES)} bones")


if __name__ == "__main__":
    main()
