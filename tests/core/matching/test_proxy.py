"""Large-mesh path: geodesic-Voronoi proxies, barycentric lifting, and match() through a proxy."""

import numpy as np
import pytest
from messy_shapes import posed
from shapes import bend_z, creature, grid, rotation

import fmaps_core as fc
from fmaps_core.matching.proxy import cluster_proxy, lift_point_map, proxies, same_connectivity, shared_proxy


@pytest.fixture(scope="module")
def dense():
    """Bumpy shape with 2562 vertices (the 'large' mesh of these tests)."""
    return creature(symmetric=False, subdivisions=4)


def test_proxy_size_location_and_interpolation(dense):
    p = cluster_proxy(dense, 500)
    assert 0.85 * 500 <= p.mesh.n_vertices <= 1.15 * 500
    assert p.cluster.shape == (dense.n_vertices,) and p.cluster.min() >= 0
    # Proxy vertices are input vertices (the seeds), so they lie on the surface.
    d = np.min(np.linalg.norm(p.mesh.vertices[:, None] - dense.vertices[None], axis=2), axis=1)
    assert d.max() < 1e-12
    assert np.all(p.weights >= 0) and np.allclose(p.weights.sum(axis=1), 1.0)
    # Barycentric interpolation of the proxy coordinates lands within a cell of every vertex.
    moved = p.interpolation() @ p.mesh.vertices
    assert np.linalg.norm(moved - dense.vertices, axis=1).max() < p.cell
    assert p.mesh.report()["components"] == 1


def test_proxy_keeps_close_sheets_apart():
    """Two parallel sheets closer than a grid cell: geodesic cells never join them (a Euclidean grid would)."""
    v, f = grid(30, 30, 1.0, 1.0)
    sheets = fc.Mesh(np.vstack([v, v + [0.0, 0.0, 0.01]]), np.vstack([f, f + len(v)]), name="sheets")
    p = cluster_proxy(sheets, 150)
    assert p.cell > 0.01
    lower = set(p.cluster[: len(v)].tolist())
    assert lower.isdisjoint(p.cluster[len(v):].tolist())
    assert p.mesh.report()["components"] == 2


def test_lift_of_the_identity_is_near_identity(dense):
    p = cluster_proxy(dense, 500)
    T = lift_point_map(np.arange(p.mesh.n_vertices), dense, p, dense, p)
    err = np.linalg.norm(dense.vertices[T] - dense.vertices, axis=1)
    assert np.median(err) < 0.25 * p.cell and err.max() < p.cell


def test_match_through_proxies(dense):
    target, truth = posed(dense, seed=5)
    geo = fc.HeatGeodesics(dense)
    m = fc.match(dense, target, k=30, k_init=15, proxy_vertices=600, proxy_above=1000)
    assert m.info["proxy"]["source_vertices"] < 700 and m.target_to_source.shape == (target.n_vertices,)
    err = fc.geodesic_errors(dense, m.target_to_source[::4], truth[::4], geodesics=geo).mean()
    assert err < 0.06
    # The lifted bases cover every vertex and are close to mass-orthonormal.
    b = m.target_basis
    assert b.n_vertices == target.n_vertices
    G = b.evecs.T @ (b.mass[:, None] * b.evecs)
    assert np.abs(G - np.eye(b.k)).max() < 0.1
    assert np.all(np.isfinite(m.transfer(dense.vertices[:, 0])))


def test_proxy_only_for_the_large_mesh(dense):
    """A large source against a small target: only the source gets a proxy."""
    small = creature(symmetric=False, subdivisions=3)
    target, _ = posed(small, seed=6)
    m = fc.match(dense, target, k=30, k_init=15, proxy_vertices=600, proxy_above=1000)
    assert m.info["proxy"]["target_vertices"] is None
    assert m.target_to_source.max() < dense.n_vertices


def test_match_bases_rebuilds_the_lifted_proxy_bases(dense):
    """The bases C of a proxy match lives in, rebuilt from the meshes alone (deterministic proxies)."""
    small = creature(symmetric=False, subdivisions=3)
    target, _ = posed(small, seed=6)
    opts = dict(proxy_vertices=600, proxy_above=1000)
    m = fc.match(dense, target, k=30, k_init=15, **opts)
    assert m.info["proxy"]["proxy_vertices"] == 600 and m.info["proxy"]["proxy_above"] == 1000  # what rebuilds them
    bs, bt = fc.match_bases(dense, target, 30, **opts)
    for got, want in ((bs, m.source_basis), (bt, m.target_basis)):
        assert np.allclose(got.mass, want.mass) and np.allclose(got.evecs, want.evecs, atol=1e-8)
    plain = fc.compute_basis(dense, 30).scaled_to_unit_area()
    assert not np.allclose(np.abs(plain.evecs[:, 1]), np.abs(bs.evecs[:, 1]), atol=1e-3)


def test_a_loaded_proxy_match_rebuilds_its_bases(dense, tmp_path, monkeypatch):
    """Match.rebuild_bases reads the proxy size and threshold from the saved info; a file saved before they were
    recorded was made with 12000-vertex proxies."""
    import importlib
    import json

    small = creature(symmetric=False, subdivisions=3)
    target, _ = posed(small, seed=6)
    m = fc.match(dense, target, k=30, k_init=15, proxy_vertices=600, proxy_above=1000)
    m.save(tmp_path / "m.npz")
    loaded = fc.Match.load(tmp_path / "m.npz")
    bs, bt = loaded.rebuild_bases(dense, target)
    assert np.allclose(bs.evecs, m.source_basis.evecs, atol=1e-8) and np.allclose(bt.evecs, m.target_basis.evecs)
    np.testing.assert_allclose(loaded.transfer(dense.vertices), m.transfer(dense.vertices), atol=1e-8)
    # An old file: no size recorded.
    info = dict(loaded.info, proxy={k: v for k, v in loaded.info["proxy"].items() if k != "proxy_vertices"})
    old = fc.Match(loaded.C, loaded.target_to_source, info=json.loads(json.dumps(info)))
    seen = []
    module = importlib.import_module("fmaps_core.matching.result")
    real = module.match_bases
    monkeypatch.setattr(module, "match_bases", lambda *a, **kw: seen.append(kw) or real(*a, **kw))
    old.rebuild_bases(dense, target)
    assert seen[0]["proxy_vertices"] == 12000 and seen[0]["proxy_above"] == 1000  # the outer call
    monkeypatch.undo()
    # A match that used no proxy (proxy_above=None) on the same meshes rebuilds the whole-mesh bases.
    whole = fc.match(dense, target, k=30, k_init=15, proxy_above=None)
    assert whole.info["proxy_above"] is None
    again = fc.Match(whole.C, whole.target_to_source, info=whole.info).rebuild_bases(dense, target)[0]
    assert np.allclose(np.abs(again.evecs), np.abs(whole.source_basis.evecs), atol=1e-6)


@pytest.fixture(scope="module")
def bent(dense):
    """The dense shape bent and turned, with its faces and vertex order: a pose of the same base mesh."""
    return fc.Mesh(bend_z(dense.vertices, 3.0) @ rotation([0.3, 0.6, 0.9]).T, dense.faces, name="bent")


def test_two_proxies_built_in_two_processes_are_those_built_in_one(dense, bent):
    one = proxies(dense, bent, 600, 1000, shared=False)
    two = proxies(dense, bent, 600, 1000, shared=False, n_jobs=2)
    assert not one[2] and not two[2]
    for a, b in zip(one[:2], two[:2], strict=True):
        assert np.array_equal(a.mesh.faces, b.mesh.faces) and np.array_equal(a.mesh.vertices, b.mesh.vertices)
        assert np.array_equal(a.corners, b.corners) and np.array_equal(a.weights, b.weights)
        assert np.array_equal(a.seeds, b.seeds) and a.cell == b.cell


def test_one_proxy_for_two_poses_of_one_base_mesh(dense, bent):
    """Same connectivity: the target's proxy is the source's moved to the target's positions, so the
    proxies' identity lifts to the exact identity; a shuffled vertex order is another connectivity."""
    ps, pt, shared = proxies(dense, bent, 600, 1000)
    assert shared and np.array_equal(pt.mesh.faces, ps.mesh.faces) and np.array_equal(pt.cluster, ps.cluster)
    assert np.array_equal(pt.mesh.vertices, bent.vertices[ps.seeds])
    assert np.array_equal(lift_point_map(np.arange(ps.mesh.n_vertices), dense, ps, bent, pt), np.arange(dense.n_vertices))
    assert not same_connectivity(dense, posed(dense, seed=5)[0])
    assert not proxies(dense, bent, 600, 1000, shared=False)[2]
    lips = bent.vertices.copy()
    lips[1] = lips[0]  # two vertices coincide in one pose only: welded differently, so not one surface
    assert not same_connectivity(dense, fc.Mesh(lips, bent.faces))
    with pytest.raises(fc.FmapsError, match="same faces"):
        shared_proxy(ps, creature(symmetric=False, subdivisions=3))
    geo = fc.HeatGeodesics(dense)
    errors = {}
    for share in (True, False):
        m = fc.match(dense, bent, k=30, k_init=15, proxy_vertices=600, proxy_above=1000, proxy_shared=share)
        assert m.info["proxy"]["shared"] is share
        assert ("one proxy for both" in m.summary()) is share
        errors[share] = fc.geodesic_errors(dense, m.target_to_source, np.arange(dense.n_vertices), geodesics=geo).mean()
    assert errors[True] < 0.035 and errors[False] < 0.05  # measured 0.031 and 0.038
    with pytest.raises(fc.FmapsError, match="proxy_shared"):
        fc.match(dense, bent, proxy_above=1000, proxy_shared="yes")


def test_a_shared_proxy_match_rebuilds_its_bases_and_an_older_one_its_own(dense, bent):
    """match_bases and Match.rebuild_bases follow the sharing a match recorded; a match saved before it was
    recorded had a proxy of each mesh."""
    opts = dict(proxy_vertices=600, proxy_above=1000)
    m = fc.match(dense, bent, k=30, k_init=15, **opts)
    bs, bt = fc.match_bases(dense, bent, 30, **opts)
    assert np.allclose(bt.evecs, m.target_basis.evecs, atol=1e-8)
    again = fc.Match(m.C, m.target_to_source, info=m.info)
    assert np.allclose(again.rebuild_bases(dense, bent)[1].evecs, m.target_basis.evecs, atol=1e-8)
    own = fc.match_bases(dense, bent, 30, proxy_shared=False, **opts)[1]
    assert not np.allclose(own.evecs, bt.evecs, atol=1e-3)  # so the check below can fail
    old = fc.Match(m.C, m.target_to_source, info=dict(m.info, proxy={k: v for k, v in m.info["proxy"].items() if k != "shared"}))
    assert np.allclose(old.rebuild_bases(dense, bent)[1].evecs, own.evecs, atol=1e-8)
