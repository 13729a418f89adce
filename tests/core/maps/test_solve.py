"""The energy solve and the extrinsic height descriptors that feed it."""

import numpy as np
from shapes import K, rotation

import fmaps_core as fc
from fmaps_core.maps.solve import solve_energy
from fmaps_core.spectral.descriptors import height_functions


def _energy_problem(seed, k=8, d=12):
    rng = np.random.default_rng(seed)
    A, B = rng.normal(size=(k, d)), rng.normal(size=(k, d))
    evals = np.sort(rng.uniform(0, 50, size=k))
    ops = rng.normal(size=(3, k, k))
    return A, B, evals, ops


def _energy(C, A, B, evals, ops, w_lap=1e-2, w_dcomm=1e-1):
    from fmaps_core.maps.solve import laplacian_mask
    e = np.sum((C @ A - B) ** 2) + w_lap * np.sum(laplacian_mask(evals, evals) * C**2)
    return e + w_dcomm * sum(np.sum((C @ o - o @ C) ** 2) for o in ops)


def test_solve_energy_is_the_exact_minimiser():
    A, B, evals, ops = _energy_problem(0)
    C = solve_energy(A, B, evals, evals, dcomm_source=ops, dcomm_target=ops)
    e0 = _energy(C, A, B, evals, ops)
    rng = np.random.default_rng(1)
    for _ in range(20):
        assert _energy(C + 1e-3 * rng.normal(size=C.shape), A, B, evals, ops) > e0


def test_stacked_targets_solve_like_one_at_a_time():
    A, B, evals, ops = _energy_problem(2)
    B2 = B[::-1].copy()
    both = solve_energy(A, np.stack([B, B2]), evals, evals, dcomm_source=ops, dcomm_target=ops)
    assert both.shape == (2, 8, 8)
    for Bi, Ci in zip((B, B2), both, strict=True):
        np.testing.assert_allclose(Ci, solve_energy(A, Bi, evals, evals, dcomm_source=ops, dcomm_target=ops),
                                   atol=1e-10)


def test_pinned_columns_are_kept():
    # Pinning pairs w e_i -> w s_i e_i (the sign-flip starts of match) fix the first columns of C.
    A, B, evals, ops = _energy_problem(3)
    s = np.array([1.0, -1.0, -1.0])
    E = np.zeros((8, 3))
    E[np.arange(3), np.arange(3)] = 100.0
    C = solve_energy(np.hstack([A, E]), np.hstack([B, E * s]), evals, evals, dcomm_source=ops, dcomm_target=ops)
    np.testing.assert_allclose(C[:, :3], np.eye(8)[:, :3] * s, atol=5e-3)


def test_heights_on_a_sphere_match_the_cap_formula(sphere):
    # On a sphere of radius R the surface within chord r of a point lies below its tangent plane at
    # heights spread uniformly over [0, r^2 / 2R] (Archimedes), so the mean height over r is -r / 4R,
    # R in units of sqrt(area): R = 1 / sqrt(4 pi).
    b = fc.compute_basis(sphere, K)
    radii = (0.08, 0.16, 0.3)
    H = height_functions(sphere.vertices, sphere.faces, b, radii=radii, n_probes=sphere.n_vertices,
                         n_queries=sphere.n_vertices)
    R = 1 / np.sqrt(4 * np.pi)
    for c, r in enumerate(radii):
        np.testing.assert_allclose(H[:, c], -r / (4 * R), rtol=0.06)


def test_heights_ignore_rigid_motion_scale_and_winding(asym, asym_basis):
    H = height_functions(asym.vertices, asym.faces, asym_basis)
    moved = 3.0 * asym.vertices @ rotation([0.3, -1.1, 0.7]).T + [5.0, -2.0, 1.0]
    flipped = fc.Mesh(moved, asym.faces[:, ::-1])
    H2 = height_functions(flipped.vertices, flipped.faces, fc.compute_basis(flipped, K))
    np.testing.assert_allclose(H2, H, atol=1e-6 * np.abs(H).max())
    # ... and they are not constant: they describe the shape.
    assert np.all(H.std(axis=0) > 0.1 * np.abs(H).mean(axis=0))


def test_commutator_normal_equals_its_kronecker_form():
    # sum_f K_f^T K_f with K_f = P_s^T kron I - I kron P_t, here for a rectangular map (k_t != k_s).
    from fmaps_core.maps.solve import _commutator_normal
    rng = np.random.default_rng(5)
    Ps, Pt = rng.normal(size=(4, 3, 3)), rng.normal(size=(4, 5, 5))
    K = [np.kron(p.T, np.eye(5)) - np.kron(np.eye(3), t) for p, t in zip(Ps, Pt, strict=True)]
    np.testing.assert_allclose(_commutator_normal(Ps, Pt), sum(k.T @ k for k in K), atol=1e-12)
