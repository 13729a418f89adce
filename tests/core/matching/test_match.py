"""The match() pipeline on shapes with a known map, its invariances, options and the Match object."""

import functools
import importlib

import numpy as np
import pytest
from shapes import K, rotation

import fmaps_core as fc
from fmaps_core import MapError, Match, OptionError, compute_basis, match
from fmaps_core.matching import verification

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


def test_invariant_to_rigid_motion_and_scale(bilateral_pair):
    """Bases, denoising and descriptors computed by match itself: a moved, turned, scaled target changes nothing."""
    moved = bilateral_pair.target.transformed(rotation([0.0, 1.4, 1.4]), scale=3.0, translate=(5, 5, -5))
    here = match(bilateral_pair.source, bilateral_pair.target, **OPTS)
    m = match(bilateral_pair.source, moved, **OPTS, source_basis=here.source_basis)
    assert np.mean(m.target_to_source == here.target_to_source) > 0.95
    assert bilateral_pair.error(m.target_to_source, here.target_to_source) < 0.005
    # Eigenvector signs may differ between the two target bases, magnitudes may not.
    np.testing.assert_allclose(np.abs(m.C), np.abs(here.C), atol=1e-4)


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


def test_vertex_face_input_and_cache(tmp_path, bilateral_pair):
    src, tgt = bilateral_pair.source, bilateral_pair.target
    here = match(src, tgt, **OPTS)
    m = match((src.vertices, src.faces), (tgt.vertices, tgt.faces), **OPTS, cache_dir=tmp_path)
    np.testing.assert_array_equal(m.target_to_source, here.target_to_source)
    np.testing.assert_allclose(m.C, here.C, atol=1e-8)
    assert len(list(tmp_path.iterdir())) == 2
    again = match(src, tgt, **OPTS, cache_dir=tmp_path)  # the bases from the cache
    np.testing.assert_allclose(again.C, here.C, atol=1e-8)
    assert len(list(tmp_path.iterdir())) == 2


def test_denoised_bases_are_recorded_and_rebuilt(bilateral_pair):
    """With denoise, the bases are those of the denoised copies; the match records it and match_bases rebuilds them."""
    src, tgt = bilateral_pair.source, bilateral_pair.target
    m = match(src, tgt, **OPTS, denoise=10)
    assert m.basis_options()["denoise"] == 10 and fc.Match.from_dict(m.to_dict()).basis_options()["denoise"] == 10
    bs, bt = fc.match_bases(src, tgt, **m.basis_options())
    np.testing.assert_allclose(bt.evals, m.target_basis.evals)
    np.testing.assert_allclose(bs.mass, m.source_basis.mass)
    plain = fc.match_bases(src, tgt, K)[1]
    assert not np.allclose(plain.mass, bt.mass)  # the denoised copy is another surface
    assert bilateral_pair.error(m.target_to_source) < GOOD


def test_a_noisy_target_smooths_both_meshes_by_default_and_match_bases_agrees(bilateral_pair):
    """A noisy target: both operators are of smoothed copies (recorded), the map stays right, and match_bases with
    the default options rebuilds the match's bases (it decides on the same meshes)."""
    src, tgt = bilateral_pair.source, bilateral_pair.target
    v = tgt.vertices
    h = np.linalg.norm(v[tgt.faces[:, 0]] - v[tgt.faces[:, 1]], axis=1).mean()
    noisy = fc.Mesh(v + np.random.default_rng(4).normal(scale=0.2 * h, size=v.shape), tgt.faces)
    m = match(src, noisy, **OPTS)
    assert m.info["denoise"] == 10 and m.basis_options()["denoise"] == 10 and "smoothed by 10" in m.summary()
    bs, bt = fc.match_bases(src, noisy, K)
    np.testing.assert_allclose(bs.evals, m.source_basis.evals)
    np.testing.assert_allclose(bt.mass, m.target_basis.mass)
    assert not np.allclose(bs.mass, fc.match_bases(src, noisy, K, denoise=0)[0].mass)  # the clean source smoothed too
    assert bilateral_pair.error(m.target_to_source) < GOOD
    assert match(src, tgt, **OPTS).info["denoise"] == 0


def test_given_bases_keep_a_noisy_pair_as_given(bilateral_pair):
    """A basis given for one mesh is of that mesh as given: the pair is not smoothed (recorded so), and the
    stored map's bases are rebuilt as they were; the pipeline's own entry decides None as match does."""
    from fmaps_core.matching.options import MatchOptions
    from fmaps_core.matching.pipeline import match_direct
    from fmaps_core.matching.sides import sides as side_stage

    src, tgt = bilateral_pair.source, bilateral_pair.target
    v = tgt.vertices
    h = np.linalg.norm(v[tgt.faces[:, 0]] - v[tgt.faces[:, 1]], axis=1).mean()
    noisy = fc.Mesh(v + np.random.default_rng(4).normal(scale=0.2 * h, size=v.shape), tgt.faces)
    given = fc.compute_basis(src, K).scaled_to_unit_area()
    m = match(src, noisy, source_basis=given, **OPTS)
    assert m.info["denoise"] == 0 and "smoothed" not in m.summary()
    bs, bt = Match.from_dict(m.to_dict()).rebuild_bases(src, noisy)
    np.testing.assert_allclose(bt.evals, m.target_basis.evals)
    np.testing.assert_allclose(bs.evals, m.source_basis.evals)
    smoothed = match(src, noisy, **OPTS)
    assert smoothed.info["denoise"] == 10
    options = MatchOptions.from_keywords(**OPTS)  # denoise None, as a caller of the stages has it
    np.testing.assert_array_equal(match_direct(src, noisy, options).target_to_source, smoothed.target_to_source)
    np.testing.assert_allclose(side_stage(src, noisy, options).bt.evals, smoothed.target_basis.evals)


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
    assert two.info["verified"][0]["height_misfit"] is not None  # the verification refined a turned alternative
    assert len(forks) == 5  # bases, candidates, the verified maps and their fine heights, the judge's mesh functions


def _worst_right_way(candidates):
    return max((c for c in candidates if c["orientation_residual"] < 1.0), key=lambda c: c["score"])


def _lowest(scored_candidates, choose):
    """``scored_candidates`` with the candidate ``choose`` names given the lowest score: a forced wrong pick."""
    def scored(*args, **kwargs):
        cands = scored_candidates(*args, **kwargs)
        chosen = choose(cands)
        chosen["score"] = min(c["score"] for c in cands) - 1e-3
        return cands
    return scored


def test_verification_overturns_a_turned_pick(bilateral_pair, bilateral_bases, monkeypatch):
    """A wrong pick that keeps left and right (a turn: the score alone cannot always tell it, FAUST 016 -> 002)
    is overturned when the best distinct maps are refined and judged by fine surface heights."""
    module = importlib.import_module("fmaps_core.matching.pipeline")

    monkeypatch.setattr(module, "scored_candidates", _lowest(module.scored_candidates, _worst_right_way))
    wrong = run(bilateral_pair, bilateral_bases, n_verify=1)
    assert bilateral_pair.error(wrong.target_to_source) > MIRROR and wrong.info["verified"] == []
    fixed = run(bilateral_pair, bilateral_bases)
    assert bilateral_pair.error(fixed.target_to_source) < GOOD
    verified = fixed.info["verified"]
    assert len(verified) >= 2 and verified[0]["start"] == wrong.info["chosen"]  # the pick and close contenders
    misfits = [v["height_misfit"] for v in verified]
    assert (1 - verification.VERIFY_MARGIN) * misfits[0] > min(misfits)  # the wrong pick is ruled out
    picked = next(v for v in verified if v["start"] == fixed.info["chosen"])
    assert picked["differs_from_pick"] and picked["start"] != wrong.info["chosen"]
    assert "preserves the fine extrinsic heights clearly worse" in fixed.info["reason"]


def test_the_best_turned_map_is_refined_whatever_its_coarse_score(bilateral_pair, bilateral_bases, monkeypatch):
    """The best turned alternative to a wrong pick is refined and judged even when no coarse score is close:
    the coarse score can rank a turned body well below the truth (a noisy FAUST target), and only the refined
    maps tell them apart."""
    module = importlib.import_module("fmaps_core.matching.pipeline")

    monkeypatch.setattr(module, "scored_candidates", _lowest(module.scored_candidates, _worst_right_way))
    monkeypatch.setattr(module, "contenders", functools.partial(verification.contenders, window=-np.inf))
    m = run(bilateral_pair, bilateral_bases)
    assert len(m.info["verified"]) == 2  # the pick and its best turned alternative: the window admits no score
    assert m.info["verified"][1]["differs_from_pick"]
    assert bilateral_pair.error(m.target_to_source) < GOOD


def test_verification_keeps_the_pick_without_clear_evidence(bilateral_pair, bilateral_bases, monkeypatch):
    """On the plain match the score's pick is right, and refined contenders do not displace it, even
    those outside the window of close scores that are not refined by default."""
    module = importlib.import_module("fmaps_core.matching.pipeline")
    assert bilateral_pair.error(run(bilateral_pair, bilateral_bases).target_to_source) < GOOD
    monkeypatch.setattr(module, "contenders", functools.partial(verification.contenders, window=np.inf))
    m = run(bilateral_pair, bilateral_bases)
    verified = m.info["verified"]
    assert len(verified) >= 2 and m.info["chosen"] == verified[0]["start"]
    assert "it stays" in m.info["reason"]
    assert bilateral_pair.error(m.target_to_source) < GOOD
