"""A known map represented in n eigenfunctions and recovered (§5.1, the paper's Figures 3 and 4, in small)."""

import numpy as np
import pytest
from shapes import K

from fmaps_core import compute_basis, fmap_from_pointwise, pointwise_from_fmap

NS = (5, 10, 20, K)


@pytest.fixture(scope="module")
def bent_bases(bent_pair):
    return [compute_basis(m, K).scaled_to_unit_area() for m in (bent_pair.source, bent_pair.target)]


def test_recovered_map_error_falls_as_n_grows(bent_pair, bent_bases):
    """Through C and back: the more eigenfunctions, the closer the recovered map to the known one."""
    bs, bt = bent_bases
    errors, exact = [], []
    for n in NS:
        C = fmap_from_pointwise(bent_pair.truth, bs, bt, k_source=n, k_target=n)
        T = pointwise_from_fmap(C, bs, bt)
        errors.append(bent_pair.error(T, every=1))
        exact.append(np.mean(T == bent_pair.truth))
    assert all(a > b for a, b in zip(errors, errors[1:], strict=False)), errors
    assert errors[0] > 0.01  # five functions cannot tell the vertices apart
    assert errors[-1] < 1e-3 and exact[-1] > 0.99  # forty functions nearly recover the map (642 vertices)


def test_near_isometry_C_is_sparse_but_keeps_the_energy(bent_pair, bent_bases):
    """Few entries of |C| exceed 0.1, fewer as n grows, and they carry nearly all of C (near-orthonormal)."""
    bs, bt = bent_bases
    shares = []
    for n in (10, K):
        C = fmap_from_pointwise(bent_pair.truth, bs, bt, k_source=n, k_target=n)
        big = np.abs(C) > 0.1
        shares.append(big.mean())
        energy = (C**2).sum()
        assert energy > 0.85 * n  # not sparse merely by being small: columns keep their unit norm
        assert (C[big] ** 2).sum() > 0.95 * energy
    assert shares[1] < 0.2 and shares[1] < shares[0]
    # A map with no structure spreads C thin: its entries above 0.1 hold little of it.
    rand = np.random.default_rng(0).integers(0, bs.n_vertices, bt.n_vertices)
    C = fmap_from_pointwise(rand, bs, bt)
    assert (C[np.abs(C) > 0.1] ** 2).sum() < 0.6 * (C**2).sum()
