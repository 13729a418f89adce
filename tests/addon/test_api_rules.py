"""The headless api keeps the operators' rules: locked target groups are skipped unless asked, the group order
stays, and a map judged failed or doubtful is refused (one AddonError naming the objects, nothing written) unless
explicitly allowed."""

import os
import sys
import warnings
from pathlib import Path

import bpy
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "sample_scenes"))
sys.path.insert(0, str(ROOT / "tests" / "core"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import shapes  # noqa: E402
from bpy_helpers import SKIN_GROUPS, copy_object, group_weights, new_object, paint, paint_skin, snapshot  # noqa: E402
from make_pair import make_pair  # noqa: E402

import fmaps_addon  # noqa: E402
import fmaps_core as fc  # noqa: E402
from fmaps_addon import api, quality, store  # noqa: E402

K = 30
NAMES = SKIN_GROUPS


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
    assert quality.verdict(api.compute_map(src, base, k=K))[0] == "good"
    yield {"src": src, "base": base}
    fmaps_addon.unregister()
    del os.environ[api.BASES_CACHE_ENV]


def _transfer(*args, k=K, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", api.AddonWarning)
        out = api.transfer_vertex_groups(*args, k=k, **kwargs)
    return out, [str(w.message) for w in caught if issubclass(w.category, api.AddonWarning)]


def test_locked_groups_are_skipped_by_default_and_the_order_kept(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Locked")
    n = len(tgt.data.vertices)
    paint(tgt, "keep", np.full(n, 0.5))
    paint(tgt, "side.R", np.full(n, 0.1))
    paint(tgt, "side.L", np.full(n, 0.3)).lock_weight = True
    names, said = _transfer(src, tgt)
    assert names == ["head", "side.R"]
    assert said == ["Locked: locked vertex group side.L left as it was "
                    "(Lock Handling: Overwrite to replace locked groups)."]
    assert [(g.name, g.lock_weight) for g in tgt.vertex_groups] == [
        ("keep", False), ("side.R", False), ("side.L", True), ("head", False)]  # replaced in place, new at the end
    np.testing.assert_allclose(group_weights(tgt, "side.L"), 0.3, atol=1e-6)
    np.testing.assert_allclose(group_weights(tgt, "keep"), 0.5, atol=1e-6)
    # The written groups share what the locked one leaves of each vertex's 1.
    written = group_weights(tgt, "head") + group_weights(tgt, "side.R")
    assert (written > 0).mean() > 0.5
    np.testing.assert_allclose((written + group_weights(tgt, "side.L"))[written > 0], 1.0, atol=1e-5)


def test_locked_groups_are_overwritten_on_request_and_stay_locked(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "Overwrite")
    paint(tgt, "side.L", np.full(len(tgt.data.vertices), 0.3)).lock_weight = True
    names, said = _transfer(src, tgt, locked="overwrite")
    assert names == NAMES and said == []
    assert [(g.name, g.lock_weight) for g in tgt.vertex_groups] == [("side.L", True), ("head", False), ("side.R", False)]
    assert np.abs(group_weights(tgt, "side.L") - 0.3).max() > 0.5  # replaced by the transferred weights
    with pytest.raises(api.AddonError, match="lock handling must be one of skip, overwrite, got 'keep'"):
        api.transfer_vertex_groups(src, tgt, k=K, locked="keep")


def test_every_group_locked_is_refused_with_what_to_do(scene):
    src, tgt = scene["src"], copy_object(scene["base"], "AllLocked")
    for name in NAMES:
        paint(tgt, name, np.full(len(tgt.data.vertices), 0.2)).lock_weight = True
    before = snapshot(tgt)
    with pytest.raises(api.AddonError, match="AllLocked: every group to transfer is locked"):
        api.transfer_vertex_groups(src, tgt, k=K)
    assert snapshot(tgt) == before


@pytest.fixture(scope="module")
def unrelated(scene):
    """A sphere onto a long bent tube: a map the core judges failed."""
    sphere = new_object("Sphere", shapes.icosphere(3))
    paint_skin(sphere, shapes.icosphere(3).vertices)
    tv, tf = shapes.tube(16, 60, 0.15, 4.0)
    tube = new_object("Tube", fc.Mesh(shapes.bend_z(tv, 1.0), tf))
    assert quality.verdict(api.compute_map(sphere, tube, k=K))[0] == "failed"
    del tube[api.MAP_KEY]  # each transfer below makes its own
    return sphere, tube


@pytest.mark.parametrize("action", ["vertex_groups", "coordinates", "segmentation"])
def test_a_failed_map_is_refused_by_every_transfer(unrelated, action):
    sphere, tube = unrelated
    run = {"vertex_groups": api.transfer_vertex_groups, "coordinates": api.transfer_coordinates,
           "segmentation": api.transfer_segmentation}[action]
    before = {o.name: snapshot(o) for o in (sphere, tube)}
    for allow in ({}, {"allow_doubtful": True}):
        with pytest.raises(api.AddonError) as caught:
            run(sphere, tube, k=K, **allow)
        text = str(caught.value)
        assert isinstance(caught.value, fc.FmapsError) and "\n" not in text
        assert text.startswith("the map from Sphere failed (Tube: ") and "height misfit" in text
        assert "nothing was written" in text and "pass allow_failed=True to write anyway" in text
        assert {o.name: snapshot(o) for o in (sphere, tube)} == before  # not even the new map is stored
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", api.AddonWarning)
        run(sphere, tube, k=K, allow_failed=True)
    assert any(str(w.message).startswith("Tube: the map is failed: ") for w in caught)
    assert store.read_match(tube) is not None  # written, with its map
    del tube[api.MAP_KEY]


def _top_cut_off(mesh, share):
    """The mesh without the faces above the ``share`` quantile of face heights (and the vertices left in none)."""
    z = mesh.vertices[mesh.faces].mean(axis=1)[:, 2]
    faces = mesh.faces[z < np.quantile(z, share)]
    used = np.unique(faces)
    index = np.full(mesh.n_vertices, -1)
    index[used] = np.arange(len(used))
    return fc.Mesh(mesh.vertices[used], index[faces], name=mesh.name)


def test_a_doubtful_map_is_refused_unless_allowed():
    source, target, _ = make_pair(1500, 1700, bend=0.2)
    # A quarter of the target cut away: no map fits it well (error about 14; heights, WKS and confidence doubtful).
    src, tgt = new_object("Whole", source), new_object("Cut", _top_cut_off(target, 0.75))
    paint_skin(src, source.vertices)
    api.compute_map(src, tgt, k=30)
    assert quality.verdict(api.stored_match(src, tgt))[0] == "doubtful"
    before = {o.name: snapshot(o) for o in (src, tgt)}
    with pytest.raises(api.AddonError) as caught:
        api.transfer_vertex_groups(src, tgt, k=30)
    text = str(caught.value)
    assert text.startswith("the map from Whole is doubtful (Cut: the map preserves local surface heights poorly")
    assert "nothing was written" in text and "pass allow_doubtful=True to write anyway" in text
    with pytest.raises(api.AddonError, match="is doubtful"):
        api.transfer_segmentation(src, tgt, k=30)
    assert {o.name: snapshot(o) for o in (src, tgt)} == before
    names, said = _transfer(src, tgt, k=30, allow_doubtful=True)
    assert names == NAMES and [g.name for g in tgt.vertex_groups] == NAMES
    assert any(t.startswith("Cut: the map is doubtful: ") for t in said)
