"""The denoised copy the operators are built on (fmaps_core/geometry/smooth.py)."""

import numpy as np
import pytest
from shapes import K, creature, icosphere, rotation

import fmaps_core as fc
from fmaps_core.geometry.smooth import NOISE_AMPLITUDE, denoised, noise_amplitude, pair_steps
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


def test_noise_amplitude_tells_noise_from_curvature_at_any_scale():
    """Clean surfaces, fine or coarse (42 and 162 vertices: curvature at the edges' scale), round or not, stay well
    below the threshold; noise of 0.1 edge length is above."""
    ellipsoid = fc.Mesh(icosphere(4).vertices * [1.0, 0.7, 0.5], icosphere(4).faces)
    clean = [icosphere(1), icosphere(2), icosphere(4), ellipsoid, creature(symmetric=False, subdivisions=2)]
    assert all(noise_amplitude(m) < 0.5 * NOISE_AMPLITUDE for m in clean)  # measured 0.001-0.015
    for m in clean:
        assert noise_amplitude(_noisy(m, 0.1)) > 1.2 * NOISE_AMPLITUDE  # measured 0.068-0.082
        assert noise_amplitude(_noisy(m, 0.2)) > 2 * NOISE_AMPLITUDE  # measured 0.123-0.146
    R = rotation([0.4, -1.1, 0.7])
    noisy = _noisy(ellipsoid, 0.1)
    moved = fc.Mesh(7.0 * noisy.vertices @ R.T + [1, 2, 3], noisy.faces)
    assert np.isclose(noise_amplitude(moved), noise_amplitude(noisy))
    loose = fc.Mesh(np.vstack([noisy.vertices, [[5.0, 5.0, 5.0]]]), noisy.faces)
    assert noise_amplitude(loose) == noise_amplitude(noisy)


def test_a_noisy_mesh_smooths_both_of_the_pair():
    """Default (None): both meshes get the steps when either is noisy, neither when both are clean; a number wins."""
    clean, other = icosphere(3), fc.Mesh(icosphere(3).vertices * [1.0, 0.8, 0.6], icosphere(3).faces)
    noisy = _noisy(other, 0.2)
    assert pair_steps(clean, other, None) == 0
    assert pair_steps(clean, noisy, None) == pair_steps(noisy, clean, None) == 10
    assert pair_steps(clean, noisy, 0) == 0 and pair_steps(clean, other, 3) == 3
    assert pair_steps(clean, noisy, None, bases_given=True) == 0  # a given basis is of its mesh as given
    for bad in (-1, 2.5, "3", True, float("nan")):
        with pytest.raises(fc.OptionError, match="denoise must be a whole number"):
            pair_steps(clean, noisy, bad)
        with pytest.raises(fc.OptionError, match="denoise must be a whole number"):
            fc.match_bases(clean, noisy, 10, denoise=bad)
