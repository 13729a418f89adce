"""Holes are closed by fans for the match: the map then sees the surface the holes were cut from."""

import numpy as np
import pytest
from shapes import K, grid, icosphere, tube

import fmaps_core as fc
import fmaps_core.matching.holes as holes
from fmaps_core import OptionError

OPTS = dict(k=K, k_init=20)


def _cut(mesh, centres, radius):
    """The mesh without the faces whose centroid is within ``radius`` of the given vertices (their vertices stay)."""
    c = mesh.vertices[mesh.faces].mean(axis=1)
    near = np.min(np.linalg.norm(c[:, None] - mesh.vertices[centres][None], axis=2), axis=1) < radius
    return fc.Mesh(mesh.vertices, mesh.faces[~near], name=f"{mesh.name}-holes")


def _directed(faces):
    return {tuple(e) for f in faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}


def test_a_hole_is_closed_by_one_fan_wound_with_its_rim():
    sphere = icosphere(3)
    holed = _cut(sphere, [0], 0.3)
    found = holes.holes_of(holed)
    closed = holes.closed(holed, found)
    assert len(found) == 1 and closed.n_vertices == holed.n_vertices + 1
    np.testing.assert_array_equal(closed.vertices[: holed.n_vertices], holed.vertices)
    report = closed.report()
    assert report["boundary_edges"] == 0 and report["non_manifold_edges"] == 0
    # Consistent winding: every directed edge is met once, in the opposite direction, by a neighbouring face.
    directed = _directed(closed.faces)
    assert all((b, a) in directed for a, b in directed) and len(directed) == 3 * closed.n_faces
    assert closed.face_areas()[holed.n_faces:].min() > 0


def test_wide_openings_stay_the_surface_edges_and_small_ones_close():
    sheet = fc.Mesh(*grid(20, 10, 2.0, 1.0))
    assert holes.holes_of(sheet) == []  # its rim's fan would be as large as the sheet
    # An open tube's ends each cover 5% of its side: holes.
    tube_mesh = fc.Mesh(*tube())
    found = holes.holes_of(tube_mesh)
    assert len(found) == 2 and holes.closed(tube_mesh, found).report()["boundary_edges"] == 0


def test_holes_both_meshes_have_stay_open_and_the_others_close():
    sphere = icosphere(3)
    at = [int(np.argmax(sphere.vertices @ d)) for d in ((0, 0, 1), (0, 0, -1), (1, 0, 0))]  # far apart
    both = holes.holes_of(_cut(sphere, at[:2], 0.3))
    extra = holes.holes_of(_cut(sphere, at, 0.3))  # a third hole of the same size: one of them stays unpaired
    assert len(both) == 2 and len(extra) == 3
    a, b = holes.unshared(both, extra)
    assert not a.any() and b.sum() == 1
    a, b = holes.unshared(both, holes.holes_of(sphere))
    assert a.all() and len(b) == 0
    tiny = holes.holes_of(_cut(sphere, at[:1], 0.12))  # a hole far smaller than the other mesh's is not like it
    assert holes.unshared(tiny, holes.holes_of(_cut(sphere, at[:1], 0.4)))[0].all()


def test_holes_in_the_target_cost_no_precision_once_closed(bilateral_pair, monkeypatch):
    """Three holes leave the closed match as precise as the intact one; left open, the rims cost 12%."""
    intact = bilateral_pair.error(fc.match(bilateral_pair.source, bilateral_pair.target, **OPTS).target_to_source)
    targets = [_cut(bilateral_pair.target, np.random.default_rng(seed).choice(bilateral_pair.target.n_vertices, 3,
                                                                             replace=False), 0.25)
               for seed in range(3)]
    closed = [fc.match(bilateral_pair.source, t, **OPTS) for t in targets]
    assert all(m.info["holes"]["target"] == 3 for m in closed)
    monkeypatch.setattr(holes, "CAP_SHARE", 0.0)  # no loop is a hole: the match sees the rims
    left_open = [fc.match(bilateral_pair.source, t, **OPTS) for t in targets]
    assert all("holes" not in m.info for m in left_open)
    e_closed = np.mean([bilateral_pair.error(m.target_to_source) for m in closed])
    e_open = np.mean([bilateral_pair.error(m.target_to_source) for m in left_open])
    assert e_closed < 1.05 * intact < e_open


def test_a_source_fan_centre_is_never_an_image_and_results_cover_the_input(bilateral_pair):
    source = _cut(bilateral_pair.source, [5, 300], 0.25)
    m = fc.match(source, bilateral_pair.target, **OPTS)
    assert m.info["holes"] == {"source": 2, "target": 0, "note": m.info["holes"]["note"]}
    assert "2 hole(s) of the source that the other mesh has not were closed" in m.summary()
    assert m.target_to_source.shape == (bilateral_pair.target.n_vertices,)
    assert m.target_to_source.max() < source.n_vertices
    assert m.source_basis.n_vertices == source.n_vertices and m.target_basis.n_vertices == bilateral_pair.target.n_vertices
    assert np.all(np.isfinite(m.C)) and m.info["source_vertices"] == source.n_vertices


def test_given_bases_and_region_masks_work_on_holed_meshes(bilateral_pair):
    source = _cut(bilateral_pair.source, [5], 0.25)
    n = source.n_vertices
    region_s = np.zeros(n, bool)
    region_s[:40] = True
    region_t = np.isin(np.arange(bilateral_pair.target.n_vertices), np.flatnonzero(np.isin(bilateral_pair.truth, np.arange(40))))
    m = fc.match(source, bilateral_pair.target, **OPTS, regions=[(region_s, region_t)])
    assert m.info["holes"]["source"] == 1 and m.target_to_source.max() < n
    # Regions are checked on the input mesh, not on the closed one (its fan centre is no vertex of the user's).
    for bad in (np.array([0, 1, n]), np.zeros(n + 1, bool)):
        with pytest.raises(OptionError, match="region"):
            fc.match(source, bilateral_pair.target, **OPTS, regions=[(bad, region_t)])
    # A given basis is of the mesh as it is: that mesh is not closed, and the basis is used as given.
    bs = fc.compute_basis(source, K)
    given = fc.match(source, bilateral_pair.target, **OPTS, source_basis=bs)
    scale = bs.evecs[0, 0] / given.source_basis.evecs[0, 0]  # the match scales bases to unit area
    assert "holes" not in given.info and np.allclose(scale * given.source_basis.evecs, bs.evecs)
    small = fc.compute_basis(icosphere(2), K)  # another mesh's basis: the input's own count in the message
    with pytest.raises(OptionError, match=f"source mesh {n}"):
        fc.match(source, bilateral_pair.target, **OPTS, source_basis=small)


def test_a_flipped_face_or_a_seam_of_split_vertices_is_no_hole(bilateral_pair):
    mesh = bilateral_pair.source
    flipped = mesh.faces.copy()
    flipped[10] = flipped[10][::-1]
    assert holes.holes_of(fc.Mesh(mesh.vertices, flipped)) == []
    # The faces of one cap re-indexed to copies of their vertices: a closed seam, welded by the Laplacian.
    cap = (mesh.vertices[mesh.faces].mean(axis=1)[:, 2] > 0.6 * mesh.vertices[:, 2].max())
    copied = np.unique(mesh.faces[cap])
    index = np.arange(mesh.n_vertices)
    index[copied] = mesh.n_vertices + np.arange(len(copied))
    faces = mesh.faces.copy()
    faces[cap] = index[faces[cap]]
    seamed = fc.Mesh(np.vstack([mesh.vertices, mesh.vertices[copied]]), faces)
    assert seamed.report()["boundary_edges"] > 0 and holes.holes_of(seamed) == []


def test_match_bases_rebuild_the_bases_of_a_match_with_closed_holes(bilateral_pair):
    """A stored map's C is read in the bases it was made in: match_bases closes the same holes."""
    target = _cut(bilateral_pair.target, [10, 400], 0.25)
    m = fc.match(bilateral_pair.source, target, **OPTS)
    assert m.info["holes"]["target"] >= 1
    bs, bt = fc.match_bases(bilateral_pair.source, target, K)
    np.testing.assert_allclose(np.abs(bt.evecs), np.abs(m.target_basis.evecs), atol=1e-8)
    np.testing.assert_allclose(bt.mass, m.target_basis.mass)
    np.testing.assert_allclose(np.abs(bs.evecs), np.abs(m.source_basis.evecs), atol=1e-8)
