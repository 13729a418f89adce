"""Vertices in no face change nothing: the match runs without them and maps each as its nearest surface vertex."""

import numpy as np
import pytest
from shapes import K

import fmaps_core as fc
from fmaps_core import OptionError

OPTS = dict(k=K, k_init=20)


@pytest.fixture(scope="module")
def clean(bilateral_pair):
    return fc.match(bilateral_pair.source, bilateral_pair.target, **OPTS)


def _with_loose(mesh, n=30, seed=0):
    """The mesh with n stray vertices appended a little off its surface (in no face)."""
    rng = np.random.default_rng(seed)
    at = rng.choice(mesh.n_vertices, n, replace=False)
    stray = mesh.vertices[at] * 1.05 + rng.normal(scale=0.01, size=(n, 3))
    return fc.Mesh(np.vstack([mesh.vertices, stray]), mesh.faces, name=mesh.name), stray


def test_loose_target_vertices_change_nothing(bilateral_pair, clean):
    target, stray = _with_loose(bilateral_pair.target)
    m = fc.match(bilateral_pair.source, target, **OPTS)
    n = bilateral_pair.target.n_vertices
    assert m.target_to_source.shape == (target.n_vertices,)
    np.testing.assert_array_equal(m.target_to_source[:n], clean.target_to_source)
    np.testing.assert_allclose(m.C, clean.C)
    # Each stray vertex is mapped as its nearest surface vertex, and carries no mass in the basis.
    nearest = np.argmin(np.linalg.norm(stray[:, None] - bilateral_pair.target.vertices[None], axis=2), axis=1)
    np.testing.assert_array_equal(m.target_to_source[n:], clean.target_to_source[nearest])
    assert np.all(m.target_basis.mass[n:] == 0) and np.allclose(m.target_basis.evecs[n:], clean.target_basis.evecs[nearest])
    assert m.info["loose"]["target"] == 30 and m.info["loose"]["source"] == 0
    assert m.info["quality"]["verdict"] == clean.info["quality"]["verdict"]


def test_loose_source_vertices_are_never_images_and_bases_rebuild(bilateral_pair, clean):
    source, _ = _with_loose(bilateral_pair.source, seed=1)
    m = fc.match(source, bilateral_pair.target, **OPTS)
    np.testing.assert_array_equal(m.target_to_source, clean.target_to_source)  # loose source vertices are never images
    bs, bt = fc.match_bases(source, bilateral_pair.target, K)  # as the match had them
    np.testing.assert_allclose(np.abs(bs.evecs), np.abs(m.source_basis.evecs), atol=1e-8)
    assert np.all(bs.mass[bilateral_pair.source.n_vertices:] == 0)


def test_a_landmark_on_a_loose_vertex_is_refused(bilateral_pair):
    target, _ = _with_loose(bilateral_pair.target)
    with pytest.raises(OptionError, match="no face"):
        fc.match(bilateral_pair.source, target, **OPTS, landmarks=[(0, target.n_vertices - 1)])
