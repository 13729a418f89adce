"""Spectral ICP and ZoomOut improve poor initial maps on shapes with a known map."""

import numpy as np
import pytest
from scipy.linalg import expm
from shapes import K

import fmaps_core as fc
from fmaps_core import compute_basis, fmap_from_pointwise, icp, pointwise_from_fmap, zoomout


def bases(pair, k=K):
    return [compute_basis(m, k).scaled_to_unit_area() for m in (pair.source, pair.target)]


def perturbed(C, eps, seed):
    """C composed with a random rotation exp(eps * S) of its source coefficients."""
    S = np.random.default_rng(seed).standard_normal(C.shape)
    return C @ expm(eps * (S - S.T))


@pytest.fixture(scope="module")
def rigid_bases(rigid_pair):
    return bases(rigid_pair)


@pytest.fixture(scope="module")
def bent_bases(bent_pair):
    return bases(bent_pair)


@pytest.mark.parametrize("seed", [0, 2])
def test_icp_and_zoomout_recover_a_rigid_copy(rigid_pair, rigid_bases, seed):
    bs, bt = rigid_bases
    C0 = perturbed(fmap_from_pointwise(rigid_pair.truth, bs, bt, 20, 20), 0.15, seed)
    assert rigid_pair.error(pointwise_from_fmap(C0, bs, bt)) > 0.04
    C, T = icp(C0, bs, bt)
    assert C.shape == (20, 20) and rigid_pair.error(T) < 1e-3
    C, T = zoomout(C0, bs, bt, k_final=K)
    assert C.shape == (K, K) and rigid_pair.error(T) < 1e-3


@pytest.mark.parametrize("seed", [2, 3])
def test_icp_and_zoomout_lower_error_on_near_isometry(bent_pair, bent_bases, seed):
    bs, bt = bent_bases
    C0 = perturbed(fmap_from_pointwise(bent_pair.truth, bs, bt, 20, 20), 0.15, seed)
    before = bent_pair.error(pointwise_from_fmap(C0, bs, bt))
    assert before > 0.08
    after_icp = bent_pair.error(icp(C0, bs, bt)[1])
    after_zoomout = bent_pair.error(zoomout(C0, bs, bt, k_final=K)[1])
    assert after_icp < 0.05 and after_icp < 0.6 * before
    assert after_zoomout < 0.045 and after_zoomout < 0.5 * before


def test_zoomout_from_a_tiny_map(bent_pair, bent_bases):
    """ZoomOut grows a 3x3 map (too coarse to locate points) into an accurate 40x40 one."""
    bs, bt = bent_bases
    C0 = fmap_from_pointwise(bent_pair.truth, bs, bt, 3, 3)
    before = bent_pair.error(pointwise_from_fmap(C0, bs, bt))
    C, T = zoomout(C0, bs, bt)
    assert C.shape == (K, K)
    assert before > 0.1 and bent_pair.error(T) < 0.05


def test_one_sided_zoomout_on_all_vertices(bent_pair, bent_bases):
    bs, bt = bent_bases
    C0 = perturbed(fmap_from_pointwise(bent_pair.truth, bs, bt, 20, 20), 0.15, 2)
    C, T = zoomout(C0, bs, bt, step=3, n_samples=None, bidirectional=False)
    assert C.shape == (K, K) and bent_pair.error(T) < 0.045


def test_icp_returns_orthonormal_C_and_its_point_map(bent_pair, bent_bases):
    bs, bt = bent_bases
    C0 = perturbed(fmap_from_pointwise(bent_pair.truth, bs, bt, 15, 15), 0.1, 0)
    C, T = icp(C0, bs, bt)
    np.testing.assert_allclose(C.T @ C, np.eye(15), atol=1e-10)
    np.testing.assert_array_equal(T, pointwise_from_fmap(C, bs, bt))


def test_refinement_is_deterministic(bent_pair, bent_bases):
    bs, bt = bent_bases
    C0 = fmap_from_pointwise(bent_pair.truth, bs, bt, 5, 5)
    a, b = zoomout(C0, bs, bt, k_final=20, n_samples=300), zoomout(C0, bs, bt, k_final=20, n_samples=300)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_zoomout_options(bent_bases):
    bs, bt = bent_bases
    with pytest.raises(fc.OptionError):
        zoomout(np.eye(5)[:4], bs, bt)
    with pytest.raises(fc.OptionError):
        zoomout(np.eye(5), bs, bt, k_final=K + 1)
    with pytest.raises(fc.OptionError):
        zoomout(np.eye(5), bs, bt, step=0)
