"""patch_rigidity: zero for rigid motions, blind to rigid motion, sees mirrors and front/back turns."""

import numpy as np
import pytest
from shapes import grid, rotation

from fmaps_core import OptionError
from fmaps_core.geometry.rigidity import PatchRigidity, patch_rigidity


def curled_strip():
    """Flat 2 x 1 strip with its x > 1 half rolled up (radius 0.3): a developable, so any in-plane
    isometry of the flat strip, the 180-degree turn included, is an isometry of this surface too."""
    v, _ = grid(41, 21, 2.0, 1.0)
    x = v[:, 0]
    t = np.clip(x - 1.0, 0.0, None) / 0.3
    curled = np.where(x > 1.0, 1.0 + 0.3 * np.sin(t), x)
    return v, np.column_stack([curled, v[:, 1], np.where(x > 1.0, 0.3 * (1 - np.cos(t)), 0.0)])


def test_rigid_motion_scores_zero_and_is_invisible():
    flat, p = curled_strip()
    q = p @ rotation([0.4, -1.1, 0.7]).T + [3.0, -2.0, 0.5]
    assert np.nanmax(patch_rigidity(p, q, 0.31)) < 1e-10
    # A map that is not rigid scores the same whatever rigid motion either shape has had.
    bent = p * [1.0, 1.0, 1.6]
    base = patch_rigidity(p, bent, 0.31)
    moved = patch_rigidity(p @ rotation([1.0, 0.2, -0.5]).T + 1.0, bent @ rotation([-0.3, 0.9, 0.1]).T - 2.0, 0.31)
    assert np.nanmedian(base) > 1e-3
    np.testing.assert_allclose(moved, base, atol=1e-9)


def test_mirror_is_not_a_rotation():
    _, p = curled_strip()
    mirror = patch_rigidity(p, p * [1.0, 1.0, -1.0] @ rotation([0.2, 0.3, 0.1]).T, 0.31)
    rolled = np.flatnonzero(p[:, 2] > 0.05)  # curved patches: no rotation undoes their reflection
    assert np.nanmedian(mirror[rolled]) > 0.01
    # Asked for reflections (a map meant to mirror), the mirror is the rigid one; either: both are.
    reflected = p * [1.0, 1.0, -1.0] @ rotation([0.2, 0.3, 0.1]).T
    assert np.nanmax(patch_rigidity(p, reflected, 0.31, handedness=-1)) < 1e-10
    assert np.nanmax(patch_rigidity(p, reflected, 0.31, handedness=0)) < 1e-10
    assert np.nanmedian(patch_rigidity(p, p, 0.31, handedness=-1)[rolled]) > 0.01
    assert np.nanmax(patch_rigidity(p, p @ rotation([0.2, 0.3, 0.1]).T, 0.31)) < 1e-10


def test_true_map_beats_the_front_back_turn():
    # The turn (x, y) -> (2 - x, 1 - y) of the flat strip is orientation-preserving and an exact
    # isometry of the curled strip too, so intrinsic descriptors and the orientation term score it like
    # the identity; it sends the rolled half onto the flat half, which no rotation aligns.
    flat, p = curled_strip()
    from scipy.spatial import cKDTree

    turn = cKDTree(flat[:, :2]).query(np.column_stack([2.0 - flat[:, 0], 1.0 - flat[:, 1]]))[1]
    target = p @ rotation([0.5, 0.1, -0.8]).T  # the target: the same surface moved
    truth = np.nanmedian(patch_rigidity(target, p, 0.31))
    turned = np.nanmedian(patch_rigidity(target, p[turn], 0.31))
    assert truth < 1e-10
    assert turned > 0.01


def test_small_patches_and_bad_input():
    p = np.random.default_rng(0).normal(size=(20, 3))
    assert np.isnan(patch_rigidity(p, p, 1e-6)).all()  # a patch of one point says nothing
    with pytest.raises(OptionError):
        patch_rigidity(p, p[:10], 0.5)
    with pytest.raises(OptionError):
        patch_rigidity(p, p, 0.0)


def unit_area_points(mesh):
    return (mesh.vertices - mesh.vertices.mean(axis=0)) / np.sqrt(mesh.area)


def test_bent_shape_true_map_is_more_rigid_than_its_mirror(bilateral_pair):
    # The mirror of a left/right symmetric shape is an isometry as good as the truth; on the bent,
    # moved copy the truth still moves patches nearly rigidly and the mirror does not.
    patches = PatchRigidity(unit_area_points(bilateral_pair.target), 0.2)
    xs = unit_area_points(bilateral_pair.source)
    truth = np.nanmedian(patches(xs[bilateral_pair.truth]))
    mirror = np.nanmedian(patches(xs[bilateral_pair.mirror]))
    assert truth < 0.02
    assert mirror > max(0.04, 5 * truth)


def test_match_reports_and_can_skip_the_rigidity_term(bilateral_pair, bilateral_bases):
    from shapes import K

    from fmaps_core import match

    bs, bt = bilateral_bases
    kw = dict(k=K, source_basis=bs, target_basis=bt)
    with_term = match(bilateral_pair.source, bilateral_pair.target, **kw)
    without = match(bilateral_pair.source, bilateral_pair.target, w_rigid=0, **kw)
    assert all(c["patch_rigidity"] >= 0 for c in with_term.info["candidates"])
    assert "patch_rigidity" not in without.info["candidates"][0]
    for r in (with_term, without):
        assert bilateral_pair.error(r.target_to_source) < 0.06
