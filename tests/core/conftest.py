"""Session-cached generated meshes and known maps (see shapes.py); nothing is read from disk."""

import pytest
from hypothesis import settings
from shapes import K, bend_strip, bend_z, creature, grid, icosphere, known_map, rotation, tube

import fmaps_core as fc

# Property tests draw the same examples on every run: no flaky CI, failures reproduce.
settings.register_profile("fmaps-core", deadline=None, derandomize=True)
settings.load_profile("fmaps-core")


@pytest.fixture(scope="session")
def sphere():
    """Icosphere of radius 2 with 2562 vertices."""
    return icosphere(4, radius=2.0)


@pytest.fixture(scope="session")
def asym():
    """Bumpy elongated shape without symmetries (642 vertices)."""
    return creature(symmetric=False)


@pytest.fixture(scope="session")
def asym_basis(asym):
    return fc.compute_basis(asym, K)


@pytest.fixture(scope="session")
def strip():
    """Flat 2.6 x 1 strip (1113 vertices) and the same strip rolled onto a cylinder (exact isometry)."""
    v, f = grid(53, 21, 2.6, 1.0)
    return fc.Mesh(v, f, name="strip"), fc.Mesh(bend_strip(v, 0.9), f, name="rolled-strip")


@pytest.fixture(scope="session")
def tubes():
    """Straight open tube (1440 vertices) and the same tube bent along an arc (near-isometry)."""
    v, f = tube()
    return fc.Mesh(v, f, name="tube"), fc.Mesh(bend_z(v, 3.0), f, name="bent-tube")


@pytest.fixture(scope="session")
def rigid_pair(asym):
    """Asymmetric shape and a rotated, translated, vertex-shuffled copy."""
    return known_map(asym, asym.vertices @ rotation([0.3, 0.6, 0.9]).T + [0.3, -1.0, 2.0], seed=1)


@pytest.fixture(scope="session")
def bent_pair(asym):
    """Asymmetric shape and a bent, rotated, vertex-shuffled copy (near-isometric)."""
    return known_map(asym, bend_z(asym.vertices, 3.0) @ rotation([0.3, 0.6, 0.9]).T + [0.3, -1.0, 2.0], seed=2)


@pytest.fixture(scope="session")
def bilateral_pair():
    """Left-right symmetric shape and a bent, rotated, shuffled copy: the mirror map is an isometry too."""
    source = creature(symmetric=True)
    return known_map(source, bend_z(source.vertices, 3.0) @ rotation([0.3, 0.6, 0.9]).T + [0.3, -1.0, 2.0], seed=3)


@pytest.fixture(scope="session")
def bilateral_bases(bilateral_pair):
    return fc.compute_basis(bilateral_pair.source, K), fc.compute_basis(bilateral_pair.target, K)
