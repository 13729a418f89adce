"""Fixed-radius neighbour pairs against all distances computed directly."""

import numpy as np
import pytest

from fmaps_core.geometry import grid
from fmaps_core.geometry.grid import close_pairs, radius_pairs, runs


def direct(q, p, r):
    d = np.linalg.norm(q[:, None] - p[None], axis=2)
    i, j = np.nonzero(d <= r)
    return i, j, d[i, j]


@pytest.mark.parametrize("brute", [True, False])
@pytest.mark.parametrize("shift", [0.0, 1e4])
def test_radius_pairs_equal_all_distances(monkeypatch, brute, shift):
    if not brute:
        monkeypatch.setattr(grid, "_BRUTE_PAIRS", 0)  # force the grid path
    rng = np.random.default_rng(3)
    q = rng.random((700, 3)) + shift
    p = np.vstack([rng.random((500, 3)) + shift, q[:20] + 1e-3])
    for r in (0.02, 0.1, 0.35):
        got = radius_pairs(q, p, r)
        want = direct(q, p, r)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_allclose(a, b, atol=1e-9)


def test_grid_holds_a_tiny_radius_and_exact_duplicates(monkeypatch):
    monkeypatch.setattr(grid, "_BRUTE_PAIRS", 0)
    rng = np.random.default_rng(4)
    v = rng.random((3000, 3)) * 100.0
    v[10:20] = v[:10]  # exact copies
    v[20:25] = v[:5] + 1e-8  # copies within the welding tolerance (1e-9 of the extent is 1e-7)
    pairs = close_pairs(v, 1e-7)
    want = {(i, i + 10) for i in range(10)} | {(i, i + 20) for i in range(5)} | {(i + 10, i + 20) for i in range(5)}
    assert set(map(tuple, pairs.tolist())) == want
    assert len(close_pairs(v, 0.0)) == 10  # radius 0: exact coincidence only


def test_empty_and_degenerate_inputs():
    z = np.zeros((0, 3))
    for out in (radius_pairs(z, np.ones((4, 3)), 1.0), radius_pairs(np.ones((4, 3)), z, 1.0)):
        assert all(len(a) == 0 for a in out)
    same = np.ones((5, 3))  # zero extent
    assert len(close_pairs(same, 0.0)) == 10


def test_a_radius_past_every_distance_gives_all_pairs(monkeypatch):
    monkeypatch.setattr(grid, "_BRUTE_PAIRS", 0)  # the grid path; its radius squared is past float range
    rng = np.random.default_rng(5)
    q, p = rng.random((30, 3)), rng.random((40, 3))
    i, j, d = radius_pairs(q, p, 1e200)
    assert len(i) == 30 * 40 and np.array_equal(i * 40 + j, np.arange(30 * 40))
    np.testing.assert_allclose(d, np.linalg.norm(q[i] - p[j], axis=1))


def test_runs_lay_index_runs_end_to_end_with_their_owners():
    rows, idx = runs(np.array([7, 8, 9]), np.array([10, 20, 30]), np.array([2, 0, 3]))
    np.testing.assert_array_equal(rows, [7, 7, 9, 9, 9])
    np.testing.assert_array_equal(idx, [10, 11, 30, 31, 32])
    rows, idx = runs(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert rows.shape == idx.shape == (0,)
