"""The artist's data and the operators' own settings: locked groups, group order,
linked meshes, all or nothing, objects that are not meshes, one preview per target; operator properties from
scripts, the panel's values as defaults, Deform Bones Only and the target mask."""

import json
import os
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "sample_scenes"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bpy_helpers import SKIN_GROUPS, copy_object, group_weights, new_object, paint, paint_skin, select  # noqa: E402
from fake_ui import FakeOperator, fake_context  # noqa: E402
from make_pair import make_pair  # noqa: E402

import fmaps_addon  # noqa: E402
import fmaps_core as fc  # noqa: E402
from fmaps_addon import api, operators  # noqa: E402

K = 30
NAMES = SKIN_GROUPS
TRANSFER = operators.FMAPS_OT_transfer_vertex_groups


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    os.environ[api.BASES_CACHE_ENV] = str(tmp_path_factory.mktemp("bases"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    # A right map at k=30 (error 1.4), judged good.
    source, target, _ = make_pair(700, 800, bend=0.2)
    src = new_object("Source", source)
    paint_skin(src, source.vertices)
    base = new_object("Base", target)
    api.compute_map(src, base, k=K)
    yield {"src": src, "base": base}
    fmaps_addon.unregister()
    del os.environ[api.BASES_CACHE_ENV]


def _transfer(src, *targets, expect="FINISHED", **props):
    op = FakeOperator(TRANSFER, k=K, **props)
    assert op.execute(fake_context(src, *targets)) == {expect}, op.reports
    return op


def _weights(obj, names):
    return np.column_stack([group_weights(obj, n) for n in names])


def test_locked_groups_are_skipped_by_default_and_named(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Locked")
    n = len(tgt.data.vertices)
    paint(tgt, "side.L", np.full(n, 0.3)).lock_weight = True
    op = _transfer(src, tgt)
    assert op.texts("WARNING") == ["Locked: locked vertex group side.L left as it was "
                                   "(Lock Handling: Overwrite to replace locked groups)."]
    assert "Locked: 2 groups" in op.texts("INFO")[0]
    np.testing.assert_allclose(group_weights(tgt, "side.L"), 0.3, atol=1e-6)
    assert tgt.vertex_groups["side.L"].lock_weight
    # The written groups share what the locked one leaves: every vertex still sums to 1.
    written = _weights(tgt, ["head", "side.R"]).sum(axis=1)
    np.testing.assert_allclose(written[written > 0], 0.7, atol=1e-5)

    op = _transfer(src, tgt, lock_handling="overwrite")
    assert not op.texts("WARNING")
    assert not np.allclose(group_weights(tgt, "side.L"), 0.3) and tgt.vertex_groups["side.L"].lock_weight
    sums = _weights(tgt, NAMES).sum(axis=1)
    np.testing.assert_allclose(sums[sums > 0], 1.0, atol=1e-5)


def test_every_group_locked_is_refused(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "AllLocked")
    for name in NAMES:
        paint(tgt, name, np.full(len(tgt.data.vertices), 0.25)).lock_weight = True
    op = _transfer(src, tgt, expect="CANCELLED")
    assert op.texts("ERROR") == ["AllLocked: every group to transfer is locked (head, side.L, side.R); unlock them "
                                 "or set Lock Handling to Overwrite."]
    np.testing.assert_allclose(_weights(tgt, NAMES), 0.25, atol=1e-6)


def test_group_order_and_unrelated_groups_stay(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Ordered")
    n = len(tgt.data.vertices)
    ramp = np.linspace(0.0, 1.0, n)
    paint(tgt, "unrelated.A", ramp)
    paint(tgt, "side.R", np.full(n, 0.5))
    paint(tgt, "unrelated.B", ramp[::-1])
    paint(tgt, "head", np.full(n, 0.5)).lock_weight = False
    tgt.vertex_groups.active_index = tgt.vertex_groups["unrelated.B"].index
    mask = tgt.modifiers.new("Mask", "MASK")
    mask.vertex_group = "unrelated.B"
    _transfer(src, tgt)
    assert [g.name for g in tgt.vertex_groups] == ["unrelated.A", "side.R", "unrelated.B", "head", "side.L"]
    assert tgt.vertex_groups.active.name == "unrelated.B" and mask.vertex_group == "unrelated.B"
    np.testing.assert_allclose(group_weights(tgt, "unrelated.A"), np.where(ramp > 0, ramp, 0), atol=1e-6)
    np.testing.assert_allclose(group_weights(tgt, "unrelated.B"), ramp[::-1], atol=1e-6)
    assert not np.allclose(group_weights(tgt, "side.R"), 0.5)  # replaced in its place


def test_linked_duplicate_and_the_source_are_refused(scene):
    src = scene["src"]
    linked = src.copy()  # Alt+D: a new object on the source's own mesh
    linked.name = "Linked"
    bpy.context.scene.collection.objects.link(linked)
    groups_before = [g.name for g in src.vertex_groups]
    select(src, linked)
    with pytest.raises(RuntimeError, match="Linked: shares its mesh data with the source Source"):
        bpy.ops.object.fmaps_transfer_vertex_groups(k=K)
    with pytest.raises(RuntimeError, match="Linked: shares its mesh data"):
        bpy.ops.object.fmaps_refine_map()
    assert api.MAP_KEY not in linked and api.MAP_KEY not in src
    assert api.POINT_MAP_ATTRIBUTE not in src.data.attributes and [g.name for g in src.vertex_groups] == groups_before
    with pytest.raises(api.AddonError, match="Source: the source cannot be its own target"):
        api.check_distinct(src, src)
    bpy.data.objects.remove(linked)


def test_several_targets_all_or_nothing(scene, monkeypatch):
    src = scene["src"]
    ready = copy_object(scene["base"], "Ready")  # has a stored map: solved first, without a match
    bare = new_object("NeedsMatch", make_pair(700, 800)[1])

    def fail(*args, **kwargs):
        raise fc.BasisError("NeedsMatch: the eigensolver did not converge")

    monkeypatch.setattr(fc, "match", fail)
    record = ready[api.MAP_KEY]
    op = _transfer(src, ready, bare, expect="CANCELLED")
    assert op.texts("ERROR") == ["NeedsMatch: the eigensolver did not converge"]
    assert len(ready.vertex_groups) == 0 and ready[api.MAP_KEY] == record  # the first target was not written
    assert len(bare.vertex_groups) == 0 and api.MAP_KEY not in bare


def test_objects_that_are_not_meshes_are_named(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "WithCurve")
    curve = bpy.data.objects.new("Curve", bpy.data.curves.new("Curve", "CURVE"))
    empty = bpy.data.objects.new("Empty", None)
    for obj in (curve, empty):
        bpy.context.scene.collection.objects.link(obj)
    op = _transfer(src, tgt, curve, empty)
    assert op.texts("WARNING") == ["not meshes, left out: Curve, Empty"]
    assert "WithCurve: 3 groups" in op.texts("INFO")[0]
    for obj in (curve, empty):
        bpy.data.objects.remove(obj)


def test_each_target_keeps_its_preview_image(scene, tmp_path):
    src, a, b = scene["src"], copy_object(scene["base"], "PreviewA"), copy_object(scene["base"], "PreviewB")
    select(src, a, b)
    assert bpy.ops.object.fmaps_preview_map() == {"FINISHED"}
    assert operators.preview_image(a).name == "fmaps C PreviewA" and operators.preview_image(b).name == "fmaps C PreviewB"
    blend = tmp_path / "previews.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    check = f"""
import json, bpy
bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
print(json.dumps({{n: bpy.data.objects[n]["fmaps_preview"].name for n in ("PreviewA", "PreviewB")}}))
"""
    r = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=ROOT, check=False)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {"PreviewA": "fmaps C PreviewA", "PreviewB": "fmaps C PreviewB"}


def test_operator_properties_from_scripts(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Scripted")
    select(src, tgt)
    settings = bpy.context.scene.fmaps
    assert bpy.ops.object.fmaps_transfer_vertex_groups(group_pattern="side.*", max_influences=1, normalize=False,
                                                       transfer_method="nearest", k=K) == {"FINISHED"}
    assert [g.name for g in tgt.vertex_groups] == ["side.L", "side.R"]
    assert ((_weights(tgt, ["side.L", "side.R"]) > 0).sum(axis=1) <= 1).all()
    assert settings.group_pattern == "*" and settings.max_influences == 4  # the panel's values are untouched
    with pytest.raises(TypeError):
        bpy.ops.object.fmaps_transfer_vertex_groups(lock_handling="steal")


def test_unset_properties_take_the_panel_values(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Defaults")
    settings = bpy.context.scene.fmaps
    settings.group_pattern, settings.max_influences = "head", 2
    try:
        op = _transfer(src, tgt, normalize=False)
    finally:
        settings.property_unset("group_pattern"), settings.property_unset("max_influences")
    assert (op.group_pattern, op.max_influences, op.normalize, op.lock_handling) == ("head", 2, False, "skip")
    assert [g.name for g in tgt.vertex_groups] == ["head"]


def _armature(bones):
    arm = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    for i, (name, deform) in enumerate(bones):
        b = arm.data.edit_bones.new(name)
        b.head, b.tail, b.use_deform = (i, 0, 0), (i, 0, 1), deform
    bpy.ops.object.mode_set(mode="OBJECT")
    return arm


def test_deform_bones_only(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Deformed")
    op = _transfer(src, tgt, deform_only=True, expect="CANCELLED")
    assert op.texts("ERROR") == ["Source: no Armature modifier with an armature; 'Deform Bones Only' needs one."]
    arm = _armature([("head", True), ("side.L", True), ("side.R", False), ("root", True)])
    mod = src.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    try:
        _transfer(src, tgt, deform_only=True)
        assert [g.name for g in tgt.vertex_groups] == ["head", "side.L"]
    finally:
        src.modifiers.remove(mod)
        bpy.data.objects.remove(arm)


def test_target_mask_limits_where_weights_are_written(scene):
    src, masked, ref = scene["src"], copy_object(scene["base"], "Masked"), copy_object(scene["base"], "Unmasked")
    n = len(masked.data.vertices)
    co = np.array([v.co for v in masked.data.vertices])
    inside = co[:, 2] > np.median(co[:, 2])
    for obj in (masked, ref):
        paint(obj, "head", np.full(n, 0.2))
    paint(masked, "upper", inside.astype(float))
    opts = dict(group_pattern="head", normalize=False, max_influences=0, transfer_method="nearest")
    _transfer(src, masked, mask_group="upper", **opts)
    _transfer(src, ref, **opts)
    got, want = group_weights(masked, "head"), group_weights(ref, "head")
    np.testing.assert_allclose(got[~inside], 0.2, atol=1e-6)  # outside the mask the old weights stay
    np.testing.assert_allclose(got[inside], want[inside], atol=1e-6)
    np.testing.assert_allclose(group_weights(masked, "upper"), inside.astype(float), atol=1e-6)  # the mask itself too
    op = _transfer(src, masked, mask_group="nope", expect="CANCELLED", **opts)
    assert op.texts("ERROR") == ["Masked: no vertex group named 'nope' to use as the mask."]


class _Layout:
    def __init__(self):
        self.log = []

    def prop(self, data, name, **kw):
        self.log.append(name)

    def prop_search(self, data, name, search_data, search_name, **kw):
        self.log.append((name, search_data.name, search_name))

    def label(self, text=""):
        pass


def test_redo_panel_draws_the_operator_settings(scene):
    src, tgt = scene["src"], scene["base"]
    op = FakeOperator(TRANSFER, blend_mode="mix")
    op.layout = _Layout()
    op._fill_from_scene(fake_context(src, tgt))
    op.draw(fake_context(src, tgt))
    drawn = ["group_pattern", "deform_only", "transfer_method", "blend_mode", "mix_factor",
             "max_influences", "normalize", "lock_handling", "allow_doubtful", "write_confidence",
             ("mask_group", "Base", "vertex_groups"),
             "k", "orientation", "proxy_vertices", "evaluated", "precise"]
    assert op.layout.log == drawn
    op.precise, op.layout = True, _Layout()  # the size of the precise map only when it is on
    op.draw(fake_context(src, tgt))
    assert op.layout.log == [*drawn, "k_precise"]
