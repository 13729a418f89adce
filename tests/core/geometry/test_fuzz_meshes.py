"""Property-based tests over broken meshes: every one ends in a valid result or one clear FmapsError, fast."""

import time

import numpy as np
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fmaps_core as fc

FUZZ = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
TIME_BOUND = 10.0  # seconds per example (compute_basis + match on at most ~200 vertices), generous for 2 shared cores

_SPHERE = trimesh.creation.icosphere(1)  # 42 vertices, 80 faces


def _apply(kind, v, f, rng):
    """One kind of damage to (vertices, faces)."""
    n = len(v)
    if kind == "holes" and len(f) > 4:
        f = np.delete(f, rng.choice(len(f), size=max(1, len(f) // 5), replace=False), axis=0)
    elif kind == "random_faces":
        f = np.vstack([f, rng.integers(0, n, size=(rng.integers(1, 15), 3))])
    elif kind == "duplicate_vertices":
        pick = rng.choice(n, size=max(1, n // 4), replace=False)
        new = n + np.arange(len(pick))
        remap = np.arange(n)
        remap[pick] = new
        rows = rng.random(len(f)) < 0.5
        f = f.copy()
        f[rows] = remap[f[rows]]
        v = np.vstack([v, v[pick]])
    elif kind == "duplicate_faces":
        f = np.vstack([f, f[rng.choice(len(f), size=max(1, len(f) // 4))]])
    elif kind == "slivers" and len(f):
        v = v.copy()
        for a, b, c in f[rng.choice(len(f), size=max(1, len(f) // 6))]:
            v[c] = v[a] + rng.random() * (v[b] - v[a]) + 1e-9 * rng.standard_normal(3)  # c onto edge ab
    elif kind == "isolated_vertices":
        v = np.vstack([v, rng.standard_normal((rng.integers(1, 6), 3))])
    elif kind == "components":
        f = np.vstack([f, f + n, f[: max(1, len(f) // 8)] + 2 * n])
        v = np.vstack([v, v * 0.3 + [4.0, 0.0, 0.0], v * 0.1 + [0.0, 3.0, 0.0]])
    elif kind == "degenerate_faces" and len(f):
        f = f.copy()
        rows = rng.choice(len(f), size=max(1, len(f) // 6))
        f[rows, 2] = f[rows, 0]
    elif kind == "flipped_faces" and len(f):
        f = f.copy()
        rows = rng.random(len(f)) < 0.3
        f[rows] = f[rows][:, ::-1]
    elif kind == "nan":
        v = v.copy()
        v[rng.integers(0, len(v)), rng.integers(0, 3)] = np.nan
    return v, f


KINDS = ["holes", "random_faces", "duplicate_vertices", "duplicate_faces", "slivers", "isolated_vertices",
         "components", "degenerate_faces", "flipped_faces", "nan"]


@st.composite
def broken_meshes(draw):
    """A base (sphere, random soup, single triangle, flat strip) with up to three kinds of damage."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    base = draw(st.sampled_from(["sphere", "soup", "triangle", "strip"]))
    if base == "sphere":
        v, f = np.asarray(_SPHERE.vertices) * rng.uniform(0.01, 100.0), np.asarray(_SPHERE.faces)
    elif base == "soup":
        n = draw(st.integers(3, 40))
        v, f = rng.standard_normal((n, 3)), rng.integers(0, n, size=(draw(st.integers(1, 60)), 3))
    elif base == "triangle":
        v, f = rng.standard_normal((3, 3)), np.array([[0, 1, 2]])
    else:
        x, y = np.meshgrid(np.linspace(0, 3, 12), np.linspace(0, 1, 5), indexing="ij")
        v = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
        idx = np.arange(60).reshape(12, 5)
        a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        f = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    kinds = draw(st.lists(st.sampled_from(KINDS), max_size=3))
    for kind in kinds:
        v, f = _apply(kind, v, f, rng)
    return base, kinds, v, f


def _check_basis(mesh, b):
    assert b.n_vertices == mesh.n_vertices and 1 <= b.k <= 8
    assert np.all(np.isfinite(b.evals)) and np.all(np.isfinite(b.evecs)) and np.all(np.isfinite(b.mass))
    assert np.all(b.mass >= 0) and np.all(np.diff(b.evals) >= -1e-9 * max(1.0, abs(b.evals).max()))
    np.testing.assert_allclose(b.evecs.T @ (b.mass[:, None] * b.evecs), np.eye(b.k), atol=1e-6)


@FUZZ
@given(broken_meshes())
def test_basis_of_broken_mesh_is_valid_or_one_clear_error(case):
    base, kinds, v, f = case
    start = time.perf_counter()
    try:
        mesh = fc.Mesh(v, f, name="fuzzed")
        report = mesh.report()
        assert report["vertices"] == len(v)
        b = fc.compute_basis(mesh, 8)
    except fc.FmapsError as exc:
        assert str(exc).strip()
        if "nan" in kinds:
            assert "NaN" in str(exc)
    else:
        assert "nan" not in kinds
        _check_basis(mesh, b)
    assert time.perf_counter() - start < TIME_BOUND


@FUZZ
@given(broken_meshes(), st.integers(0, 3))
def test_match_of_broken_meshes_is_valid_or_one_clear_error(case, turn):
    """The broken mesh against a rotated copy of itself: a full point map or one FmapsError."""
    base, kinds, v, f = case
    start = time.perf_counter()
    angle = 0.5 * turn
    R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    try:
        m = fc.match((v, f), (np.asarray(v) @ R.T, f), k=8, k_init=4, sign_modes=3, sign_candidates=2, k_select=8)
    except fc.FmapsError as exc:
        assert str(exc).strip()
    else:
        T = m.target_to_source
        assert T.shape == (len(v),) and T.dtype == np.int64
        assert T.min() >= 0 and T.max() < len(v)
        assert np.all(np.isfinite(m.C))
    assert time.perf_counter() - start < TIME_BOUND
