"""Map algebra (fmaps_core.fmap): vector space, composition, inverse, identity, checked bases (§5.2, §5.6)."""

import numpy as np
import pytest
from scipy.stats import special_ortho_group
from shapes import K, creature

import fmaps_core as fc
from fmaps_core import Basis, FunctionalMap, MapError, Match


@pytest.fixture(scope="module")
def three_bases(bilateral_bases, asym_basis):
    bs, bt = bilateral_bases
    return bs, bt, asym_basis


def orthonormal_map(source, target, seed, k=20):
    return FunctionalMap(special_ortho_group.rvs(k, random_state=seed), source, target)


def test_vector_space_and_interpolation(bilateral_pair, bilateral_bases):
    bs, bt = bilateral_bases
    A = FunctionalMap.from_point_map(bilateral_pair.truth, bs, bt)
    B = FunctionalMap.from_point_map(bilateral_pair.mirror, bs, bt)
    assert A.shape == (K, K) and A.source_basis is bs and A.target_basis is bt
    np.testing.assert_allclose((A + B).C, A.C + B.C)
    np.testing.assert_allclose((A - B).C, A.C - B.C)
    np.testing.assert_allclose((2 * A - A).C, A.C)
    np.testing.assert_allclose((A * 0.5).C, (A / 2).C)
    np.testing.assert_allclose((-A).C, -A.C)
    mix = A.interpolate(B, 0.3)
    np.testing.assert_allclose(mix.C, 0.3 * A.C + 0.7 * B.C)
    np.testing.assert_allclose(fc.interpolate(A, B, 1.0).C, A.C)
    # An equal copy of a basis is the same basis; a truncation is the same basis in its leading functions.
    copy = Basis(bs.evals.copy(), bs.evecs.copy(), bs.mass.copy())
    np.testing.assert_allclose((FunctionalMap(A.C, copy, bt) + A).C, 2 * A.C)
    np.testing.assert_allclose((A.truncate(10, 10) + FunctionalMap(B.C[:10, :10], bs.truncate(10), bt)).C,
                               A.C[:10, :10] + B.C[:10, :10])


def test_identity_laws(bilateral_pair, bilateral_bases):
    bs, bt = bilateral_bases
    A = FunctionalMap.from_point_map(bilateral_pair.truth, bs, bt)
    np.testing.assert_array_equal((A @ FunctionalMap.identity(bs)).C, A.C)
    np.testing.assert_array_equal((FunctionalMap.identity(bt) @ A).C, A.C)
    assert FunctionalMap.identity(bs, 10).shape == (10, 10)
    assert FunctionalMap.identity(bs).distance_from_identity() == 0.0
    # The point map of a shape onto itself projects to (nearly) the identity; its mirror does not.
    S = FunctionalMap.from_point_map(np.arange(bs.n_vertices), bs, bs)
    assert S.distance_from_identity() < 1e-8
    mirror_on_source = bilateral_pair.mirror[np.argsort(bilateral_pair.truth)]
    assert FunctionalMap.from_point_map(mirror_on_source, bs, bs).distance_from_identity() > 0.5


def test_composition_inverse_of_orthonormal_maps(three_bases):
    b1, b2, b3 = three_bases
    A = orthonormal_map(b1, b2, seed=1)  # M -> N
    B = orthonormal_map(b2, b3, seed=2)  # N -> L
    BA = B @ A
    assert BA.source_basis is b1 and BA.target_basis is b3
    np.testing.assert_allclose(BA.C, B.C @ A.C)
    assert BA.orthogonality_error() < 1e-12
    np.testing.assert_allclose(BA.inverse().C, (A.inverse() @ B.inverse()).C, atol=1e-12)
    np.testing.assert_allclose(BA.inverse().C, BA.inverse(method="pinv").C, atol=1e-10)
    np.testing.assert_allclose(BA.inverse().C, BA.C.T)  # orthonormal: the transpose
    assert (A.inverse() @ A).distance_from_identity() < 1e-12
    assert (A @ A.inverse()).distance_from_identity() < 1e-12


def test_inverse_of_a_general_map_is_the_pseudo_inverse(bilateral_pair, bilateral_bases):
    bs, bt = bilateral_bases
    A = FunctionalMap.from_point_map(bilateral_pair.truth, bs, bt)
    assert 1e-3 < A.orthogonality_error() < 0.5  # near-isometry: nearly, not exactly, orthonormal
    inv = A.inverse()
    assert inv.source_basis is bt and inv.target_basis is bs
    np.testing.assert_allclose(inv.C, np.linalg.pinv(A.C, rcond=1e-10))
    assert (inv @ A).distance_from_identity() < 1e-8
    # A rectangular map has a left inverse when it has more target functions than source functions.
    R = A.truncate(K, 15)
    assert (R.inverse() @ R).distance_from_identity() < 1e-8
    with pytest.raises(fc.OptionError):
        A.inverse(method="solve")


def test_mismatched_bases_and_shapes_raise(bilateral_pair, three_bases):
    b1, b2, b3 = three_bases
    A = orthonormal_map(b1, b2, seed=3)
    with pytest.raises(MapError, match="different source bases"):
        A + orthonormal_map(b3, b2, seed=4)
    with pytest.raises(MapError, match="different target bases"):
        A - orthonormal_map(b1, b3, seed=4)
    with pytest.raises(MapError, match="do not meet"):
        A @ A  # A ends on N, not on M
    with pytest.raises(MapError, match="truncate"):
        orthonormal_map(b2, b3, seed=5, k=15) @ A  # 15 source functions against 20 target ones
    with pytest.raises(MapError, match="shapes"):
        A + A.truncate(20, 10)
    with pytest.raises(MapError):
        A.interpolate(orthonormal_map(b2, b1, seed=6), 0.5)
    with pytest.raises(MapError, match="real number"):
        A * np.ones(20)
    with pytest.raises(MapError, match="real number"):
        np.ones(20) * A
    with pytest.raises(MapError):
        A @ np.ones(20)
    with pytest.raises(TypeError):
        A + 1.0
    with pytest.raises(MapError, match="onto itself"):
        A.distance_from_identity()
    with pytest.raises(MapError, match="basis has"):
        FunctionalMap(np.eye(K + 1), b1, b2)
    with pytest.raises(MapError, match="NaN"):
        FunctionalMap(np.full((3, 3), np.nan), b1, b2)
    with pytest.raises(MapError, match="shape"):
        A.transfer(np.zeros(b1.n_vertices + 1))
    with pytest.raises(MapError):
        FunctionalMap.from_point_map(np.zeros(3, dtype=int), b1, b2)


def test_point_map_round_trip(rigid_pair):
    bs, bt = (fc.compute_basis(m, K).scaled_to_unit_area() for m in (rigid_pair.source, rigid_pair.target))
    A = FunctionalMap.from_point_map(rigid_pair.truth, bs, bt)
    assert A.orthogonality_error() < 0.05  # a rigid copy: the map of an isometry is orthonormal
    assert rigid_pair.error(A.to_point_map()) < 1e-3


def test_horse_algebra(bilateral_pair, bilateral_bases):
    """Figure 1: the orientation-preserving map = the ambivalent map - the orientation-reversing one.

    On a left/right-symmetric shape, the ambivalent map sends f to f o T + f o (mirror o T): it keeps
    the symmetric part of a function (doubled) and loses the antisymmetric part. Subtracting the
    orientation-reversing map (here: the truth composed with the shape's own symmetry, by @) gives
    back a map that tells left from right.
    """
    bs, bt = bilateral_bases
    pair = bilateral_pair
    truth = FunctionalMap.from_point_map(pair.truth, bs, bt)
    symmetry = FunctionalMap.from_point_map(pair.mirror[np.argsort(pair.truth)], bs, bs)  # source onto itself
    reversing = truth @ symmetry
    direct = FunctionalMap.from_point_map(pair.mirror, bs, bt)
    assert np.linalg.norm((reversing - direct).C) < 0.25 * np.linalg.norm(direct.C)
    ambivalent = truth + reversing

    v = pair.source.vertices
    x = v[:, 0] - np.average(v[:, 0], weights=bs.mass)  # antisymmetric under the mirror x -> -x
    z = v[:, 2]  # symmetric
    ref = np.linalg.norm(truth.transfer(x))
    assert np.linalg.norm(ambivalent.transfer(x)) < 0.1 * ref
    np.testing.assert_allclose(ambivalent.transfer(z), 2 * truth.transfer(z), atol=0.1 * np.abs(z).max())

    preserving = ambivalent - reversing
    T = preserving.to_point_map()
    assert pair.error(T) < 0.05
    assert pair.error(T) < 0.2 * pair.error(T, truth=pair.mirror)
    T_amb = ambivalent.to_point_map()  # cannot tell left from right: far from the truth in places
    assert pair.error(T_amb) > 2 * pair.error(T)


def test_match_exposes_its_functional_map(bilateral_bases):
    bs, bt = bilateral_bases
    C = special_ortho_group.rvs(K, random_state=0)
    m = Match(C, np.zeros(bt.n_vertices, dtype=np.int64), bs, bt)
    fm = m.fmap
    assert isinstance(fm, FunctionalMap) and fm.source_basis is bs and fm.target_basis is bt
    np.testing.assert_array_equal(fm.C, m.C)
    f = bs.evecs[:, 3]
    np.testing.assert_allclose(m.transfer(f), fm.transfer(f))
    with pytest.raises(MapError, match="no bases"):
        _ = Match(C, m.target_to_source).fmap
    assert "FunctionalMap(40x40" in repr(fm)


def test_a_basis_of_another_shape_never_fits():
    other = fc.compute_basis(creature(symmetric=False, subdivisions=2), 10)
    same = fc.compute_basis(creature(symmetric=True, subdivisions=2), 10)
    A = FunctionalMap(np.eye(10), same, same)
    with pytest.raises(MapError):
        A + FunctionalMap(np.eye(10), other, other)  # same vertex count, another geometry


def test_composition_follows_the_point_maps(asym_basis, bent_pair, rigid_pair):
    """M -> N then N -> L, composed with @, is the direct M -> L map (the point maps compose the same way)."""
    bM = asym_basis
    bN, bL = fc.compute_basis(bent_pair.target, K), fc.compute_basis(rigid_pair.target, K)
    A = FunctionalMap.from_point_map(bent_pair.truth, bM, bN)  # M -> N
    n_from_l = np.argsort(bent_pair.truth)[rigid_pair.truth]  # L vertex -> N vertex over the same M vertex
    B = FunctionalMap.from_point_map(n_from_l, bN, bL)  # N -> L
    direct = FunctionalMap.from_point_map(rigid_pair.truth, bM, bL)
    BA = B @ A
    assert BA.source_basis is bM and BA.target_basis is bL
    # Exact in the leading functions; towards k the composed map misses what N's first k functions
    # cannot carry (measured relative differences: 1e-4 at 10, 0.006 at 20, 0.22 over all 40).
    assert np.linalg.norm((BA - direct).C[:20, :20]) < 0.02 * np.linalg.norm(direct.C[:20, :20])
    assert rigid_pair.error(BA.to_point_map()) < 0.02
    with pytest.raises(MapError, match="do not meet"):
        A @ B  # L -> ... does not start where B ends
