"""Closest points on triangles (any dimension, broadcast) and the faces around each vertex."""

import numpy as np

from fmaps_core.geometry.triangles import closest_on_triangles, incident_faces


def _brute(p, a, b, c, n=400):
    """Squared distance to a dense sampling of the triangle (an upper bound close to the true one)."""
    s, t = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    keep = s + t <= 1
    s, t = s[keep], t[keep]
    pts = a + s[:, None] * (b - a) + t[:, None] * (c - a)
    return ((pts - p) ** 2).sum(axis=1).min()


def test_closest_point_matches_a_dense_sampling_in_3d_and_higher_dimensions():
    rng = np.random.default_rng(0)
    for d in (3, 7):
        p, a, b, c = rng.normal(size=(4, 40, d))
        bary, d2 = closest_on_triangles(p, a, b, c)
        assert bary.shape == (40, 3) and d2.shape == (40,)
        assert np.all(bary >= 0) and np.allclose(bary.sum(axis=1), 1.0)
        q = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
        np.testing.assert_allclose(((q - p) ** 2).sum(axis=1), d2, atol=1e-12)
        brute = np.array([_brute(*x) for x in zip(p, a, b, c, strict=True)])
        assert np.all(d2 <= brute + 1e-12) and np.all(brute - d2 < 1e-2 * (1 + brute))


def test_inside_edge_vertex_and_degenerate_cases():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    p = np.array([[0.25, 0.25, 2.0], [2.0, 2.0, 0.0], [-1.0, -1.0, 0.0], [0.5, -1.0, 0.0]])
    bary, d2 = closest_on_triangles(p, a, b, c)
    np.testing.assert_allclose(bary, [[0.5, 0.25, 0.25], [0, 0.5, 0.5], [1, 0, 0], [0.5, 0.5, 0]], atol=1e-12)
    np.testing.assert_allclose(d2, [4.0, 4.5, 2.0, 1.0], atol=1e-12)
    # Collinear or coincident corners: the closest point of the segment (or the point), still convex weights.
    bary, d2 = closest_on_triangles(np.array([[0.5, 1.0, 0.0], [3.0, 0, 0]]), a, b, np.array([2.0, 0, 0]))
    assert np.all(bary >= 0) and np.allclose(bary.sum(axis=1), 1.0)
    np.testing.assert_allclose(d2, [1.0, 1.0], atol=1e-12)
    bary, d2 = closest_on_triangles(np.array([1.0, 1.0, 1.0]), a, a, a)
    np.testing.assert_allclose(d2, 3.0)
    np.testing.assert_allclose(bary.sum(), 1.0)


def test_broadcasting_one_point_against_several_triangles():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(5, 1, 3))
    tri = rng.normal(size=(5, 4, 3, 3))
    bary, d2 = closest_on_triangles(p, tri[:, :, 0], tri[:, :, 1], tri[:, :, 2])
    assert bary.shape == (5, 4, 3) and d2.shape == (5, 4)
    flat = closest_on_triangles(np.repeat(p, 4, axis=1).reshape(-1, 3), *(tri[:, :, j].reshape(-1, 3) for j in range(3)))
    np.testing.assert_allclose(d2.ravel(), flat[1])


def test_incident_faces():
    faces = np.array([[0, 1, 2], [0, 2, 3], [3, 2, 4]])
    offsets, ids = incident_faces(faces, 6)
    got = [sorted(ids[offsets[v]:offsets[v + 1]].tolist()) for v in range(6)]
    assert got == [[0, 1], [0], [0, 1, 2], [1, 2], [2], []]
