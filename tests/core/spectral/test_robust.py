"""The robust Laplacian (tufted cover + intrinsic Delaunay), welding of coincident vertices, and 'auto' weights."""

import numpy as np
import pytest
import scipy.linalg
import trimesh
from messy_shapes import fin, seam_split, sliver_sphere, sphere_band_evals
from shapes import grid, icosphere

import fmaps_core as fc
from fmaps_core.geometry.clean import choose_weights
from fmaps_core.geometry.mesh import weld_duplicates
from fmaps_core.spectral import delaunay, robust
from fmaps_core.spectral.cotangent import weights_from_cotangents
from fmaps_core.spectral.robust import intrinsic_delaunay, robust_laplacian, tufted_cover


def spectrum(L, mass, n):
    return scipy.linalg.eigh(L.toarray(), np.diag(mass), eigvals_only=True)[:n]


def off_diagonal(L):
    off = L.tocoo()
    return off.data[off.row != off.col]


def test_equals_cotangent_on_a_delaunay_mesh():
    """An icosphere is already intrinsically Delaunay: no flips, the same operator."""
    s = icosphere(2)
    L, m, info = robust_laplacian(s.vertices, s.faces, return_info=True)
    Lc, mc = fc.laplacian(s.vertices, s.faces)
    assert info["flips"] == 0 and info["mollify_epsilon"] == 0.0
    np.testing.assert_allclose(L.toarray(), Lc.toarray(), atol=1e-12)
    np.testing.assert_allclose(m, mc, rtol=1e-12)


def test_tufted_cover_of_a_closed_manifold_is_two_copies():
    s = icosphere(1)
    tris, twin = tufted_cover(s.vertices, s.faces)
    assert np.array_equal(twin[twin], np.arange(len(twin))) and not np.any(twin == np.arange(len(twin)))
    # Halfedges and twins run opposite ways, and fronts (even copies) glue to fronts only.
    src, dst = tris.ravel(), tris[:, [1, 2, 0]].ravel()
    assert np.array_equal(src[twin], dst) and np.array_equal(dst[twin], src)
    assert np.array_equal((twin // 3) % 2, (np.arange(len(twin)) // 3) % 2)


def test_tufted_cover_glues_sheets_in_angular_order():
    """Four sheets on one spine, listed out of angular order: across the spine each sheet is glued to
    its two angular neighbours only (Sharp & Crane 2020, section 4.1), and the cover is still oriented."""
    angles = [0.0, 2.5, 1.0, 4.0]  # angular order: sheets 0, 2, 1, 3
    v, faces = [(0, 0, 0), (0, 0, 1)], []
    for t in angles:
        base = len(v)
        v += [(np.cos(t), np.sin(t), 0), (np.cos(t), np.sin(t), 1)]
        faces += [(0, base, base + 1), (0, base + 1, 1)]
    tris, twin = tufted_cover(np.array(v, float), np.array(faces))
    src, dst = tris.ravel(), tris[:, [1, 2, 0]].ravel()
    assert np.array_equal(twin[twin], np.arange(len(twin))) and np.array_equal(src[twin], dst)
    spine = np.flatnonzero(np.minimum(src, dst) + 2 * np.maximum(src, dst) == 2)  # halfedges 0-1, 1-0

    def sheet(h):  # halfedge -> cover triangle -> face -> sheet
        return h // 6 // 2

    glued = {frozenset((int(sheet(h)), int(sheet(twin[h])))) for h in spine}
    assert glued == {frozenset(p) for p in [(0, 2), (2, 1), (1, 3), (3, 0)]}


def test_slivers_get_no_negative_weights():
    """Faces split next to an edge: cotangent weights go negative, the robust ones never do."""
    mesh = sliver_sphere(2, share=1.0, offset=1e-3)
    Lc, _ = fc.laplacian(mesh.vertices, mesh.faces)
    L, m, info = robust_laplacian(mesh.vertices, mesh.faces, return_info=True)
    assert off_diagonal(Lc).max() > 1e-3  # a negative weight is a positive off-diagonal entry
    assert off_diagonal(L).max() <= 1e-12 and info["flips"] > 0
    ev = spectrum(L, m, 25)
    assert abs(ev[0]) < 1e-9 and ev[1] > 0
    assert np.mean(np.abs(ev[1:] - sphere_band_evals(25)[1:]) / sphere_band_evals(25)[1:]) < 0.05


def test_zero_area_faces_are_kept_and_glue_the_surface():
    """Points exactly on an edge make zero-area faces; dropping them (cotangent) leaves slits and
    lowers the spectrum, mollifying them (robust) keeps the sphere's l(l+1) within 5 %."""
    mesh = sliver_sphere(2, share=0.5, on_chord=True)
    assert mesh.report()["degenerate_faces"] > 0
    want = sphere_band_evals(25)[1:]
    cot = fc.compute_basis(mesh, 25, weights="cotangent").evals[1:]
    rob = fc.compute_basis(mesh, 25, weights="robust").evals[1:]
    err_cot, err_rob = np.mean(np.abs(cot - want) / want), np.mean(np.abs(rob - want) / want)
    assert err_rob < 0.05 and err_rob < 0.6 * err_cot
    assert fc.compute_basis(mesh, 5).evals[1] == pytest.approx(rob[0])  # auto picks robust here


def test_non_manifold_fin_with_duplicate_face():
    mesh = fin()
    assert mesh.report()["non_manifold_edges"] == 2  # the spine, and the diagonal of the doubled face
    L, m = robust_laplacian(mesh.vertices, mesh.faces)
    A = L.toarray()
    np.testing.assert_allclose(A, A.T, atol=1e-14)
    assert off_diagonal(L).max() <= 1e-12
    np.testing.assert_allclose(A.sum(axis=1), 0.0, atol=1e-12)
    assert np.all(m > 0) and m.sum() == pytest.approx(3.0 + 0.5, rel=1e-9)  # three unit sheets + the duplicate
    ev = spectrum(L, m, len(m))
    assert np.all(np.isfinite(ev)) and ev.min() > -1e-10
    assert choose_weights(mesh, "auto") == "robust"
    b = fc.compute_basis(mesh, 6)
    np.testing.assert_allclose(b.evecs.T @ (b.mass[:, None] * b.evecs), np.eye(6), atol=1e-8)


def test_auto_is_cotangent_on_clean_meshes(asym, asym_basis):
    assert choose_weights(asym, "auto") == "cotangent"
    b = fc.compute_basis(asym, asym_basis.k, weights="cotangent")
    np.testing.assert_array_equal(b.evals, asym_basis.evals)


def test_duplicate_vertices_are_welded_and_copied_back():
    """A seam (duplicated vertices) would cut the sphere; welded, the spectrum is the sphere's and every
    duplicate carries its twin's values with zero mass."""
    whole = icosphere(2)
    split, touched = seam_split(whole)
    assert split.report()["duplicate_vertices"] == len(touched)
    rep = weld_duplicates(split.vertices)
    assert np.array_equal(rep[whole.n_vertices:], touched)
    a, b = fc.compute_basis(whole, 12), fc.compute_basis(split, 12)
    np.testing.assert_allclose(b.evals, a.evals, rtol=1e-8, atol=1e-10)
    assert b.n_vertices == split.n_vertices
    np.testing.assert_array_equal(b.evecs[whole.n_vertices:], b.evecs[touched])
    assert np.all(b.mass[whole.n_vertices:] == 0) and b.area == pytest.approx(a.area)


def test_robust_is_mesh_independent_in_scale(asym):
    """Mollification is relative to the mean edge length: a scaled mesh has the scaled spectrum."""
    L1, m1 = robust_laplacian(asym.vertices, asym.faces)
    L2, m2 = robust_laplacian(asym.vertices * 1000.0, asym.faces)
    np.testing.assert_allclose(L2.toarray(), L1.toarray(), atol=1e-9)
    np.testing.assert_allclose(m2, m1 * 1e6, rtol=1e-9)


def test_single_triangle_and_bad_option():
    L, m = robust_laplacian(np.eye(3), np.array([[0, 1, 2]]))
    Lc, mc = fc.laplacian(np.eye(3), np.array([[0, 1, 2]]))
    np.testing.assert_allclose(L.toarray(), Lc.toarray(), atol=1e-14)
    with pytest.raises(fc.OptionError, match="robust"):
        fc.compute_basis(icosphere(1), 4, weights="intrinsic")


def test_match_on_a_non_manifold_mesh():
    """A fin glued onto a shape: the default pipeline runs (robust automatically, the fin left out of the operator) and
    covers every vertex."""
    s = trimesh.creation.icosphere(2)
    v = np.vstack([s.vertices, [[0.0, 0.0, 1.6]]])
    top = int(np.argmax(s.vertices[:, 2]))
    nb = [j for j in s.faces[np.any(s.faces == top, axis=1)].ravel() if j != top][0]
    f = np.vstack([s.faces, [[top, nb, len(v) - 1]]])  # a flap on edge (top, nb): now non-manifold
    mesh = fc.Mesh(v * [1.0, 0.8, 1.3], f, name="flapped")
    assert mesh.report()["non_manifold_edges"] == 1
    m = fc.match(mesh, mesh, k=20, k_init=10)
    assert m.target_to_source.shape == (mesh.n_vertices,)
    assert np.all(np.isfinite(m.C))


def jittered_grid(seed=0):
    """A flat grid with every vertex moved by up to 0.45 of the spacing: many non-Delaunay edges."""
    v, f = grid(14, 12, 13.0, 11.0)
    v[:, :2] += np.random.default_rng(seed).uniform(-0.45, 0.45, (len(v), 2))
    return v, f


def finned_slivers():
    """A sliver sphere with three flaps on one edge (non-manifold) and one face listed twice."""
    s = sliver_sphere(2, share=0.6, offset=1e-4, seed=3)
    v, f = s.vertices, s.faces
    a, b = f[0, 0], f[0, 1]
    tips = v[a] + v[b] + np.array([[1.0, 0.2, 0.1], [0.1, 1.0, -0.3], [-0.4, 0.3, 1.0]])
    flaps = [(a, b, len(v) + i) for i in range(3)]
    return np.vstack([v, tips]), np.vstack([f, flaps, f[5:6]])


def ellipse_fan(n=60):
    """A flat ellipse triangulated as a fan from one boundary vertex: long chains of dependent flips.
    The points are jittered so no four are co-circular (the triangulation, and so the mass, is unique)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False) + np.random.default_rng(1).uniform(0, 0.3 / n, n)
    v = np.column_stack([3 * np.cos(t), np.sin(t), 0 * t])
    return v, np.array([(0, i, i + 1) for i in range(1, n - 1)])


def cover_lengths(v, f):
    tris, twin = tufted_cover(v, f)
    return tris, twin, np.linalg.norm(v[tris[:, [1, 2, 0]]] - v[tris], axis=2).ravel()


def assert_valid_delaunay(tris, length, twin):
    """A consistent halfedge mesh (twins run opposite ways, share a length, real triangles) on which
    every flippable edge has cot(alpha) + cot(beta) >= 0 (up to the flip test's 1e-12)."""
    h = np.arange(len(twin))
    assert np.array_equal(twin[twin], h) and not np.any(twin == h)
    src, dst = tris.ravel(), tris[:, [1, 2, 0]].ravel()
    assert np.array_equal(src[twin], dst) and np.array_equal(length[twin], length)
    L = length.reshape(-1, 3)
    assert np.all(L.sum(axis=1) - 2 * L.max(axis=1) > 0)
    co = delaunay.side_cotangents(L).ravel()
    flippable = h // 3 != twin // 3
    assert np.all((co + co[twin])[flippable] >= -1e-12)


MESSY = {
    "slivers": lambda: (lambda m: (m.vertices, m.faces))(sliver_sphere(2, share=1.0, offset=1e-3)),
    "zero-area slivers": lambda: (lambda m: (m.vertices, m.faces))(sliver_sphere(2, share=0.5, on_chord=True)),
    "jittered grid": jittered_grid,
    "fin": lambda: (fin().vertices, fin().faces),
    "finned slivers": finned_slivers,
    "ellipse fan": ellipse_fan,
}


@pytest.mark.parametrize("name", list(MESSY))
def test_flip_rounds_give_the_loops_laplacian(name, monkeypatch):
    """The intrinsic Delaunay cotangent Laplacian is unique (even with co-circular ties), so the rounds
    of independent flips must give the reference loop's operator, and leave every edge Delaunay."""
    v, f = MESSY[name]()
    tris, twin, length = cover_lengths(v, f)
    n_bad = delaunay.side_cotangents(length.reshape(-1, 3)).ravel()
    n_bad = int(np.sum(n_bad + n_bad[twin] < -1e-12))
    assert name == "fin" or n_bad > 20  # the meshes really need flips
    out = intrinsic_delaunay(tris, twin, length)
    assert out[2] > 0 or name == "fin"
    assert_valid_delaunay(out[0], out[1], out[3])
    L, m = robust_laplacian(v, f)
    monkeypatch.setattr(robust, "intrinsic_delaunay", delaunay.intrinsic_delaunay_loop)
    L_ref, m_ref = robust_laplacian(v, f)
    scale = abs(L_ref).max()
    np.testing.assert_allclose(L.toarray(), L_ref.toarray(), rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(m, m_ref, rtol=1e-10)


def test_slow_rounds_hand_the_rest_to_the_loop(monkeypatch):
    """The fan's last rounds flip few edges; with no slow rounds allowed the loop finishes the job, to
    the same operator as rounds alone; a flip budget is respected and leaves a valid mesh."""
    v, f = ellipse_fan(60)
    tris, twin, length = cover_lengths(v, f)
    calls = []
    loop = delaunay.intrinsic_delaunay_loop

    def spy(*args):
        calls.append(len(args[4]))
        return loop(*args)

    monkeypatch.setattr(delaunay, "intrinsic_delaunay_loop", spy)
    mixed = intrinsic_delaunay(tris, twin, length, max_slow_rounds=0)
    assert len(calls) == 1 and calls[0] > 0
    rounds = intrinsic_delaunay(tris, twin, length, max_slow_rounds=10**9)
    assert len(calls) == 1
    for out in (mixed, rounds):
        assert_valid_delaunay(out[0], out[1], out[3])
    # The cotangent weights of both triangulations, assembled as in robust_laplacian.
    W = [weights_from_cotangents(o[0], delaunay.corner_cotangents(*o[1].reshape(-1, 3)[:, [1, 2, 0]].T)[0], len(v))
         for o in (mixed, rounds)]
    np.testing.assert_allclose(W[0].toarray(), W[1].toarray(), rtol=0, atol=1e-11 * abs(W[1]).max())
    few = intrinsic_delaunay(tris, twin, length, max_flips=7)
    assert few[2] == 7
    assert np.array_equal(few[3][few[3]], np.arange(len(twin)))
