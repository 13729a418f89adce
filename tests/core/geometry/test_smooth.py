"""The denoised copy the operators are built on (fmaps_core/geometry/smooth.py)."""

import numpy as np
import pytest
from shapes import K, icosphere, rotation

import fmaps_core as fc
from fmaps_core.geometry.smooth import denoised
from fmaps_core.spectral.descriptors import wks


def _noisy(mesh, scale, seed=0):
    h = np.linalg.norm(mesh.vertices[mesh.faces[:, 0]] - mesh.vertices[mesh.faces[:, 1]], axis=1).mean()
    return fc.Mesh(mesh.vertices + np.random.default_rng(seed).normal(scale=scale * h, size=mesh.vertices.shape), mesh.faces)


def test_noise_goes_and_the_shape_stays():
    sphere = icosphere(4)
    noisy = _noisy(sphere, 0.2)
    smooth = denoised(noisy, 10)
    assert smooth.n_vertices == noisy.n_vertices and np.array_equal(smooth.faces, noisy.faces)
    r_noisy, r_smooth = np.linalg.norm(noisy.vertices, axis=1), np.linalg.norm(smooth.vertices, axis=1)
    assert r_smooth.std() < r_noisy.std() / 2  # bumps at the edges' scale mostly gone (measured 0.38x)
    assert abs(r_smooth.mean() - 1.0) < 0.01  # and the sphere is not shrunk (Taubin's lambda|mu)
    assert np.allclose(np.linalg.norm(denoised(sphere, 10).vertices, axis=1), 1.0, atol=0.01)


def test_no_steps_is_the_mesh_and_the_input_is_untouched():
    noisy = _noisy(icosphere(2), 0.2)
    before = noisy.vertices.copy()
    assert denoised(noisy, 0) is noisy
    denoised(noisy, 5)
    assert np.array_equal(noisy.vertices, before)


def test_rigid_motion_and_scale_commute_with_it():
    noisy = _noisy(icosphere(3), 0.2)
    R = rotation([0.4, -1.1, 0.7])
    moved = fc.Mesh(3.0 * noisy.vertices @ R.T + [1, 2, 3], noisy.faces)
    assert np.allclose(denoised(moved, 10).vertices, 3.0 * denoised(noisy, 10).vertices @ R.T + [1, 2, 3])


def test_vertices_in_no_face_stay():
    sphere = icosphere(2)
    loose = fc.Mesh(np.vstack([sphere.vertices, [[5.0, 5.0, 5.0]]]), sphere.faces)
    assert np.array_equal(denoised(loose, 10).vertices[-1], [5.0, 5.0, 5.0])


def test_denoised_descriptors_of_a_noisy_copy_match_the_clean_ones():
    """What the operators need: the wave kernel signature of a noisy copy, denoised, is close to the clean one's."""
    sphere = fc.Mesh(icosphere(4).vertices * [1.0, 0.7, 0.5], icosphere(4).faces)  # an ellipsoid: distinct modes
    noisy = _noisy(sphere, 0.3)

    def misfit(a, b):
        da, db = wks(fc.compute_basis(a, K).scaled_to_unit_area(), 20), wks(fc.compute_basis(b, K).scaled_to_unit_area(), 20)
        return np.linalg.norm(da - db) / np.linalg.norm(da - da.mean(axis=0))

    assert misfit(denoised(sphere, 10), denoised(noisy, 10)) < 0.7 * misfit(sphere, noisy)  # measured 0.55x


def test_only_noisy_meshes_are_smoothed_by_default():
    """denoise=0 smooths a mesh when smoothing lowers its roughness clearly: noise does, a clean surface not."""
    from shapes import creature, tube

    from fmaps_core.geometry.smooth import denoise_steps, operator_copy, roughness

    clean = [icosphere(3), icosphere(4), creature(True), creature(False, subdivisions=4), fc.Mesh(*tube())]
    for mesh in clean:
        assert denoise_steps(mesh, 0) == 0 and operator_copy(mesh, 0) is mesh
        assert denoise_steps(mesh, 3) == 3  # a given number of steps is taken as it is
    for mesh in clean[:4]:  # (the open tube's rim vertices have one-sided umbrellas)
        assert denoise_steps(_noisy(mesh, 0.2), 0) == 10
    # Noise counts against the surface's own curvature at the edges' scale: a tenth of an edge on a coarse
    # 642-vertex sphere (ratio 1.19) is not noisy, on the 2562-vertex one (2.0) it is.
    assert denoise_steps(_noisy(icosphere(3), 0.1), 0) == 0 and denoise_steps(_noisy(icosphere(4), 0.1), 0) == 10
    # Roughness is about curvature, whatever the resolution or the size.
    assert abs(roughness(icosphere(3)) / roughness(icosphere(4)) - 1.0) < 0.1
    assert roughness(fc.Mesh(5.0 * icosphere(3).vertices, icosphere(3).faces)) == pytest.approx(roughness(icosphere(3)))


def test_a_noisy_target_gets_the_bases_of_its_smoothed_copy_and_match_bases_rebuilds_them(bilateral_pair):
    src, tgt = bilateral_pair.source, _noisy(bilateral_pair.target, 0.2)
    m = fc.match(src, tgt, k=K, k_init=20)
    assert m.info["denoised"] == [0, 10] and m.basis_options()["denoise"] == 0
    bs, bt = fc.match_bases(src, tgt, **m.basis_options())
    np.testing.assert_allclose(bt.evals, m.target_basis.evals)
    np.testing.assert_allclose(bt.mass, m.target_basis.mass)
    np.testing.assert_allclose(bt.mass, fc.match_bases(src, denoised(tgt, 10), K)[1].mass)
