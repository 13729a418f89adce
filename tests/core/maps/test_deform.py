"""Deformation rounds (maps/deform.py): a smooth displacement of the source onto the target, matching in 3-D."""

import numpy as np
import pytest
from shapes import K, bend_z, creature, known_map, rotation

import fmaps_core as fc
from fmaps_core import compute_basis, fmap_from_pointwise
from fmaps_core.maps.deform import deformed_maps


def _stretched(v):
    """Unevenly stretched: wider, and the +z end longer than the -z end (not an isometry)."""
    v = v * [1.25, 1.0, 1.0]
    v[:, 2] *= 1 + 0.25 * v[:, 2]
    return v


@pytest.fixture(scope="module")
def stretched_pair():
    source = creature(symmetric=False, subdivisions=4)
    moved = bend_z(_stretched(source.vertices), 3.0) @ rotation([0.3, 0.6, 0.9]).T * 1.7 + [0.3, -1.0, 2.0]
    pair = known_map(source, moved, seed=4)
    return pair, [compute_basis(m, 60).scaled_to_unit_area() for m in (pair.source, pair.target)]


def _run(pair, bases, C, T, **kw):
    bs, bt = bases
    return deformed_maps(C, T, bs, bt, pair.source.vertices, pair.source.faces, pair.target.vertices,
                         pair.target.faces, **kw)


def test_the_true_map_of_a_stretched_copy_stays_where_zoomout_drifts(stretched_pair):
    # Between shapes that are not isometric the true map is no fixed point of ZoomOut, whose energies
    # prefer a slid map; aligned in 3-D, the true map stays (within a vertex spacing).
    pair, (bs, bt) = stretched_pair
    C_true = fmap_from_pointwise(pair.truth, bs, bt, 60, 60)
    _, T_zoomout = fc.zoomout(fmap_from_pointwise(pair.truth, bs, bt, 59, 59), bs, bt, k_final=60, n_samples=None)
    C, T = _run(pair, (bs, bt), C_true, pair.truth)
    drift = pair.error(T_zoomout)
    assert drift > 0.005
    assert pair.error(T) < 0.003 and pair.error(T) < 0.3 * drift
    assert C.shape == (60, 60) and np.allclose(C, fmap_from_pointwise(T, bs, bt, 60, 60))  # C is T's projection


def test_a_rigid_copy_keeps_its_exact_map_at_any_scale(rigid_pair):
    bs, bt = [compute_basis(m, K).scaled_to_unit_area() for m in (rigid_pair.source, rigid_pair.target)]
    C0 = fmap_from_pointwise(rigid_pair.truth, bs, bt, K, K)
    big = fc.Mesh(rigid_pair.target.vertices * 3.0, rigid_pair.target.faces)  # coordinates at unit area
    _, T = deformed_maps(C0, rigid_pair.truth, bs, bt, rigid_pair.source.vertices, rigid_pair.source.faces,
                         big.vertices, big.faces, n_rounds=2)
    assert rigid_pair.error(T) < 1e-3


def test_no_rounds_is_refused(rigid_pair):
    bs, bt = [compute_basis(m, 20).scaled_to_unit_area() for m in (rigid_pair.source, rigid_pair.target)]
    args = (np.eye(20), rigid_pair.truth, bs, bt, rigid_pair.source.vertices, rigid_pair.source.faces,
            rigid_pair.target.vertices, rigid_pair.target.faces)
    with pytest.raises(fc.OptionError, match="at least one round"):
        deformed_maps(*args, n_rounds=0)
