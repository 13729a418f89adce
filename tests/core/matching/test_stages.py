"""Each stage of the direct pipeline on its own, on the bilateral creature with its known map and mirror."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
from shapes import K, grid

from fmaps_core import MatchOptions, fmap_from_pointwise, pointwise_from_fmap
from fmaps_core.matching import candidates, refinement, selection, sides, verification

OPTIONS = MatchOptions.from_keywords(k=K, k_init=20, denoise=0)


@pytest.fixture(scope="module")
def stage_sides(bilateral_pair, bilateral_bases):
    return sides.sides(bilateral_pair.source, bilateral_pair.target, OPTIONS, None, None, *bilateral_bases)


@pytest.fixture(scope="module")
def samples(stage_sides):
    return candidates.sample_vertices(stage_sides.bs, stage_sides.bt)


@pytest.fixture(scope="module")
def starts(bilateral_pair, stage_sides, samples):
    return candidates.candidate_starts(bilateral_pair.source, bilateral_pair.target, stage_sides, OPTIONS, samples)


@pytest.fixture(scope="module")
def scored(bilateral_pair, stage_sides, starts, samples):
    return selection.scored_candidates(bilateral_pair.source, bilateral_pair.target, stage_sides, starts, OPTIONS, samples)


def true_fmap(sd, T, k):
    return fmap_from_pointwise(T, sd.bs, sd.bt, k, k)


def turned(pair):
    """The known map composed with a turn of the source by 180 degrees about its long axis (front to back,
    keeping the orientation): a wrong map the orientation criteria cannot see."""
    src = pair.source.vertices
    return cKDTree(src).query(src * [-1, -1, 1])[1][pair.truth]


def test_sides_are_unit_area_with_matching_descriptors(bilateral_pair, stage_sides):
    sd = stage_sides
    assert sd.k == K and sd.k_inits == [20] and sd.k_top == 20 and sd.k_select == K and sd.k_orient == 30
    assert np.isclose(sd.bs.mass.sum(), 1.0) and np.isclose(sd.bt.mass.sum(), 1.0)
    assert sd.Ds.shape[1] == sd.Dt.shape[1] == sd.n_plain  # no landmarks or regions
    assert sd.A.shape == sd.B.shape == (20, sd.Ds.shape[1])
    # The descriptors are intrinsic (and the heights rigid-invariant): the truth carries them over.
    truth = bilateral_pair.truth
    misfit = np.linalg.norm(sd.Dt - sd.Ds[truth]) / np.linalg.norm(sd.Dt)
    unrelated = np.linalg.norm(sd.Dt - sd.Ds[np.random.default_rng(0).permutation(truth)]) / np.linalg.norm(sd.Dt)
    assert misfit < 0.3 * unrelated
    assert sd.score_s.shape[1:] == (sd.k_orient, sd.k_orient) and sd.orient_s.shape[0] == sd.Ds.shape[1]


def test_landmarks_add_functions_and_are_checked(bilateral_pair, bilateral_bases):
    lm = sides.landmark_pairs([(0, int(np.argsort(bilateral_pair.truth)[0]))], 642, 642)
    sd = sides.sides(bilateral_pair.source, bilateral_pair.target, OPTIONS, lm, None, *bilateral_bases)
    assert sd.Ds.shape[1] == sd.n_plain + 1
    assert sides.landmark_pairs([], 642, 642) is None
    with pytest.raises(Exception, match="outside"):
        sides.landmark_pairs([(0, 642)], 642, 642)


def test_sizes_never_exceed_k():
    assert sides.sizes(100, [20], 50) == ([20], 20, 50, 30)
    assert sides.sizes(30, [10, 40], 50) == ([10, 30], 30, 30, 30)


def test_candidates_hold_a_start_near_the_known_map_and_one_near_its_mirror(bilateral_pair, stage_sides, starts):
    """The starts cover both orientations: the point map of one is close to the truth, another's to the mirror."""
    labels = [label for label, _ in starts]
    assert labels[:2] == ["energy solve k=20, orientation +1", "energy solve k=20, orientation -1"]
    assert sum(lb.startswith("sign-flip") for lb in labels) == 8 and sum(lb.startswith("rigid") for lb in labels) == 2
    assert all(C0.shape == (20, 20) for _, C0 in starts)

    errors = [(bilateral_pair.error(T), bilateral_pair.error(T, bilateral_pair.mirror))
              for T in (pointwise_from_fmap(C0, stage_sides.bs, stage_sides.bt) for _, C0 in starts)]
    # The solve for the preserving orientation is near the known map, the reversing one near its mirror.
    assert errors[0][0] < 0.06 < 0.15 < errors[0][1]
    assert errors[1][1] < 0.06 < 0.15 < errors[1][0]
    assert min(e[0] for e in errors[2:]) < 0.06  # and some sign-flip or rigid start reaches it too


def test_sign_candidates_start_with_the_best_fitting_diagonal():
    A = np.diag([1.0, -2.0, 3.0])
    Cs = candidates.sign_candidates(A, A * [[1.0], [-1.0], [1.0]], 3, 2)
    np.testing.assert_array_equal(Cs[0], np.diag([1.0, -1.0, 1.0]))
    assert len(Cs) == 2


def test_selection_picks_the_known_map_over_its_mirror(bilateral_pair, stage_sides, scored):
    chosen = min(scored, key=lambda c: c["score"])
    T = pointwise_from_fmap(chosen["C"], stage_sides.bs, stage_sides.bt)
    assert bilateral_pair.error(T) < 0.1 < bilateral_pair.error(T, bilateral_pair.mirror)
    assert chosen["orientation_residual"] < 1.0
    mirrors = [c for c in scored if c["orientation_residual"] > 1.0]
    assert mirrors and min(c["score"] for c in mirrors) > chosen["score"]
    assert all(c["C"].shape == (K, K) and c["images"].shape == (642, 3) for c in scored)


def test_orientation_residual_and_penalty():
    rng = np.random.default_rng(0)
    op = rng.normal(size=(5, 5))
    op = op - op.T  # an orientation operator is antisymmetric
    assert selection.orientation_residual(np.eye(5), op, op) == 0.0
    assert np.isclose(selection.orientation_residual(np.eye(5), op, -op), 2.0)
    c = {"orientation_residual": 0.4}
    assert selection.orientation_penalty(c, 1.0, 0.5) == 0.2 and selection.orientation_penalty(c, 0.0, 0.5) == 0.0
    assert np.isclose(selection.orientation_penalty(c, -1.0, 0.5), 0.8)


def test_verification_keeps_a_right_map_against_a_front_back_turn(bilateral_pair, stage_sides):
    """Refined to k, the truth preserves fine heights clearly better than the turned map: it is kept when
    it is the pick, and it replaces the turned map when that is the pick."""
    src, tgt, sd = bilateral_pair.source, bilateral_pair.target, stage_sides
    right = {"start": "right", "score": 0.0, "C0": true_fmap(sd, bilateral_pair.truth, 20)}
    wrong = {"start": "turned", "score": 0.1, "C0": true_fmap(sd, turned(bilateral_pair), 20)}
    kept = verification.verified_maps(src, tgt, sd, [right, wrong], OPTIONS)
    assert (kept["index"], kept["why"]) == (0, "kept")
    assert kept["apart"][0][1] > verification.TURN_SHARE  # a turn differs on most of the surface
    assert kept["maps"][0][0] < (1 - verification.VERIFY_MARGIN) * kept["maps"][1][0]
    overturned = verification.verified_maps(src, tgt, sd, [wrong, right], OPTIONS)
    assert (overturned["index"], overturned["why"]) == (1, "heights")
    _, cand, C, T = overturned["maps"][1]
    assert cand is right and C.shape == (K, K) and bilateral_pair.error(T) < 0.06
    assert "clearly worse" in verification.verify_reason("heights", overturned["maps"], overturned["seams"])


def test_verification_heights_are_of_the_surfaces_the_operators_saw(bilateral_pair, stage_sides, monkeypatch):
    """The fine heights are measured on the sides' operator copies (denoised, a layer put on), as the descriptors'
    heights are, not on the meshes as given."""
    from dataclasses import replace

    from fmaps_core.spectral.layer import offset_copy

    src, tgt = bilateral_pair.source, bilateral_pair.target
    sd = replace(stage_sides, source_op=offset_copy(src, 0.01), target_op=offset_copy(tgt, 0.02))
    seen = []
    real = verification.height_functions
    monkeypatch.setattr(verification, "height_functions", lambda v, f, b, **kw: (seen.append(v), real(v, f, b, **kw))[1])
    right = {"start": "right", "score": 0.0, "C0": true_fmap(sd, bilateral_pair.truth, 20)}
    wrong = {"start": "turned", "score": 0.1, "C0": true_fmap(sd, turned(bilateral_pair), 20)}
    verification.verified_maps(src, tgt, sd, [right, wrong], MatchOptions.from_keywords(k=K, k_init=20, denoise=0,
                                                                                         n_jobs=1))
    assert len(seen) == 2
    np.testing.assert_array_equal(seen[0], sd.source_op.vertices)
    np.testing.assert_array_equal(seen[1], sd.target_op.vertices)


@pytest.mark.parametrize("refine", ["zoomout", "icp", "none"])
def test_refinement_gives_a_k_by_k_map(bilateral_pair, stage_sides, scored, refine):
    """Every refinement returns C of the requested size, also when candidates are compared at a smaller one."""
    options = OPTIONS.with_keywords(refine=refine, k_select=24)
    cand = dict(scored[0], C=scored[0]["C"][:24, :24])
    C, T = refinement.refined(cand, stage_sides, options)
    assert C.shape == (K, K) and T.shape == (bilateral_pair.target.n_vertices,)
    if refine == "none":
        np.testing.assert_array_equal(C[:24, :24], cand["C"])
        assert not C[24:].any() and not C[:, 24:].any()
        np.testing.assert_array_equal(T, pointwise_from_fmap(cand["C"], stage_sides.bs, stage_sides.bt))
    if refine == "icp":
        np.testing.assert_allclose(C.T @ C, np.eye(K), atol=1e-8)


def _candidates(rng, scores_and_offsets):
    """Candidates with the given scores whose sample images are one map moved by the given offsets."""
    base = rng.normal(size=(300, 3))
    out = []
    for i, (score, offset) in enumerate(scores_and_offsets):
        images = base + offset
        out.append({"start": f"c{i}", "score": score, "images": images})
    return out


def test_verification_rules_maps_out_and_the_score_decides():
    """Heights rule out a map only against one that differs from it on most of the surface (a turn, not a
    swapped leg), and among those left the score decides (figures measured on FAUST pairs)."""
    verdict = verification.verdict
    no_seams = [0.0, 0.0, 0.0]
    # FAUST 000 -> 005 on proxies at 441k vertices: the pick (truth) 0.138, a swapped leg 0.106 (23% lower,
    # 18% of the area) and a turn 0.371: the swap differs on a leg only, so the pick stays; were it a turn, it
    # would win. The swap's seam (0.9) is the longer one, so continuity keeps the pick too.
    leg = [[0.0, 0.18, 1.0], [0.18, 0.0, 1.0], [1.0, 1.0, 0.0]]
    assert verdict([0.138, 0.106, 0.371], [0.815, 0.817, 0.870], leg, [0.0, 0.9, 0.0]) == (0, "kept")
    assert verdict([0.138, 0.106, 0.371], [0.815, 0.817, 0.870], [[1.0] * 3] * 3, no_seams) == (1, "heights")
    # FAUST 017 -> 023: a turned pick 0.937; the truth 0.635 and a leg swap 0.594 are both left, the truth
    # scores better.
    shares = [[0.0, 0.9, 0.9], [0.9, 0.0, 0.2], [0.9, 0.2, 0.0]]
    assert verdict([0.937, 0.635, 0.594], [1.248, 1.397, 1.525], shares, no_seams) == (1, "heights")
    # FAUST 014 -> 003: only the truth (0.476) is left; it wins although it scored worse than the turned pick.
    assert verdict([0.742, 0.476, 0.872], [2.624, 2.669, 2.752], [[1.0] * 3] * 3, no_seams) == (1, "heights")
    assert verdict([0.5], [1.0], [[0.0]], [0.0]) == (0, "kept")


def test_the_turned_maps_the_heights_cannot_tell_from_the_winner_are_unsettled():
    """Maps that differ from the winner on most of the surface and are not clearly worse by heights, lowest first."""
    unsettled = verification.unsettled
    leg = [[0.0, 0.18, 1.0], [0.18, 0.0, 1.0], [1.0, 1.0, 0.0]]
    # FAUST 000 -> 005: the leg swap differs on a leg only, the turn is clearly worse (0.371 against 0.138).
    assert unsettled(0, [0.138, 0.106, 0.371], leg) == []
    # A turn 4% worse than the winner (FAUST 018 -> 007, where the turned map won): only the score chose.
    assert unsettled(0, [0.544, 0.568], [[0.0, 0.99], [0.99, 0.0]]) == [1]
    # Two such maps, the lower misfit first; a winner chosen by heights has none (it is clearly better).
    assert unsettled(0, [0.5, 0.52, 0.49], [[0.0, 0.9, 0.9], [0.9, 0.0, 0.1], [0.9, 0.1, 0.0]]) == [2, 1]
    assert unsettled(1, [0.742, 0.476, 0.872], [[1.0] * 3] * 3) == []
    assert unsettled(0, [None, None], [[0.0, 0.01], [0.01, 0.0]]) == []  # the heights were not consulted


def test_verification_takes_the_map_without_a_torn_off_limb():
    """A map that differs from the pick on part of the surface and tears clearly less replaces it."""
    verdict = verification.verdict
    # FAUST 021 -> 028, one proxy at 441k vertices: the pick has both arms swapped (8.5% of the area; seam
    # 1.02), the truth none (0.00), another map one more part (26%; 1.25). Heights alone keep the pick.
    shares = [[0.0, 0.085, 0.261], [0.085, 0.0, 0.25], [0.261, 0.25, 0.0]]
    args = [0.123, 0.092, 0.114], [0.216, 0.247, 0.584], shares
    assert verdict(*args, [1.02, 0.0, 1.25]) == (1, "seam")
    assert verdict(*args, [0.0, 0.0, 0.0]) == (0, "kept")
    # No two maps differ on most of the surface: the heights are not computed, and not needed.
    assert verdict([None] * 3, *args[1:], [1.02, 0.0, 1.25]) == (1, "seam")
    maps = [(None, {"start": f"c{i}"}, None, None) for i in range(3)]
    assert "height misfit" not in verification.verify_reason("seam", maps, [1.02, 0.0, 1.25])
    # Right maps tear at the fingers too: FAUST 003 -> 022 (6890 vertices), the pick 1.43 against 0.98 for a
    # map 16% apart, with mean errors 3.13 and 3.02: not clearly shorter, the pick stays.
    assert verdict([0.5, 0.5], [1.0, 1.1], [[0.0, 0.16], [0.16, 0.0]], [1.43, 0.98]) == (0, "kept")
    # A turn is for the heights to judge, however continuous (differs on most of the surface).
    assert verdict([0.5, 0.5], [1.0, 1.1], [[0.0, 0.9], [0.9, 0.0]], [1.0, 0.0]) == (0, "kept")
    # Nor a map that is the pick up to a sliver.
    assert verdict([0.5, 0.5], [1.0, 1.1], [[0.0, 0.01], [0.01, 0.0]], [1.0, 0.0]) == (0, "kept")
    # Nor a map the heights ruled out: map 1 is torn less than the pick but turned against map 2.
    assert verdict([0.5, 0.6, 0.3], [1.0, 1.1, 1.2], [[0.0, 0.2, 0.3], [0.2, 0.0, 0.9], [0.3, 0.9, 0.0]],
                   [1.0, 0.0, 0.8]) == (0, "kept")
    # After the heights replaced a turned pick, the seam is compared with the map they chose.
    assert verdict([0.5, 0.4, 0.3], [1.0, 2.0, 3.0], [[0.0, 0.9, 0.9], [0.9, 0.0, 0.1], [0.9, 0.1, 0.0]],
                   [0.0, 5.0, 0.0]) == (2, "seam")


def test_seam_is_the_length_where_a_map_tears():
    """On a unit square: the identity has no seam; swapping the left and right halves tears the map along
    the middle (a tear of length 1: the edges across it and their diagonals sum to about 2.5); moving only
    the bottom-left quarter tears it along a cut of the same length."""
    module = verification
    v, f = grid(21, 21, 1.0, 1.0)
    edges = np.unique(np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    assert module.seam(np.arange(len(v)), v, v, edges) == 0.0
    left = v[:, 0] < 0.5 - 1e-9
    swap = cKDTree(v).query(v + np.where(left, 0.5, -0.5)[:, None] * [1.0, 0.0, 0.0])[1]
    seam = module.seam(swap, v, v, edges)
    assert 2.0 <= seam <= 3.0
    bottom = left & (v[:, 1] < 0.5 - 1e-9)
    quarter = cKDTree(v).query(v + np.where(bottom, 0.5, 0.0)[:, None] * [1.0, 0.0, 0.0])[1]
    assert 0.3 * seam < module.seam(quarter, v, v, edges) < 1.5 * seam


def test_apart_tells_a_turn_from_a_swapped_part():
    module = verification
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (400, 3))
    T = rng.permutation(400)
    near = np.argsort(np.linalg.norm(points[:, None] - points[None], axis=2), axis=1)
    part = np.arange(400) < 120  # 30% of the (equal-mass) target vertices
    swapped = np.where(part, near[T, 5], T)  # a few neighbours away on the part only
    turned = near[T, 5]
    shares = np.array(module.apart([T, swapped, turned], points, np.ones(400), 0.03))
    assert np.allclose(np.diag(shares), 0.0) and np.allclose(shares, shares.T)
    assert abs(shares[0, 1] - 0.3) < 0.05 and shares[0, 2] > module.TURN_SHARE >= shares[0, 1] > module.PART_SHARE


def test_contenders_are_distinct_and_keep_the_orientation():
    module = verification
    rng = np.random.default_rng(0)
    cands = _candidates(rng, [(0.1, 0.0), (0.2, 0.001), (0.3, 0.5), (0.4, 1.0), (0.5, 2.0)])
    for c, ori in zip(cands, [0.3, 0.3, 1.6, 0.4, 0.2], strict=True):
        c["orientation_residual"] = ori
    names = lambda taken: [c["start"] for c in taken]  # noqa: E731
    # c1 reaches c0's map; c2 is a mirror (anticommutes with the orientation operators).
    assert names(module.contenders(cands[0], cands, 3, 0.03, 1.0, 0.1, np.inf)) == ["c0", "c3", "c4"]
    assert names(module.contenders(cands[0], cands, 3, 0.03, 0.0, 0.1, np.inf)) == ["c0", "c2", "c3"]
    assert names(module.contenders(cands[2], cands, 3, 0.03, -1.0, 0.1, np.inf)) == ["c2"]
    assert names(module.contenders(cands[3], cands, 2, 0.03, 1.0, 0.1, np.inf)) == ["c3", "c0"]
    assert names(module.contenders(cands[2], cands, 3, 0.03, 1.0, 0.1, np.inf)) == ["c2"]  # a mirror pick is left to the score
    # Only close contenders: scores at most the window above the lowest (0.1 + 0.3 keeps c3, not c4).
    assert names(module.contenders(cands[0], cands, 3, 0.03, 1.0, 0.1, 0.3)) == ["c0", "c3"]
    # The best turned alternative whatever its score (0.4 against a limit of 0.1 + 0.1), then no other.
    assert names(module.contenders(cands[0], cands, 3, 0.03, 1.0, 0.1, 0.1)) == ["c0", "c3"]
    # With radius 0 every other map is distinct (c1 after the turn), and the pick is not taken twice.
    assert names(module.contenders(cands[0], cands, 3, 0.0, 1.0, 0.1, np.inf)) == ["c0", "c3", "c1"]


def test_contenders_include_the_best_turn_whatever_its_score():
    """The heights judge only maps apart on most of the surface: the best such map is refined first."""
    module = verification
    rng = np.random.default_rng(0)
    part = np.zeros((300, 3))
    part[:90] = 0.5  # 30% of the samples elsewhere: a swapped limb, judged by seams
    cands = _candidates(rng, [(0.1, 0.0), (0.2, part), (0.3, part * 2), (0.9, 1.0), (1.0, 2.0)])
    for c in cands:
        c["orientation_residual"] = 0.3
    names = lambda taken: [c["start"] for c in taken]  # noqa: E731
    assert names(module.contenders(cands[0], cands, 3, 0.03, 1.0, 0.1, 0.3)) == ["c0", "c3", "c1"]
    assert names(module.contenders(cands[0], cands, 2, 0.03, 1.0, 0.1, 0.3)) == ["c0", "c3"]
    # After the turn, only close scores (limit 0.1 + 0.3): c4 is out however many may be refined.
    assert names(module.contenders(cands[0], cands, 5, 0.03, 1.0, 0.1, 0.3)) == ["c0", "c3", "c1", "c2"]
    # A mirrored turn is not taken: the next turn is.
    cands[3]["orientation_residual"] = 1.6
    assert names(module.contenders(cands[0], cands, 2, 0.03, 1.0, 0.1, 0.3)) == ["c0", "c4"]
    # Without a turn, the first distinct alternative whatever its score, then only close ones (limit 0.1 + 0.1).
    plain = [cands[0], dict(cands[1], score=0.9), dict(cands[2], score=0.95)]
    assert names(module.contenders(plain[0], plain, 3, 0.03, 1.0, 0.1, 0.1)) == ["c0", "c1"]
    # Over half of the samples just beyond the radius, the rest unmoved: one map with the pick, not a turn.
    near = np.zeros((300, 3))
    near[:160] = 0.031
    close = [cands[0], dict(cands[0], start="c5", score=0.15, images=cands[0]["images"] + near)]
    assert names(module.contenders(close[0], close, 3, 0.03, 1.0, 0.1, 0.3)) == ["c0"]
    # Distinct from the pick on over half of the samples, but by less than the coarse maps resolve (0.1): the
    # same map as the pick at that resolution, so the turn after it in score is the one refined.
    fuzz = np.zeros((300, 3))
    fuzz[:170] = 0.05
    blurred = [cands[0], dict(cands[0], start="c5", score=0.15, images=cands[0]["images"] + fuzz), cands[4]]
    assert names(module.contenders(blurred[0], blurred, 2, 0.03, 1.0, 0.1, 0.3)) == ["c0", "c4"]
    assert names(module.contenders(blurred[0], blurred, 2, 0.03, 1.0, 0.04, 0.3)) == ["c0", "c5"]


def test_coarse_resolution_is_half_the_wavelength_of_the_last_eigenfunction():
    # The unit flat torus: eigenvalue (2 pi)^2 (m^2 + n^2), plane waves of wavelength 1 / sqrt(m^2 + n^2).
    evals = (2 * np.pi) ** 2 * np.array([0.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, 4.0])
    assert verification.coarse_resolution(evals, 2) == pytest.approx(0.5)
    assert verification.coarse_resolution(evals, 10) == pytest.approx(0.25)


def test_height_misfit_is_zero_for_the_truth_and_about_one_for_an_unrelated_map(bilateral_pair, bilateral_bases):
    module = verification
    from fmaps_core.spectral.descriptors import height_functions
    src, tgt = bilateral_pair.source, bilateral_pair.target
    bs, bt = bilateral_bases
    Hs = height_functions(src.vertices, src.faces, bs, radii=module.VERIFY_RADII, k=K)
    Ht = height_functions(tgt.vertices, tgt.faces, bt, radii=module.VERIFY_RADII, k=K)
    truth = module.height_misfit(Hs, Ht, bilateral_pair.truth, bt.mass)
    shuffled = module.height_misfit(Hs, Ht, np.random.default_rng(0).permutation(bilateral_pair.truth), bt.mass)
    assert truth < 0.2  # the bend changes heights a little
    assert 0.8 < shuffled < 3.0
