"""The precise map: a coarse point map continued on every vertex into larger bases on a shape with a known map."""

import numpy as np
import pytest
from scipy.linalg import expm
from shapes import K

import fmaps_core as fc
from fmaps_core import compute_basis, fmap_from_pointwise, pointwise_from_fmap
from fmaps_core.maps.precise import precise_map


@pytest.fixture(scope="module")
def big_bases(bent_pair):
    return [compute_basis(m, 60).scaled_to_unit_area() for m in (bent_pair.source, bent_pair.target)]


@pytest.mark.parametrize("seed", [2, 3])
def test_precise_map_lowers_the_error_of_a_poor_map(bent_pair, big_bases, seed):
    bs, bt = big_bases
    C0 = fmap_from_pointwise(bent_pair.truth, bs, bt, 20, 20)
    S = np.random.default_rng(seed).standard_normal(C0.shape)
    T0 = pointwise_from_fmap(C0 @ expm(0.15 * (S - S.T)), bs, bt)  # the true map turned a little in its basis
    before = bent_pair.error(T0)
    assert before > 0.08
    C, T = precise_map(T0, bs, bt, bent_pair.source, bent_pair.target, k_start=20, k_final=60)
    after = bent_pair.error(T)
    assert C.shape == (60, 60) and T.shape == (bent_pair.target.n_vertices,)
    assert after < 0.035 and after < 0.5 * before


def test_precise_map_keeps_an_exact_map(rigid_pair):
    bs, bt = [compute_basis(m, K).scaled_to_unit_area() for m in (rigid_pair.source, rigid_pair.target)]
    C, T = precise_map(rigid_pair.truth, bs, bt, rigid_pair.source, rigid_pair.target, k_start=20, k_final=K)
    assert rigid_pair.error(T) < 1e-3
    assert np.allclose(C.T @ C, np.eye(K), atol=0.05)  # a rigid copy's map is orthonormal
    assert np.allclose(C, fmap_from_pointwise(T, bs, bt, K, K))  # C is the projection of the point map


def test_precise_map_refuses_bad_sizes(bent_pair, big_bases):
    bs, bt = big_bases
    bent_pair_meshes = bent_pair.source, bent_pair.target
    with pytest.raises(fc.OptionError, match="k_start < k_final"):
        precise_map(bent_pair.truth, bs, bt, *bent_pair_meshes, k_start=60, k_final=60)
    with pytest.raises(fc.OptionError, match="k_start < k_final <= 60"):
        precise_map(bent_pair.truth, bs, bt, *bent_pair_meshes, k_start=20, k_final=80)
    with pytest.raises(fc.OptionError, match="at least one step"):
        precise_map(bent_pair.truth, bs, bt, *bent_pair_meshes, k_start=20, k_final=40, n_steps=0)
    with pytest.raises(fc.MapError):
        precise_map(bent_pair.truth[:-1], bs, bt, *bent_pair_meshes, k_start=20, k_final=40)
