"""The surface the operator sees: doubled faces, fins and stray faces dropped; sheets and separate parts kept."""

import numpy as np
import pytest
from messy_shapes import fin
from shapes import creature, icosphere

import fmaps_core as fc
from fmaps_core.geometry.clean import FLAP_SHARE, operator_surface, surface_faces


def damaged(mesh, seed=0, n_fins=12):
    """``mesh`` with a tenth of its faces listed twice (half of them wound the other way), ``n_fins`` fins on
    existing edges (each a triangle to a new tip vertex off the surface) and one stray face."""
    rng = np.random.default_rng(seed)
    v, f = mesh.vertices, mesh.faces
    doubled = f[rng.choice(len(f), len(f) // 10, replace=False)].copy()
    doubled[::2] = doubled[::2, ::-1]
    edges = f[rng.choice(len(f), n_fins, replace=False)][:, :2]
    h = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()
    tips = v[edges].mean(axis=1) + rng.normal(size=(n_fins, 3)) * h
    fins = np.column_stack([edges, len(v) + np.arange(n_fins)])
    a, b, c = f[0]
    d = next(x for face in f[1:] for x in face if b in face and c in face and x not in (a, b, c))
    stray = np.array([[a, d, b]])  # over the two faces on edge (b, c), meeting them at edges and vertices
    return fc.Mesh(np.vstack([v, tips]), np.vstack([f, doubled, fins, stray]), name="damaged")


@pytest.fixture(scope="module")
def body():
    return creature(symmetric=False, subdivisions=3)


def test_doubled_faces_fins_and_stray_faces_are_dropped(body):
    mesh = damaged(body)
    keep = surface_faces(mesh.vertices, mesh.faces)
    assert keep[: body.n_faces].all() and not keep[body.n_faces :].any()
    welded, faces, weights = operator_surface(mesh, "auto")
    assert weights == "robust"  # chosen on the mesh as given (non-manifold), built on its surface
    np.testing.assert_array_equal(faces, body.faces)
    assert surface_faces(body.vertices, body.faces).all()


def test_the_basis_of_a_damaged_mesh_is_the_clean_mesh_s(body):
    """The same eigenpairs (of the robust Laplacian, which the damage asks for) on the original vertices; each fin
    tip takes its nearest vertex's values, no mass."""
    mesh = damaged(body)
    a, b = fc.compute_basis(body, 12, weights="robust"), fc.compute_basis(mesh, 12)
    np.testing.assert_allclose(b.evals, a.evals, rtol=1e-8, atol=1e-10)
    n = body.n_vertices
    np.testing.assert_allclose(b.evecs[:n], a.evecs, atol=1e-7)
    assert np.all(b.mass[n:] == 0) and b.area == pytest.approx(a.area, rel=1e-12)
    tips = mesh.vertices[n:]
    nearest = np.argmin(np.linalg.norm(tips[:, None] - body.vertices[None], axis=2), axis=1)
    np.testing.assert_array_equal(b.evecs[n:], a.evecs[nearest])


def test_a_fin_tip_is_matched_where_its_nearest_vertex_is():
    s = icosphere(2)
    v = np.vstack([s.vertices, [[0.0, 0.0, 1.6]]])
    top = int(np.argmax(s.vertices[:, 2]))
    nb = [j for j in s.faces[np.any(s.faces == top, axis=1)].ravel() if j != top][0]
    mesh = fc.Mesh(v * [1.0, 0.8, 1.3], np.vstack([s.faces, [[top, nb, len(v) - 1]]]), name="flapped")
    m = fc.match(mesh, mesh, k=20, k_init=10)
    assert m.target_to_source[-1] == m.target_to_source[top]  # the tip's nearest vertex is the top


def test_sheets_and_separate_parts_stay():
    """Three equal sheets on one spine (a 'book') are surface, only the doubled face goes; a part that meets
    nothing stays however small; a sheet goes only below FLAP_SHARE of the largest piece."""
    book = fin()
    keep = surface_faces(book.vertices, book.faces)
    assert keep.sum() == book.n_faces - 1 and not keep[-1]
    s = icosphere(2)
    eye = icosphere(1, radius=0.01)
    v = np.vstack([s.vertices, eye.vertices + [0.0, 0.0, 1.05]])
    f = np.vstack([s.faces, eye.faces + s.n_vertices])
    assert surface_faces(v, f).all()
    area = fc.Mesh(s.vertices, s.faces).area
    a, b = s.faces[0, :2]
    for share, kept in ((0.5 * FLAP_SHARE, False), (2.0 * FLAP_SHARE, True)):
        # a triangle standing out of edge (a, b), of that share of the sphere's area (height 2 share area / base)
        base = np.linalg.norm(s.vertices[a] - s.vertices[b])
        out = s.vertices[a] / np.linalg.norm(s.vertices[a])
        tip = 0.5 * (s.vertices[a] + s.vertices[b]) + out * 2.0 * share * area / base
        keep = surface_faces(np.vstack([s.vertices, tip]), np.vstack([s.faces, [[a, b, s.n_vertices]]]))
        assert keep[: s.n_faces].all() and keep[-1] == kept


def test_a_part_s_own_fin_goes_and_the_part_stays():
    """An eye with a fin of its own: the fin is small against the eye it is joined to, the eye is its own part
    (judged against the body, all of it would go)."""
    body, eye = icosphere(3), icosphere(2, radius=0.08)
    v = np.vstack([body.vertices, eye.vertices + [0.0, 0.0, 1.2]])
    a, b = eye.faces[0, :2] + body.n_vertices
    tip = v[[a, b]].mean(axis=0) + [0.0, 0.0, 0.01]
    f = np.vstack([body.faces, eye.faces + body.n_vertices, [[a, b, len(v)]]])
    keep = surface_faces(np.vstack([v, tip]), f)
    assert keep[:-1].all() and not keep[-1]


def test_a_closed_piece_cut_off_by_a_ring_of_fins_stays():
    """A skirt of fins around a small cap makes the cap a piece of its own that meets the body; the skirt
    dangles (free edges) and goes, the cap is closed surface and stays."""
    s = icosphere(3)
    v, f = s.vertices, s.faces
    cap = np.flatnonzero(v[f].mean(axis=1)[:, 2] > 0.98)  # 10 faces around the north pole: 0.8 % of the area
    e = np.sort(f[cap][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    keys, counts = np.unique(e[:, 0] * len(v) + e[:, 1], return_counts=True)
    rim = np.stack([keys[counts == 1] // len(v), keys[counts == 1] % len(v)], axis=1)  # the cap's rim loop
    tips = v[rim].mean(axis=1) * 1.1
    skirt = np.column_stack([rim, len(v) + np.arange(len(rim))])
    keep = surface_faces(np.vstack([v, tips]), np.vstack([f, skirt]))
    assert keep[: len(f)].all() and not keep[len(f) :].any()
