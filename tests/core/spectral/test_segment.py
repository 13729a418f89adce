"""Persistence-based WKS segmentation (fmaps_core.segment, §7.1) on generated bodies with protrusions."""

import numpy as np
import pytest
import scipy.sparse as sp
from shapes import ARM_DIRECTIONS, body_directions, direction_map, permuted, protrusion_body, rotation

import fmaps_core as fc
from fmaps_core import OptionError, segment
from fmaps_core.spectral.segment import persistence_clusters


@pytest.fixture(scope="module")
def body5():
    return protrusion_body(5)


@pytest.fixture(scope="module")
def body5_basis(body5):
    return fc.compute_basis(body5, 100)


@pytest.fixture(scope="module")
def seg5(body5, body5_basis):
    return segment(body5, basis=body5_basis)


def arm_vertices(mesh, arm):
    """Vertices well out on protrusion ``arm`` (within about 18 degrees of its axis)."""
    return np.nonzero(body_directions(mesh) @ ARM_DIRECTIONS[arm] > 0.95)[0]


def agreement(labels_a, labels_b, mass):
    """Area share on which two labellings agree after matching each segment of b to its majority in a."""
    best = {lb: np.bincount(labels_a[labels_b == lb], weights=mass[labels_b == lb]).argmax() for lb in np.unique(labels_b)}
    mapped = np.array([best[lb] for lb in labels_b])
    return float(mass[mapped == labels_a].sum() / mass.sum())


def test_every_vertex_gets_a_label(body5, seg5):
    assert isinstance(seg5, fc.Segmentation)
    assert seg5.labels.shape == (body5.n_vertices,) and np.issubdtype(seg5.labels.dtype, np.integer)
    assert set(np.unique(seg5.labels)) == set(range(seg5.n_segments))
    assert seg5.seeds.shape == (seg5.n_segments,) and seg5.persistence.shape == (seg5.n_segments,)
    # Each segment holds its own seed, the peaks come highest first, the kept ones stand out.
    np.testing.assert_array_equal(seg5.labels[seg5.seeds], np.arange(seg5.n_segments))
    assert np.all(np.diff(seg5.function[seg5.seeds]) <= 0)
    assert np.isinf(seg5.persistence[0]) and np.all(seg5.persistence >= seg5.threshold)
    np.testing.assert_allclose(sum(seg5.info["area_fractions"]), 1.0)


@pytest.mark.parametrize("n_arms", [3, 4, 5, 6])
def test_one_segment_per_protrusion(n_arms):
    mesh = protrusion_body(n_arms)
    seg = segment(mesh)
    # One per protrusion, plus at most two bare ends of the body (the WKS also peaks there).
    assert n_arms <= seg.n_segments <= n_arms + 2 and 3 <= seg.n_segments <= 7
    tips = [int(np.argmax(body_directions(mesh) @ d)) for d in ARM_DIRECTIONS[:n_arms]]
    assert len(set(seg.labels[tips])) == n_arms  # different protrusions, different segments
    for arm, tip in enumerate(tips):
        assert np.all(seg.labels[arm_vertices(mesh, arm)] == seg.labels[tip])


def test_stable_under_remeshing(body5, seg5):
    other = protrusion_body(5, "uv")  # same surface, latitude-longitude tessellation
    assert other.n_vertices != body5.n_vertices
    seg_other = segment(other)
    assert seg_other.n_segments == seg5.n_segments
    corr = direction_map(body5, other)  # body5 vertex nearest to each vertex of the other mesh
    basis = fc.compute_basis(other, 10)
    assert agreement(seg5.labels[corr], seg_other.labels, basis.mass) > 0.9
    for arm in range(5):  # protrusions correspond one to one
        assert len(np.unique(seg_other.labels[arm_vertices(other, arm)])) == 1


def test_rigid_motion_scale_and_vertex_order(body5, seg5):
    moved = body5.transformed(rotation([0.4, -1.0, 0.7]), scale=3.7, translate=(2.0, -1.0, 5.0))
    seg = segment(moved)
    np.testing.assert_array_equal(seg.seeds, seg5.seeds)
    assert np.mean(seg.labels == seg5.labels) > 0.99
    perm = np.random.default_rng(0).permutation(body5.n_vertices)
    seg_p = segment(permuted(body5.vertices, body5.faces, perm, "shuffled"))
    assert seg_p.n_segments == seg5.n_segments
    assert np.mean(seg_p.labels == seg5.labels[perm]) > 0.99  # vertex i of the copy is vertex perm[i]


def test_loose_vertex_takes_its_neighbours_label(body5, seg5):
    tip = int(np.argmax(body_directions(body5) @ ARM_DIRECTIONS[0]))
    extra = fc.Mesh(np.vstack([body5.vertices, body5.vertices[tip] * 1.01]), body5.faces)
    seg = segment(extra)
    assert seg.labels.shape == (body5.n_vertices + 1,)
    assert seg.labels[-1] == seg.labels[tip]
    assert seg.n_segments == seg5.n_segments


def test_threshold_controls_merging(body5, body5_basis, seg5):
    fine = segment(body5, basis=body5_basis, persistence=0.0)
    coarse = segment(body5, basis=body5_basis, persistence=1.0)
    assert fine.n_segments > seg5.n_segments
    assert coarse.n_segments == 1 and np.all(coarse.labels == 0)


def test_persistence_clusters_on_a_path():
    # Two peaks (values 5 and 3) joined through a saddle at 1: the lower peak has persistence 2.
    f = np.array([0.0, 5.0, 2.0, 1.0, 3.0, 0.5])
    n = len(f)
    graph = sp.diags([np.ones(n - 1), np.ones(n - 1)], [-1, 1], format="csr")
    root, first = persistence_clusters(f, graph, threshold=1.5)
    np.testing.assert_array_equal(root, [1, 1, 1, 4, 4, 4])
    assert first[4] == 1.0 and np.isneginf(first[1])
    root, _ = persistence_clusters(f, graph, threshold=2.5)
    np.testing.assert_array_equal(root, [1] * n)


@pytest.mark.parametrize("kwargs", [{"energy": 0}, {"energy": 101}, {"energy": 2.5}, {"persistence": -0.1},
                                    {"persistence": float("nan")}])
def test_bad_options(body5, body5_basis, kwargs):
    with pytest.raises(OptionError):
        segment(body5, basis=body5_basis, **kwargs)


def test_basis_of_another_mesh(body5):
    with pytest.raises(OptionError, match="basis has"):
        segment(body5, basis=fc.compute_basis(protrusion_body(5, "uv"), 20))
    with pytest.raises(OptionError, match="needs the mesh"):
        segment(fc.compute_basis(body5, 20))


def test_sphere_is_one_segment_and_parts_are_separate():
    """A sphere's WKS is flat up to discretisation noise; two disjoint bodies never share a segment."""
    from shapes import icosphere

    sphere = icosphere(3)
    assert segment(sphere).n_segments == 1
    a, b = protrusion_body(3), protrusion_body(4)
    both = fc.Mesh(np.vstack([a.vertices, b.vertices + [10.0, 0, 0]]), np.vstack([a.faces, b.faces + a.n_vertices]))
    seg = segment(both)
    assert not set(seg.labels[: a.n_vertices]) & set(seg.labels[a.n_vertices:])
    assert seg.persistence.shape == (seg.n_segments,) and np.isinf(seg.persistence).sum() == 2
