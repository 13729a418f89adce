"""The sample scene (sample_scenes/make_scene.py) and the batch command on it: characters that read as bodies,
rig, weights, segmentation, transfer through the pipeline entry point, scored on the scene's known
correspondence against Blender's Data Transfer."""

import json
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "sample_scenes"))
sys.path.insert(0, str(ROOT))
from characters import BONES, PROPORTIONS, bones, make_character, skin_weights, surface  # noqa: E402
from make_pair import sphere_mesh  # noqa: E402
from make_scene import CHARACTERS, SEGMENT_ATTRIBUTE, SOURCE, TRUTH_ATTRIBUTE, build_scene  # noqa: E402

from fmaps_addon import mesh_io  # noqa: E402


def test_sample_scene_is_rigged_and_reproducible():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    objects = build_scene()
    src = objects[SOURCE]
    sizes = {n: len(o.data.vertices) for n, o in objects.items()}
    assert sizes == {n: c[0] for n, c in CHARACTERS.items()} and len(set(sizes.values())) == 3
    rig = src.parent
    assert rig.type == "ARMATURE" and [b.name for b in rig.data.bones] == list(BONES)
    assert src.modifiers["Armature"].object == rig
    w = mesh_io.read_vertex_groups(src, list(BONES))
    assert np.allclose(w.sum(axis=1), 1.0, atol=1e-5) and ((w > 0).sum(axis=1) <= 4).all()
    labels = mesh_io.read_int_attribute(src.data, SEGMENT_ATTRIBUTE)
    np.testing.assert_array_equal(labels, w.argmax(axis=1))
    assert set(labels.tolist()) == set(range(len(BONES)))
    # .L is +X (Blender's convention): the arm.L group lives on the positive side.
    v, _ = mesh_io.object_geometry(src)
    assert v[w[:, BONES.index("arm.L")] > 0.5, 0].min() > v[:, 0].mean()
    # Standing side by side on the floor, apart.
    boxes = {n: mesh_io.object_geometry(o)[0] for n, o in objects.items()}
    for n, x in boxes.items():
        assert abs(x[:, 2].min()) < 1e-6, n
    spans = sorted((x[:, 0].min(), x[:, 0].max()) for x in boxes.values())
    assert all(a[1] < b[0] for a, b in zip(spans, spans[1:], strict=False)), spans
    # Same numbers on a second build.
    again = build_scene()
    np.testing.assert_array_equal(mesh_io.object_geometry(again["Body_B"])[0], mesh_io.object_geometry(objects["Body_B"])[0])


def test_each_bone_of_the_rig_deforms_its_part():
    """Turning one bone of Rig_A moves the vertices of its part (and of its children) and nothing it has no
    weight on: the armature, the groups and the Armature modifier fit together."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    src = build_scene()[SOURCE]
    rig = src.parent
    rest, _ = mesh_io.object_geometry(src, evaluated=True)
    w = mesh_io.read_vertex_groups(src, list(BONES))
    height = np.ptp(rest[:, 2])
    children = {b: {c.name for c in rig.data.bones[b].children_recursive} | {b} for b in BONES}
    for j, b in enumerate(BONES):
        pb = rig.pose.bones[b]
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = (0.0, 0.0, 0.0)
        pb.rotation_euler[0] = np.radians(40)
        bpy.context.view_layer.update()
        posed, _ = mesh_io.object_geometry(src, evaluated=True)
        pb.rotation_euler = (0.0, 0.0, 0.0)
        bpy.context.view_layer.update()
        moved = np.linalg.norm(posed - rest, axis=1)
        part = w.argmax(axis=1) == j
        unaffected = w[:, [BONES.index(c) for c in children[b]]].sum(axis=1) == 0
        assert part.sum() > 50, (b, part.sum())
        # measured (median, max) over the part, in heights: spine 0.065, 0.135; arms 0.021, 0.14; legs 0.046, 0.36
        assert np.median(moved[part]) > 0.01 * height and moved[part].max() > 0.05 * height, b
        assert moved[unaffected].max() < 1e-5, (b, moved[unaffected].max())


def test_characters_read_as_bodies_of_distinct_proportions():
    """Each rest shape has a head on top, arms at the sides, two separate legs below; average, stocky and lanky
    differ in height, build and limb length."""
    params, _ = sphere_mesh(3000, seed=1)
    measures = {}
    for name, props in PROPORTIONS.items():
        v, segs = surface(params, props), bones(props)
        part = skin_weights(v, segs).argmax(axis=1)
        c = {b: v[part == j].mean(axis=0) for j, b in enumerate(BONES)}
        height, width = np.ptp(v[:, 2]), np.ptp(v[part == 0, 0])
        assert c["head"][2] > max(c["arm.L"][2], c["spine"][2]) > max(c["leg.L"][2], c["leg.R"][2]), name
        assert c["arm.L"][0] > width / 2 and c["arm.R"][0] < -width / 2, name  # arms beside the torso
        assert v[part == 1, 2].min() > v[part == 0, 2].max() - 0.2 * height, name  # the head above the torso
        # Two legs: across their lower 40% nothing is near the middle (x = 0). Measured: the crotch is at 44-46%.
        legs = v[np.isin(part, [4, 5]), 2]
        low = v[v[:, 2] < legs.min() + 0.4 * np.ptp(legs)]
        assert np.abs(low[:, 0]).min() > 0.02 * height, (name, np.abs(low[:, 0]).min() / height)
        assert (v[part == 4, 0] > 0).mean() > 0.99 and (v[part == 5, 0] < 0).mean() > 0.99, name
        measures[name] = np.array([height, width / height, np.linalg.norm(np.subtract(*segs["leg.L"])) / height])
    # measured: height 4.52 / 4.05 / 5.22; torso width 0.14 / 0.17 / 0.13 of the height; legs 0.48 / 0.43 / 0.51
    assert measures["lanky"][0] > measures["average"][0] > measures["stocky"][0]
    assert measures["stocky"][1] > measures["average"][1] > measures["lanky"][1]
    assert measures["lanky"][2] > measures["average"][2] > measures["stocky"][2]
    for a in measures:
        for b in measures:
            if a < b:
                assert np.max(np.abs(measures[a] / measures[b] - 1)) > 0.1, (a, b, measures[a], measures[b])
    assert len({c[1] for c in CHARACTERS.values()}) == 3 and len({c[2] for c in CHARACTERS.values()}) == 3


def test_posed_characters_are_smooth_deformations():
    """Posing bends the characters without tearing or folding them (the posing weights once dropped all but the
    strongest four bones and jumped where those changed: edges stretched 4.5x, folds of 176 degrees)."""
    import trimesh

    for name, (n, props, pose, seed, _) in CHARACTERS.items():
        posed, faces, params, _, _ = make_character(n, props, pose, seed)
        rest = surface(params, PROPORTIONS[props])
        e = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        ratio = np.linalg.norm(np.subtract(*posed[e.T]), axis=1) / np.linalg.norm(np.subtract(*rest[e.T]), axis=1)
        folds = np.degrees(trimesh.Trimesh(posed, faces, process=False).face_adjacency_angles)
        rest_folds = np.degrees(trimesh.Trimesh(rest, faces, process=False).face_adjacency_angles)
        # measured 0.67-1.32 (Body_B: the raised arm squeezes the shoulder), at most 1.15 elsewhere
        assert 0.6 < ratio.min() and ratio.max() < 1.4, (name, ratio.min(), ratio.max())
        assert folds.max() < rest_folds.max() + 15, (name, folds.max(), rest_folds.max())
        assert trimesh.Trimesh(posed, faces, process=False).is_watertight, name


def test_batch_on_the_sample_scene(tmp_path):
    """The batch command's weights against Data Transfer's on the same targets: the share of each target
    vertex's weight on the right body part (sum over bones of min(w, w_true), render_scene.overlap)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    build_scene()
    blend, out = tmp_path / "scene.blend", tmp_path / "result.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    targets = [n for n in CHARACTERS if n != SOURCE]
    cmd = [sys.executable, "-m", "fmaps_addon.batch", str(blend), "--source", SOURCE, "--targets", *targets,
           "--vertex-groups", "--segmentation", SEGMENT_ATTRIBUTE, "--k", "60", "--evaluated", "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    for t in targets:
        assert f"{SOURCE} -> {t}: {len(BONES)} groups (new map), verdict " in p.stdout
        assert f"{SOURCE} -> {t}: {len(BONES)} segments (stored map, k 60), verdict " in p.stdout
    check = f"""
import json, sys, bpy, numpy as np
sys.path.insert(0, {str(ROOT)!r}); sys.path.insert(0, {str(ROOT / "sample_scenes")!r})
from fmaps_addon import api, mesh_io
from render_scene import data_transfer, overlap
bpy.ops.wm.open_mainfile(filepath={str(out)!r})
src = bpy.data.objects[{SOURCE!r}]
bones = {list(BONES)!r}
labels = mesh_io.read_int_attribute(src.data, {SEGMENT_ATTRIBUTE!r})
out = {{}}
for name in {targets!r}:
    tgt = bpy.data.objects[name]
    w = mesh_io.read_vertex_groups(tgt, bones)
    truth = mesh_io.read_int_attribute(tgt.data, {TRUTH_ATTRIBUTE!r})
    true_w = mesh_io.read_vertex_groups(src, bones)[truth]
    dt = mesh_io.read_vertex_groups(data_transfer(bpy, src, tgt), bones)
    in_place = mesh_io.read_vertex_groups(data_transfer(bpy, src, tgt, laid_over=False), bones)
    out[name] = {{"groups": [g.name for g in tgt.vertex_groups], "fmaps": overlap(w, true_w),
                 "data_transfer": overlap(dt, true_w), "data_transfer_in_place": overlap(in_place, true_w),
                 "sums": [float(w.sum(1).min()), float(w.sum(1).max())],
                 "segments": float(np.mean(mesh_io.read_int_attribute(tgt.data, api.SEGMENT_ATTRIBUTE) == labels[truth]))}}
print(json.dumps(out))
"""
    r = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    for t, g in got.items():
        print(f"{SOURCE} -> {t}: weight on the right part: fmaps {g['fmaps']:.3f}, Data Transfer {g['data_transfer']:.3f} "
              f"laid over the source, {g['data_transfer_in_place']:.3f} side by side; segments {g['segments']:.3f}")
        assert sorted(g["groups"]) == sorted(BONES)
        assert np.allclose(g["sums"], 1.0, atol=1e-5)
        # measured at k=60: fmaps 0.943 (Body_B) and 0.945 (Body_C), short of 0.95; Data Transfer laid over the
        # source 0.901 and 0.932, side by side 0.159 and 0.133; segments 0.902 and 0.909
        assert g["fmaps"] > 0.93 and g["segments"] > 0.88, (t, g)
        assert g["fmaps"] > g["data_transfer"] and g["data_transfer_in_place"] < 0.3, (t, g)
    # The source went through its Armature modifier (rest pose: the same geometry), and the record says so.
    r = subprocess.run([sys.executable, "-c", f"import bpy, json; bpy.ops.wm.open_mainfile(filepath={str(out)!r}); "
                        f"print(json.loads(bpy.data.objects['Body_B']['fmaps_map'])['info']['blender']['evaluated'])"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.stdout.strip().splitlines()[-1] == "True"
