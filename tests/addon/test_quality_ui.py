"""Doubtful maps are visible: the verdict in the reports and in the stored record (the
synchronous and the background path), the confidence as colours and as a selection, the panel's rows, the
refusal of targets too small to match, and of a "failed" map for Transfer Vertex Groups."""

import json
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "core"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import shapes  # noqa: E402
from bpy_helpers import new_object, paint, point_attribute  # noqa: E402
from fake_ui import FakeOperator, event, fake_context, run_modal  # noqa: E402

import fmaps_addon  # noqa: E402
import fmaps_core as fc  # noqa: E402
from fmaps_addon import api, operators, quality, store  # noqa: E402

K = 30


def _paint(obj, v):
    z = (v[:, 2] - v[:, 2].min()) / np.ptp(v[:, 2])
    paint(obj, "top", np.clip((z - 0.6) / 0.4, 0, 1))
    paint(obj, "bottom", np.clip((0.4 - z) / 0.4, 0, 1))


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    import os

    os.environ[api.BASES_CACHE_ENV] = str(tmp_path_factory.mktemp("bases"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    body = shapes.creature(False, 3)  # the same body, its vertices shuffled: a good map
    perm = np.random.default_rng(0).permutation(body.n_vertices)
    inv = np.argsort(perm)
    src = new_object("Body", body)
    _paint(src, body.vertices)
    twin = fc.Mesh(body.vertices[perm], inv[body.faces], name="twin")
    tv, tf = shapes.tube(16, 60, 0.15, 4.0)
    tube = fc.Mesh(shapes.bend_z(tv, 1.0), tf, name="tube")  # a long bent tube: nothing like the body
    sphere = shapes.icosphere(3)
    yield {"src": src, "twin": twin, "tube": tube, "sphere": sphere}
    fmaps_addon.unregister()
    del os.environ[api.BASES_CACHE_ENV]


def _record(obj):
    return json.loads(obj[api.MAP_KEY])


def test_a_good_pair_reports_info_with_the_verdict_and_the_record_carries_it(meshes):
    tgt = new_object("Twin", meshes["twin"])
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K, write_confidence=True, allow_doubtful=False)
    assert op.execute(fake_context(meshes["src"], tgt)) == {"FINISHED"}
    assert not op.texts("WARNING") and not op.texts("ERROR")
    assert "Twin: 2 groups (new map), verdict good" in op.texts("INFO")[0]
    record = _record(tgt)
    assert record["info"]["quality"]["verdict"] == "good"
    assert abs(record["info"]["blender"]["created"] - __import__("time").time()) < 600
    confidence = point_attribute(tgt, store.CONFIDENCE_VALUE_ATTRIBUTE, "FLOAT", "value")
    assert confidence.shape == (len(tgt.data.vertices),) and np.all((confidence >= 0) & (confidence <= 1))
    colours = point_attribute(tgt, quality.CONFIDENCE_ATTRIBUTE, "FLOAT_COLOR", "color", 4)
    assert np.allclose(colours[:, :3], quality.confidence_colours(confidence), atol=1e-6)
    # The stored map read back has its verdict and its confidence.
    m = store.read_match(tgt)
    assert quality.verdict(m) == ("good", []) and np.allclose(m.confidence, confidence)
    # The map is reused: its INFO line says so and still gives the verdict.
    again = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K)
    assert again.execute(fake_context(meshes["src"], tgt)) == {"FINISHED"}
    assert "(stored map, k 30), verdict good" in again.texts("INFO")[0]


def test_the_background_solve_stores_the_verdict_too(meshes, monkeypatch):
    monkeypatch.setattr(operators, "_interactive", lambda: True)
    tgt = new_object("TwinModal", meshes["twin"])
    ctx = fake_context(meshes["src"], tgt)
    op = FakeOperator(operators.FMAPS_OT_compute_map, k=K)
    assert op.invoke(ctx, event("NONE")) == {"RUNNING_MODAL"}
    assert run_modal(op, ctx) == {"FINISHED"}
    assert _record(tgt)["info"]["quality"]["verdict"] == "good"
    assert "verdict good" in op.texts("INFO")[0]
    assert store.CONFIDENCE_VALUE_ATTRIBUTE in tgt.data.attributes
    assert quality.CONFIDENCE_ATTRIBUTE not in tgt.data.attributes  # the colours only when asked


def test_an_unrelated_pair_warns_and_a_failed_map_writes_no_groups(meshes):
    sphere = new_object("Sphere", meshes["sphere"])
    _paint(sphere, meshes["sphere"].vertices)
    tube = new_object("Tube", meshes["tube"])
    ctx = fake_context(sphere, tube)
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K, allow_doubtful=False)
    assert op.execute(ctx) == {"CANCELLED"}
    (error,) = op.texts("ERROR")
    assert "the map failed (Tube: " in error and "no weights were written" in error and "height misfit" in error
    assert len(tube.vertex_groups) == 0 and api.MAP_KEY not in tube  # nothing written at all
    # Compute alone stores it, with a WARNING naming the target and the reasons.
    op = FakeOperator(operators.FMAPS_OT_compute_map, k=K)
    assert op.execute(ctx) == {"FINISHED"}
    (warning,) = op.texts("WARNING")
    assert warning.startswith("Tube: the map is failed: ") and "height misfit" in warning
    assert _record(tube)["info"]["quality"]["verdict"] == "failed"
    assert "verdict failed" in op.texts("INFO")[0]
    # Write Anyway: the weights are written, with the warning.
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K, allow_doubtful=True)
    assert op.execute(ctx) == {"FINISHED"}
    assert {g.name for g in tube.vertex_groups} == {"top", "bottom"}
    assert any(t.startswith("Tube: the map is failed") for t in op.texts("WARNING"))


def test_targets_too_small_to_match_are_refused(meshes):
    tiny = new_object("Tiny", fc.Mesh(*shapes.grid(3, 3, 1.0, 1.0)))  # 9 vertices
    op = FakeOperator(operators.FMAPS_OT_compute_map, k=K)
    assert op.execute(fake_context(meshes["src"], tiny)) == {"CANCELLED"}
    assert op.texts("ERROR") == ["Tiny: 9 vertices are too few to match (at least 20 and at least k = 30); use a finer "
                                 "mesh or fewer eigenfunctions."]
    small = new_object("Small", fc.Mesh(*shapes.grid(6, 6, 1.0, 1.0)))  # 36 vertices: fewer than k
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=40)
    assert op.execute(fake_context(meshes["src"], small)) == {"CANCELLED"}
    assert "Small: 36 vertices are too few to match" in op.texts("ERROR")[0]
    assert len(small.vertex_groups) == 0 and api.MAP_KEY not in small
    with pytest.raises(api.AddonError, match="too few to match"):
        api.compute_map(meshes["src"], tiny, k=K)


class _Layout:
    """Stands in for a UILayout: records what the panel draws (labels with the row's alert state)."""

    def __init__(self, log, alert=False):
        self.log, self.alert = log, alert

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, name
        self.log.append(("prop", name))

    def prop_search(self, data, name, *args, **kw):
        self.log.append(("prop", name))

    def operator(self, idname, **kw):
        self.log.append(("operator", idname))

    def label(self, text="", icon="NONE"):
        self.log.append(("alert label" if self.alert else "label", text))

    def template_icon(self, icon_value, scale=1.0):
        self.log.append(("icon", icon_value))

    def box(self):
        return _Layout(self.log)

    def row(self, **kw):
        return _Layout(self.log)


def _draw(active):
    class Panel:
        layout = _Layout([])

    ctx = fake_context(active)
    fmaps_addon.FMAPS_PT_main.draw(Panel, ctx)
    return Panel.layout.log


def test_the_panel_shows_the_active_objects_map_its_verdict_reasons_and_age(meshes):
    good = bpy.data.objects["Twin"]
    drawn = _draw(good)
    assert ("label", "Verdict: good") in drawn
    assert ("label", "Map on Twin: from Body, k 30, just now") in drawn
    assert ("operator", "object.fmaps_select_doubtful") in drawn
    failed = bpy.data.objects["Tube"]
    drawn = _draw(failed)
    assert ("alert label", "Verdict: failed") in drawn
    reasons = quality.verdict(store.read_match(failed))[1]
    assert reasons and all(("label", r) in drawn for r in reasons)
    assert not any(text.startswith("Map on") for _, text in _draw(meshes["src"]))  # no map: no rows
    assert quality.age_text(1000.0, now=1000.0 + 185) == "3 min ago"
    assert quality.age_text(0.0, now=3 * 86400.0) == "3 days ago"


def test_select_doubtful_selects_exactly_the_vertices_below_the_threshold(meshes):
    from fmaps_addon import doubtful, mesh_io

    obj = bpy.data.objects["Tube"]
    n = len(obj.data.vertices)
    c = np.random.default_rng(1).uniform(0, 1, n)
    mesh_io.write_float_attribute(obj.data, store.CONFIDENCE_VALUE_ATTRIBUTE, c)
    c = point_attribute(obj, store.CONFIDENCE_VALUE_ATTRIBUTE, "FLOAT", "value")  # as stored (float32)
    op = FakeOperator(doubtful.FMAPS_OT_select_doubtful, threshold=0.3)
    assert op.execute(fake_context(obj)) == {"FINISHED"}
    sel = np.zeros(n, dtype=bool)
    obj.data.vertices.foreach_get("select", sel)
    assert np.array_equal(sel, c < 0.3)
    assert op.texts("INFO") == [f"Tube: {int((c < 0.3).sum())} of {n} vertices selected with confidence below 0.30"]
    # In Edit mode, through bpy.ops with the default threshold 0.5.
    for o in bpy.context.view_layer.objects:
        o.select_set(o is obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        assert bpy.ops.object.fmaps_select_doubtful() == {"FINISHED"}
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    obj.data.vertices.foreach_get("select", sel)
    assert np.array_equal(sel, c < 0.5)
    assert not doubtful.FMAPS_OT_select_doubtful.poll(fake_context(meshes["src"]))  # no map on the source
