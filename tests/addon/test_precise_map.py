"""The precision stage from the add-on: the setting reaches fmaps_core.match, the stored map records it and is
not reused for a request with another one, the barycentric pull-back goes through the precise C and bases
(also when read back from the store in a new session), and a bad value is one clear error with nothing written."""

import json
import os
import sys
import warnings
from pathlib import Path

import bpy
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "sample_scenes"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bpy_helpers import copy_object, group_weights, new_object, paint, snapshot  # noqa: E402
from fake_ui import FakeOperator, fake_context  # noqa: E402
from make_pair import make_pair  # noqa: E402

import fmaps_addon  # noqa: E402
import fmaps_core as fc  # noqa: E402
from fmaps_addon import api, maps, mesh_io, operators, quality, store  # noqa: E402

K, KP = 30, 40
N_PARTS = 8


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A source with hard part groups (farthest-point seeds) and a bent, remeshed target: good maps at k=30, 40."""
    os.environ[api.BASES_CACHE_ENV] = str(tmp_path_factory.mktemp("bases"))
    api.forget_bases()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    source, target, _ = make_pair(1200, 1300, bend=0.1)
    src, base = new_object("Source", source), new_object("Base", target)
    v = source.vertices
    seeds, d = [0], np.linalg.norm(v - v[0], axis=1)
    for _ in range(N_PARTS - 1):
        seeds.append(int(d.argmax()))
        d = np.minimum(d, np.linalg.norm(v - v[seeds[-1]], axis=1))
    part = np.argmin(np.linalg.norm(v[:, None] - v[seeds][None], axis=2), axis=1)
    names = [f"part{j}" for j in range(N_PARTS)]
    for j, name in enumerate(names):
        paint(src, name, (part == j).astype(float))
    yield {"src": src, "base": base, "source": source, "target": target, "names": names}
    fmaps_addon.unregister()
    del os.environ[api.BASES_CACHE_ENV]


def _record(obj):
    return json.loads(obj[api.MAP_KEY])


def _operator(src, tgt, **props):
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K, **props)
    result = op.execute(fake_context(src, tgt))
    return result, op


def _weights(obj, names):
    return np.column_stack([group_weights(obj, n) for n in names])


def test_the_precise_map_is_made_stored_and_rebuilt_at_its_size(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Made")
    m = api.compute_map(src, tgt, k=K, k_precise=KP)
    assert m.C.shape == (KP, KP) and m.source_basis.k == KP and m.target_basis.k == KP
    assert quality.verdict(m)[0] == "good"
    record = _record(tgt)
    assert record["info"]["k_precise"] == KP and record["info"]["k"] == K  # the core's own record
    assert record["info"]["blender"]["k_precise"] == KP and record["basis_options"]["k"] == KP
    assert quality.summary(tgt)["precise"] and quality.summary(tgt)["k"] == KP
    stored = store.read_match(tgt)
    assert stored.C.shape == (KP, KP) and stored.source_basis is None
    np.testing.assert_allclose(stored.C, m.C)
    # A new session: the bases rebuilt for the stored C are the precise ones the match used.
    api.forget_bases()
    bs, bt = maps.bases(stored, scene["source"], scene["target"], api.basis_cache_dir())
    assert (bs.k, bt.k) == (KP, KP) and (bs.n_vertices, bt.n_vertices) == (1200, 1300)
    np.testing.assert_allclose(bs.evals, m.source_basis.evals, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(bt.evals, m.target_basis.evals, rtol=1e-6, atol=1e-8)
    # Refining keeps the size and the bases: ZoomOut grows the leading block back to k_precise.
    C, _ = api.refine_map(src, tgt, method="zoomout")
    assert C.shape == (KP, KP) and store.read_match(tgt).C.shape == (KP, KP)
    assert _record(tgt)["info"]["blender"]["k_precise"] == KP


def test_a_map_made_otherwise_is_not_reused_and_the_report_says_why(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Reuse")
    api.compute_map(src, tgt, k=K)  # without the precision stage
    assert _record(tgt)["info"]["blender"]["k_precise"] is None
    result, op = _operator(src, tgt, precise=True, k_precise=KP)
    assert result == {"FINISHED"}, op.reports
    assert ("Reuse: 8 groups (map recomputed: the settings changed (Precise Map on, 40 functions; the stored map "
            "was made without it)), verdict good") in op.texts("INFO")[0]
    assert store.read_match(tgt).C.shape == (KP, KP)
    result, op = _operator(src, tgt, precise=True, k_precise=KP)
    assert "Reuse: 8 groups (stored map, k 40)" in op.texts("INFO")[0]
    assert api.map_status(src, tgt, k_precise=KP + 10)[1] == (
        "the settings changed (Precise Map with 50 functions; the stored map was made with 40)")
    result, op = _operator(src, tgt, precise=False, k_precise=KP)  # the size alone does not turn it on
    assert ("(map recomputed: the settings changed (Precise Map off; the stored map was made with 40 precision "
            "functions))") in op.texts("INFO")[0]
    assert store.read_match(tgt).C.shape == (K, K)
    # Unset operator properties take the panel's: Precise Map on there makes a precise map.
    settings = bpy.context.scene.fmaps
    settings.precise, settings.k_precise = True, KP
    try:
        op = FakeOperator(operators.FMAPS_OT_compute_map, k=K)
        assert op.execute(fake_context(src, tgt)) == {"FINISHED"}, op.reports
    finally:
        settings.precise = False
    assert store.read_match(tgt).C.shape == (KP, KP) and _record(tgt)["info"]["blender"]["k_precise"] == KP


def test_a_record_without_the_entry_was_made_without_the_stage(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Older")
    api.compute_map(src, tgt, k=K)
    record = _record(tgt)
    del record["info"]["blender"]["k_precise"]  # as stored before the add-on had the setting
    tgt[api.MAP_KEY] = json.dumps(record)
    found, why = api.map_status(src, tgt, k_precise=None)
    assert why is None and found.C.shape == (K, K)
    assert api.map_status(src, tgt, k_precise=KP)[1] == (
        "the settings changed (Precise Map on, 40 functions; the stored map was made without it)")
    assert api.stored_match(src, tgt, k_precise=KP) is None and api.stored_match(src, tgt) is not None
    assert not quality.summary(tgt)["precise"]


def test_weights_go_through_the_precise_c_and_bases_and_stay_valid(scene):
    src, names = scene["src"], scene["names"]
    plain, precise = copy_object(scene["base"], "Plain"), copy_object(scene["base"], "Precise")
    assert api.transfer_vertex_groups(src, plain, k=K) == names
    assert api.transfer_vertex_groups(src, precise, k=K, k_precise=KP) == names
    w_plain, w_precise = _weights(plain, names), _weights(precise, names)
    n_t = len(precise.data.vertices)
    assert w_precise.shape == (n_t, N_PARTS)
    assert w_precise.min() >= 0.0 and w_precise.max() <= 1.0
    np.testing.assert_allclose(w_precise.sum(axis=1), 1.0, atol=1e-5)  # every vertex got its weights
    assert (np.abs(w_precise - w_plain) > 1e-3).any(axis=1).mean() > 0.05  # part borders moved
    # They are the barycentric pull-back through the stored 40 x 40 C in 40-function bases.
    m = store.read_match(precise)
    assert m.C.shape == (KP, KP)
    source, target = scene["source"], scene["target"]
    bs, bt = fc.match_bases(source, target, **m.basis_options())
    w_src = mesh_io.read_vertex_groups(src, names)
    weights = fc.maps.weights

    def pulled(C, b_s, b_t):
        corners, bary = weights.barycentric_points(C, b_s, b_t, m.target_to_source, source.faces)
        return weights.limit_and_normalize(weights.pull_back_barycentric(w_src, corners, bary), 4, True)

    # Bases computed again here agree with the transfer's to the eigensolver's tolerance, not bit for bit.
    np.testing.assert_allclose(w_precise, pulled(m.C, bs, bt), atol=1e-5)
    bs_k, bt_k = fc.match_bases(source, target, K)
    assert np.abs(w_precise - pulled(m.C[:K, :K], bs_k, bt_k)).max() > 1e-2  # not the leading k x k block
    # A new session reads the stored precise map back and writes the same weights through it.
    api.forget_bases()
    precise.vertex_groups["part0"].add(list(range(n_t)), 0.0, "REPLACE")  # written again by the transfer
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", api.AddonWarning)
        api.transfer_vertex_groups(src, precise, k=K, k_precise=KP)
    assert not caught
    assert _record(precise)["info"]["blender"]["seconds"] == m.info["blender"]["seconds"]  # not recomputed
    np.testing.assert_allclose(_weights(precise, names), w_precise, atol=1e-6)


@pytest.mark.parametrize("value", [K, K - 10, 0, True, 40.0, "40"])
def test_a_bad_k_precise_is_one_clear_error_and_nothing_is_written(scene, value):
    src, tgt = scene["src"], copy_object(scene["base"], "Bad")
    before = {o.name: snapshot(o) for o in (src, tgt)}
    want = f"precision functions (k_precise) must be a whole number above the eigenfunctions k = {K}, got {value!r}"
    for run in (api.compute_map, api.transfer_vertex_groups, api.transfer_coordinates, api.transfer_segmentation):
        with pytest.raises(api.AddonError) as caught:
            run(src, tgt, k=K, k_precise=value)
        assert str(caught.value).startswith(want) and "\n" not in str(caught.value)
    assert {o.name: snapshot(o) for o in (src, tgt)} == before


def test_too_few_vertices_for_k_precise_and_a_size_not_above_k_in_the_operator(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Small")
    before = {o.name: snapshot(o) for o in (src, tgt)}
    with pytest.raises(api.AddonError, match=r"^Source: 1200 vertices are too few to match \(at least 20 and at "
                                             r"least k_precise = 1250\)"):
        api.transfer_vertex_groups(src, tgt, k=K, k_precise=1250)
    result, op = _operator(src, tgt, precise=True, k_precise=K)
    assert result == {"CANCELLED"}
    assert [lv for lv, _ in op.reports] == ["ERROR"]
    assert op.texts("ERROR")[0].startswith("precision functions (k_precise) must be a whole number above")
    assert {o.name: snapshot(o) for o in (src, tgt)} == before


def test_a_precise_map_leaves_the_next_plain_map_as_it_would_be(scene):
    """The session keeps bases under their own size: a precise match's 40-function bases must not serve k=30."""
    src = scene["src"]
    api.forget_bases()
    alone = api.compute_map(src, copy_object(scene["base"], "Alone"), k=K)
    api.forget_bases()
    api.compute_map(src, copy_object(scene["base"], "First"), k=K, k_precise=KP)
    after = api.compute_map(src, copy_object(scene["base"], "After"), k=K)
    assert after.C.shape == (K, K) and after.source_basis.k == K
    np.testing.assert_allclose(after.C, alone.C, atol=1e-8)
    np.testing.assert_array_equal(after.target_to_source, alone.target_to_source)
