"""A map stored on a target is used again after save, reload and a new session, also where C lives in the
bases of the main parts (a character with separate eyes and nails) rather than of the whole meshes. It is
stored in fmaps_core's format; records of the add-on's earlier format are read as the same map, and one
that cannot be read is refused with a message to compute the map again."""

import json
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "core"))
sys.path.insert(0, str(ROOT))
from bpy_helpers import new_object, select  # noqa: E402
from messy_shapes import character, posed  # noqa: E402

import fmaps_addon  # noqa: E402
from fmaps_addon import api  # noqa: E402

# The keys of the add-on's record before it stored fmaps_core's format (fmaps 0.1), all side by side.
FORMER_KEYS = ("source", "k", "orientation", "evaluated", "proxy_vertices", "proxy_shared", "source_geometry",
               "target_geometry", "version", "chosen", "hints", "landmarks", "hint_key", "refined", "seconds")


def _former_record(tgt, *, drop=()):
    """The stored map rewritten by hand as the earlier add-on wrote it: C flattened with its shape."""
    d = json.loads(tgt[api.MAP_KEY])
    made, options = d["info"]["blender"], d["basis_options"]
    record = {"source": made["source"], "k": options["k"], "orientation": made["orientation"],
              "evaluated": made["evaluated"], "proxy_vertices": options["proxy_vertices"],
              "proxy_shared": options["proxy_shared"], "source_geometry": made["source_geometry"],
              "target_geometry": made["target_geometry"], "version": "0.1.0", "chosen": d["info"].get("chosen", ""),
              "hints": made["hints"], "landmarks": made["landmarks"], "hint_key": made["hint_key"],
              "refined": made["refined"], "seconds": made["seconds"],
              "C": np.ravel(d["C"]).tolist(), "shape": list(np.shape(d["C"]))}
    assert set(record) == set(FORMER_KEYS) | {"C", "shape"}
    return json.dumps({k: v for k, v in record.items() if k not in drop})


def _colours(obj):
    attr = obj.data.attributes[api.COORDINATES_ATTRIBUTE]
    out = np.zeros(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get("color", out)
    return out.reshape(-1, 4)[:, :3]


def test_parts_map_reused_after_reload_in_a_new_session(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    try:
        source, label = character()
        target, truth = posed(source)
        src, tgt = new_object("Source", source), new_object("Target", target)
        select(src, tgt)
        m = api.compute_map(src, tgt, k=30)
        assert "parts" in m.info
        # About persistence, not the verdict: at k=30 this coarse pair's WKS misfit sits at the doubtful bar.
        before = api.transfer_coordinates(src, tgt, k=30, allow_doubtful=True)
        # On the body the colours are the source's pulled back by the true map (up to the smoothing of C).
        body = label[truth] == 0
        want = _colours(src)[truth]
        assert np.corrcoef(before[body, 2], want[body, 2])[0, 1] > 0.9
        path = str(tmp_path / "stored.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path)
        api.forget_bases()  # a new session: nothing cached
        bpy.ops.wm.open_mainfile(filepath=path)
        src, tgt = bpy.data.objects["Source"], bpy.data.objects["Target"]
        stored = api.stored_match(src, tgt)
        assert stored is not None and np.allclose(stored.C, m.C) and stored.source_basis is None
        assert stored.basis_options() == m.basis_options()
        after = api.transfer_coordinates(src, tgt, k=30, allow_doubtful=True)
        np.testing.assert_allclose(after, before, atol=1e-5)
    finally:
        fmaps_addon.unregister()


def test_proxy_map_reused_with_the_proxy_size_it_was_made_with(tmp_path):
    """A mesh above 50k vertices is matched on a proxy; the stored map records the proxy size, and a new
    session rebuilds the bases C lives in at that size, not at the current default."""
    from shapes import creature

    import fmaps_core as fc

    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    try:
        source = creature(symmetric=False, subdivisions=7)  # 163,842 vertices
        assert source.n_vertices > 50000
        target, _ = posed(creature(symmetric=False, subdivisions=3), seed=6)
        src, tgt = new_object("Source", source), new_object("Target", target)
        select(src, tgt)
        # Judged failed at k=20 on proxies this coarse: these tests are about the bases C is read in, not the map.
        m = api.compute_map(src, tgt, k=20, proxy_vertices=2000)
        assert m.info["proxy"]["proxy_vertices"] == 2000 and m.info["proxy"]["target_vertices"] is None
        # The colours C gives in the bases the match made it in.
        want = fc.transfer_coordinates(m.C, m.source_basis, m.target_basis, source.vertices)[1]
        np.testing.assert_allclose(api.transfer_coordinates(src, tgt, k=20, allow_failed=True), want, atol=1e-5)
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "proxy.blend"))
        api.forget_bases()
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "proxy.blend"))
        src, tgt = bpy.data.objects["Source"], bpy.data.objects["Target"]
        assert api.stored_match(src, tgt).basis_options()["proxy_vertices"] == 2000
        np.testing.assert_allclose(api.transfer_coordinates(src, tgt, k=20, allow_failed=True), want, atol=1e-5)
        # The same map in the add-on's earlier record format: read as the same map, in the same bases.
        full, sizeless = _former_record(tgt), _former_record(tgt, drop=("proxy_vertices",))
        tgt[api.MAP_KEY] = full
        api.forget_bases()
        np.testing.assert_allclose(api.stored_match(src, tgt).C, m.C)
        np.testing.assert_allclose(api.transfer_coordinates(src, tgt, k=20, allow_failed=True), want, atol=1e-5)
        # A map stored before the record held the size was made with 12,000-vertex proxies: read in those bases.
        tgt[api.MAP_KEY] = sizeless
        api.forget_bases()
        read = api.as_core_mesh(src), api.as_core_mesh(tgt)  # the geometry as the add-on reads it (float32)
        legacy = fc.transfer_coordinates(m.C, *fc.match_bases(*read, 20, proxy_vertices=12000, denoise=0),
                                         read[0].vertices)[1]
        assert np.abs(legacy - want).max() > 1e-3  # the bases differ, so the check below can fail
        np.testing.assert_allclose(api.transfer_coordinates(src, tgt, k=20, allow_failed=True), legacy, atol=1e-5)
    finally:
        fmaps_addon.unregister()


def test_shared_proxy_map_reused_and_an_older_one_read_in_its_own_proxies(tmp_path):
    """Two poses of one 163k-vertex base mesh share one proxy; the stored record says so and a new session
    rebuilds those bases. A record from before it said so was made with a proxy of each mesh."""
    from shapes import bend_z, creature

    import fmaps_core as fc

    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    try:
        source = creature(symmetric=False, subdivisions=7)
        target = fc.Mesh(bend_z(source.vertices, 3.0), source.faces, name="bent")  # same faces, same vertex order
        src, tgt = new_object("Source", source), new_object("Target", target)
        select(src, tgt)
        # Judged failed at k=20 on proxies this coarse: these tests are about the bases C is read in, not the map.
        m = api.compute_map(src, tgt, k=20, proxy_vertices=2000)
        assert m.info["proxy"]["shared"] is True
        want = fc.transfer_coordinates(m.C, m.source_basis, m.target_basis, source.vertices)[1]
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "shared.blend"))
        api.forget_bases()
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "shared.blend"))
        src, tgt = bpy.data.objects["Source"], bpy.data.objects["Target"]
        assert api.stored_match(src, tgt).basis_options()["proxy_shared"] is True
        np.testing.assert_allclose(api.transfer_coordinates(src, tgt, k=20, allow_failed=True), want, atol=1e-5)
        tgt[api.MAP_KEY] = _former_record(tgt, drop=("proxy_shared",))
        api.forget_bases()
        read = api.as_core_mesh(src), api.as_core_mesh(tgt)
        own = fc.transfer_coordinates(m.C, *fc.match_bases(*read, 20, proxy_vertices=2000, proxy_shared=False,
                                                           denoise=0), read[0].vertices)[1]
        assert np.abs(own - want).max() > 1e-3  # the bases differ, so the check below can fail
        np.testing.assert_allclose(api.transfer_coordinates(src, tgt, k=20, allow_failed=True), own, atol=1e-5)
    finally:
        fmaps_addon.unregister()


def test_a_stored_map_that_cannot_be_read_is_refused_with_what_to_do():
    """Broken records (not JSON, an earlier record without C, a record in the current format with C as text)
    give one AddonError naming the target and saying to compute the map again; Compute replaces them."""
    from shapes import creature

    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    try:
        source = creature(symmetric=False, subdivisions=3)
        target, _ = posed(source, seed=3)
        src, tgt = new_object("Source", source), new_object("Target", target)
        m = api.compute_map(src, tgt, k=20)
        good = tgt[api.MAP_KEY]
        d = json.loads(good)
        broken = {
            "{not json": "is not a JSON record",
            _former_record(tgt, drop=("C",)): "earlier version without a readable C",
            json.dumps(dict(d, C="[[1, 0], [0, 1]]")): "C must be a non-empty 2-D array of numbers .* got a string",
            json.dumps(dict(d, info=[1, 2])): "info must be a dict",
            json.dumps(dict(d, format_version=7)): "format version 7",
        }
        for raw, message in broken.items():
            tgt[api.MAP_KEY] = raw
            for action in (lambda: api.transfer_coordinates(src, tgt, k=20), lambda: api.preview_map(tgt),
                           lambda: api.refine_map(src, tgt)):
                with pytest.raises(api.AddonError, match=f"^Target: the stored map \\(custom property fmaps_map\\).*"
                                                         f"{message}") as caught:
                    action()
                assert "\n" not in str(caught.value)
                assert "compute the map again" in str(caught.value) or "update" in str(caught.value)
            assert tgt[api.MAP_KEY] == raw  # refused, nothing rewritten
        api.compute_map(src, tgt, k=20)  # computing again replaces it
        np.testing.assert_allclose(api.stored_match(src, tgt).C, m.C, atol=1e-8)
        assert json.loads(tgt[api.MAP_KEY])["format_version"] == 2
        # An earlier record that is whole is the same map.
        tgt[api.MAP_KEY] = _former_record(tgt)
        again = api.stored_match(src, tgt)
        np.testing.assert_allclose(again.C, m.C)
        np.testing.assert_array_equal(again.target_to_source, m.target_to_source)
        # Made before the meshes were denoised or layered for the operators: read in the bases of the meshes as given.
        assert again.basis_options() == {"k": 20, "denoise": 0, "layer": None, "proxy_vertices": 24000,
                                         "proxy_above": 50000, "proxy_shared": False}
    finally:
        fmaps_addon.unregister()
