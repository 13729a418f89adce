"""Meshes in several parts: the body is matched spectrally, small parts are carried by the body map."""

import numpy as np
import pytest
from messy_shapes import ball, character, posed, seam_split
from shapes import creature, tube

import fmaps_core as fc
from fmaps_core.geometry.components import split_parts

OPTS = dict(k=30, k_init=15)


def euclidean(mesh, a, b):
    return np.linalg.norm(mesh.vertices[a] - mesh.vertices[b], axis=1) / np.sqrt(mesh.area)


@pytest.fixture(scope="module")
def character_pair():
    source, label = character()
    target, truth = posed(source)
    return source, label, target, truth, fc.match(source, target, **OPTS)


def test_split_parts_covers_every_vertex_once():
    mesh, label = character()
    parts = split_parts(mesh)
    assert len(parts) == 6
    assert np.array_equal(np.sort(np.concatenate([p.vertices for p in parts])), np.arange(mesh.n_vertices))
    assert [p.area for p in parts] == sorted((p.area for p in parts), reverse=True)
    assert np.array_equal(parts[0].vertices, np.flatnonzero(label == 0))


def test_seams_do_not_make_parts():
    mesh, _ = character(eyes=False, nails=0)
    split, _ = seam_split(mesh)
    assert len(split_parts(split)) == 1


def test_every_part_lands_on_its_counterpart(character_pair):
    source, label, target, truth, m = character_pair
    T = m.target_to_source
    assert T.shape == (target.n_vertices,)
    assert np.array_equal(label[T], label[truth])  # eyes on eyes, nails on nails
    err = euclidean(source, T, truth)
    body = label[truth] == 0
    assert err[body].mean() < 0.06
    assert err[~body].mean() < 0.03  # small parts: the rigid carry-over is nearly exact


def test_info_says_how_each_part_was_treated(character_pair):
    *_, m = character_pair
    parts = m.info["parts"]
    assert m.info["source_parts"] == m.info["target_parts"] == 6
    assert parts[0]["treatment"].startswith("spectral (main part)")
    assert all("carried by the body map" in p["treatment"] for p in parts[1:])
    assert "target part 3" in m.summary()
    # C and the bases are the body's, extended by zero (zero mass) over the other parts.
    assert m.source_basis.n_vertices == m.info["source_vertices"]
    assert m.C.shape == (OPTS["k"], OPTS["k"])
    np.testing.assert_allclose(m.source_basis.area, 1.0)


def test_parts_missing_on_the_source_go_to_the_nearest_surface():
    """Target with eyes, source without: the eyes map near where they sit, on the body."""
    with_eyes, label = character(nails=0)
    body_only = creature(symmetric=False)  # the character's body part alone
    target, truth = posed(with_eyes)
    m = fc.match(body_only, target, **OPTS)
    assert m.target_to_source.max() < body_only.n_vertices
    eyes = label[truth] > 0
    assert all("no source counterpart" in p["treatment"] for p in m.info["parts"][1:])
    # Each eye vertex lands on the body near the eye (its radius is 0.12, the body about 2.4 across).
    d = np.linalg.norm(body_only.vertices[m.target_to_source[eyes]] - with_eyes.vertices[truth[eyes]], axis=1)
    assert np.median(d) < 0.3


def test_large_parts_are_matched_spectrally():
    """A second large part (a tube beside the body, like clothing) is paired by size and position."""
    tv, tf = tube(n_around=16, n_along=24, radius=0.4, length=2.0)
    source, label = character(nails=0, extra=[(tv + [2.2, 0.0, 0.0], tf)])
    target, truth = posed(source, seed=4)
    m = fc.match(source, target, **OPTS)
    tube_part = [p for p in m.info["parts"] if p["vertices"] == len(tv)]
    assert tube_part and tube_part[0]["treatment"] == "spectral (paired by size and position)"
    T = m.target_to_source
    assert np.array_equal(label[T], label[truth])


def test_parts_that_cannot_be_paired_raise_one_map_error():
    """Three equal balls against one: no part of the first is like the whole second."""
    parts = [ball(np.array([3.0 * i, 0.0, 0.0]), 1.0, 2) for i in range(3)]
    v = np.vstack([p[0] for p in parts])
    f = np.vstack([p[1] + 162 * i for i, p in enumerate(parts)])
    three = fc.Mesh(v, f, name="three-balls")
    one = fc.Mesh(*ball(np.zeros(3), 1.0, 2), name="one-ball")
    with pytest.raises(fc.MapError, match="parts cannot be paired"):
        fc.match(three, one, **OPTS)


def test_landmarks_on_parts_are_kept_for_the_body(character_pair):
    source, label, target, truth, _ = character_pair
    inverse = np.argsort(truth)
    body = np.flatnonzero(label == 0)
    lm = [(int(s), int(inverse[s])) for s in (body[5], body[300], body[600])]
    lm.append((int(np.flatnonzero(label == 1)[0]), int(inverse[np.flatnonzero(label == 1)[0]])))  # on an eye
    m = fc.match(source, target, landmarks=lm, **OPTS)
    assert np.array_equal(label[m.target_to_source], label[truth])


def test_match_bases_rebuilds_the_bases_of_a_parts_match(character_pair, tmp_path):
    """After save/load only C is kept; match_bases gives back the main-part bases it is expressed in."""
    source, _, target, _, m = character_pair
    m.save(tmp_path / "m.npz")
    loaded = fc.Match.load(tmp_path / "m.npz")
    bs, bt = fc.match_bases(source, target, max(loaded.C.shape))
    for got, want in ((bs, m.source_basis), (bt, m.target_basis)):
        assert got.n_vertices == want.n_vertices
        assert np.allclose(got.mass, want.mass) and np.allclose(got.evecs[:, :want.k], want.evecs, atol=1e-8)
    # Zero off the main part, and the full-mesh basis would be a different one.
    assert np.count_nonzero(bs.mass == 0) > 0
    f = source.vertices[:, 1]
    assert np.allclose(fc.transfer_function(loaded.C, bs, bt, f), m.transfer(f), atol=1e-8)
