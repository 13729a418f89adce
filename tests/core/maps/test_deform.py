"""Deformation rounds (maps/deform.py): a displacement of the source onto the target, matching in 3-D."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
from shapes import K, bend_z, creature, grid, icosphere, known_map, rotation

import fmaps_core as fc
import fmaps_core.maps.deform as deform
from fmaps_core import compute_basis, fmap_from_pointwise
from fmaps_core.maps.deform import deformed_maps
from fmaps_core.spectral.descriptors import vertex_normals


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


def test_the_true_map_of_a_stretched_copy_stays_where_zoomout_drifts(stretched_pair, monkeypatch):
    # Between shapes that are not isometric the true map is no fixed point of ZoomOut, whose energies
    # prefer a slid map; aligned in 3-D, the true map stays (within a vertex spacing). Reliefs off: on this
    # smooth creature they are mostly its overall curvature, which the 25 % stretch changes (they move the
    # true map by about a vertex spacing; see the bumpy sphere below for what they are for).
    monkeypatch.setattr(deform, "RELIEF_WEIGHT", 0.0)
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


def test_a_pair_far_from_the_origin_keeps_its_map(rigid_pair):
    """Both meshes moved 1000 sizes away: the float32 searches see coordinates about one shared centre."""
    bs, bt = [compute_basis(m, K).scaled_to_unit_area() for m in (rigid_pair.source, rigid_pair.target)]
    C0 = fmap_from_pointwise(rigid_pair.truth, bs, bt, K, K)
    shift = 1000.0 * np.ptp(rigid_pair.source.vertices, axis=0).max()
    far = [m.vertices + shift for m in (rigid_pair.source, rigid_pair.target)]
    _, T = deformed_maps(C0, rigid_pair.truth, bs, bt, far[0], rigid_pair.source.faces, far[1],
                         rigid_pair.target.faces, n_rounds=2)
    assert rigid_pair.error(T) < 1e-3


def test_no_rounds_is_refused(rigid_pair):
    bs, bt = [compute_basis(m, 20).scaled_to_unit_area() for m in (rigid_pair.source, rigid_pair.target)]
    args = (np.eye(20), rigid_pair.truth, bs, bt, rigid_pair.source.vertices, rigid_pair.source.faces,
            rigid_pair.target.vertices, rigid_pair.target.faces)
    with pytest.raises(fc.OptionError, match="at least one round"):
        deformed_maps(*args, n_rounds=0)


def _bumpy_sphere(n_bumps=12, seed=0):
    """A unit sphere with Gaussian bumps: even everywhere for position and normal, but not for its relief."""
    sphere = icosphere(4)
    u = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    centres = np.random.default_rng(seed).standard_normal((n_bumps, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    bumps = sum(0.08 * np.exp(-((u - c) ** 2).sum(1) / (2 * 0.15**2)) for c in centres)
    return fc.Mesh(u * (1 + bumps)[:, None], sphere.faces, name="bumpy sphere")


def test_reliefs_stop_a_slide_that_position_and_normals_cannot_see(monkeypatch):
    # A map turned 12 degrees about an axis of a bumpy, stretched sphere: the deformed source lies on the
    # target either way, so without reliefs the slide stays; the bumps' reliefs pull it back.
    source = _bumpy_sphere()
    pair = known_map(source, (source.vertices * [1.1, 1.0, 0.9]) @ rotation([0.2, -0.4, 0.5]).T * 2.0 + 1.0, seed=1)
    bases = [compute_basis(m, 60).scaled_to_unit_area() for m in (pair.source, pair.target)]
    turn = cKDTree(source.vertices).query(source.vertices @ rotation([0, 0, np.radians(12)]).T)[1]
    T0 = turn[pair.truth]
    C0 = fmap_from_pointwise(T0, *bases, 60, 60)
    _, T = _run(pair, bases, C0, T0)
    with monkeypatch.context() as m:
        m.setattr(deform, "FINE_ROUNDS", 0)
        _, T_smooth = _run(pair, bases, C0, T0)
    monkeypatch.setattr(deform, "RELIEF_WEIGHT", 0.0)
    _, T_flat = _run(pair, bases, C0, T0)
    assert pair.error(T_flat) > 0.9 * pair.error(T0)
    assert pair.error(T) < 0.6 * pair.error(T0)
    assert pair.error(T) < 0.97 * pair.error(T_smooth)  # the rounds on every vertex fit what the basis cannot


def test_a_flat_sheet_in_any_pose_keeps_its_true_map():
    # A flat mesh has only rounding for relief; scaled up to unit spread it would be noise matched like bumps.
    v, f = grid(30, 30, 1.0, 1.0)
    jitter = np.random.default_rng(0).normal(scale=0.004, size=(len(v), 2))
    for turn in ([0.0, 0.0, 0.0], [0.3, 0.7, -0.4]):
        R = rotation(turn)
        source = fc.Mesh((v + np.c_[jitter, np.zeros(len(v))]) @ R.T, f)
        target = fc.Mesh((v * [1.1, 0.9, 1.0]) @ R.T, f)
        bs, bt = [compute_basis(m, 40).scaled_to_unit_area() for m in (source, target)]
        truth = np.arange(len(v))
        _, T = deformed_maps(fmap_from_pointwise(truth, bs, bt, 40, 40), truth, bs, bt, source.vertices, f,
                             target.vertices, f, n_rounds=3)
        assert (T != truth).mean() < 0.01


def test_reliefs_are_rigid_invariant_and_rise_on_bumps():
    source = _bumpy_sphere()
    moved = fc.Mesh(source.vertices @ rotation([0.3, 0.6, 0.9]).T * 2.5 + [1.0, -2.0, 0.5], source.faces)
    heights = []
    for m in (source, moved):
        x = deform._unit_area(m.vertices, m.faces)
        heights.append(deform._reliefs(x, vertex_normals(x, m.faces), compute_basis(m, 80).scaled_to_unit_area()))
    assert heights[0].shape == (source.n_vertices, len(deform.RELIEF_RADII))
    assert np.allclose(heights[0], heights[1], atol=1e-8)
    radius = np.linalg.norm(source.vertices, axis=1)
    top, bottom = radius > np.quantile(radius, 0.95), radius < np.quantile(radius, 0.2)
    # The bumps (0.04 sqrt(area) wide) stand out from the sphere between them at the scale that holds them,
    # and on average at every scale.
    assert (heights[0][top, -1] > heights[0][bottom, -1].max()).all()
    assert (heights[0][top].mean(axis=0) > heights[0][bottom].mean(axis=0)).all()


def test_a_vertex_in_no_face_leaves_the_fine_rounds_solvable(rigid_pair):
    # A loose vertex has neither a fit nor stiffness; the sparse system must stay regular.
    v = np.vstack([rigid_pair.source.vertices, rigid_pair.source.vertices.mean(0) + 5.0])
    loose = fc.Mesh(v, rigid_pair.source.faces)
    bs, bt = [compute_basis(m, 30).scaled_to_unit_area() for m in (loose, rigid_pair.target)]
    C0 = fmap_from_pointwise(rigid_pair.truth, bs, bt, 30, 30)
    C, T = deformed_maps(C0, rigid_pair.truth, bs, bt, loose.vertices, loose.faces, rigid_pair.target.vertices,
                         rigid_pair.target.faces, n_rounds=1)
    assert np.isfinite(C).all() and T.max() < loose.n_vertices
    assert rigid_pair.error(T) < 1e-3
