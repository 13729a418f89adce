"""Stored maps that last and bases on disk: a moved, turned or scaled object keeps
its map; the report says why a map was recomputed; a new session does not pay the eigensolve again."""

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
from bpy_helpers import copy_object, new_object, paint, select  # noqa: E402
from fake_ui import FakeOperator, fake_context  # noqa: E402
from make_pair import make_pair  # noqa: E402

import fmaps_addon  # noqa: E402
from fmaps_addon import api, cache, maps, mesh_io, operators  # noqa: E402
from fmaps_core import Mesh  # noqa: E402

K = 30


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    cache = tmp_path_factory.mktemp("bases")
    os.environ[api.BASES_CACHE_ENV] = str(cache)
    api.forget_bases()  # bases other modules left in memory would not reach the disk
    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    # A right map at k=30 (error 1.4), judged good.
    source, target, _ = make_pair(700, 800, bend=0.2)
    src, tgt = new_object("Source", source), new_object("Target", target)
    paint(src, "head", np.clip(source.vertices[:, 2], 0, 1))
    api.compute_map(src, tgt, k=K)
    yield {"src": src, "tgt": tgt, "cache": cache}
    fmaps_addon.unregister()
    del os.environ[api.BASES_CACHE_ENV]


def _world_key(obj):
    """The geometry key an earlier version stored: of the world-space coordinates."""
    return maps.geometry_key(Mesh(*mesh_io.object_geometry(obj, space="world")))


def _transfer(src, tgt, **props):
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K, **props)
    assert op.execute(fake_context(src, tgt)) == {"FINISHED"}, op.reports
    return op.texts("INFO")[0]


def test_shape_matrix_ignores_moves_turns_and_uniform_scale():
    from mathutils import Euler, Matrix

    turn = Euler((0.3, -1.2, 2.0)).to_matrix().to_4x4()
    assert mesh_io.shape_matrix(Matrix.Translation((1, 2, 3)) @ turn @ Matrix.Scale(2.5, 4)) is None
    stretch = Matrix.Diagonal((1.0, 2.0, 1.0, 1.0))
    moved = Matrix.Translation((4, 0, 0)) @ turn @ stretch @ Matrix.Scale(3, 4)
    a, b = mesh_io.shape_matrix(stretch), mesh_io.shape_matrix(moved)
    np.testing.assert_allclose(a, b, atol=2e-6)
    assert abs(np.linalg.det(a) - 1.0) < 1e-5  # the overall size is left out
    mirror = mesh_io.shape_matrix(Matrix.Diagonal((-1.0, 1.0, 1.0, 1.0)))
    assert mirror is not None and np.linalg.det(mirror) < 0


def test_moved_turned_and_scaled_objects_keep_their_map(scene):
    src, tgt = scene["src"], copy_object(scene["tgt"], "Moved")
    record = json.loads(tgt[api.MAP_KEY])
    tgt.location, tgt.rotation_euler, tgt.scale = (5.0, -2.0, 1.0), (0.4, 1.2, -0.7), (1.7, 1.7, 1.7)
    src.location, src.rotation_euler = (-3.0, 0.0, 0.0), (0.0, 0.0, 2.0)
    bpy.context.view_layer.update()
    try:
        found, reason = api.map_status(src, tgt)
        assert reason is None and np.allclose(found.C, record["C"])
        assert api.stored_match(src, tgt) is not None
        assert "Moved: 1 groups (stored map, k 30)" in _transfer(src, tgt)
        made = json.loads(tgt[api.MAP_KEY])["info"]["blender"]
        assert made["seconds"] == record["info"]["blender"]["seconds"]  # not recomputed
    finally:
        src.location, src.rotation_euler = (0, 0, 0), (0, 0, 0)
        bpy.context.view_layer.update()


def test_the_report_says_why_a_map_was_recomputed(scene):
    src = scene["src"]
    stretched = copy_object(scene["tgt"], "Stretched")
    stretched.scale = (1.0, 1.0, 1.6)  # a new shape, not a move
    bpy.context.view_layer.update()
    assert api.map_status(src, stretched)[1] == "the target's geometry changed (Stretched)"
    assert "Stretched: 1 groups (map recomputed: the target's geometry changed (Stretched))" in _transfer(src, stretched)
    assert api.map_status(src, stretched)[1] is None  # the new map is stored

    mirrored = copy_object(scene["tgt"], "Mirrored")
    mirrored.scale = (-1.0, 1.0, 1.0)
    bpy.context.view_layer.update()
    assert api.map_status(src, mirrored)[1] == "the target's geometry changed (Mirrored)"

    edited = copy_object(scene["tgt"], "Edited")
    edited.data.vertices[0].co.z += 0.3
    assert api.map_status(src, edited)[1] == "the target's geometry changed (Edited)"

    other = copy_object(src, "OtherSource")
    reason = api.map_status(other, copy_object(scene["tgt"], "FromOther"))[1]
    assert reason == "the source changed (the stored map is from Source)"

    settings = copy_object(scene["tgt"], "Evaluated")
    assert api.map_status(src, settings, evaluated=True)[1] == "the settings changed (Shape Keys & Modifiers on)"

    hinted = copy_object(scene["tgt"], "Hinted")
    for obj in (src, hinted):
        obj.vertex_groups.new(name="fmaps:top").add(list(range(40)), 1.0, "REPLACE")
    try:
        assert api.map_status(src, hinted)[1] == "the fmaps: hint groups changed"
    finally:
        src.vertex_groups.remove(src.vertex_groups["fmaps:top"])

    legacy = copy_object(scene["tgt"], "Legacy")  # a map stored by an earlier version: keys of world coordinates
    legacy.location = (2.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    record = json.loads(legacy[api.MAP_KEY])
    made = record["info"]["blender"]
    made["source_geometry"], made["target_geometry"] = _world_key(src), _world_key(legacy)
    legacy[api.MAP_KEY] = json.dumps(record)
    assert api.map_status(src, legacy)[1] == "the stored map was keyed on world-space geometry (an earlier version of the add-on)"

    bare = new_object("Bare", make_pair(700, 800)[1])
    assert api.map_status(src, bare)[1] == "no map was stored"
    assert "Bare: 1 groups (new map)" in _transfer(src, bare)
    # map_status and stored_match agree on what is usable.
    for obj in (stretched, mirrored, edited, bare, legacy):
        assert (api.map_status(src, obj)[0] is None) == (api.stored_match(src, obj) is None)


def _count_eigensolves(monkeypatch):
    from fmaps_core.spectral import basis

    calls = []
    real = basis.eigenpairs

    def counted(*args, **kwargs):
        calls.append(args[2])
        return real(*args, **kwargs)

    monkeypatch.setattr(basis, "eigenpairs", counted)
    return calls


def test_bases_cached_on_disk_spare_the_eigensolve(scene, monkeypatch):
    src = scene["src"]
    assert api.basis_cache_dir() == str(scene["cache"]) and list(scene["cache"].glob("*.npz"))
    calls = _count_eigensolves(monkeypatch)
    api.forget_bases()  # this session's memory cache gone
    fresh = new_object("Fresh", make_pair(700, 800)[1])
    select(src, fresh)
    assert bpy.ops.object.fmaps_compute_map(k=K) == {"FINISHED"}
    assert calls == []  # both bases came from the disk
    api.forget_bases()
    select(src, fresh)
    assert bpy.ops.object.fmaps_transfer_coordinates(k=K) == {"FINISHED"}  # the stored map, bases from disk
    assert calls == []
    other = new_object("Other", make_pair(800, 760)[1])  # new geometry: one new eigensolve, for it alone
    select(src, other)
    assert bpy.ops.object.fmaps_compute_map(k=K) == {"FINISHED"}
    assert len(calls) == 1


def test_a_new_session_does_not_pay_the_eigensolve_again(scene, tmp_path):
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    check = f"""
import json, sys
import bpy
sys.path.insert(0, {str(ROOT)!r})
import fmaps_addon
from fmaps_core.spectral import basis
calls = []
real = basis.eigenpairs
basis.eigenpairs = lambda *a, **kw: (calls.append(1), real(*a, **kw))[1]
bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
fmaps_addon.register()
src, tgt = bpy.data.objects["Source"], bpy.data.objects["Target"]
for o in bpy.context.view_layer.objects:
    o.select_set(o in (src, tgt))
bpy.context.view_layer.objects.active = src
result = bpy.ops.object.fmaps_transfer_vertex_groups(k={K}, transfer_method="barycentric")
print(json.dumps({{"result": sorted(result), "eigensolves": len(calls)}}))
"""
    env = {**os.environ, api.BASES_CACHE_ENV: str(scene["cache"]), "OPENBLAS_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got == {"result": ["FINISHED"], "eigensolves": 0}


def test_cache_folder_and_size_cap(tmp_path, monkeypatch):
    monkeypatch.delenv(api.BASES_CACHE_ENV, raising=False)
    monkeypatch.setattr(cache, "_bases_cache_folder", [])
    import tempfile

    # Not an installed extension (tests, running from source): the temporary folder.
    assert api.basis_cache_dir() == os.path.join(tempfile.gettempdir(), "fmaps_bases")
    monkeypatch.setenv(api.BASES_CACHE_ENV, "off")
    assert api.basis_cache_dir() is None
    for i in range(5):
        p = tmp_path / f"b{i}.npz"
        p.write_bytes(b"x" * 1000)
        os.utime(p, (1000 + i, 1000 + i))
    (tmp_path / "keep.txt").write_bytes(b"x" * 5000)  # not a basis: never deleted
    assert sorted(api.prune_basis_cache(tmp_path, limit_bytes=2500)) == ["b0.npz", "b1.npz", "b2.npz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b3.npz", "b4.npz", "keep.txt"]


def test_bases_of_a_match_with_closed_holes_are_not_kept_as_the_meshes_own():
    """Closed for the match, a hole changes the bases: they are not the mesh's own for another match."""
    source, target, _ = make_pair(700, 800, bend=0.2)
    c = target.vertices[target.faces].mean(axis=1)
    holed = Mesh(target.vertices, target.faces[np.linalg.norm(c - target.vertices[0], axis=1) > 0.15])
    api.forget_bases()
    m = fmaps_addon._core.fc.match(source, holed, k=K)
    assert m.info["holes"]["target"] == 1
    maps.remember(source, holed, m)
    assert maps.cached_bases(source, holed, K) == {"source_basis": None, "target_basis": None}
    plain = fmaps_addon._core.fc.match(source, target, k=K)
    maps.remember(source, target, plain)
    assert maps.cached_bases(source, target, K)["target_basis"] is plain.target_basis
    api.forget_bases()


def test_a_noisy_pair_neither_keeps_nor_uses_the_meshes_own_bases():
    """Smoothed because of its partner, a mesh's bases are the pair's: not kept as its own, and a noisy pair is not
    handed bases of the meshes as given (its map is the one fmaps_core.match makes headless)."""
    source, target, _ = make_pair(700, 800, bend=0.2)
    v = target.vertices
    h = np.linalg.norm(v[target.faces[:, 0]] - v[target.faces[:, 1]], axis=1).mean()
    noisy = Mesh(v + np.random.default_rng(2).normal(scale=0.2 * h, size=v.shape), target.faces)
    api.forget_bases()
    plain = fmaps_addon._core.fc.match(source, target, k=K)
    maps.remember(source, target, plain)
    assert maps.cached_bases(source, noisy, K)["source_basis"] is plain.source_basis  # the clean source's own
    m = maps.new_match(source, noisy, "source", ([], [], np.zeros((0, 2), int)), k=K, orientation="preserving",
                       evaluated=False, proxy_vertices=24000)
    headless = fmaps_addon._core.fc.match(source, noisy, k=K)
    assert m.info["denoise"] == 10
    np.testing.assert_array_equal(m.target_to_source, headless.target_to_source)
    np.testing.assert_allclose(m.source_basis.evals, headless.source_basis.evals)
    api.forget_bases()
    maps.new_match(source, noisy, "source", ([], [], np.zeros((0, 2), int)), k=K, orientation="preserving",
                   evaluated=False, proxy_vertices=24000)
    assert maps.cached_bases(source, target, K) == {"source_basis": None, "target_basis": None}
    api.forget_bases()


def test_a_stored_noisy_map_is_read_in_its_own_bases_whatever_is_cached():
    """A denoised map stored in an earlier session: its bases are rebuilt from smoothed copies, not from the
    clean source's own basis that this session has cached from another pair."""
    source, target, _ = make_pair(700, 800, bend=0.2)
    v = target.vertices
    h = np.linalg.norm(v[target.faces[:, 0]] - v[target.faces[:, 1]], axis=1).mean()
    noisy = Mesh(v + np.random.default_rng(2).normal(scale=0.2 * h, size=v.shape), target.faces)
    api.forget_bases()
    maps.remember(source, target, fmaps_addon._core.fc.match(source, target, k=K))
    assert maps.cached_bases(source, noisy, K)["source_basis"] is not None
    fresh = fmaps_addon._core.fc.match(source, noisy, k=K)
    stored = fmaps_addon._core.fc.Match.from_dict(fresh.to_dict())
    bs, bt = maps.bases(stored, source, noisy)
    np.testing.assert_allclose(bs.evals, fresh.source_basis.evals)
    np.testing.assert_allclose(bt.evals, fresh.target_basis.evals)
    api.forget_bases()


def test_a_layered_pair_neither_keeps_nor_uses_the_meshes_own_bases(monkeypatch):
    """When one mesh looks like the other under a layer, match builds that mesh's operators on an offset copy:
    the cached bases of the meshes as given are not handed to it, its bases are not kept as the meshes' own, and
    its stored map is read in the offset copy's basis."""
    source, target, _ = make_pair(700, 800, bend=0.2)
    api.forget_bases()
    plain = fmaps_addon._core.fc.match(source, target, k=K)
    maps.remember(source, target, plain)
    assert None not in maps.cached_bases(source, target, K).values()
    monkeypatch.setattr(fmaps_addon._core.fc.spectral.layer, "find_layer", lambda *args: ("source", 0.01))
    m = maps.new_match(source, target, "source", ([], [], np.zeros((0, 2), int)), k=K, orientation="preserving",
                       evaluated=False, proxy_vertices=24000)
    headless = fmaps_addon._core.fc.match(source, target, k=K)
    assert m.info["layer"] == headless.info["layer"] == {"mesh": "source", "thickness": 0.01}
    np.testing.assert_array_equal(m.target_to_source, headless.target_to_source)
    assert not np.allclose(m.source_basis.evals, plain.source_basis.evals)
    api.forget_bases()
    maps.remember(source, target, m)
    assert maps.cached_bases(source, target, K) == {"source_basis": None, "target_basis": None}
    maps.remember(source, target, plain)  # the meshes' own bases cached, then the layered map read again
    stored = fmaps_addon._core.fc.Match.from_dict(m.to_dict())
    bs, bt = maps.bases(stored, source, target)
    np.testing.assert_allclose(bs.evals, m.source_basis.evals)
    np.testing.assert_allclose(bt.evals, m.target_basis.evals)
    api.forget_bases()


def test_a_pair_with_one_mesh_cached_is_matched_as_headless():
    """One mesh's basis cached, the other with a hole of its own: the add-on's map is the headless one (the hole
    closed for the match) and a stored copy is read in the same bases."""
    source, target, _ = make_pair(700, 800, bend=0.2)
    holed = Mesh(source.vertices, source.faces[~np.any(source.faces == 5, axis=1)])
    api.forget_bases()
    maps.remember(source, target, fmaps_addon._core.fc.match(source, target, k=K))
    assert maps.cached_bases(holed, target, K)["target_basis"] is not None
    m = maps.new_match(holed, target, "source", ([], [], np.zeros((0, 2), int)), k=K, orientation="preserving",
                       evaluated=False, proxy_vertices=24000)
    headless = fmaps_addon._core.fc.match(holed, target, k=K)
    assert m.info["holes"] == headless.info["holes"]
    np.testing.assert_array_equal(m.target_to_source, headless.target_to_source)
    api.forget_bases()
    bs, bt = maps.bases(fmaps_addon._core.fc.Match.from_dict(m.to_dict()), holed, target)
    np.testing.assert_allclose(bs.evals, m.source_basis.evals)
    api.forget_bases()
