"""Each stage of the direct pipeline on its own, on the bilateral creature with its known map and mirror."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fmaps_core import MatchOptions, fmap_from_pointwise, pointwise_from_fmap
from fmaps_core.matching import candidates, refinement, selection, sides, verification
from shapes import K

OPTIONS = MatchOptions.from_keywords(k=K, k_init=20)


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
    chosen, _ = selection.select(scored, 0.2, 0.03)
    T = pointwise_from_fmap(chosen["C"], stage_sides.bs, stage_sides.bt)
    assert bilateral_pair.error(T) < 0.1 < bilateral_pair.error(T, bilateral_pair.mirror)
    assert chosen["orientation_residual"] < 1.0
    mirrors = [c for c in scored if c["orientation_residual"] > 1.0]
    assert mirrors and min(c["score"] for c in mirrors) > chosen["score"]
    assert all(c["C"].shape == (K, K) and c["images"].shape == (642, 3) for c in scored)


def test_orientation_residual_and_penalty():
    rng = np.random.default_rng(0)
    O = rng.normal(size=(5, 5))
    O = O - O.T  # an orientation operator is antisymmetric
    assert selection.orientation_residual(np.eye(5), O, O) == 0.0
    assert np.isclose(selection.orientation_residual(np.eye(5), O, -O), 2.0)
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
