"""The quality verdict and per-vertex confidence of a map (fmaps_core/matching/quality.py), on generated shapes."""

import numpy as np
import pytest
from shapes import K, bend_z, creature, icosphere, known_map, rotation, tube

import fmaps_core as fc
from fmaps_core import cli
from fmaps_core.matching.bases import match_bases
from fmaps_core.matching.quality import assess, attach


def _fmap(T, bs, bt):
    """C of a point map: the target coefficients of the pulled-back source eigenfunctions."""
    return bt.evecs.T @ (bt.mass[:, None] * bs.evecs[T])


@pytest.fixture(scope="module")
def pair():
    """A bumpy asymmetric shape (2562 vertices) and a bent, rotated, shuffled copy, with unit-area bases."""
    source = creature(symmetric=False, subdivisions=4)
    p = known_map(source, bend_z(source.vertices, 3.0) @ rotation([0.3, 0.6, 0.9]).T + [0.3, -1.0, 2.0], seed=2)
    bs, bt = match_bases(p.source, p.target, K)
    return p, bs, bt


def _assess(pair_, T, target=None):
    p, bs, bt = pair_
    target = p.target if target is None else target
    bt_ = bt if target is p.target else match_bases(p.source, target, K)[1]
    return assess(p.source, target, _fmap(T, bs, bt_), T, bs, bt_)


def test_true_map_is_good_with_high_confidence(pair):
    quality, confidence = _assess(pair, pair[0].truth)
    assert quality["verdict"] == "good", quality["reasons"]
    assert confidence.shape == (pair[0].target.n_vertices,) and confidence.dtype == float
    assert confidence.min() >= 0.0 and confidence.max() <= 1.0
    assert confidence.mean() > 0.85


def test_random_point_map_is_not_good(pair):
    T = np.random.default_rng(0).permutation(pair[0].source.n_vertices)
    quality, confidence = _assess(pair, T)
    assert quality["verdict"] == "failed"
    assert confidence.mean() < 0.3


def test_mirrored_map_is_not_good():
    """A left/right mirrored map of a mirror-symmetric shape is an isometry, but reverses orientation."""
    source = creature(symmetric=True, subdivisions=4)
    p = known_map(source, bend_z(source.vertices, 3.0), seed=3)
    bs, bt = match_bases(p.source, p.target, K)
    quality, _ = assess(p.source, p.target, _fmap(p.mirror, bs, bt), p.mirror, bs, bt)
    assert quality["verdict"] != "good"
    assert quality["orientation"] < 0
    wanted, _ = assess(p.source, p.target, _fmap(p.mirror, bs, bt), p.mirror, bs, bt, orientation="reversing")
    assert wanted["orientation"] > 0


def test_unrelated_shapes_are_not_good():
    """A sphere matched onto a long bent tube: whatever map the pipeline finds, it is not trusted."""
    v, f = tube(n_around=24, n_along=80, length=6.0)
    result = fc.match(icosphere(3), fc.Mesh(bend_z(v, 2.0), f), k=30)
    assert result.info["quality"]["verdict"] != "good"
    assert result.info["quality"]["reasons"]
    assert result.confidence.shape == (len(v),)


def test_torn_region_has_low_confidence_there_only(pair):
    p, _, _ = pair
    x = p.target.vertices
    scale = np.sqrt(p.target.area)
    a = int(np.argmax(x[:, 0]))
    b = int(np.argmax(np.linalg.norm(x - x[a], axis=1)))  # the far end of the shape
    d_a = np.linalg.norm(x - x[a], axis=1)
    patch = d_a < 0.12 * scale
    T = p.truth.copy()
    far = np.argsort(np.linalg.norm(x - x[b], axis=1))[: patch.sum()]
    T[np.flatnonzero(patch)[np.argsort(d_a[patch])]] = p.truth[far]  # the patch sent onto a far patch
    quality, confidence = _assess(pair, T)
    assert confidence[patch].mean() < 0.4
    assert confidence[d_a > 0.35 * scale].mean() > 0.8
    assert quality["low_confidence_share"] > 0.5 * patch.mean()  # the patch, about 5% of the area, counts
    assert quality["tear"] > 0


def test_confidence_invariant_to_rigid_motion_and_scale(pair):
    p, _, _ = pair
    q0, c0 = _assess(pair, p.truth)
    moved = fc.Mesh(p.target.vertices @ rotation([1.0, -0.4, 2.0]).T * 7.5 + [10.0, -3.0, 4.0], p.target.faces)
    q1, c1 = _assess(pair, p.truth, target=moved)
    assert q1["verdict"] == q0["verdict"]
    assert np.abs(c1 - c0).max() < 0.05
    for key in ("height_misfit", "descriptor_misfit", "tear", "coverage", "orientation"):
        assert q1[key] == pytest.approx(q0[key], abs=0.05)


def test_multipart_target_gets_confidence_on_every_vertex():
    """A body with a small sphere beside it goes part by part; the sphere takes the body's nearby confidence."""
    body = creature(symmetric=False)
    ball = icosphere(1, radius=0.1)
    v = np.vstack([body.vertices, ball.vertices + [0.0, 0.0, 2.0]])
    f = np.vstack([body.faces, ball.faces + body.n_vertices])
    result = fc.match(body, fc.Mesh(v, f), k=30)
    assert result.confidence.shape == (len(v),)
    assert np.isfinite(result.confidence).all() and result.confidence.min() >= 0 and result.confidence.max() <= 1
    assert result.info["quality"]["verdict"] in ("good", "doubtful", "failed")


def test_save_load_keeps_confidence_and_verdict(pair, tmp_path):
    p, bs, bt = pair
    m = attach(fc.Match(_fmap(p.truth, bs, bt), p.truth, bs, bt), p.source, p.target)
    m.save(tmp_path / "m.npz")
    back = fc.Match.load(tmp_path / "m.npz")
    np.testing.assert_allclose(back.confidence, m.confidence)
    assert back.info["quality"]["verdict"] == m.info["quality"]["verdict"]
    assert back.info["quality"]["reasons"] == m.info["quality"]["reasons"]


def test_load_tolerates_files_without_confidence(pair, tmp_path):
    p, _, _ = pair
    fc.Match(np.eye(3), p.truth).save(tmp_path / "old.npz")
    assert fc.Match.load(tmp_path / "old.npz").confidence is None


def test_require_good_exits_3_and_writes_nothing(tmp_path, capsys):
    v, f = tube(n_around=24, n_along=80, length=6.0)
    icosphere(3).save(tmp_path / "sphere.off")
    fc.Mesh(bend_z(v, 2.0), f).save(tmp_path / "tube.off")
    out, points = tmp_path / "m.npz", tmp_path / "T.txt"
    rc = cli.main(["match", str(tmp_path / "sphere.off"), str(tmp_path / "tube.off"), "--out", str(out),
                   "--point-map", str(points), "--k", "30", "--jobs", "1", "--require-good"])
    printed = capsys.readouterr().out
    assert rc == 3
    assert not out.exists() and not points.exists()
    assert next(line for line in printed.splitlines() if line.startswith("quality: ")).split()[1] in ("doubtful", "failed")


def test_height_balls_hold_enough_vertices_of_the_coarser_mesh():
    """On a fine mesh the radii stay as stated; on a coarse one they grow so a ball holds BALL_VERTICES vertices."""
    from fmaps_core.matching.quality import BALL_VERTICES, HEIGHT_RADII, height_radii

    assert height_radii(8000) == HEIGHT_RADII
    coarse = height_radii(1500)
    assert all(r >= h for r, h in zip(coarse, HEIGHT_RADII, strict=True))
    assert np.isclose(np.pi * coarse[0] ** 2 * 1500, BALL_VERTICES)


@pytest.mark.parametrize("k", [30, 100])
def test_a_right_map_between_two_coarse_meshings_is_good(k):
    """Two meshings of one coarse surface (1500 and 1700 vertices): the true map is judged good, not doubtful
    for heights or (at k=100) high eigenfunctions that only the meshing changes."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "sample_scenes"))
    from make_pair import make_pair

    source, target, truth = make_pair(1500, 1700, bend=0.2)[:3]
    m = fc.match(source, target, k=k)
    assert 100 * fc.geodesic_errors(source, m.target_to_source, truth).mean() < 5
    assert m.info["quality"]["verdict"] == "good", m.info["quality"]["reasons"]


def test_a_map_with_a_rival_is_at_best_doubtful(pair):
    """When the match left a turned map the returned one does not beat on every compared figure, the verdict says so."""
    p, bs, bt = pair
    C = _fmap(p.truth, bs, bt)
    plain = attach(fc.Match(C, p.truth, bs, bt, info={"rival": None}), p.source, p.target)
    assert plain.info["quality"]["verdict"] == "good", plain.info["quality"]["reasons"]
    rival = {"start": "rigid alignment 1", "figures": {"height_misfit": 0.57, "descriptor_misfit": 0.2, "orientation": 0.9},
             "chosen_figures": {"height_misfit": 0.54, "descriptor_misfit": 0.21, "orientation": 0.95}}
    doubted = attach(fc.Match(C, p.truth, bs, bt, info={"rival": rival}), p.source, p.target)
    quality = doubted.info["quality"]
    assert quality["verdict"] == "doubtful"
    # Only the figure the rival is as good by is named.
    assert any("rigid alignment 1" in r and "descriptor misfit 0.20 against 0.21" in r and "height" not in r
               for r in quality["reasons"])
    assert np.array_equal(doubted.confidence, plain.confidence)  # the per-vertex figures are the map's own


def test_beats_is_dominance_on_the_compared_figures():
    from fmaps_core.matching.quality import beats

    good = {"height_misfit": 0.3, "descriptor_misfit": 0.1, "orientation": 0.9, "tear": 0.5}
    assert beats(good, {"height_misfit": 0.31, "descriptor_misfit": 0.11, "orientation": 0.89, "tear": 0.0})
    assert not beats(good, {"height_misfit": 0.31, "descriptor_misfit": 0.11, "orientation": 0.91})  # orientation
    assert not beats(good, {"height_misfit": 0.29, "descriptor_misfit": 0.11, "orientation": 0.89})  # heights
    assert beats(good, {"height_misfit": 0.31, "descriptor_misfit": 0.1, "orientation": 0.9})  # ties tell neither way
    assert not beats(good, dict(good))  # but one figure must be better


def test_a_rival_is_an_alternative_neither_failed_nor_beaten():
    """Judge.rival skips alternatives the verdict fails by their own figures and those the chosen map beats."""
    from types import SimpleNamespace

    from fmaps_core.matching.quality import Judge

    figures = {"chosen": {"height_misfit": 0.40, "descriptor_misfit": 0.10, "orientation": 0.95},
               "beaten": {"height_misfit": 0.45, "descriptor_misfit": 0.12, "orientation": 0.90},
               "mirrored": {"height_misfit": 0.38, "descriptor_misfit": 0.10, "orientation": -0.10},
               "turned": {"height_misfit": 0.39, "descriptor_misfit": 0.11, "orientation": 0.85}}
    judge = SimpleNamespace(figures=lambda C, T: figures[C])
    maps = [(name, name, None) for name in ("beaten", "mirrored", "turned")]
    rival = Judge.rival(judge, ("chosen", None), maps)
    assert rival == {"start": "turned", "figures": figures["turned"], "chosen_figures": figures["chosen"]}
    assert Judge.rival(judge, ("chosen", None), maps[:2]) is None  # beaten; mirrored, failed by its orientation


def test_the_judge_finds_the_rival_the_true_map_does_not_beat(pair):
    """The true map beats a blurred copy of itself that is good by its own figures; an alternative as good is a rival."""
    import scipy.sparse as sp

    from fmaps_core.matching.quality import Judge, verdict

    p, bs, bt = pair
    judge = Judge(p.source, p.target, bs, bt)
    truth = (_fmap(p.truth, bs, bt), p.truth)
    # Each target vertex sent to a random neighbour of its true image: a right map, less precise.
    edges = p.source.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    ring = sp.csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(p.source.n_vertices,) * 2)
    rng = np.random.default_rng(1)
    blurred = np.array([rng.choice(ring.indices[ring.indptr[t]:ring.indptr[t + 1]]) for t in p.truth])
    alternative = ("blurred", _fmap(blurred, bs, bt), blurred)
    assert verdict(judge.figures(*alternative[1:]))["verdict"] == "good"
    assert judge.rival(truth, [alternative]) is None
    rival = judge.rival(truth, [alternative, ("the same map", *truth)])
    assert rival["start"] == "the same map" and rival["figures"] == rival["chosen_figures"]
    assert set(rival["figures"]) == {"height_misfit", "descriptor_misfit", "orientation"}


def test_the_pipeline_hands_the_unsettled_maps_to_the_judge_and_the_rival_to_the_verdict(pair):
    """pipeline._rival names the unsettled map by its start; attach then words it, as a real match would."""
    from types import SimpleNamespace

    from fmaps_core.matching.options import MatchOptions
    from fmaps_core.matching.pipeline import _rival

    p, bs, bt = pair
    truth = _fmap(p.truth, bs, bt)
    maps = [(0.3, {"start": "rigid alignment 0"}, truth, p.truth), (0.31, {"start": "sign-flip start 2"}, truth, p.truth)]
    sd = SimpleNamespace(bs=bs, bt=bt)
    assert _rival(p.source, p.target, sd, MatchOptions(), {"maps": maps, "index": 0, "unsettled": []}) is None
    rival = _rival(p.source, p.target, sd, MatchOptions(), {"maps": maps, "index": 0, "unsettled": [1]})
    assert rival["start"] == "sign-flip start 2"
    quality = attach(fc.Match(truth, p.truth, bs, bt, info={"rival": rival}), p.source, p.target).info["quality"]
    assert quality["verdict"] == "doubtful" and any("sign-flip start 2" in r for r in quality["reasons"])


def test_one_judge_scores_several_maps_as_assess_does(pair):
    """A Judge gives each map the figures assess gives it; its per-mesh functions are kept on the bases."""
    from fmaps_core.matching.quality import Judge

    p, bs, bt = pair
    shuffled = np.random.default_rng(3).permutation(p.truth)
    judge = Judge(p.source, p.target, bs, bt)
    for T in (p.truth, shuffled):
        quality, _ = assess(p.source, p.target, _fmap(T, bs, bt), T, bs, bt)
        figures = judge.figures(_fmap(T, bs, bt), T)
        assert all(np.isclose(figures[key], quality[key]) for key in figures)
    right, wrong = judge.figures(_fmap(p.truth, bs, bt), p.truth), judge.figures(_fmap(shuffled, bs, bt), shuffled)
    assert wrong["descriptor_misfit"] > 3 * right["descriptor_misfit"] and wrong["tear"] > 3 * right["tear"]
    assert Judge(p.source, p.target, bs, bt).Hs is judge.Hs  # computed once per basis


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_the_meshes_functions_in_two_processes_give_the_same_verdict(pair, monkeypatch):
    """With n_jobs=2 each mesh's judge functions come from its own process: the same figures and confidence."""
    from fmaps_core import parallel
    from fmaps_core.matching import quality

    monkeypatch.setattr(parallel, "_can_fork", lambda: True)  # pytest's worker runs threads: fork anyway
    spread = []
    monkeypatch.setattr(quality, "fork_map", lambda fn, items, n_jobs: (
        spread.append(parallel.n_processes(n_jobs, len(items))), parallel.fork_map(fn, items, n_jobs))[1])
    p, bs, bt = pair
    results = []
    for n_jobs in (1, 2):
        for b in (bs, bt):
            for key in [key for key in b._cache if key[0] == "quality"]:
                del b._cache[key]
        results.append(assess(p.source, p.target, _fmap(p.truth, bs, bt), p.truth, bs, bt, n_jobs=n_jobs))
    (q1, c1), (q2, c2) = results
    assert spread == [1, 2]
    assert q1 == q2 and np.array_equal(c1, c2)


def test_a_larger_basis_judges_the_same_map_alike(pair):
    """The signature is compared in the first WKS_K functions: a k_precise-size basis gives the map the same misfit."""
    from fmaps_core.matching.quality import WKS_K

    p, _, _ = pair
    big_s, big_t = match_bases(p.source, p.target, WKS_K + 30)
    small_s, small_t = big_s.truncate(WKS_K), big_t.truncate(WKS_K)
    T = p.truth
    big = assess(p.source, p.target, _fmap(T, big_s, big_t), T, big_s, big_t)[0]
    small = assess(p.source, p.target, _fmap(T, small_s, small_t), T, small_s, small_t)[0]
    assert np.isclose(big["descriptor_misfit"], small["descriptor_misfit"], rtol=1e-9)
    assert big["verdict"] == small["verdict"] == "good"
