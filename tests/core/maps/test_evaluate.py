"""Heat-method geodesics, geodesic errors of point maps and the cumulative error curve."""

import numpy as np
import pytest

import fmaps_core as fc
from fmaps_core import HeatGeodesics, cumulative_curve, geodesic_errors

RADIUS = 2.0


@pytest.fixture(scope="module")
def sphere_geodesics(sphere):
    return HeatGeodesics(sphere)


def great_circle(sphere, i):
    v = sphere.vertices
    return RADIUS * np.arccos(np.clip(v @ v[i] / RADIUS**2, -1.0, 1.0))


def test_sphere_distances_match_great_circles(sphere, sphere_geodesics):
    sources = [0, 100, 1234, 2561]
    D = sphere_geodesics.distances(sources)
    assert D.shape == (sphere.n_vertices, 4)
    for j, i in enumerate(sources):
        true = great_circle(sphere, i)
        assert D[i, j] == 0.0 and np.all(D[:, j] >= 0)
        assert np.abs(D[:, j] - true).max() < 0.025 * np.pi * RADIUS  # measured 1%
        far = true > 0.1 * RADIUS
        assert np.mean(np.abs(D[far, j] - true[far]) / true[far]) < 0.025  # measured 1%
        assert abs(D[:, j].max() - np.pi * RADIUS) < 0.03 * np.pi * RADIUS


def test_distances_are_nearly_symmetric(sphere_geodesics):
    idx = np.arange(0, 2562, 97)
    D = sphere_geodesics.distances(idx)[idx]
    assert np.abs(D - D.T).max() < 0.03 * np.pi * RADIUS


def test_pairs_match_distances(sphere, sphere_geodesics):
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 40, 80), rng.integers(0, sphere.n_vertices, 80)
    d = sphere_geodesics.pairs(a, b, block=7)
    uniq = np.unique(a)
    expected = sphere_geodesics.distances(uniq)[b, np.searchsorted(uniq, a)]
    np.testing.assert_allclose(d, expected, rtol=1e-8, atol=1e-10)


def test_geodesic_errors_identity_and_normalisation(sphere, sphere_geodesics):
    idn = np.arange(sphere.n_vertices)
    some = idn[::25]
    np.testing.assert_array_equal(geodesic_errors(sphere, some, some, geodesics=sphere_geodesics), 0.0)
    antipode = np.argmin(sphere.vertices[:50] @ sphere.vertices.T, axis=1)
    raw = geodesic_errors(sphere, antipode, idn[:50], normalize=False, geodesics=sphere_geodesics)
    np.testing.assert_allclose(raw, np.pi * RADIUS, rtol=0.03)
    norm = geodesic_errors(sphere, antipode, idn[:50], geodesics=sphere_geodesics)
    np.testing.assert_allclose(norm, raw / np.sqrt(sphere.area))
    np.testing.assert_allclose(geodesic_errors(sphere, antipode, idn[:50]), norm)


def test_geodesic_errors_bad_input(sphere, sphere_geodesics):
    n = sphere.n_vertices
    with pytest.raises(fc.MapError):
        geodesic_errors(sphere, np.arange(3), np.arange(4), geodesics=sphere_geodesics)
    with pytest.raises(fc.MapError, match="predicted"):
        geodesic_errors(sphere, [n], [0], geodesics=sphere_geodesics)
    with pytest.raises(fc.MapError, match="true"):
        geodesic_errors(sphere, [0], [-1], geodesics=sphere_geodesics)


def test_cumulative_curve():
    errors = np.random.default_rng(1).exponential(0.05, 500)
    t, share = cumulative_curve(errors)
    assert t.shape == share.shape == (51,)
    assert t[0] == 0.0 and np.isclose(t[-1], 0.25)
    assert np.all(np.diff(share) >= 0) and np.all((share >= 0) & (share <= 1))
    t, share = cumulative_curve(errors, np.linspace(0, errors.max(), 20))
    assert share[-1] == 1.0 and np.all(np.diff(share) >= 0)
    assert np.isclose(share[10], np.mean(errors <= t[10]))
    assert cumulative_curve(np.zeros(10))[1][0] == 1.0
