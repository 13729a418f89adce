"""Generalized winding numbers, and the surface pushed through itself that they reveal."""

import numpy as np
from shapes import icosphere

import fmaps_core as fc
from fmaps_core.geometry.winding import winding_numbers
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
    big, small = icosphere(3), icosphere(2, radius=0.2)
    body = fc.Mesh(np.vstack([big.vertices, small.vertices + [3.0, 0.0, 0.0]]),
                   np.vstack([big.faces, small.faces + big.n_vertices]))
    unit = 1.0 / np.sqrt(body.area)  # offsets are in sqrt(area)
    assert not inside_out(body)
    assert not inside_out(offset_copy(body, -0.1 * unit))  # thinner, still the right way out
    assert not inside_out(offset_copy(body, 0.3 * unit))  # a layer on it is fine
    # Deflated by 0.3, the small part (radius 0.2) goes through its centre: the body is inside out there.
    assert inside_out(offset_copy(body, -0.3 * unit))
