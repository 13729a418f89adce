"""HKS, WKS, landmark and region functions."""

import numpy as np
import pytest
from shapes import K, rotation

import fmaps_core as fc
from fmaps_core import compute_basis, hks, landmark_functions, region_functions, wks


@pytest.fixture(scope="module")
def moved_bases(asym, asym_basis):
    """Unit-area bases of the shape, a rigidly moved copy and a rigidly moved, 2.5x scaled copy."""
    R = rotation([1.0, -2.0, 0.5])
    moved = compute_basis(asym.transformed(R, 1.0, (3, -2, 1)), K)
    scaled = compute_basis(asym.transformed(R, 2.5, (3, -2, 1)), K)
    return asym_basis.scaled_to_unit_area(), moved.scaled_to_unit_area(), scaled.scaled_to_unit_area(), scaled


@pytest.mark.parametrize("descriptor", [hks, wks])
def test_shape_and_sign(asym_basis, descriptor):
    d = descriptor(asym_basis.scaled_to_unit_area())
    assert d.shape == (asym_basis.n_vertices, 100)
    assert np.all(np.isfinite(d)) and np.all(d >= 0)
    assert descriptor(asym_basis, 17).shape == (asym_basis.n_vertices, 17)
    assert np.ptp(d, axis=0).min() > 0  # every scale tells vertices apart


@pytest.mark.parametrize("descriptor", [hks, wks])
def test_columns_are_normalised(asym_basis, descriptor):
    """Each column is divided by its trace, so it integrates to one over the surface."""
    for b in (asym_basis, asym_basis.scaled_to_unit_area()):
        np.testing.assert_allclose(b.mass @ descriptor(b, 30), 1.0, rtol=1e-8)


@pytest.mark.parametrize("descriptor", [hks, wks])
def test_invariant_to_rigid_motion_and_scale(moved_bases, descriptor):
    base, moved, scaled, scaled_raw = moved_bases
    d = descriptor(base)
    scale = np.abs(d).max()
    np.testing.assert_allclose(descriptor(moved), d, atol=1e-8 * scale)
    np.testing.assert_allclose(descriptor(scaled), d, atol=1e-8 * scale)
    # Without the unit-area scaling the values change with size.
    assert np.abs(descriptor(scaled_raw) - d).max() > 0.1 * scale


def test_hks_explicit_times(asym_basis):
    b = asym_basis.scaled_to_unit_area()
    d = hks(b, times=[1e-3, 1e-2, 10.0])
    assert d.shape == (b.n_vertices, 3)
    # After a long time only the slowest non-constant mode is left: HKS follows phi_1^2.
    assert np.corrcoef(d[:, 2], b.evecs[:, 1] ** 2)[0, 1] > 0.999
    assert np.corrcoef(d[:, 0], b.evecs[:, 1] ** 2)[0, 1] < 0.9


def test_descriptors_need_non_constant_modes(asym):
    tiny = compute_basis(asym, 2)
    with pytest.raises(fc.OptionError):
        hks(tiny)
    with pytest.raises(fc.OptionError):
        wks(tiny)


def test_landmark_functions_peak_at_landmarks(asym_basis):
    b = asym_basis.scaled_to_unit_area()
    idx = [3, 200, 450]
    f = landmark_functions(b, idx)
    assert f.shape == (b.n_vertices, 3)
    np.testing.assert_allclose(np.abs(f).max(axis=0), 1.0)
    np.testing.assert_array_equal(np.argmax(f, axis=0), idx)
    two = landmark_functions(b, idx, times=[1e-3, 1e-2])
    assert two.shape == (b.n_vertices, 6)


def test_landmark_out_of_range(asym_basis):
    with pytest.raises(fc.OptionError):
        landmark_functions(asym_basis, [0, asym_basis.n_vertices])
    with pytest.raises(fc.OptionError):
        landmark_functions(asym_basis, [-1])


def test_region_functions():
    mask = np.zeros(6, bool)
    mask[[1, 2]] = True
    f = region_functions(6, [[0, 5], mask])
    np.testing.assert_array_equal(f, [[1, 0], [0, 1], [0, 1], [0, 0], [0, 0], [1, 0]])
    with pytest.raises(fc.OptionError):
        region_functions(6, [np.ones(5, bool)])
