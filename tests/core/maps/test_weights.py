"""Weights from source to target (fmaps_core.maps.weights): points on source triangles, their convex
combinations, limiting and normalising influences, and blending with weights already there."""

import numpy as np
import pytest
from shapes import grid

import fmaps_core as fc
from fmaps_core.geometry.neighbors import nearest_neighbors
from fmaps_core.maps.weights import (
    BLEND_MODES,
    TRANSFER_METHODS,
    barycentric_points,
    blend,
    clip_unit,
    limit_and_normalize,
    pull_back_barycentric,
)


@pytest.fixture(scope="module")
def coarse_to_dense():
    """A coarse and a dense sampling of one flat strip, their bases and the map C of the true point map."""
    src = fc.Mesh(*grid(14, 6, 2.6, 1.0), name="coarse")
    tgt = fc.Mesh(*grid(53, 21, 2.6, 1.0), name="dense")
    bs, bt = fc.compute_basis(src, 20), fc.compute_basis(tgt, 20)
    C = fc.fmap_from_pointwise(nearest_neighbors(tgt.vertices, src.vertices, "kdtree"), bs, bt)
    return src, tgt, bs, bt, C, fc.pointwise_from_fmap(C, bs, bt)


def test_points_on_triangles_beat_vertices_and_stay_convex(coarse_to_dense):
    src, tgt, bs, bt, C, T = coarse_to_dense
    corners, bary = barycentric_points(C, bs, bt, T, src.faces, block=1000)  # several blocks
    assert corners.shape == bary.shape == (tgt.n_vertices, 3)
    assert np.all(bary >= 0) and np.allclose(bary.sum(axis=1), 1.0)
    # Never worse than the vertex match in the spectral embedding (the matched vertex is a candidate) ...
    emb_s, emb_t = bs.evecs @ C.T, bt.evecs
    at_point = np.einsum("ic,icd->id", bary, emb_s[corners])
    assert np.all(np.linalg.norm(at_point - emb_t, axis=1) <= np.linalg.norm(emb_s[T] - emb_t, axis=1) + 1e-9)
    # ... and on the surface a denser target lands between source vertices, nearer its true point.
    on_surface = pull_back_barycentric(src.vertices, corners, bary)
    assert np.linalg.norm(on_surface - tgt.vertices, axis=1).mean() < 0.8 * np.linalg.norm(
        src.vertices[T] - tgt.vertices, axis=1).mean()


def test_a_vertex_in_no_triangle_stays_itself(coarse_to_dense):
    src, tgt, bs, bt, C, T = coarse_to_dense
    corners, bary = barycentric_points(C, bs, bt, np.zeros(tgt.n_vertices, dtype=int), np.zeros((0, 3), int))
    assert np.all(corners == 0) and np.all(bary[:, 0] == 1.0)


def test_pull_back_keeps_range_and_partition_of_unity():
    rng = np.random.default_rng(0)
    w = rng.random((10, 4))
    w /= w.sum(axis=1, keepdims=True)
    corners = rng.integers(0, 10, size=(6, 3))
    bary = rng.random((6, 3))
    bary /= bary.sum(axis=1, keepdims=True)
    moved = pull_back_barycentric(w, corners, bary)
    assert moved.shape == (6, 4) and np.allclose(moved.sum(axis=1), 1.0) and moved.min() >= 0
    np.testing.assert_allclose(moved[0], bary[0] @ w[corners[0]])


def test_limit_and_normalize():
    w = np.array([[0.5, 0.3, 0.1, 0.1], [0.0, 0.0, 0.0, 0.0], [0.2, 0.0, 0.0, 0.6]])
    np.testing.assert_allclose(limit_and_normalize(w, 2), [[0.625, 0.375, 0, 0], [0, 0, 0, 0], [0.25, 0, 0, 0.75]])
    np.testing.assert_allclose(limit_and_normalize(w, 0, normalize=False), w)
    assert limit_and_normalize(w, 2) is not w and w[0, 2] == 0.1  # the input is left alone


def test_blend_modes_and_clip():
    old, new = np.array([[0.4, 0.6]]), np.array([[1.0, 0.0]])
    np.testing.assert_allclose(blend(old, new, "replace"), new)
    np.testing.assert_allclose(blend(old, new, "mix", 0.5), [[0.7, 0.3]])
    np.testing.assert_allclose(blend(old, new, "add", 0.8), [[1.0, 0.6]])
    with pytest.raises(fc.OptionError, match="mode must be one of replace, mix, add"):
        blend(old, new, "multiply")
    with pytest.raises(fc.OptionError, match="factor"):
        blend(old, new, "mix", 1.5)
    np.testing.assert_allclose(clip_unit(np.array([-0.1, 0.5, 1.2])), [0.0, 0.5, 1.0])
    assert TRANSFER_METHODS == ("barycentric", "nearest", "spectral") and BLEND_MODES == ("replace", "mix", "add")
