"""Laplace-Beltrami bases: orthonormality, spectrum, determinism, cache, loose vertices, scale."""

import os

import numpy as np
import pytest
from shapes import K, grid, icosphere, rotation

import fmaps_core as fc
from fmaps_core import Basis, Mesh, compute_basis


def gram(basis):
    return basis.evecs.T @ (basis.mass[:, None] * basis.evecs)


@pytest.fixture(scope="module")
def sphere_basis(sphere):
    return compute_basis(sphere, 25)


@pytest.fixture(scope="module")
def small_grid():
    """Below the dense-solver size: exercises the other eigensolver path."""
    v, f = grid(14, 11, 1.3, 1.0)
    return Mesh(v, f, name="small-grid")


@pytest.mark.parametrize("which", ["asym", "sphere", "small_grid"])
def test_mass_orthonormal_and_ascending(request, which):
    mesh = request.getfixturevalue(which)
    b = compute_basis(mesh, 25)
    assert b.evecs.shape == (mesh.n_vertices, 25) and b.evals.shape == (25,) and b.k == 25
    np.testing.assert_allclose(gram(b), np.eye(25), atol=1e-8)
    assert np.all(np.diff(b.evals) >= -1e-10)
    assert np.isclose(b.area, mesh.area, rtol=1e-10)


@pytest.mark.parametrize("which", ["asym", "sphere", "small_grid"])
def test_first_eigenpair_is_constant(request, which):
    mesh = request.getfixturevalue(which)
    b = compute_basis(mesh, 10)
    assert abs(b.evals[0]) < 1e-8 * b.evals[1] and b.evals[1] > 0
    np.testing.assert_allclose(b.evecs[:, 0], 1 / np.sqrt(mesh.area), rtol=1e-8)


def test_sphere_spectrum(sphere_basis):
    """Eigenvalues l(l+1)/r^2 with multiplicity 2l+1 on a radius-2 sphere."""
    r = 2.0
    ls = np.concatenate([[deg] * (2 * deg + 1) for deg in range(5)])
    expected = ls * (ls + 1) / r**2
    np.testing.assert_allclose(sphere_basis.evals[1:], expected[1:], rtol=0.02)
    for deg in range(1, 5):  # the gap to the next band is far larger than the spread inside one
        band = sphere_basis.evals[ls == deg]
        assert np.ptp(band) < 0.01 * band.mean()


def test_sphere_first_band_spans_coordinates(sphere, sphere_basis):
    """The l=1 eigenfunctions span the coordinate functions x, y, z."""
    coords = sphere.vertices
    fitted = sphere_basis.evecs[:, 1:4] @ sphere_basis.project(coords)[1:4]
    assert np.linalg.norm(coords - fitted) < 0.01 * np.linalg.norm(coords)


def test_deterministic(asym):
    a, b = compute_basis(asym, 30), compute_basis(asym, 30)
    np.testing.assert_array_equal(a.evals, b.evals)
    np.testing.assert_array_equal(a.evecs, b.evecs)
    np.testing.assert_array_equal(a.mass, b.mass)


def test_cache_dir_reuses_the_stored_basis(tmp_path, asym):
    first = compute_basis(asym, 12, cache_dir=tmp_path)
    files = os.listdir(tmp_path)
    assert len(files) == 1
    second = compute_basis(asym, 12, cache_dir=tmp_path)
    assert os.listdir(tmp_path) == files
    for name in ("evals", "evecs", "mass"):
        np.testing.assert_array_equal(getattr(second, name), getattr(first, name))
    # The stored entry is what is returned: a marked copy (stored as built from this mesh) comes back unchanged.
    built_from = {"geometry": asym.geometry_hash(), "n_vertices": asym.n_vertices, "k": 12, "weights": "auto",
                  "mass": "voronoi"}
    Basis(first.evals + 1.0, first.evecs, first.mass).save(tmp_path / files[0], built_from)
    np.testing.assert_array_equal(compute_basis(asym, 12, cache_dir=tmp_path).evals, first.evals + 1.0)
    compute_basis(asym, 13, cache_dir=tmp_path)
    compute_basis(asym, 12, weights="uniform", cache_dir=tmp_path)
    assert len(os.listdir(tmp_path)) == 3


def test_broken_cache_entry_is_recomputed(tmp_path, asym):
    first = compute_basis(asym, 12, cache_dir=tmp_path)
    (name,) = os.listdir(tmp_path)
    (tmp_path / name).write_bytes(b"not an npz file")
    np.testing.assert_array_equal(compute_basis(asym, 12, cache_dir=tmp_path).evecs, first.evecs)


def test_uniform_weights(asym, asym_basis):
    b = compute_basis(asym, 20, weights="uniform")
    np.testing.assert_allclose(gram(b), np.eye(20), atol=1e-8)
    assert np.all(np.diff(b.evals) >= 0) and abs(b.evals[0]) < 1e-8 and b.evals[1] > 0
    assert not np.allclose(b.evals, asym_basis.evals[:20], rtol=0.05)


def test_barycentric_mass(asym, asym_basis):
    b = compute_basis(asym, 20, mass="barycentric")
    np.testing.assert_allclose(gram(b), np.eye(20), atol=1e-8)
    np.testing.assert_allclose(b.mass.sum(), asym.area)
    np.testing.assert_allclose(b.evals[1:], asym_basis.evals[1:20], rtol=0.05)


@pytest.mark.parametrize("kwargs", [dict(k=0), dict(k=2.5), dict(weights="cot"), dict(mass="area")])
def test_bad_options(asym, kwargs):
    with pytest.raises(fc.OptionError):
        compute_basis(asym, **{"k": 10, **kwargs})


def test_needs_a_mesh(asym):
    with pytest.raises(fc.OptionError):
        compute_basis((asym.vertices, asym.faces), 10)


def test_loose_vertex_gets_zero_mass_and_nearest_value(asym, asym_basis):
    j = 17
    extra = asym.vertices[j] + 1e-3 * np.array([1.0, -1.0, 0.5])
    loose = Mesh(np.vstack([asym.vertices[:5], [extra], asym.vertices[5:]]),
                 np.where(asym.faces >= 5, asym.faces + 1, asym.faces))
    b = compute_basis(loose, K)
    assert b.n_vertices == asym.n_vertices + 1
    assert b.mass[5] == 0.0
    jj = j + 1  # index of vertex j in the mesh with the inserted vertex
    np.testing.assert_array_equal(b.evecs[5], b.evecs[jj])
    keep = np.delete(np.arange(loose.n_vertices), 5)
    np.testing.assert_allclose(b.evals, asym_basis.evals, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(np.abs(b.evecs[keep]), np.abs(asym_basis.evecs), atol=1e-8)
    np.testing.assert_allclose(gram(b), np.eye(K), atol=1e-8)


def test_degenerate_faces_are_ignored(asym, asym_basis):
    faces = np.vstack([asym.faces, [[0, 0, 1], [2, 3, 3]]])
    b = compute_basis(Mesh(asym.vertices, faces), K)
    np.testing.assert_allclose(b.evals, asym_basis.evals, rtol=1e-8, atol=1e-10)


def test_unit_area_scaling_is_scale_invariant(asym, asym_basis):
    big = asym.transformed(rotation([0.2, -0.4, 1.0]), scale=3.7, translate=(1, 2, 3))
    b = compute_basis(big, K)
    np.testing.assert_allclose(b.evals[1:], asym_basis.evals[1:] / 3.7**2, rtol=1e-8)
    s, t = asym_basis.scaled_to_unit_area(), b.scaled_to_unit_area()
    np.testing.assert_allclose(t.evals, s.evals, rtol=1e-8, atol=1e-10)
    assert np.isclose(s.area, 1.0) and np.isclose(t.area, 1.0)
    np.testing.assert_allclose(gram(t), np.eye(K), atol=1e-8)
    np.testing.assert_allclose(np.abs(t.evecs), np.abs(s.evecs), atol=1e-8)


def test_laplacian_of_single_triangles():
    """Cotangent weights and mixed Voronoi masses by hand: right and obtuse triangles."""
    right = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    L, mass = fc.laplacian(right, np.array([[0, 1, 2]]))
    np.testing.assert_allclose(L.toarray(), [[1, -0.5, -0.5], [-0.5, 0.5, 0], [-0.5, 0, 0.5]], atol=1e-12)
    np.testing.assert_allclose(mass, [0.25, 0.125, 0.125])
    _, bary = fc.laplacian(right, np.array([[0, 1, 2]]), mass="barycentric")
    np.testing.assert_allclose(bary, [1 / 6] * 3)
    obtuse = np.array([[0, 0.2, 0], [-1, 0, 0], [1, 0, 0]], float)  # obtuse at vertex 0, area 0.2
    _, mass = fc.laplacian(obtuse, np.array([[0, 1, 2]]))
    np.testing.assert_allclose(mass, [0.1, 0.05, 0.05])
    _, uniform_mass = fc.laplacian(obtuse, np.array([[0, 1, 2]]), weights="uniform")
    np.testing.assert_allclose(uniform_mass, mass)


def test_laplacian_is_symmetric_psd_with_constant_kernel(asym):
    L, mass = fc.laplacian(asym.vertices, asym.faces)
    np.testing.assert_allclose((L - L.T).toarray(), 0.0, atol=1e-12)
    np.testing.assert_allclose(L @ np.ones(asym.n_vertices), 0.0, atol=1e-10)
    x = np.random.default_rng(0).standard_normal(asym.n_vertices)
    assert x @ (L @ x) > 0 and np.isclose(mass.sum(), asym.area)
    with pytest.raises(fc.OptionError):
        fc.laplacian(asym.vertices, asym.faces, weights="graph")


def test_project_reconstruct_truncate(asym_basis):
    coeffs = np.random.default_rng(0).standard_normal((K, 3))
    np.testing.assert_allclose(asym_basis.project(asym_basis.reconstruct(coeffs)), coeffs, atol=1e-10)
    t = asym_basis.truncate(10)
    assert t.k == 10
    np.testing.assert_array_equal(t.evecs, asym_basis.evecs[:, :10])
    with pytest.raises(fc.MapError):
        asym_basis.truncate(K + 1)


def test_save_load(tmp_path, asym_basis):
    asym_basis.save(tmp_path / "b.npz")
    back = Basis.load(tmp_path / "b.npz")
    for name in ("evals", "evecs", "mass"):
        np.testing.assert_array_equal(getattr(back, name), getattr(asym_basis, name))


def _operator(mesh):
    """(S, sigma, v0) as the eigensolver sets them up: D L D with D = M^(-1/2), shift below the spectrum."""
    import scipy.sparse as sp

    L, mass = fc.laplacian(mesh.vertices, mesh.faces)
    d = sp.diags(1.0 / np.sqrt(mass))
    return (d @ L @ d).tocsc(), -1e-3 / mass.sum(), np.random.default_rng(0).standard_normal(mesh.n_vertices)


@pytest.mark.parametrize("k", [100, 140])
def test_sliced_spectrum_is_the_whole_spectrum(asym, k):
    """The spectrum in slices (two or three shift-invert solves) is the dense solver's, pair for pair."""
    import scipy.linalg

    from fmaps_core.spectral.eigensolver import _sliced

    S, sigma, v0 = _operator(asym)
    w, y = _sliced(S, k, sigma, v0)  # raises if the slices did not join
    w_all, y_all = scipy.linalg.eigh(S.toarray())
    np.testing.assert_allclose(w, w_all[:k], rtol=1e-9, atol=1e-9 * w_all[k])
    np.testing.assert_allclose(y.T @ y, np.eye(k), atol=1e-8)
    np.testing.assert_allclose(np.abs(np.sum(y * y_all[:, :k], axis=0)), 1.0, atol=1e-6)  # distinct eigenvalues


def _dense_spectrum(mesh, k):
    import scipy.linalg

    L, mass = fc.laplacian(mesh.vertices, mesh.faces)
    return scipy.linalg.eigh(L.toarray(), np.diag(mass), eigvals_only=True)[:k]


def test_repeated_eigenvalues_are_all_found():
    """Exact copies of an eigenvalue (an icosphere's bands, 61 separate parts' zeros), which one ARPACK solve of
    half the pairs can miss, are all there: the count of eigenvalues below the top (inertia) checks the slices."""
    sphere = icosphere(3)
    np.testing.assert_allclose(compute_basis(sphere, 100).evals, _dense_spectrum(sphere, 100), rtol=1e-8, atol=1e-10)
    rng = np.random.default_rng(0)
    parts = [icosphere(0, radius=0.1) for _ in range(60)] + [icosphere(2)]
    offsets = np.cumsum([0] + [p.n_vertices for p in parts])[:-1]
    vertices = np.vstack([p.vertices + rng.normal(size=3) * 3 for p in parts[:-1]]
                         + [parts[-1].vertices + rng.normal(scale=1e-3, size=parts[-1].vertices.shape)])
    several = Mesh(vertices, np.vstack([p.faces + o for p, o in zip(parts, offsets, strict=True)]), name="61 parts")
    b = compute_basis(several, 100)
    np.testing.assert_allclose(b.evals, _dense_spectrum(several, 100), rtol=1e-8, atol=1e-10 * b.evals[-1])
    assert np.sum(b.evals < 1e-8 * b.evals[-1]) == 61


def test_count_below_is_the_inertia(asym):
    from fmaps_core.spectral.eigensolver import _count_below

    S, _, _ = _operator(asym)
    w = np.linalg.eigvalsh(S.toarray())
    for i in (0, 10, 99):
        assert _count_below(S, 0.5 * (w[i] + w[i + 1])) == i + 1


def test_clustered_spectrum_is_complete(sphere):
    """A sphere's bands of 2l+1 near-equal eigenvalues do not split between slices: every band is whole."""
    b = compute_basis(sphere, 100)
    L, mass = fc.laplacian(sphere.vertices, sphere.faces)
    import scipy.linalg

    w_all = scipy.linalg.eigh(L.toarray(), np.diag(mass), eigvals_only=True)
    np.testing.assert_allclose(b.evals, w_all[:100], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(gram(b), np.eye(100), atol=1e-8)
    residual = L @ b.evecs - (mass[:, None] * b.evecs) * b.evals
    assert np.abs(residual).max() < 1e-6 * b.evals[-1] * mass.max()


def test_a_slice_that_fails_leaves_one_solve(asym, monkeypatch):
    """A slice's solve that fails (a shift on an eigenvalue, say) costs time, not the basis: one solve instead."""
    from fmaps_core.spectral import eigensolver

    expected = compute_basis(asym, 100)
    solve = eigensolver._shift_invert

    def failing_inside(S, sigma, k, v0):
        if sigma > 0:
            raise RuntimeError("Factor is exactly singular")
        return solve(S, sigma, k, v0)

    monkeypatch.setattr(eigensolver, "_shift_invert", failing_inside)
    b = compute_basis(asym, 100)
    np.testing.assert_allclose(b.evals, expected.evals, rtol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(b.evecs * expected.evecs * b.mass[:, None], axis=0)), 1.0, atol=1e-6)
