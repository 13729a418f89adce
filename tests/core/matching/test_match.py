"""The match() pipeline on shapes with a known map, its invariances, options and the Match object."""

import importlib

import numpy as np
import pytest
from scipy.spatial import cKDTree

import fmaps_core as fc
from fmaps_core import Match, MapError, OptionError, compute_basis, match
from fmaps_core.matching import verification
from shapes import K, grid, rotation

OPTS = dict(k=K, k_init=20)
GOOD = 0.06  # mean geodesic error / sqrt(area) of a correct map (measured about 0.03)
MIRROR = 0.15  # the mirror map is about 0.26 away from the true one


def run(pair, bases, **kwargs):
    bs, bt = bases
    return match(pair.source, pair.target, **{**OPTS, "source_basis": bs, "target_basis": bt, **kwargs})


def landmarks(pair, directions):
    """(source, target) vertex pairs at the source vertices furthest along the given directions."""
    src = [int(np.argmax(pair.source.vertices @ np.asarray(d, float))) for d in directions]
    inverse = np.argsort(pair.truth)
    return [(s, int(inverse[s])) for s in src]


@pytest.fixture(scope="module")
def default(bilateral_pair, bilateral_bases):
    return run(bilateral_pair, bilateral_bases)


def test_recovers_known_map_not_its_mirror(bilateral_pair, default):
    assert isinstance(default, Match)
    assert default.target_to_source.shape == (bilateral_pair.target.n_vertices,)
    assert default.C.shape == (K, K)
    assert bilateral_pair.error(default.target_to_source) < GOOD
    assert bilateral_pair.error(default.target_to_source, bilateral_pair.mirror) > MIRROR


def test_asymmetric_shape(bent_pair, asym_basis):
    m = match(bent_pair.source, bent_pair.target, **OPTS, source_basis=asym_basis)
    assert bent_pair.error(m.target_to_source) < GOOD


def test_reversing_asks_for_the_mirror_map(bilateral_pair, bilateral_bases):
    m = run(bilateral_pair, bilateral_bases, orientation="reversing")
    assert bilateral_pair.error(m.target_to_source, bilateral_pair.mirror) < GOOD
    assert bilateral_pair.error(m.target_to_source) > MIRROR


@pytest.mark.parametrize("refine", ["icp", "none"])
def test_other_refinements(bilateral_pair, bilateral_bases, refine):
    """C has the requested size k, also when the candidates are compared at a smaller k_select."""
    m = run(bilateral_pair, bilateral_bases, refine=refine, k_select=30)
    assert m.C.shape == (K, K)
    assert bilateral_pair.error(m.target_to_source) < GOOD
    if refine == "icp":
        np.testing.assert_allclose(m.C.T @ m.C, np.eye(K), atol=1e-8)


def test_invariant_to_rigid_motion_and_scale(bilateral_pair, default):
    moved = bilateral_pair.target.transformed(rotation([0.0, 1.4, 1.4]), scale=3.0, translate=(5, 5, -5))
    m = match(bilateral_pair.source, moved, **OPTS, source_basis=default.source_basis)
    assert np.mean(m.target_to_source == default.target_to_source) > 0.95
    assert bilateral_pair.error(m.target_to_source, default.target_to_source) < 0.005
    # Eigenvector signs may differ between the two target bases, magnitudes may not.
    np.testing.assert_allclose(np.abs(m.C), np.abs(default.C), atol=1e-4)


def test_landmark_pairs_steer_an_orientation_free_match(bilateral_pair, bilateral_bases):
    """With orientation="any" left and right look alike; landmarks decide, mirrored ones flip the map."""
    pairs = landmarks(bilateral_pair, [(1, 0.3, 0.2), (0, 0, 1), (0, -1, -0.5)])
    right = run(bilateral_pair, bilateral_bases, orientation="any", landmarks=pairs)
    assert bilateral_pair.error(right.target_to_source) < GOOD
    flipped = [(int(bilateral_pair.mirror[t]), t) for _, t in pairs]
    wrong = run(bilateral_pair, bilateral_bases, orientation="any", landmarks=np.array(flipped))
    assert bilateral_pair.error(wrong.target_to_source, bilateral_pair.mirror) < GOOD


def test_region_pairs_steer_an_orientation_free_match(bilateral_pair, bilateral_bases):
    """Segment constraints (§5.3): one side's region picks the map; the mirrored region picks its mirror."""
    src = bilateral_pair.source.vertices
    right_side = src[:, 0] > np.percentile(src[:, 0], 75)  # the x-mirror swaps it with the left side
    on_target = right_side[bilateral_pair.truth]
    right = run(bilateral_pair, bilateral_bases, orientation="any", regions=[(right_side, on_target)])
    assert bilateral_pair.error(right.target_to_source) < GOOD
    mirrored = right_side[bilateral_pair.mirror]  # target vertices whose mirror image is on the right side
    wrong = run(bilateral_pair, bilateral_bases, orientation="any", regions=[(right_side, mirrored)])
    assert bilateral_pair.error(wrong.target_to_source, bilateral_pair.mirror) < GOOD


def test_vertex_face_input_and_cache(tmp_path, bilateral_pair, default):
    src, tgt = bilateral_pair.source, bilateral_pair.target
    m = match((src.vertices, src.faces), (tgt.vertices, tgt.faces), **OPTS, cache_dir=tmp_path)
    np.testing.assert_array_equal(m.target_to_source, default.target_to_source)
    np.testing.assert_allclose(m.C, default.C, atol=1e-8)
    assert len(list(tmp_path.iterdir())) == 2


def test_transfer_of_smooth_functions(bilateral_pair, default):
    v = bilateral_pair.source.vertices
    truth = v[bilateral_pair.truth]
    moved = default.transfer(v)
    assert moved.shape == truth.shape
    mass = default.target_basis.mass

    def rel(a, b):
        d, c = a - b, b - mass @ b / mass.sum()
        return np.sqrt(mass @ d**2 / (mass @ c**2))

    assert rel(moved[:, 0], truth[:, 0]) < 0.12  # measured 0.06; the mirror map gives about 2
    assert rel(moved[:, 2], truth[:, 2]) < 0.25  # measured 0.15
    np.testing.assert_allclose(default.transfer(v[:, 2]), moved[:, 2])
    np.testing.assert_array_equal(default.pull_back(v), v[default.target_to_source])


def test_save_load_round_trip(tmp_path, default):
    path = tmp_path / "result.npz"
    default.save(path)
    back = Match.load(path)
    np.testing.assert_array_equal(back.C, default.C)
    np.testing.assert_array_equal(back.target_to_source, default.target_to_source)
    assert back.info["k"] == K and back.info["source_vertices"] == default.info["source_vertices"]
    with pytest.raises(MapError):
        back.transfer(np.zeros(len(default.target_to_source)))
    (tmp_path / "bad.npz").write_bytes(b"not a match")
    with pytest.raises(MapError):
        Match.load(tmp_path / "bad.npz")


def test_summary_and_timings(default):
    text = default.summary()
    assert f"{K} x {K}" in text and "candidate chosen" in text
    assert default.timings["total"] >= default.timings["solve"] > 0


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(k=20, k_init=30),
        dict(k_init=1),
        dict(refine="newton"),
        dict(orientation="left"),
        dict(proxy_vertices=0),
        dict(proxy_vertices=-5),
        dict(proxy_vertices=2000.5),
        dict(proxy_above=-1),
        dict(landmarks=[(0, 1, 2)]),
        dict(landmarks=[0, 1]),
        dict(landmarks=[(0.0, 1.0)]),
        dict(landmarks=[(0, 10**6)]),
        dict(landmarks=[(-1, 0)]),
    ],
)
def test_bad_options_raise_option_error(bilateral_pair, kwargs):
    with pytest.raises(OptionError):
        match(bilateral_pair.source, bilateral_pair.target, **{**OPTS, **kwargs})


def test_bad_descriptor_and_basis(bilateral_pair, bilateral_bases, asym):
    with pytest.raises(OptionError):
        run(bilateral_pair, bilateral_bases, descriptors="sift")
    other = compute_basis(fc.Mesh(asym.vertices[:-1], asym.faces[np.all(asym.faces < asym.n_vertices - 1, axis=1)]), 10)
    with pytest.raises(OptionError):
        run(bilateral_pair, (other, bilateral_bases[1]))
    with pytest.raises(OptionError):
        match(42, bilateral_pair.target)
    with pytest.raises(fc.MeshError):
        match("no/such/file.obj", bilateral_pair.target)


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")  # forced, see test_parallel
def test_two_processes_give_the_serial_result(bilateral_pair, default, monkeypatch):
    """n_jobs=2 spreads bases and candidate scoring over processes; the map must not change."""
    import os

    from fmaps_core import parallel
    forks = []
    monkeypatch.setattr(parallel, "_can_fork", lambda: True)  # even beside a test's threads
    real_fork = os.fork
    monkeypatch.setattr(parallel.os, "fork", lambda: forks.append(1) or real_fork())  # counted in this process
    two = match(bilateral_pair.source, bilateral_pair.target, **OPTS, n_jobs=2)
    one = match(bilateral_pair.source, bilateral_pair.target, **OPTS, n_jobs=1)
    np.testing.assert_allclose(two.C, one.C, atol=1e-10)
    np.testing.assert_array_equal(two.target_to_source, one.target_to_source)
    assert [c["start"] for c in two.info["candidates"]] == [c["start"] for c in one.info["candidates"]]
    assert len(forks) == 2  # bases, then candidates


def _candidates(rng, scores_and_offsets):
    """Candidates with the given scores whose sample images are one map moved by the given offsets."""
    base = rng.normal(size=(300, 3))
    out = []
    for i, (score, offset) in enumerate(scores_and_offsets):
        images = base + offset
        out.append({"start": f"c{i}", "score": score, "images": images})
    return out


def test_a_near_tie_goes_to_the_map_several_starts_reach():
    from fmaps_core.matching.selection import select
    rng = np.random.default_rng(0)
    swap = np.zeros((300, 3))
    swap[:30] = 0.5  # a tenth of the samples sent half a unit away: one limb on the other side
    noise = 1e-3 * rng.normal(size=(300, 3))
    cands = _candidates(rng, [(0.30, swap), (0.335, 0.0), (0.337, noise), (0.9, 0.0)])
    chosen, agreeing = select(cands, margin=0.2, radius=0.03)
    assert chosen["start"] == "c1" and agreeing == ["c2"]  # c3 reaches it too but is no near tie
    # Two in the tie, or no tie margin: the lowest score decides.
    chosen, agreeing = select(cands[:2] + cands[3:], margin=0.2, radius=0.03)
    assert chosen["start"] == "c0" and agreeing == []
    assert select(cands, margin=0.0, radius=0.03) == (cands[0], [])
    # Maps that differ by more than the radius are no group: the lowest score again.
    far = _candidates(rng, [(0.30, swap), (0.335, 0.0), (0.337, 0.1)])
    assert select(far, margin=0.2, radius=0.03)[0]["start"] == "c0"
    # The lowest score is kept when its own group is the largest.
    cands = _candidates(rng, [(0.30, 0.0), (0.31, noise), (0.32, swap)])
    assert select(cands, margin=0.2, radius=0.03) == (cands[0], [])


def test_a_half_wrong_map_near_the_group_does_not_take_it_over():
    """Links chain: a wrong map near a half-wrong one near the right maps is in their group, but only members
    close to at least half of the group can win."""
    from fmaps_core.matching.selection import select
    rng = np.random.default_rng(1)
    half = np.full((300, 3), 0.0167)  # 0.029 from each right map, under the radius
    wrong = np.full((300, 3), 0.0334)  # 0.029 from the half-wrong map, 0.058 from the right ones
    cands = _candidates(rng, [(0.30, wrong), (0.33, half), (0.331, 0.0), (0.332, 0.0), (0.333, 0.0)])
    chosen, agreeing = select(cands, margin=0.2, radius=0.03)
    assert chosen["start"] == "c1" and sorted(agreeing) == ["c0", "c2", "c3", "c4"]  # close to all, lowest of them
    cands = _candidates(rng, [(0.30, wrong), (0.34, half), (0.331, 0.0), (0.332, 0.0), (0.333, 0.0)])
    chosen, agreeing = select(cands, margin=0.2, radius=0.03)
    assert chosen["start"] == "c2" and sorted(agreeing) == ["c0", "c1", "c3", "c4"]


def test_near_tie_window_when_the_lowest_score_is_zero():
    """Scores are relative misfits, so the best can be exactly 0 (no rigidity, any orientation): the window
    keeps a floor instead of closing."""
    from fmaps_core.matching.selection import select
    rng = np.random.default_rng(2)
    swap = np.zeros((300, 3))
    swap[:30] = 0.5
    cands = _candidates(rng, [(0.0, swap), (0.005, 0.0), (0.006, 0.0)])
    assert select(cands, margin=0.2, radius=0.03)[0]["start"] == "c1"
    # Equal scores: the lowest score wins and nothing is reported as overridden.
    cands = _candidates(rng, [(0.3, 0.0), (0.3, 0.0), (0.3, swap)])
    chosen, agreeing = select(cands, margin=0.2, radius=0.03)
    assert chosen["score"] == 0.3 and agreeing == []


def test_an_overriding_near_tie_is_reported_and_saved(bilateral_pair, bilateral_bases, monkeypatch, tmp_path):
    """When the tie rule picks a candidate over the lowest score, the reason says so; the sample images the
    rule compared stay out of info, so the Match saves."""
    module = importlib.import_module("fmaps_core.matching.pipeline")
    real = module.select

    def second_best(candidates, margin, radius):
        ranked = sorted(candidates, key=lambda c: c["score"])
        assert all(c["images"].shape == ranked[0]["images"].shape for c in candidates)
        return ranked[1], [ranked[2]["start"]]

    monkeypatch.setattr(module, "select", second_best)
    m = run(bilateral_pair, bilateral_bases, n_verify=1)  # the tie rule's pick, not overturned by the heights
    ranked = sorted(m.info["candidates"], key=lambda c: c["score"])
    assert m.info["chosen"] == ranked[1]["start"]
    assert m.info["reason"].startswith("score ") and f"chosen over the lowest score {ranked[0]['score']:.3f}" in m.info["reason"]
    assert ranked[2]["start"] in m.info["reason"]
    assert all("images" not in c for c in m.info["candidates"])
    m.save(tmp_path / "m.npz")
    assert fc.Match.load(tmp_path / "m.npz").info["chosen"] == ranked[1]["start"]
    monkeypatch.setattr(module, "select", real)


def test_verification_overturns_a_turned_pick(bilateral_pair, bilateral_bases, monkeypatch):
    """A wrong pick that keeps left and right (a turn: the score alone cannot always tell it, FAUST 016 -> 002)
    is overturned when the best distinct maps are refined and judged by fine surface heights."""
    module = importlib.import_module("fmaps_core.matching.pipeline")

    def worst_right_way(candidates, margin, radius):
        return max((c for c in candidates if c["orientation_residual"] < 1.0), key=lambda c: c["score"]), []

    monkeypatch.setattr(module, "select", worst_right_way)
    wrong = run(bilateral_pair, bilateral_bases, n_verify=1)
    assert bilateral_pair.error(wrong.target_to_source) > MIRROR and wrong.info["verified"] == []
    fixed = run(bilateral_pair, bilateral_bases)
    assert bilateral_pair.error(fixed.target_to_source) < GOOD
    verified = fixed.info["verified"]
    assert len(verified) == 3 and verified[0]["start"] == wrong.info["chosen"]
    misfits = [v["height_misfit"] for v in verified]
    assert (1 - verification.VERIFY_MARGIN) * misfits[0] > min(misfits)  # the wrong pick is ruled out
    picked = next(v for v in verified if v["start"] == fixed.info["chosen"])
    assert picked["differs_from_pick"] and picked["start"] != wrong.info["chosen"]
    assert "preserves the fine extrinsic heights clearly worse" in fixed.info["reason"]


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


def test_verification_takes_the_map_without_a_torn_off_limb():
    """A map that differs from the pick on part of the surface and tears clearly less replaces it."""
    verdict = verification.verdict
    # FAUST 021 -> 028, one proxy at 441k vertices: the pick has both arms swapped (8.5% of the area; seam
    # 1.02), the truth none (0.00), another map one more part (26%; 1.25). Heights alone keep the pick.
    shares = [[0.0, 0.085, 0.261], [0.085, 0.0, 0.25], [0.261, 0.25, 0.0]]
    args = [0.123, 0.092, 0.114], [0.216, 0.247, 0.584], shares
    assert verdict(*args, [1.02, 0.0, 1.25]) == (1, "seam")
    assert verdict(*args, [0.0, 0.0, 0.0]) == (0, "kept")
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


def test_verification_keeps_the_pick_without_clear_evidence(bilateral_pair, bilateral_bases):
    """On the plain match the score's pick is right, and the refined contenders do not displace it."""
    m = run(bilateral_pair, bilateral_bases)
    verified = m.info["verified"]
    assert len(verified) >= 2 and m.info["chosen"] == verified[0]["start"]
    assert "it stays" in m.info["reason"]
    assert bilateral_pair.error(m.target_to_source) < GOOD


def test_contenders_are_distinct_and_keep_the_orientation():
    module = verification
    rng = np.random.default_rng(0)
    cands = _candidates(rng, [(0.1, 0.0), (0.2, 0.001), (0.3, 0.5), (0.4, 1.0), (0.5, 2.0)])
    for c, ori in zip(cands, [0.3, 0.3, 1.6, 0.4, 0.2]):
        c["orientation_residual"] = ori
    names = lambda taken: [c["start"] for c in taken]  # noqa: E731
    # c1 reaches c0's map; c2 is a mirror (anticommutes with the orientation operators).
    assert names(module.contenders(cands[0], cands, 3, 0.03, 1.0)) == ["c0", "c3", "c4"]
    assert names(module.contenders(cands[0], cands, 3, 0.03, 0.0)) == ["c0", "c2", "c3"]
    assert names(module.contenders(cands[2], cands, 3, 0.03, -1.0)) == ["c2"]
    assert names(module.contenders(cands[3], cands, 2, 0.03, 1.0)) == ["c3", "c0"]
    assert names(module.contenders(cands[2], cands, 3, 0.03, 1.0)) == ["c2"]  # a mirror pick is left to the score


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
