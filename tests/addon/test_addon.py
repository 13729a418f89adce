"""The Blender add-on in a bpy session: operators on generated characters, stored maps, bad selections."""

import json
import sys
from pathlib import Path

import bpy  # noqa: E402  (bpy==5.0.1 from PyPI, installed by make test)
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "sample_scenes"))
sys.path.insert(0, str(ROOT))
from bpy_helpers import group_weights as _target_weights  # noqa: E402
from bpy_helpers import new_object as _object  # noqa: E402
from bpy_helpers import paint, skin_weights  # noqa: E402
from bpy_helpers import point_attribute as _attribute  # noqa: E402
from bpy_helpers import select as _select  # noqa: E402
from make_pair import make_pair  # noqa: E402

import fmaps_addon  # noqa: E402
from fmaps_addon import api  # noqa: E402


@pytest.fixture(scope="module")
def scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    source, target, truth = make_pair(1500, 1700, bend=0.2)
    src = _object("Source", source)
    weights = skin_weights(source.vertices)
    for name, w in weights.items():
        paint(src, name, w)
    tgt = _object("Target", target)
    # A rotated, moved target: the add-on works in world space and the map must not care.
    tgt.rotation_euler = (0.3, -0.2, 1.1)
    tgt.location = (3.0, 0.0, 1.0)
    bpy.context.view_layer.update()
    yield {"src": src, "tgt": tgt, "truth": truth, "weights": weights}
    fmaps_addon.unregister()


def test_compute_map_stores_map_and_point_map(scene):
    _select(scene["src"], scene["tgt"])
    assert bpy.ops.object.fmaps_compute_map() == {"FINISHED"}
    tgt = scene["tgt"]
    record = json.loads(tgt[api.MAP_KEY])  # fmaps_core's stored format, the point map in the attribute
    assert record["format"] == "fmaps match" and record["format_version"] == 2 and "target_to_source" not in record
    assert np.shape(record["C"]) == (100, 100) and record["info"]["blender"]["source"] == "Source"
    assert record["basis_options"]["k"] == 100
    attr = tgt.data.attributes[api.POINT_MAP_ATTRIBUTE]
    assert attr.data_type == "INT" and attr.domain == "POINT"
    T = api.stored_point_map(scene["src"], tgt)
    assert T.shape == (len(tgt.data.vertices),) and T.min() >= 0 and T.max() < len(scene["src"].data.vertices)
    # The stored map is the true one up to small errors (vertices of both meshes sample the same creature).
    import fmaps_core as fc
    source_mesh = fc.Mesh(*api.mesh_io.object_geometry(scene["src"]))
    assert fc.geodesic_errors(source_mesh, T, scene["truth"]).mean() < 0.05


def test_transfer_vertex_groups_matches_true_weights(scene):
    _select(scene["src"], scene["tgt"])
    assert bpy.ops.object.fmaps_transfer_vertex_groups() == {"FINISHED"}
    tgt = scene["tgt"]
    names = list(scene["weights"])
    raw = np.column_stack([scene["weights"][n] for n in names])[scene["truth"]]
    total = raw.sum(axis=1, keepdims=True)
    want = np.divide(raw, total, out=np.zeros_like(raw), where=total > 0)  # deform weights sum to 1
    got = np.column_stack([_target_weights(tgt, n) for n in names])
    for j, name in enumerate(names):
        assert np.mean(np.abs(got[:, j] - want[:, j])) < 0.05, name
    sums = got.sum(axis=1)
    assert np.allclose(sums[sums > 0], 1.0, atol=1e-5)
    # Left stays left: the L group overlaps the true L weights, not the R ones.
    got_l = _target_weights(tgt, "side.L")
    true_l, true_r = scene["weights"]["side.L"][scene["truth"]], scene["weights"]["side.R"][scene["truth"]]
    assert np.dot(got_l, true_l) > 5 * np.dot(got_l, true_r)


def test_pattern_and_influence_limit_touch_only_the_asked_groups(scene):
    src, tgt = scene["src"], scene["tgt"]
    before_head = _target_weights(tgt, "head")
    tgt.vertex_groups["head"].add([0], 0.123, "REPLACE")  # a value the transfer must not overwrite
    # The stored k=100 map is right (see the test above) but judged doubtful on meshes this coarse; this is about the pattern.
    names = api.transfer_vertex_groups(src, tgt, pattern="side.*", max_influences=1, normalize=False, method="nearest",
                                       allow_doubtful=True)
    assert names == ["side.L", "side.R"]
    assert _target_weights(tgt, "head")[0] == pytest.approx(0.123)
    both = np.column_stack([_target_weights(tgt, n) for n in names])
    assert ((both > 0).sum(axis=1) <= 1).all()
    raw = np.column_stack([scene["weights"][n] for n in names])[scene["truth"]]
    kept = both.max(axis=1) > 0
    assert np.mean(np.abs(both.max(axis=1)[kept] - raw.max(axis=1)[kept])) < 0.05  # not normalised
    with pytest.raises(api.AddonError, match="no vertex groups to transfer match 'arm.*'"):
        api.transfer_vertex_groups(src, tgt, pattern="arm.*")
    tgt.vertex_groups["head"].add([0], float(before_head[0]), "REPLACE")


def test_transfer_segmentation_from_vertex_groups(scene):
    _select(scene["src"], scene["tgt"])
    assert bpy.ops.object.fmaps_transfer_segmentation() == {"FINISHED"}
    src, tgt = scene["src"], scene["tgt"]
    labels = {}
    for obj in (src, tgt):
        labels[obj.name] = _attribute(obj, api.SEGMENT_ATTRIBUTE, "INT", "value")
        assert obj.data.attributes[api.SEGMENT_COLOR_ATTRIBUTE].data_type == "FLOAT_COLOR"
    # Segments of the source pulled back by the true map agree with the transferred ones almost everywhere.
    want = labels[src.name][scene["truth"]]
    assert len(np.unique(want)) == 3  # head, side.L, side.R
    assert np.mean(labels[tgt.name] == want) > 0.9


def test_hint_groups_steer_the_map(monkeypatch):
    """Vertex groups fmaps:* painted on both meshes fix a map the candidate score alone gets wrong (k=30 here;
    the verification by fine heights also finds it, checked first)."""
    import importlib

    import fmaps_core as fc

    source, target, truth = make_pair(1500, 1700, bend=0.2)
    src, tgt = _object("HintSource", source), _object("HintTarget", target)
    mesh = fc.Mesh(*api.mesh_io.object_geometry(src))
    verified = fc.geodesic_errors(mesh, api.compute_map(src, tgt, k=30).target_to_source, truth).mean()
    assert verified < 0.05, verified
    match_module = importlib.import_module("fmaps_core.matching.pipeline")
    monkeypatch.setattr(match_module, "contenders", lambda chosen, *args: [chosen])  # the score's pick alone
    before = fc.geodesic_errors(mesh, api.compute_map(src, tgt, k=30).target_to_source, truth).mean()
    v = source.vertices
    for name, d in (("fmaps:head", (0, 0, 1)), ("fmaps:arm.R", (1, 0.2, 0.3)), ("fmaps:arm.L", (-1, 0.1, 0.2))):
        score = (v - v.mean(axis=0)) @ (np.asarray(d) / np.linalg.norm(d))
        inside = score > np.percentile(score, 90)
        src.vertex_groups.new(name=name).add(np.flatnonzero(inside).tolist(), 1.0, "REPLACE")
        tgt.vertex_groups.new(name=name).add(np.flatnonzero(inside[truth]).tolist(), 1.0, "REPLACE")
    m = api.compute_map(src, tgt, k=30)
    after = fc.geodesic_errors(mesh, m.target_to_source, truth).mean()
    assert before > 0.2 and after < 0.05, (before, after)
    assert json.loads(tgt[api.MAP_KEY])["info"]["blender"]["hints"] == ["fmaps:arm.L", "fmaps:arm.R", "fmaps:head"]
    assert api.select_groups(src) == []  # hint groups are constraints, not weights to transfer
    assert api.stored_point_map(src, tgt) is not None
    tgt.vertex_groups["fmaps:head"].add([0], 1.0, "REPLACE")  # a changed hint makes the stored map stale
    assert api.stored_point_map(src, tgt) is None


def test_transfer_coordinates_through_C_only(scene):
    _select(scene["src"], scene["tgt"])
    assert bpy.ops.object.fmaps_transfer_coordinates() == {"FINISHED"}
    src, tgt = scene["src"], scene["tgt"]
    cols = {}
    for obj in (src, tgt):
        cols[obj.name] = _attribute(obj, api.COORDINATES_ATTRIBUTE, "FLOAT_COLOR", "color", width=4)[:, :3]
    # The target's colours are the source's pulled back by the true map, up to the smoothing of C.
    want = cols[src.name][scene["truth"]]
    assert np.mean(np.abs(cols[tgt.name] - want)) < 0.05
    assert np.corrcoef(cols[tgt.name][:, 2], want[:, 2])[0, 1] > 0.95


def test_stored_map_is_invalid_after_geometry_change(scene):
    src, tgt = scene["src"], scene["tgt"]
    assert api.stored_point_map(src, tgt) is not None
    co = tgt.data.vertices[0].co.copy()
    tgt.data.vertices[0].co.z += 0.5
    try:
        assert api.stored_point_map(src, tgt) is None
    finally:
        tgt.data.vertices[0].co = co


def test_one_object_selected_is_refused(scene):
    _select(scene["src"])
    assert not bpy.ops.object.fmaps_compute_map.poll()
    with pytest.raises(RuntimeError):
        bpy.ops.object.fmaps_compute_map()


def test_mesh_without_faces_fails_and_writes_nothing(scene):
    me = bpy.data.meshes.new("Points")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [])
    pts = bpy.data.objects.new("Points", me)
    bpy.context.scene.collection.objects.link(pts)
    _select(scene["src"], pts)
    # Headless, an operator's ERROR report raises; the message is the one clear sentence.
    with pytest.raises(RuntimeError, match="Points: the mesh has no faces"):
        bpy.ops.object.fmaps_transfer_vertex_groups()
    assert api.MAP_KEY not in pts and api.POINT_MAP_ATTRIBUTE not in pts.data.attributes
    assert len(pts.vertex_groups) == 0


def test_non_mesh_active_is_refused(scene):
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    _select(empty, scene["tgt"])
    assert not bpy.ops.object.fmaps_compute_map.poll()


def test_batch_entry_point_and_save_reload(scene, tmp_path):
    """The pipeline command on a saved scene; the map and the groups survive saving and reloading."""
    import subprocess

    blend, out = tmp_path / "scene.blend", tmp_path / "result.blend"
    stored = scene["tgt"].pop(api.MAP_KEY, None)  # saved without a map: the batch makes one with its options
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    if stored is not None:
        scene["tgt"][api.MAP_KEY] = stored
    cmd = [sys.executable, "-m", "fmaps_addon.batch", str(blend), "--source", "Source", "--targets", "Target",
           "--vertex-groups", "--k", "60", "--proxy-vertices", "30000", "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert "Source -> Target: 3 groups (new map), verdict " in p.stdout
    assert "Source -> Target: verdict " in p.stdout  # the batch report gives each target's verdict
    # Reload in a fresh process (opening a file here would invalidate this session's objects).
    check = f"""
import json, bpy, numpy as np
from fmaps_addon import api
bpy.ops.wm.open_mainfile(filepath={str(out)!r})
src, tgt = bpy.data.objects["Source"], bpy.data.objects["Target"]
head = np.zeros(len(tgt.data.vertices))
gi = tgt.vertex_groups["head"].index
for v in tgt.data.vertices:
    for g in v.groups:
        if g.group == gi:
            head[v.index] = g.weight
record = json.loads(tgt[api.MAP_KEY])
print(json.dumps({{"shape": np.shape(record["C"]), "proxy": record["info"]["blender"]["proxy_vertices"],
                  "fresh": api.stored_point_map(src, tgt) is not None,
                  "head": head.tolist()}}))
"""
    r = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert list(got["shape"]) == [60, 60] and got["fresh"] and got["proxy"] == 30000  # the option reaches the record
    assert np.mean(np.abs(np.array(got["head"]) - scene["weights"]["head"][scene["truth"]])) < 0.05
    # Bad input: one line on stderr, exit 2, nothing saved.
    never = tmp_path / "never.blend"
    bad = subprocess.run([*cmd[:5], "Nobody", *cmd[6:-1], str(never)], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        f"fmaps batch: error: {blend}: no object named Nobody."]
    assert not never.exists()
