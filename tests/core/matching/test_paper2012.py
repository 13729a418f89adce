"""The paper's segment-based pipeline (fmaps_core.paper2012, §7.1) and match(method="paper2012")."""

import numpy as np
import pytest
from shapes import bend_z, known_map, protrusion_body, rotation

import fmaps_core as fc
from fmaps_core import Match, OptionError, cli, match
from fmaps_core.matching import paper2012 as p12

K = 40
GOOD = 0.06  # mean geodesic error / sqrt(area) of a correct map (measured 0.028 on the bent pair)


@pytest.fixture(scope="module")
def body_pair():
    """Asymmetric 5-protrusion body and a bent, rotated, scaled, vertex-shuffled copy."""
    source = protrusion_body(5)
    return known_map(source, 2.0 * bend_z(source.vertices, 3.0) @ rotation([0.3, 0.6, 0.9]).T + [0.3, -1.0, 2.0], seed=4)


@pytest.fixture(scope="module")
def body_bases(body_pair):
    return fc.compute_basis(body_pair.source, K), fc.compute_basis(body_pair.target, K)


@pytest.fixture(scope="module")
def result(body_pair, body_bases):
    bs, bt = body_bases
    return match(body_pair.source, body_pair.target, k=K, method="paper2012", source_basis=bs, target_basis=bt)


def test_recovers_known_map(body_pair, result):
    assert isinstance(result, Match)
    assert result.C.shape == (K, K)
    assert result.target_to_source.shape == (body_pair.target.n_vertices,)
    assert body_pair.error(result.target_to_source) < GOOD
    np.testing.assert_allclose(result.C.T @ result.C, np.eye(K), atol=1e-8)  # ICP keeps C orthonormal
    assert {"basis", "segments", "solve", "refine", "total"} <= set(result.timings)
    assert result.info["method"] == "paper2012" and result.source_basis.k == K


def test_segment_pairs_used_are_true(body_pair, result):
    """Every segment pair the solve used matches the segment holding the source seed's true image."""
    inverse = np.argsort(body_pair.truth)  # source vertex -> its target vertex
    bs, bt = result.source_basis, result.target_basis
    seg_s = fc.segment(body_pair.source, basis=bs)
    seg_t = fc.segment(body_pair.target, basis=bt)
    assert result.info["source_segments"] == seg_s.n_segments == 5
    pairs = result.info["segment_pairs"]
    assert len(pairs) == 5
    for i, j in pairs:
        assert seg_t.labels[inverse[seg_s.seeds[i]]] == j


def test_exact_copy_is_recovered_exactly(body_pair):
    """Rigid motion and vertex shuffling only: the pipeline is intrinsic, so the map is exact."""
    source = body_pair.source
    pair = known_map(source, source.vertices @ rotation([1.0, -0.2, 0.4]).T * 0.3, seed=5)
    m = match(pair.source, pair.target, k=K, method="paper2012")
    assert pair.error(m.target_to_source) < 1e-3


def test_segment_descriptors_share_of_each_energy(body_pair, body_bases):
    bs = body_bases[0]
    seg = fc.segment(body_pair.source, basis=bs)
    total = p12.segment_descriptors(seg, bs, kind="sum")
    np.testing.assert_allclose(total.sum(axis=0), 1.0, rtol=1e-8)  # each WKS energy integrates to 1
    mean = p12.segment_descriptors(seg, bs, kind="mean")
    np.testing.assert_allclose(mean * np.array(seg.info["area_fractions"])[:, None], total, rtol=1e-8)
    with pytest.raises(OptionError):
        p12.segment_descriptors(seg, bs, kind="median")


def test_segment_pairs_find_a_permutation_and_keep_near_ties():
    rng = np.random.default_rng(0)
    d_s = rng.uniform(0.1, 1.0, (5, 8))
    perm = np.array([3, 0, 4, 1, 2])
    d_t = np.empty_like(d_s)
    d_t[perm] = d_s * rng.uniform(0.97, 1.03, d_s.shape)  # source segment i is target segment perm[i]
    pairs = p12.segment_pairs(d_s, d_t, ratio=0.0)
    assert sorted((i, j) for i, j, _ in pairs) == [(i, int(perm[i])) for i in range(5)]
    twin = np.vstack([d_t, d_t[perm[0]] * 1.001])  # a near copy of source 0's partner (a left/right pair)
    pairs = p12.segment_pairs(d_s, twin, ratio=0.5)
    assert {(0, int(perm[0])), (0, 5)} <= {(i, j) for i, j, _ in pairs}


def test_unknown_method_lists_the_valid_ones(body_pair):
    with pytest.raises(OptionError, match="'default', 'paper2012'"):
        match(body_pair.source, body_pair.target, method="paper2013")


def test_cli_method_option(tmp_path, body_pair):
    src, tgt = tmp_path / "s.off", tmp_path / "t.off"
    body_pair.source.save(src)
    body_pair.target.save(tgt)
    out = tmp_path / "m.npz"
    assert cli.main(["match", str(src), str(tgt), "--out", str(out), "--k", str(K), "--method", "paper2012", "--jobs", "1"]) == 0
    m = Match.load(out)
    assert m.info["method"] == "paper2012"
    assert body_pair.error(m.target_to_source) < GOOD


def test_landmarks_are_refused_not_ignored(body_pair):
    with pytest.raises(OptionError, match="landmarks"):
        match(body_pair.source, body_pair.target, method="paper2012", landmarks=[(0, 0)])
