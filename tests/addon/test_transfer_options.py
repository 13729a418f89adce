"""Add-on options beyond the first slice: transfer methods, mix modes, refine, preview, point landmarks,
evaluated geometry, bulk vertex-group I/O, and nothing half-written after a failure."""

import json
import sys
import warnings
from pathlib import Path

import bpy
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "sample_scenes"))
sys.path.insert(0, str(ROOT))
from bpy_helpers import group_weights, new_object, paint, select, skin_weights  # noqa: E402
from make_pair import creature, make_pair, sphere_mesh  # noqa: E402

import fmaps_addon  # noqa: E402
import fmaps_core as fc  # noqa: E402
from fmaps_addon import api, maps, mesh_io, objects, preview  # noqa: E402

N_SOURCE, N_TARGET = 1500, 1700
K_MAP = 60  # the pair's stored map: judged good (at k=80 these meshes' fine WKS modes already differ)


@pytest.fixture(scope="module")
def pair():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    source, target, truth = make_pair(N_SOURCE, N_TARGET, bend=0.2)
    src, tgt = new_object("Source", source), new_object("Target", target)
    ws = skin_weights(source.vertices, source.vertices)
    for name, w in ws.items():
        paint(src, name, w)
    # Exact weights on the target: the same functions at each target vertex's own point of the creature
    # (its sphere parameter), not at a source vertex.
    exact = skin_weights(creature(sphere_mesh(N_TARGET, seed=2)[0]), source.vertices)
    api.compute_map(src, tgt, k=K_MAP)
    yield {"src": src, "tgt": tgt, "truth": truth, "source": source, "exact": exact, "names": list(ws)}
    fmaps_addon.unregister()


def _read(obj, names):
    return np.column_stack([group_weights(obj, n) for n in names])


def test_bulk_vertex_group_read_and_write_round_trip(pair):
    src, tgt = pair["src"], pair["tgt"]
    names = pair["names"]
    np.testing.assert_allclose(mesh_io.read_vertex_groups(src, names), _read(src, names), atol=1e-7)
    tgt.vertex_groups.new(name="keep")
    tgt.vertex_groups["keep"].add([3, 4], 0.75, "REPLACE")
    tgt.vertex_groups.active_index = tgt.vertex_groups["keep"].index
    w = np.linspace(0.0, 1.0, len(tgt.data.vertices))
    mesh_io.write_vertex_groups(tgt, {"ramp": w})
    mesh_io.write_vertex_groups(tgt, {"ramp": w[::-1]})  # replacing an existing group
    np.testing.assert_allclose(group_weights(tgt, "ramp"), w[::-1], atol=1e-6)
    assert sum(1 for g in tgt.data.vertices[len(w) - 1].groups if g.group == tgt.vertex_groups["ramp"].index) == 0
    assert tgt.vertex_groups.active.name == "keep"
    np.testing.assert_allclose(group_weights(tgt, "keep")[[3, 4, 5]], [0.75, 0.75, 0.0])
    assert "fmaps_tmp" not in tgt.data.attributes and "fmaps_tmp" not in bpy.data.objects
    tgt.vertex_groups.remove(tgt.vertex_groups["ramp"])
    tgt.vertex_groups.remove(tgt.vertex_groups["keep"])


def test_barycentric_beats_nearest_and_keeps_partition_of_unity(pair):
    src, tgt, names = pair["src"], pair["tgt"], pair["names"]
    exact = np.column_stack([pair["exact"][n] for n in names])
    exact = exact / np.maximum(exact.sum(axis=1, keepdims=True), 1e-12)
    errors = {}
    for method in ("nearest", "barycentric"):
        assert api.transfer_vertex_groups(src, tgt, method=method, max_influences=0) == names
        got = _read(tgt, names)
        errors[method] = np.abs(got - exact)[exact.sum(axis=1) > 0].mean()
        assert got.min() >= 0 and got.max() <= 1 + 1e-6
        sums = got.sum(axis=1)
        assert np.allclose(sums[sums > 0], 1.0, atol=1e-5)
    # Points on triangles, not vertices: closer to the weights at the true points.
    assert errors["barycentric"] < 0.95 * errors["nearest"] and errors["barycentric"] < 0.03, errors
    # Left stays left.
    left, right = pair["exact"]["side.L"], pair["exact"]["side.R"]
    got_l = group_weights(tgt, "side.L")
    assert got_l @ left > 10 * (got_l @ right)


def test_spectral_transfer_is_in_unit_range_and_close(pair):
    src, tgt = pair["src"], pair["tgt"]
    api.transfer_vertex_groups(src, tgt, names=["head"], method="spectral", max_influences=0, normalize=False)
    got = group_weights(tgt, "head")
    assert got.min() >= 0 and got.max() <= 1 + 1e-6 and got.max() > 0.9
    assert np.abs(got - pair["exact"]["head"]).mean() < 0.05


def test_mix_and_add_blend_with_existing_weights(pair):
    src, tgt = pair["src"], pair["tgt"]
    n = len(tgt.data.vertices)
    opts = dict(names=["head"], method="nearest", max_influences=0, normalize=False)
    api.transfer_vertex_groups(src, tgt, **opts)
    new = group_weights(tgt, "head")
    old = np.full(n, 0.2)
    mesh_io.write_vertex_groups(tgt, {"head": old})
    api.transfer_vertex_groups(src, tgt, mode="mix", factor=0.25, **opts)
    np.testing.assert_allclose(group_weights(tgt, "head"), 0.75 * old + 0.25 * new, atol=1e-6)
    mesh_io.write_vertex_groups(tgt, {"head": old})
    api.transfer_vertex_groups(src, tgt, mode="add", factor=1.0, **opts)
    np.testing.assert_allclose(group_weights(tgt, "head"), np.minimum(old + new, 1.0), atol=1e-6)
    # Through the operator and the panel settings.
    settings = bpy.context.scene.fmaps
    mesh_io.write_vertex_groups(tgt, {"head": old})
    settings.group_pattern, settings.transfer_method, settings.blend_mode, settings.mix_factor = "head", "nearest", "mix", 0.5
    settings.max_influences, settings.normalize = 0, False
    select(src, tgt)
    try:
        assert bpy.ops.object.fmaps_transfer_vertex_groups() == {"FINISHED"}
    finally:
        settings.property_unset("group_pattern"), settings.property_unset("blend_mode")
        settings.property_unset("max_influences"), settings.property_unset("normalize")
    np.testing.assert_allclose(group_weights(tgt, "head"), 0.5 * old + 0.5 * new, atol=1e-6)


def test_bad_options_and_names_write_nothing(pair):
    src, tgt = pair["src"], pair["tgt"]
    before = {g.name: group_weights(tgt, g.name) for g in tgt.vertex_groups}
    record = tgt[api.MAP_KEY]
    for kwargs, msg in ((dict(method="magic"), "transfer method"), (dict(mode="blend"), "mode must be"),
                        (dict(mode="mix", factor=2.0), "factor in"),
                        (dict(names=["head", "tail"]), "no vertex group named tail")):
        with pytest.raises(api.AddonError, match=msg):
            api.transfer_vertex_groups(src, tgt, **kwargs)
    assert {g.name for g in tgt.vertex_groups} == set(before) and tgt[api.MAP_KEY] == record
    for name, w in before.items():
        np.testing.assert_array_equal(group_weights(tgt, name), w)


def test_refine_updates_the_stored_map_and_keeps_it_good(pair):
    src, tgt, truth = pair["src"], pair["tgt"], pair["truth"]
    mesh = fc.Mesh(*mesh_io.object_geometry(src))
    for method in ("icp", "zoomout"):
        before = api.stored_match(src, tgt)
        select(src, tgt)
        bpy.context.scene.fmaps.refine_method = method
        assert bpy.ops.object.fmaps_refine_map() == {"FINISHED"}
        after = api.stored_match(src, tgt)
        assert after is not None and after.C.shape == before.C.shape == (K_MAP, K_MAP)
        assert after.info["blender"]["refined"][-1] == method and not np.allclose(after.C, before.C)
        assert after.basis_options() == before.basis_options()
        T = api.stored_point_map(src, tgt)
        assert fc.geodesic_errors(mesh, T, truth).mean() < 0.05
    C = api.stored_match(src, tgt).C
    assert np.linalg.norm(C.T @ C - np.eye(K_MAP)) / np.sqrt(K_MAP) < 0.5  # still near-orthonormal (isometric pair)
    with pytest.raises(api.AddonError, match="refine method"):
        api.refine_map(src, tgt, method="newton")


def test_refine_without_a_stored_map_is_refused_and_writes_nothing(pair):
    source, target, _ = make_pair(300, 320)
    a, b = new_object("LoneSource", source), new_object("LoneTarget", target)
    with pytest.raises(api.AddonError, match="compute the map first"):
        api.refine_map(a, b)
    assert api.MAP_KEY not in b and api.POINT_MAP_ATTRIBUTE not in b.data.attributes
    with pytest.raises(api.AddonError, match="no stored map"):
        api.preview_map(b)
    for o in (a, b):
        bpy.data.objects.remove(o)


def test_preview_creates_a_heat_map_image_of_C(pair):
    src, tgt = pair["src"], pair["tgt"]
    select(src, tgt)
    assert bpy.ops.object.fmaps_preview_map() == {"FINISHED"}
    img = bpy.data.images[f"fmaps C {tgt.name}"]
    assert tuple(img.size) == (K_MAP, K_MAP) and bpy.context.scene.fmaps.preview_image == img
    px = np.empty(K_MAP * K_MAP * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(K_MAP, K_MAP, 4)[::-1]  # row 0 of C at the top of the image
    C = api.stored_match(src, tgt).C
    np.testing.assert_allclose(px, preview.heat_map(C), atol=0.5 / 255 + 1e-6)  # 8 bits per channel
    # Brighter where |C| is larger: the ramp is monotone in |C|.
    brightness = preview.heat_map(C)[..., :3].sum(axis=2).ravel()
    assert np.all(np.diff(brightness[np.argsort(np.abs(C).ravel())]) >= -1e-12)
    assert px[0, 0, :3].sum() > 2.5 > px[0, 40, :3].sum()  # |C(0, 0)| = 1 for the constant functions


def test_single_vertex_hint_groups_are_landmarks(pair, monkeypatch):
    """fmaps:* groups painted on one vertex per mesh become landmark constraints and fix a k=30 map that the
    candidate score alone gets wrong (the verification by fine heights is turned off for this)."""
    import importlib

    source, target, truth = make_pair(N_SOURCE, N_TARGET, bend=0.2)
    src, tgt = new_object("LmSource", source), new_object("LmTarget", target)
    mesh = fc.Mesh(*mesh_io.object_geometry(src))
    monkeypatch.setattr(importlib.import_module("fmaps_core.matching.pipeline"), "contenders", lambda chosen, *args: [chosen])
    before = fc.geodesic_errors(mesh, api.compute_map(src, tgt, k=30).target_to_source, truth).mean()
    v = source.vertices
    pairs = []
    for name, d in (("fmaps:head", (0, 0, 1)), ("fmaps:arm.R", (1, 0.2, 0.3)), ("fmaps:arm.L", (-1, 0.1, 0.2))):
        s = int(np.argmax((v - v.mean(axis=0)) @ (np.asarray(d) / np.linalg.norm(d))))
        t = int(np.argmin(np.linalg.norm(v[truth] - v[s], axis=1)))  # the target vertex sampling that point
        src.vertex_groups.new(name=name).add([s], 1.0, "REPLACE")
        tgt.vertex_groups.new(name=name).add([t], 1.0, "REPLACE")
        pairs.append([s, t])
    names, regions, landmarks = api.hint_constraints(src, tgt)
    assert regions == [] and sorted(landmarks.tolist()) == sorted(pairs)
    m = api.compute_map(src, tgt, k=30)
    after = fc.geodesic_errors(mesh, m.target_to_source, truth).mean()
    assert before > 0.2 and after < 0.05, (before, after)
    record = json.loads(tgt[api.MAP_KEY])["info"]["blender"]
    assert sorted(record["landmarks"]) == sorted(pairs) and record["hints"] == sorted(names)
    # A few vertices painted around a point stand for the middle one; more than three make a region.
    assert objects._medoid(np.array([[0.0, 0, 0], [5, 0, 0], [2, 0, 0], [4, 0, 0]]), np.array([0, 1, 3])) == 3
    four = np.argsort(np.linalg.norm(v - v[pairs[0][0]], axis=1))[:4].tolist()
    src.vertex_groups["fmaps:head"].add(four, 1.0, "REPLACE")
    _, regions, landmarks = api.hint_constraints(src, tgt)
    assert len(regions) == 1 and len(landmarks) == 2 and regions[0][0].sum() == 4
    for o in (src, tgt):
        bpy.data.objects.remove(o)


def test_evaluated_geometry_uses_shape_keys_and_ignores_topology_modifiers(pair):
    source, target, _ = make_pair(400, 450)
    obj = new_object("Keyed", target)
    base, _ = mesh_io.object_geometry(obj)
    obj.shape_key_add(name="Basis")
    key = obj.shape_key_add(name="Lift")
    co = base.copy()
    co[:, 2] += 0.5 * (co[:, 0] > 0)
    key.data.foreach_set("co", co.astype(np.float32).ravel())
    key.value = 1.0
    bpy.context.view_layer.update()
    np.testing.assert_allclose(mesh_io.object_geometry(obj)[0], base, atol=1e-6)  # base mesh by default
    np.testing.assert_allclose(mesh_io.object_geometry(obj, evaluated=True)[0], co, atol=1e-5)
    # A deform modifier is applied too; a topology-changing one is ignored with a warning.
    obj.modifiers.new("Lift", "DISPLACE").strength = 0.3
    bpy.context.view_layer.update()
    v_def = mesh_io.object_geometry(obj, evaluated=True)[0]
    assert np.abs(v_def - co).max() > 0.1 and len(v_def) == len(base)
    obj.modifiers.new("Sub", "SUBSURF")
    bpy.context.view_layer.update()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        v_sub = mesh_io.object_geometry(obj, evaluated=True)[0]
    assert any(issubclass(w.category, api.AddonWarning) and "vertex count" in str(w.message) for w in caught)
    np.testing.assert_allclose(v_sub, base, atol=1e-6)
    bpy.data.objects.remove(obj)


def test_evaluated_option_changes_the_stored_map(pair):
    """A map computed with the shape key applied differs from the base-mesh one and goes stale when off."""
    source, target, _ = make_pair(400, 450)
    src, tgt = new_object("EvSource", source), new_object("EvTarget", target)
    tgt.shape_key_add(name="Basis")
    key = tgt.shape_key_add(name="Squash")
    co = np.empty(len(tgt.data.vertices) * 3, dtype=np.float32)
    tgt.data.vertices.foreach_get("co", co)
    key.data.foreach_set("co", (co.reshape(-1, 3) * [1.0, 1.0, 0.5]).astype(np.float32).ravel())
    key.value = 1.0
    bpy.context.view_layer.update()
    api.compute_map(src, tgt, k=30, evaluated=True)
    record = json.loads(tgt[api.MAP_KEY])["info"]["blender"]
    assert record["evaluated"] and api.stored_match(src, tgt, evaluated=True) is not None
    assert api.stored_match(src, tgt, evaluated=False) is None
    assert record["target_geometry"] != maps.geometry_key(api.as_core_mesh(tgt))
    for o in (src, tgt):
        bpy.data.objects.remove(o)


def test_edit_mode_mesh_is_synced_first(pair):
    source, _, _ = make_pair(300, 320)
    obj = new_object("Edited", source)
    select(obj)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        import bmesh

        bm = bmesh.from_edit_mesh(obj.data)
        bm.verts.ensure_lookup_table()
        bm.verts[0].co.z += 1.0
        bmesh.update_edit_mesh(obj.data)
        v, _ = mesh_io.object_geometry(obj)
        assert v[0, 2] == pytest.approx(source.vertices[0, 2] + 1.0, abs=1e-5)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    bpy.data.objects.remove(obj)


class _Layout:
    """Stands in for a UILayout: records what the panel draws, checks each property exists."""

    def __init__(self, log):
        self.log = log

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, name
        self.log.append(("prop", name))

    def prop_search(self, data, name, search_data, search_name, **kw):
        self.log.append(("prop", name))

    def operator(self, idname, **kw):
        self.log.append(("operator", idname))

    def template_icon(self, icon_value, scale=1.0):
        self.log.append(("icon", icon_value))

    def label(self, text="", icon="NONE"):
        self.log.append(("label", text))

    def box(self):
        return self

    def row(self, **kw):
        return self


def test_panel_draws_every_setting_and_the_preview(pair):
    class Panel:
        layout = _Layout([])

    bpy.context.scene.fmaps.preview_image = api.preview_map(pair["tgt"])
    fmaps_addon.FMAPS_PT_main.draw(Panel, bpy.context)
    drawn = Panel.layout.log
    for name in ("k", "orientation", "evaluated", "precise", "k_precise", "refine_method", "group_pattern",
                 "transfer_method", "blend_mode", "max_influences", "normalize"):
        assert ("prop", name) in drawn
    for op in ("compute_map", "refine_map", "transfer_vertex_groups", "transfer_coordinates",
               "transfer_segmentation", "preview_map"):
        assert ("operator", f"object.fmaps_{op}") in drawn
        assert getattr(bpy.ops.object, f"fmaps_{op}").get_rna_type() is not None
    assert any(kind == "icon" for kind, _ in drawn)


def test_one_bad_target_among_several_writes_nothing_anywhere(pair):
    source, target, _ = make_pair(300, 320)
    a, b = new_object("ManySource", source), new_object("ManyGood", target)
    paint(a, "head", np.ones(len(source.vertices)))
    me = bpy.data.meshes.new("ManyPoints")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [])
    pts = bpy.data.objects.new("ManyPoints", me)
    bpy.context.scene.collection.objects.link(pts)
    select(a, b, pts)
    with pytest.raises(RuntimeError, match="ManyPoints: the mesh has no faces"):
        bpy.ops.object.fmaps_transfer_vertex_groups()
    for obj in (b, pts):
        assert api.MAP_KEY not in obj and api.POINT_MAP_ATTRIBUTE not in obj.data.attributes
        assert len(obj.vertex_groups) == 0
    for o in (a, b, pts):
        bpy.data.objects.remove(o)
