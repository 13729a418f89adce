"""The sample scene (sample_scenes/make_scene.py) and the batch command on it: rig, weights, segmentation,
transfer through the pipeline entry point, scored on the scene's known correspondence."""

import json
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "sample_scenes"))
sys.path.insert(0, str(ROOT))
from characters import BONES  # noqa: E402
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
    # Same numbers on a second build.
    again = build_scene()
    np.testing.assert_array_equal(mesh_io.object_geometry(again["Body_B"])[0], mesh_io.object_geometry(objects["Body_B"])[0])


def test_posed_characters_are_smooth_deformations():
    """Posing bends the characters without tearing or folding them (the posing weights once dropped all but the
    strongest four bones and jumped where those changed: edges stretched 4.5x, folds of 176 degrees)."""
    import trimesh
    from characters import PROPORTIONS, make_character, surface

    for name, (n, props, pose, seed, _) in CHARACTERS.items():
        posed, faces, params, _, _ = make_character(n, props, pose, seed)
        rest = surface(params, PROPORTIONS[props])
        e = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        ratio = np.linalg.norm(np.subtract(*posed[e.T]), axis=1) / np.linalg.norm(np.subtract(*rest[e.T]), axis=1)
        folds = np.degrees(trimesh.Trimesh(posed, faces, process=False).face_adjacency_angles)
        rest_folds = np.degrees(trimesh.Trimesh(rest, faces, process=False).face_adjacency_angles)
        assert 0.75 < ratio.min() and ratio.max() < 1.3, (name, ratio.min(), ratio.max())  # measured 0.80-1.14
        assert folds.max() < rest_folds.max() + 15, (name, folds.max(), rest_folds.max())


def test_batch_on_the_sample_scene(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    build_scene()
    blend, out = tmp_path / "scene.blend", tmp_path / "result.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    cmd = [sys.executable, "-m", "fmaps_addon.batch", str(blend), "--source", SOURCE, "--targets", "Body_B",
           "--vertex-groups", "--segmentation", SEGMENT_ATTRIBUTE, "--k", "60", "--evaluated", "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert f"{SOURCE} -> Body_B: {len(BONES)} groups (new map), verdict " in p.stdout
    assert f"{SOURCE} -> Body_B: {len(BONES)} segments (stored map, k 60), verdict " in p.stdout
    check = f"""
import json, sys, bpy, numpy as np
sys.path.insert(0, {str(ROOT)!r})
from fmaps_addon import api, mesh_io
bpy.ops.wm.open_mainfile(filepath={str(out)!r})
src, tgt = bpy.data.objects[{SOURCE!r}], bpy.data.objects["Body_B"]
bones = {list(BONES)!r}
w = mesh_io.read_vertex_groups(tgt, bones)
labels = mesh_io.read_int_attribute(src.data, {SEGMENT_ATTRIBUTE!r})
truth = mesh_io.read_int_attribute(tgt.data, {TRUTH_ATTRIBUTE!r})
true_w = mesh_io.read_vertex_groups(src, bones)[truth]
print(json.dumps({{"groups": [g.name for g in tgt.vertex_groups], "overlap": float(np.minimum(w, true_w).sum(1).mean()),
                  "sums": [float(w.sum(1).min()), float(w.sum(1).max())],
                  "segments": float(np.mean(mesh_io.read_int_attribute(tgt.data, api.SEGMENT_ATTRIBUTE) == labels[truth]))}}))
"""
    r = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert sorted(got["groups"]) == sorted(BONES)
    assert np.allclose(got["sums"], 1.0, atol=1e-5)
    assert got["overlap"] > 0.95 and got["segments"] > 0.93, got  # measured 0.969 and 0.951 at k=60
    # The source went through its Armature modifier (rest pose: the same geometry), and the record says so.
    r = subprocess.run([sys.executable, "-c", f"import bpy, json; bpy.ops.wm.open_mainfile(filepath={str(out)!r}); "
                        f"print(json.loads(bpy.data.objects['Body_B']['fmaps_map'])['info']['blender']['evaluated'])"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.stdout.strip().splitlines()[-1] == "True"
