"""Generalized winding numbers, and the surface pushed through itself that they reveal."""

import numpy as np
import pytest
from shapes import icosphere, sphere_and_small_part

import fmaps_core as fc
from fmaps_core.geometry.winding import fast_winding_numbers, winding_numbers
from fmaps_core.spectral.descriptors import vertex_normals
from fmaps_core.spectral.layer import inside_out, offset_copy


def test_winding_numbers_count_the_sides_of_closed_and_open_surfaces():
    sphere = icosphere(3)
    points = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [2.0, 0.0, 0.0], [0.0, -5.0, 1.0]])
    np.testing.assert_allclose(winding_numbers(sphere.vertices, sphere.faces, points), [1, 1, 0, 0], atol=1e-5)
    # wound inward: -1 inside
    np.testing.assert_allclose(winding_numbers(sphere.vertices, sphere.faces[:, ::-1], points[:2]), [-1, -1], atol=1e-5)
    # the upper half alone: half a turn at the centre
    upper = sphere.faces[sphere.vertices[sphere.faces].mean(axis=1)[:, 2] > 0]
    assert abs(abs(winding_numbers(sphere.vertices, upper, points[:1])[0]) - 0.5) < 0.05


def test_a_body_deflated_past_its_small_part_is_inside_out():
    body = sphere_and_small_part()
    unit = 1.0 / np.sqrt(body.area)  # offsets are in sqrt(area)
    assert not inside_out(body)
    assert not inside_out(offset_copy(body, -0.1 * unit))  # thinner, still the right way out
    assert not inside_out(offset_copy(body, 0.3 * unit))  # a layer on it is fine
    # Deflated by 0.3, the small part (radius 0.2) goes through its centre: the body is inside out there.
    assert inside_out(offset_copy(body, -0.3 * unit))


def test_fast_winding_numbers_agree_with_the_exact_sum_on_and_off_the_surface():
    big, body = icosphere(4), sphere_and_small_part((4, 3))
    open_faces = big.faces[big.vertices[big.faces].mean(axis=1)[:, 2] > 0]  # a hemisphere: fractions
    turned = offset_copy(body, -0.3 / np.sqrt(body.area)).vertices  # the small sphere through itself
    rng = np.random.default_rng(0)
    for v, f in ((body.vertices, body.faces), (big.vertices, open_faces), (turned, body.faces)):
        # Just off the surface on either side along the normals, and anywhere around.
        at = rng.choice(np.unique(f), 200, replace=False)
        off = 0.01 * vertex_normals(v, f)[at]
        points = np.vstack([v[at] + off, v[at] - off, rng.normal(size=(100, 3)) * 2.0])
        exact = winding_numbers(v, f, points)
        assert np.ptp(exact) > 0.4  # the points see the surface from more than one side
        np.testing.assert_allclose(fast_winding_numbers(v, f, points), exact, atol=0.05)
        assert (exact < -0.5).any() == (v is turned)  # -1 just off the part turned inside out
    assert fast_winding_numbers(body.vertices, body.faces, np.zeros((0, 3))).shape == (0,)
    flat = np.zeros((3, 3))  # faces of no area: no surface, 0 everywhere, as the exact sum says
    np.testing.assert_array_equal(fast_winding_numbers(flat, [[0, 1, 2], [0, 2, 1]], points[:5]), np.zeros(5))
    np.testing.assert_allclose(winding_numbers(flat, [[0, 1, 2], [0, 2, 1]], points[:5]), 0.0, atol=1e-9)


def test_a_body_pressed_into_itself_is_not_inside_out_whatever_its_winding():
    """Two overlapping spheres (a hand pressed into a thigh): just off one, a point is inside the other, winding
    number 1 in an outward winding and -1 in an inward one; neither is a surface pushed through itself."""
    a, b = icosphere(3), icosphere(3)
    body = fc.Mesh(np.vstack([a.vertices, b.vertices + [1.5, 0.0, 0.0]]), np.vstack([a.faces, b.faces + a.n_vertices]))
    assert not inside_out(body)
    assert not inside_out(fc.Mesh(body.vertices, body.faces[:, ::-1]))
    deflatable = sphere_and_small_part()
    deflated = offset_copy(deflatable, -0.3 / np.sqrt(deflatable.area))
    assert inside_out(fc.Mesh(deflated.vertices, deflatable.faces[:, ::-1]))


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("scale", [1e60, 1e-60])
def test_winding_numbers_of_huge_and_tiny_meshes(scale):
    """Winding numbers are scale-free: a body in coordinates float32 cannot hold gives the unit body's numbers."""
    body = sphere_and_small_part()
    points = np.array([[0.0, 0.0, 0.0], [0.5, 0.2, 0.1], [3.0, 0.0, 0.0], [2.0, 2.0, 2.0]])
    for winding in (winding_numbers, fast_winding_numbers):
        expected = winding(body.vertices, body.faces, points)
        np.testing.assert_allclose(winding(body.vertices * scale, body.faces, points * scale), expected, atol=1e-4)
