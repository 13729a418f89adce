"""Rigid-alignment starts: the rotation between two placed copies of a shape is found from the points alone."""

import numpy as np
import pytest
from shapes import rotation

from fmaps_core.geometry.align import rigid_alignments


@pytest.mark.parametrize("rotvec", [(0.3, 0.6, 0.9), (2.5, -0.4, 1.0), (0.0, 0.0, np.pi)])
def test_finds_the_rotation_of_a_rotated_shuffled_copy(asym, rotvec):
    R0 = rotation(rotvec)
    perm = np.random.default_rng(0).permutation(asym.n_vertices)
    moved = (asym.vertices @ R0.T * 2.5 + [3.0, -1.0, 0.5])[perm]  # rotated, scaled, moved, shuffled
    best = rigid_alignments(asym.vertices, moved, n_keep=2)
    assert len(best) == 2 and best[0][0] <= best[1][0]
    np.testing.assert_allclose(best[0][1], R0, atol=0.05)  # centring and scaling undo the rest


def test_handedness_selects_rotations_or_reflections(asym):
    mirrored = asym.vertices * [-1.0, 1.0, 1.0]
    proper = rigid_alignments(asym.vertices, mirrored, handedness=1, n_keep=1)[0]
    improper = rigid_alignments(asym.vertices, mirrored, handedness=-1, n_keep=1)[0]
    either = rigid_alignments(asym.vertices, mirrored, handedness=0, n_keep=1)[0]
    assert np.linalg.det(proper[1]) > 0 and np.linalg.det(improper[1]) < 0
    np.testing.assert_allclose(improper[1], np.diag([-1.0, 1.0, 1.0]), atol=0.05)
    assert improper[0] < 1e-12 and proper[0] > 1e-3  # same vertex order: the reflection fits exactly, no rotation does
    np.testing.assert_allclose(either[1], improper[1], atol=1e-9)
