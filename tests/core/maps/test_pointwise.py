"""Point maps <-> functional maps, and the structure of C for isometries (paper §5.1, §6.1)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapes import K

import fmaps_core as fc
from fmaps_core import compute_basis, fmap_from_pointwise, pointwise_from_fmap
from fmaps_core.geometry.neighbors import nearest_neighbors


def band_share(C, width):
    """Share of |C|^2 within |i - j| <= width."""
    i, j = np.indices(C.shape)
    return float((C[np.abs(i - j) <= width] ** 2).sum() / (C**2).sum())


@pytest.fixture(scope="module")
def unit(asym_basis):
    return asym_basis.scaled_to_unit_area()


@pytest.fixture(scope="module")
def strip_bases(strip):
    return [compute_basis(m, 30).scaled_to_unit_area() for m in strip]


@pytest.fixture(scope="module")
def tube_bases(tubes):
    return [compute_basis(m, K).scaled_to_unit_area() for m in tubes]


def test_identity_map_gives_identity_C(unit):
    C = fmap_from_pointwise(np.arange(unit.n_vertices), unit, unit)
    assert C.shape == (K, K)
    np.testing.assert_allclose(C, np.eye(K), atol=1e-10)
    assert fmap_from_pointwise(np.arange(unit.n_vertices), unit, unit, k_source=12, k_target=20).shape == (20, 12)


@pytest.mark.parametrize("k", [6, 20, K])
@pytest.mark.parametrize("method", ["brute", "kdtree", "auto"])
def test_identity_round_trip(unit, k, method):
    idn = np.arange(unit.n_vertices)
    C = fmap_from_pointwise(idn, unit, unit, k, k)
    T = pointwise_from_fmap(C, unit, unit, method=method)
    assert T.shape == idn.shape and T.dtype.kind == "i"
    assert np.mean(T == idn) >= 0.99


def test_round_trip_of_shuffled_rigid_copy(rigid_pair):
    bs, bt = (compute_basis(m, 20).scaled_to_unit_area() for m in (rigid_pair.source, rigid_pair.target))
    C = fmap_from_pointwise(rigid_pair.truth, bs, bt)
    np.testing.assert_array_equal(pointwise_from_fmap(C, bs, bt), rigid_pair.truth)


@settings(max_examples=25)
@given(st.integers(1, 300), st.integers(1, 400), st.integers(1, 24), st.integers(0, 2**32 - 1))
def test_brute_and_kdtree_agree(n_queries, n_points, dim, seed):
    rng = np.random.default_rng(seed)
    X, Y = rng.standard_normal((n_queries, dim)), rng.standard_normal((n_points, dim))
    brute, tree = nearest_neighbors(X, Y, "brute"), nearest_neighbors(X, Y, "kdtree")
    d_brute = np.sum((X - Y[brute]) ** 2, axis=1)
    d_tree = np.sum((X - Y[tree]) ** 2, axis=1)
    # "brute" computes in float32: ties may break differently, but only within its rounding.
    tol = 1e-6 * dim * (np.sum(X**2, axis=1) + np.sum(Y**2, axis=1).max())
    assert np.all(np.abs(d_brute - d_tree) <= tol)


def _clouds(layout, n_queries, n_points, dim, seed):
    rng = np.random.default_rng(seed)
    if layout == "tight and far from 0":  # float32-exact inputs, as a mesh read from a file is
        centre = 20.0 * rng.standard_normal(dim)
        Y = (centre + 0.007 * rng.standard_normal((n_points, dim))).astype(np.float32).astype(float)
        return (centre + 2.0 * rng.standard_normal((n_queries, dim))).astype(np.float32).astype(float), Y
    X, Y = rng.standard_normal((n_queries, dim)), rng.standard_normal((n_points, dim))
    if layout == "duplicates":  # copies of a few points, a little apart, away from 0
        Y = 10.0 + Y[rng.integers(0, max(1, n_points // 40), n_points)] + 1e-4 * rng.standard_normal((n_points, dim))
        X = Y[rng.integers(0, n_points, n_queries)] + 1e-4 * X
    return X, Y


def _assert_nearest(X, Y, found):
    assert found.shape == (len(X),)
    if len(X):
        d_exact = np.min(((X[:, None] - Y[None]) ** 2).sum(axis=2), axis=1)
        d_found = np.sum((X - Y[found]) ** 2, axis=1)
        tol = 1e-6 * X.shape[1] * (np.sum(X**2, axis=1) + np.sum(Y**2, axis=1).max())
        assert np.all(d_found - d_exact <= tol)


@settings(max_examples=40)
@given(st.integers(0, 300), st.integers(1, 400), st.integers(1, 24), st.integers(0, 2**32 - 1),
       st.sampled_from(["gaussian", "tight and far from 0", "duplicates"]))
def test_clusters_find_the_nearest_points(n_queries, n_points, dim, seed, layout):
    # Gaussian points, where the clusters' bounds prune least: the nearest within float32 rounding.
    X, Y = _clouds(layout, n_queries, n_points, dim, seed)
    _assert_nearest(X, Y, nearest_neighbors(X, Y, "clusters"))


@pytest.mark.parametrize("layout", ["tight and far from 0", "duplicates"])
def test_clusters_find_the_nearest_points_where_float32_rounds_coarsely(layout):
    # A tight cloud far from the origin: float32 distances round coarsely against the clusters' radii. Many
    # copies of a few points: a copy may round nearer to another copy than to itself, leaving a cluster empty.
    for seed in range(60):
        X, Y = _clouds(layout, 200, 373 if layout == "tight and far from 0" else 2400, 10, seed)
        _assert_nearest(X, Y, nearest_neighbors(X, Y, "clusters"))


def test_clusters_find_the_nearest_points_of_a_spectral_embedding(unit):
    # A surface's embedding, where the bounds leave a few clusters per query: the same point as one product
    # over all points, or a tie at float32 rounding; and one answer whatever the threads.
    rng = np.random.default_rng(3)
    Y = unit.evecs[:, :K]
    X = Y[rng.integers(0, len(Y), 3000)] + 0.05 * rng.standard_normal((3000, K))
    clusters, brute = nearest_neighbors(X, Y, "clusters"), nearest_neighbors(X, Y, "brute")
    d_c, d_b = (np.sum((X - Y[T]) ** 2, axis=1) for T in (clusters, brute))
    assert np.mean(clusters == brute) > 0.99
    assert np.all(d_c - d_b <= 1e-5 * (1 + d_b))
    np.testing.assert_array_equal(nearest_neighbors(X, Y, "clusters", 2), clusters)


def test_brute_and_kdtree_agree_on_spectral_embedding(bent_pair):
    bs, bt = (compute_basis(m, 30).scaled_to_unit_area() for m in (bent_pair.source, bent_pair.target))
    C = fmap_from_pointwise(bent_pair.truth, bs, bt)
    brute, tree = (pointwise_from_fmap(C, bs, bt, method=m) for m in ("brute", "kdtree"))
    assert np.mean(brute == tree) > 0.99


def test_bad_shapes_raise_map_error(unit):
    n = unit.n_vertices
    with pytest.raises(fc.MapError):
        fmap_from_pointwise(np.arange(n - 1), unit, unit)
    with pytest.raises(fc.MapError):
        fmap_from_pointwise(np.full(n, n), unit, unit)
    with pytest.raises(fc.MapError):
        fmap_from_pointwise(np.full(n, -1), unit, unit)
    with pytest.raises(fc.MapError):
        pointwise_from_fmap(np.eye(K + 1), unit, unit)
    with pytest.raises(fc.MapError):
        nearest_neighbors(np.zeros((3, 2)), np.zeros((4, 3)))
    with pytest.raises(fc.MapError):
        nearest_neighbors(np.zeros((3, 2)), np.zeros((4, 2)), method="ball")


@pytest.mark.parametrize(
    "k_source, k_target, target_k", [(K + 1, None, K), (None, K + 1, K), (K + 5, K + 5, K), (None, 21, 20), (25, 21, 20)]
)
def test_asking_for_more_functions_than_the_bases_hold_raises_map_error(unit, k_source, k_target, target_k):
    """Slicing would silently hand back a smaller C than asked for; target_k is the target basis size."""
    target, idn = unit.truncate(target_k), np.arange(unit.n_vertices)
    with pytest.raises(fc.MapError, match="functions"):
        fmap_from_pointwise(idn, unit, target, k_source=k_source, k_target=k_target)
    assert fmap_from_pointwise(idn, unit, target, k_source=K, k_target=target_k).shape == (target_k, K)


def test_rigid_copy_gives_orthonormal_diagonal_C(rigid_pair):
    bs, bt = (compute_basis(m, 30).scaled_to_unit_area() for m in (rigid_pair.source, rigid_pair.target))
    C = fmap_from_pointwise(rigid_pair.truth, bs, bt)
    np.testing.assert_allclose(C.T @ C, np.eye(30), atol=1e-8)
    np.testing.assert_allclose(np.abs(np.diag(C)), 1.0, atol=1e-8)


def test_rolled_strip_gives_orthonormal_C(strip_bases):
    """Rolling a flat strip onto a cylinder is an isometry: C is orthonormal and diagonal."""
    flat, rolled = strip_bases
    C = fmap_from_pointwise(np.arange(flat.n_vertices), flat, rolled)
    assert np.linalg.norm(C.T @ C - np.eye(30)) / np.sqrt(30) < 2e-3
    assert band_share(C, 0) > 0.99
    np.testing.assert_allclose(rolled.evals, flat.evals, rtol=2e-3, atol=1e-8)


def test_bent_tube_C_is_funnel_shaped(tube_bases):
    """Near-isometry (§5.1): C is concentrated near the diagonal and spreads with frequency."""
    straight, bent = tube_bases
    C = fmap_from_pointwise(np.arange(straight.n_vertices), straight, bent)
    assert band_share(C, 2) > 0.9
    assert band_share(C, 0) < 0.9  # a real deformation: not simply a signed identity
    i, j = np.indices(C.shape)
    off = np.abs(i - j) > 2
    low = (C[:, :10][off[:, :10]] ** 2).sum() / (C[:, :10] ** 2).sum()
    high = (C[:, 10:][off[:, 10:]] ** 2).sum() / (C[:, 10:] ** 2).sum()
    assert low < 0.02 and low < high
    profile = [np.mean(C[np.abs(i - j) == d] ** 2) for d in range(K)]
    assert profile[0] > 10 * max(profile[5:])


def test_bent_tube_C_columns_near_orthonormal(tubes):
    """Mapping 20 source functions into 40 target ones keeps them near orthonormal."""
    straight, bent = (compute_basis(m, K).scaled_to_unit_area() for m in tubes)
    C = fmap_from_pointwise(np.arange(straight.n_vertices), straight, bent, k_source=20, k_target=K)
    G = C.T @ C
    assert np.linalg.norm(G - np.eye(20)) / np.sqrt(20) < 0.12
    assert np.sqrt(np.diag(G)).min() > 0.99


def test_threaded_brute_force_matches_single_thread():
    """Spreading the distance blocks over threads changes nothing in the result."""
    rng = np.random.default_rng(3)
    X, Y = rng.standard_normal((3000, 24)), rng.standard_normal((2500, 24))
    one = nearest_neighbors(X, Y, "brute", n_threads=1)
    np.testing.assert_array_equal(nearest_neighbors(X, Y, "brute", n_threads=2), one)
    np.testing.assert_array_equal(one[:200], np.argmin(((X[:200, None, :] - Y[None]) ** 2).sum(-1), axis=1))
