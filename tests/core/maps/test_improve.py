"""Improving a given point map (fmaps_core.improve_point_map, §8.1) and `fmaps improve`."""

import contextlib
import io

import numpy as np
import pytest
from scipy.spatial import cKDTree
from shapes import K, tube

import fmaps_core as fc
from fmaps_core import MapError, OptionError, cli, improve_point_map
from fmaps_core.geometry.neighbors import nearest_neighbors
from fmaps_core.maps.improve import _CellIndex


@pytest.fixture(scope="module")
def bent_bases(bent_pair):
    return fc.compute_basis(bent_pair.source, K), fc.compute_basis(bent_pair.target, K)


def noisy(pair, radius, seed):
    """The true map with every match moved to a random source vertex within ``radius`` (x sqrt(area))."""
    src = pair.source
    balls = cKDTree(src.vertices).query_ball_point(src.vertices[pair.truth], radius * np.sqrt(src.area))
    rng = np.random.default_rng(seed)
    return np.array([b[rng.integers(len(b))] for b in balls], dtype=np.int64)


def test_the_truth_stays_the_truth(rigid_pair):
    """On a rigid copy the true map is a fixed point: never worse than the input."""
    bs, bt = (fc.compute_basis(m, K) for m in (rigid_pair.source, rigid_pair.target))
    T = improve_point_map(bs, bt, rigid_pair.truth)
    assert T.shape == rigid_pair.truth.shape and T.dtype == np.int64
    assert rigid_pair.error(T) < 1e-3


@pytest.mark.parametrize("seed", [0, 1])
def test_noisy_input_gets_better(bent_pair, bent_bases, seed):
    bs, bt = bent_bases
    T_in = noisy(bent_pair, 0.08, seed)
    before = bent_pair.error(T_in)
    assert before > 0.03
    after = bent_pair.error(improve_point_map(bs, bt, T_in))
    assert after < 0.25 * before, (before, after)  # measured 0 and 0.008 against 0.047
    # Deterministic: the same input gives the same output.
    np.testing.assert_array_equal(improve_point_map(bs, bt, T_in), improve_point_map(bs, bt, T_in))


def test_a_flipped_region_is_repaired(bilateral_pair, bilateral_bases):
    """A region mapped to its mirror image (one side of the body on the other) is mostly put back."""
    bs, bt = bilateral_bases
    pair = bilateral_pair
    x = pair.source.vertices[pair.truth, 0]
    region = x > np.quantile(x, 0.85)
    T_in = np.where(region, pair.mirror, pair.truth)
    before = pair.error(T_in)
    after = pair.error(improve_point_map(bs, bt, T_in))
    assert after < 0.2 * before, (before, after)  # measured 0 against 0.072


def test_orthonormal_icp_and_no_iterations(bent_pair, bent_bases):
    bs, bt = bent_bases
    T_in = noisy(bent_pair, 0.08, 2)
    before = bent_pair.error(T_in)
    assert bent_pair.error(improve_point_map(bs, bt, T_in, orthonormal=True)) < 0.5 * before  # measured 0.015 / 0.049
    # n_iter=0: projection and back, which already smooths the noise away.
    assert bent_pair.error(improve_point_map(bs, bt, T_in, n_iter=0)) < before


def test_cell_index_finds_the_nearest_points(tubes):
    """The coarse-to-fine search used above 4 x n_centres vertices agrees with the exact one."""
    b = fc.compute_basis(tubes[0], 30).scaled_to_unit_area()
    bt = fc.compute_basis(tubes[1], 30).scaled_to_unit_area()
    C = fc.fmap_from_pointwise(np.arange(bt.n_vertices), b, bt)
    index = _CellIndex(b.evecs, n_centres=300, n_near=8)
    assert not index.exact
    Y = b.evecs @ C.T
    found = index.query(bt.evecs, Y)
    exact = nearest_neighbors(bt.evecs, Y, "brute")
    assert np.mean(found == exact) > 0.9
    # Where they differ, the found point is nearly as near.
    d_found = np.linalg.norm(bt.evecs - Y[found], axis=1)
    d_exact = np.linalg.norm(bt.evecs - Y[exact], axis=1)
    assert np.all(d_found >= d_exact - 1e-5) and np.mean(d_found) < 1.05 * np.mean(d_exact)
    # And the improvement through the index still improves (tube -> bent tube, truth = identity).
    v, _ = tube()
    src = fc.Mesh(v, tubes[0].faces)
    balls = cKDTree(v).query_ball_point(v, 0.15)
    rng = np.random.default_rng(0)
    T_in = np.array([ball[rng.integers(len(ball))] for ball in balls])
    geo = fc.HeatGeodesics(src)
    every = np.arange(0, len(v), 4)
    err = lambda T: fc.geodesic_errors(src, T[every], every, geodesics=geo).mean()  # noqa: E731
    T = improve_point_map(fc.compute_basis(tubes[0], 30), fc.compute_basis(tubes[1], 30), T_in, n_centres=300)
    assert err(T) < 0.6 * err(T_in), (err(T_in), err(T))


def test_bad_input_raises(bent_bases):
    bs, bt = bent_bases
    T = np.zeros(bt.n_vertices, dtype=np.int64)
    with pytest.raises(MapError, match="whole vertex indices"):
        improve_point_map(bs, bt, T.astype(float))
    with pytest.raises(MapError, match="one entry per target vertex"):
        improve_point_map(bs, bt, T[:-1])
    with pytest.raises(MapError, match="outside the source"):
        improve_point_map(bs, bt, T + bs.n_vertices)
    with pytest.raises(OptionError, match="k must be"):
        improve_point_map(bs, bt, T, k=0)
    with pytest.raises(OptionError, match="n_iter"):
        improve_point_map(bs, bt, T, n_iter=-1)
    with pytest.raises(OptionError, match="Basis"):
        improve_point_map(np.eye(3), bt, T)


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def test_cli_improve(tmp_path, bent_pair):
    src, tgt = tmp_path / "source.off", tmp_path / "target.off"
    bent_pair.source.save(src)
    bent_pair.target.save(tgt)
    given, truth, out = tmp_path / "given.txt", tmp_path / "truth.txt", tmp_path / "out" / "improved.txt"
    T_in = noisy(bent_pair, 0.08, 3)
    np.savetxt(given, T_in, fmt="%d")
    np.savetxt(truth, bent_pair.truth, fmt="%d")
    rc, stdout, stderr = _run(["improve", src, tgt, "--map", given, "--out", out, "--k", K, "--jobs", 1, "--truth", truth])
    assert rc == 0, stderr
    T = np.loadtxt(out, dtype=np.int64)
    assert T.shape == T_in.shape and bent_pair.error(T) < 0.6 * bent_pair.error(T_in)
    errors = [float(x) for x in __import__("re").findall(r"map \(x100, normalised by sqrt\(area\)\): mean ([0-9.]+)", stdout)]
    assert len(errors) == 2 and errors[1] < errors[0]

    # Bad input: one line on stderr, exit 2, nothing written.
    bad = tmp_path / "short.txt"
    np.savetxt(bad, T_in[:-5], fmt="%d")
    for argv, message in (
        (["--map", bad], "indices for"),
        (["--map", tmp_path / "missing.txt"], "cannot read point map"),
        (["--map", given, "--k", 0], "k must be"),
    ):
        target_out = tmp_path / "never.txt"
        rc, _, stderr = _run(["improve", src, tgt, "--out", target_out, "--jobs", 1, *argv])
        assert rc == 2 and stderr.startswith("fmaps: error:") and message in stderr and stderr.count("\n") == 1, stderr
        assert not target_out.exists()
