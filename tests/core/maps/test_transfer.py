"""Function transfer through C alone (fmaps_core.transfer, §8.3): functions, segmentations, coordinates."""

import numpy as np
import pytest
from shapes import K

import fmaps_core as fc
from fmaps_core import FunctionalMap, MapError
from fmaps_core.maps.transfer import transfer_coordinates, transfer_function, transfer_segmentation


@pytest.fixture(scope="module")
def bent(bent_pair):
    """The bent pair's bases and its true functional map (projection of the true point map)."""
    bs, bt = (fc.compute_basis(m, K) for m in (bent_pair.source, bent_pair.target))
    return bs, bt, FunctionalMap.from_point_map(bent_pair.truth, bs, bt)


def relative_error(moved, truth, mass):
    d = moved - truth
    c = truth - mass @ truth / mass.sum()
    return float(np.sqrt(mass @ d**2 / (mass @ c**2)))


def test_function_transfer_matches_the_pull_back(bent_pair, bent):
    bs, bt, fm = bent
    v = bent_pair.source.vertices
    smooth = np.column_stack([v[:, 2], np.sin(v[:, 2]) * v[:, 1], np.exp(-np.sum((v - v[0]) ** 2, axis=1))])
    moved = transfer_function(fm.C, bs, bt, smooth)
    assert moved.shape == (bt.n_vertices, 3)
    pulled = smooth[bent_pair.truth]  # the same functions through the known point map
    for j, bound in enumerate((0.03, 0.08, 0.05)):  # measured 0.014, 0.038, 0.016
        assert relative_error(moved[:, j], pulled[:, j], bt.mass) < bound, j
    # A scalar function gives the column of the vector one; a FunctionalMap needs no bases.
    np.testing.assert_allclose(transfer_function(fm, None, None, smooth[:, 1]), moved[:, 1])
    np.testing.assert_allclose(transfer_function(fm, bs, bt, smooth), moved)
    # Through the mirror map instead, a left/right-odd function lands far off.
    x = v[:, 0]
    assert relative_error(transfer_function(fm, None, None, x), x[bent_pair.truth], bt.mass) < 0.05
    wrong = transfer_function(FunctionalMap.from_point_map(bent_pair.mirror, bs, bt), None, None, x)
    assert relative_error(wrong, x[bent_pair.truth], bt.mass) > 1.0


def test_transfer_checks_its_input(bent, asym_basis):
    bs, bt, fm = bent
    with pytest.raises(MapError, match="bases"):
        transfer_function(fm.C, None, bt, np.zeros(bs.n_vertices))
    with pytest.raises(MapError, match="not the target basis"):
        transfer_function(fm, None, fc.compute_basis(fc.Mesh(np.eye(3), [[0, 1, 2]]), 1), np.zeros(bs.n_vertices))
    with pytest.raises(MapError, match="one value per source vertex"):
        transfer_function(fm, None, None, np.zeros(bs.n_vertices - 1))
    with pytest.raises(MapError, match="NaN"):
        transfer_function(fm, None, None, np.full(bs.n_vertices, np.nan))


def test_segmentation_transfer_recovers_the_labels(bent_pair, bent):
    bs, bt, fm = bent
    v = bent_pair.source.vertices
    # Four segments: bands along the long axis, one of them split left/right; -1 is a segment too.
    z = v[:, 2]
    labels = np.digitize(z, np.quantile(z, [0.3, 0.6])).astype(np.int64)
    labels[(labels == 1) & (v[:, 0] > 0)] = -1
    res = transfer_segmentation(fm, None, None, labels)
    np.testing.assert_array_equal(res.ids, [-1, 0, 1, 2])
    assert res.soft.shape == (bt.n_vertices, 4) and res.labels.shape == (bt.n_vertices,)
    np.testing.assert_array_equal(res.labels, res.ids[np.argmax(res.soft, axis=1)])
    assert np.mean(res.labels == labels[bent_pair.truth]) > 0.95  # measured 0.99
    # The indicators sum to the constant 1; a point map's C sends the constant to the constant.
    assert np.abs(res.soft.sum(axis=1) - 1).max() < 1e-8
    labels_t, soft, ids = transfer_segmentation(fm.C, bs, bt, labels)  # also a plain tuple
    np.testing.assert_array_equal(labels_t, res.labels)
    with pytest.raises(MapError, match="whole numbers"):
        transfer_segmentation(fm, None, None, labels.astype(float))
    with pytest.raises(MapError, match="one per source vertex"):
        transfer_segmentation(fm, None, None, labels[:-1])


def test_coordinates_as_colours(bent_pair, bent):
    bs, bt, fm = bent
    v = bent_pair.source.vertices
    src_col, tgt_col = transfer_coordinates(fm, None, None, v)
    assert src_col.shape == v.shape and tgt_col.shape == (bt.n_vertices, 3)
    np.testing.assert_allclose(src_col.min(axis=0), 0) and np.testing.assert_allclose(src_col.max(axis=0), 1)
    assert tgt_col.min() >= 0 and tgt_col.max() <= 1
    assert np.abs(tgt_col - src_col[bent_pair.truth]).mean() < 0.015  # measured 0.0045
    with pytest.raises(MapError, match="shape"):
        transfer_coordinates(fm, None, None, v[:, :2])


def test_coordinate_colors_are_the_one_colouring_render_uses():
    from fmaps_core import render
    from fmaps_core.maps.transfer import coordinate_colors

    v = np.array([[0.0, 2.0, 5.0], [1.0, 4.0, 5.0], [0.5, 3.0, 5.0]])
    np.testing.assert_allclose(coordinate_colors(v), [[0, 0, 0], [1, 1, 0], [0.5, 0.5, 0]])
    assert render.coordinate_colors is coordinate_colors
