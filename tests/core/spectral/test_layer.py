"""A layer over one body: the offset copy, the search for its thickness, and the match that builds on it."""

import numpy as np
import pytest
from shapes import icosphere, sphere_and_small_part

import fmaps_core as fc
from fmaps_core.matching.bases import match_bases
from fmaps_core.spectral import layer as layer_mod
from fmaps_core.spectral.layer import LAYER_MODES, LOW_MODES, find_layer, offset_copy


def test_offset_copy_moves_every_vertex_outward_by_the_thickness():
    sphere = icosphere(3)
    for mesh in (sphere, fc.Mesh(sphere.vertices, sphere.faces[:, ::-1])):  # outward whatever the winding
        thick = offset_copy(mesh, 0.02)
        assert thick.n_vertices == mesh.n_vertices and np.array_equal(thick.faces, mesh.faces)
        radii = np.linalg.norm(thick.vertices, axis=1)
        np.testing.assert_allclose(radii, 1 + 0.02 * np.sqrt(mesh.area), rtol=2e-3)
    assert offset_copy(sphere, 0.0) is sphere


def _model(base, mesh0, low_power, layer_power):
    """A spectrum that grows with a mesh's area as a layer's would: the layer modes faster than the lowest."""
    def spectrum(mesh):
        grow = mesh.area / mesh0.area
        out = base.copy()
        out[LOW_MODES] *= grow ** low_power
        out[LAYER_MODES] *= grow ** layer_power
        return out
    return spectrum


@pytest.fixture(scope="module")
def thin():
    return icosphere(4)


@pytest.fixture(scope="module")
def base():
    return np.r_[0.0, np.linspace(1.0, 40.0, 19)]


def test_find_layer_recovers_a_known_thickness_on_either_mesh(thin, base):
    spectrum = _model(base, thin, 0.2, 2.0)
    thick = spectrum(offset_copy(thin, 0.013))
    # The thinner mesh's unit-area eigenvalues are the smaller ones: it is the one to offset, source or target.
    role, h = find_layer(base, thick, thin, thin, spectrum)
    assert role == "source" and h == pytest.approx(0.013, rel=0.03)
    role, h = find_layer(thick, base, thin, thin, spectrum)
    assert role == "target" and h == pytest.approx(0.013, rel=0.03)


def test_find_layer_leaves_builds_thin_layers_and_unreachable_gaps_alone(thin, base):
    spectrum = _model(base, thin, 0.2, 2.0)
    build = base.copy()
    build[LOW_MODES] *= 1.3  # proportions moved more than the limbs' cross-sections
    build[LAYER_MODES] *= 1.1
    assert find_layer(base, build, thin, thin, spectrum) is None
    assert find_layer(base, spectrum(offset_copy(thin, 0.0005)), thin, thin, spectrum) is None  # under half an edge
    far = base.copy()
    far[LAYER_MODES] *= 100.0  # no offset up to a tenth of sqrt(area) closes it
    assert find_layer(base, far, thin, thin, spectrum) is None
    assert find_layer(base[:15], base[:15], thin, thin, spectrum) is None  # too few eigenvalues to tell


def test_find_layer_deflates_the_thicker_mesh_when_the_thinner_went_through_itself(base):
    body = sphere_and_small_part()
    h = 0.3 / np.sqrt(body.area)
    deflated = offset_copy(body, -h)
    # Its lowest modes moved more than the layer modes (parts folded away): the build test alone would say "build".
    spectrum = _model(base, body, 3.0, 2.0)
    thin = spectrum(deflated)
    gaps = [abs(np.median(np.log(thin[modes] / base[modes]))) for modes in (LOW_MODES, LAYER_MODES)]
    assert gaps[0] > gaps[1]
    role, found = find_layer(base, thin, body, deflated, spectrum)
    assert role == "source" and found == pytest.approx(-h, rel=0.03)
    role, found = find_layer(thin, base, deflated, body, spectrum)
    assert role == "target" and found == pytest.approx(-h, rel=0.03)
    # The same spectra without the fold (a thinner mesh the right way out): a build, left alone.
    shrunk = fc.Mesh(body.vertices * 0.8, body.faces)
    assert find_layer(base, thin, body, shrunk, spectrum) is None


def test_a_found_layer_is_recorded_and_rebuilt_with_the_bases(bent_pair, monkeypatch):
    src, tgt = bent_pair.source, bent_pair.target
    plain = fc.match(src, tgt, k=30)
    assert plain.info["layer"] is None
    monkeypatch.setattr(layer_mod, "find_layer", lambda *args: ("source", 0.01))
    m = fc.match(src, tgt, k=30)
    assert m.info["layer"] == {"mesh": "source", "thickness": 0.01}
    assert "layer" in m.summary()
    offset = fc.compute_basis(offset_copy(src, 0.01), 30).scaled_to_unit_area()
    np.testing.assert_allclose(m.source_basis.evals, offset.evals, rtol=1e-10)
    np.testing.assert_array_equal(m.target_basis.evecs, plain.target_basis.evecs)
    # The stored map's bases are rebuilt the same way, so its C reads right.
    bs, bt = match_bases(src, tgt, 30)
    np.testing.assert_array_equal(bs.evecs, m.source_basis.evecs)
    np.testing.assert_array_equal(bt.evecs, m.target_basis.evecs)
    # A given basis is of its mesh as given: no layer is put on.
    given = fc.match(src, tgt, k=30, source_basis=plain.source_basis, target_basis=plain.target_basis)
    assert given.info["layer"] is None



def test_offset_copy_keeps_a_split_seam_closed():
    sphere = icosphere(3)
    # Split along a seam, as UV seams come out of exports: the vertices with x > 0.3 get copies used by half
    # of their faces.
    seam = np.nonzero(sphere.vertices[:, 0] > 0.3)[0]
    copy = np.arange(sphere.n_vertices)
    copy[seam] = sphere.n_vertices + np.arange(len(seam))
    faces = sphere.faces.copy()
    upper = sphere.vertices[faces].mean(axis=1)[:, 1] > 0
    faces[upper] = copy[faces[upper]]
    split = fc.Mesh(np.vstack([sphere.vertices, sphere.vertices[seam]]), faces)
    thick = offset_copy(split, 0.02)
    np.testing.assert_allclose(thick.vertices[sphere.n_vertices:], thick.vertices[seam], atol=1e-12)
    np.testing.assert_allclose(thick.vertices[:sphere.n_vertices], offset_copy(sphere, 0.02).vertices, atol=1e-9)


def test_a_recorded_layer_is_rebuilt_as_recorded_whatever_the_search_says(bent_pair, monkeypatch):
    """match_bases takes a stored map's layer as recorded (a precise map's larger bases, or a later version's
    search, must not decide again), and no layer for a map recorded without one."""
    src, tgt = bent_pair.source, bent_pair.target
    monkeypatch.setattr(layer_mod, "find_layer", lambda *args: ("target", 0.02))
    m = fc.match(src, tgt, k=30)
    monkeypatch.setattr(layer_mod, "find_layer", lambda *args: None)
    bs, bt = fc.match_bases(src, tgt, **m.basis_options())
    np.testing.assert_array_equal(bt.evecs, m.target_basis.evecs)
    np.testing.assert_array_equal(bs.evecs, m.source_basis.evecs)
    plain = fc.match_bases(src, tgt, 30, layer=None)[1]
    assert not np.allclose(plain.evals, m.target_basis.evals)
    with pytest.raises(fc.OptionError, match="layer="):
        fc.match_bases(src, tgt, 30, layer={"mesh": "target", "thickness": 0})


def test_an_inward_layer_is_recorded_said_saved_and_rebuilt(bent_pair, monkeypatch, tmp_path):
    """A negative thickness (the thicker mesh deflated, as the thinner went through itself) goes the same way."""
    src, tgt = bent_pair.source, bent_pair.target
    monkeypatch.setattr(layer_mod, "find_layer", lambda *args: ("target", -0.01))
    m = fc.match(src, tgt, k=30)
    assert m.info["layer"] == {"mesh": "target", "thickness": -0.01}
    assert "deflated by 0.0100" in m.summary() and "offset inward" in m.summary()
    inward = fc.compute_basis(offset_copy(tgt, -0.01), 30).scaled_to_unit_area()
    np.testing.assert_allclose(m.target_basis.evals, inward.evals, rtol=1e-10)
    m.save(tmp_path / "m.npz")
    loaded = fc.Match.load(tmp_path / "m.npz")
    assert loaded.info["layer"] == m.info["layer"]
    monkeypatch.setattr(layer_mod, "find_layer", lambda *args: None)  # rebuilt as recorded, not searched again
    _, bt = loaded.rebuild_bases(src, tgt)
    np.testing.assert_allclose(bt.evals, m.target_basis.evals, rtol=1e-10)
