"""Mesh construction, validation, file round trips and the report."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fmaps_core as fc
from fmaps_core import FmapsError, Mesh, MeshError

SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [5, 5, 5]], float)  # vertex 4 is loose
TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TET_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_mesh_error_is_fmaps_error():
    assert issubclass(MeshError, FmapsError)


def test_keeps_vertices_and_loose_vertex():
    m = Mesh(SQUARE, [[0, 1, 2], [0, 2, 3]])
    assert m.n_vertices == 5 and m.n_faces == 2
    np.testing.assert_array_equal(m.vertices, SQUARE)
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64


def test_quads_and_ngons_are_fan_triangulated():
    m = Mesh(SQUARE, [[0, 1, 2, 3], [1, 4, 2]])
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    np.testing.assert_array_equal(m.vertices, SQUARE)
    np.testing.assert_array_equal(Mesh(SQUARE, np.array([[0, 1, 2, 3]])).faces, [[0, 1, 2], [0, 2, 3]])
    pentagon = Mesh(np.vstack([SQUARE, [[0.5, 1.5, 0]]]), [[0, 1, 2, 5, 3]])
    assert pentagon.n_faces == 3 and pentagon.n_vertices == 6
    assert np.isclose(pentagon.area, 1.25)


@settings(max_examples=40)
@given(st.lists(st.lists(st.integers(0, 11), min_size=3, max_size=7), min_size=1, max_size=8))
def test_polygons_never_touch_vertices(polygons):
    v = np.random.default_rng(len(polygons)).standard_normal((12, 3))
    m = Mesh(v, polygons)
    np.testing.assert_array_equal(m.vertices, v)
    assert m.n_faces == sum(len(p) - 2 for p in polygons)
    tris = iter(m.faces.tolist())
    for p in polygons:
        for j in range(1, len(p) - 1):
            assert next(tris) == [p[0], p[j], p[j + 1]]


def test_transformed_keeps_faces_and_order(asym):
    moved = asym.transformed(np.diag([1.0, -1.0, -1.0]), scale=2.0, translate=(1, 2, 3))
    np.testing.assert_array_equal(moved.faces, asym.faces)
    np.testing.assert_allclose(moved.vertices, asym.vertices * [2, -2, -2] + [1, 2, 3])
    assert np.isclose(moved.area, 4 * asym.area)
    assert moved.geometry_hash() != asym.geometry_hash()
    assert Mesh(asym.vertices.copy(), asym.faces.copy()).geometry_hash() == asym.geometry_hash()


def test_arrays_are_read_only():
    m = Mesh(TET_V, TET_F)
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 1.0


@pytest.mark.parametrize(
    "vertices, faces, words",
    [
        (np.zeros((0, 3)), [[0, 1, 2]], "empty"),
        (SQUARE, np.zeros((0, 3), int), "no faces"),
        (SQUARE, [], "no faces"),
        (np.where(np.arange(15).reshape(5, 3) == 4, np.nan, SQUARE), [[0, 1, 2]], "NaN"),
        (np.where(np.arange(15).reshape(5, 3) == 7, -np.inf, SQUARE), [[0, 1, 2]], "infinite"),
        (SQUARE, [[0, 1, 5]], "0..4"),
        (SQUARE, [[0, -1, 2]], "0..4"),
        (SQUARE[:, :2], [[0, 1, 2]], "shape"),
        (SQUARE.ravel(), [[0, 1, 2]], "shape"),
        (SQUARE, np.array([[0, 1]]), "at least 3"),
        (SQUARE, [[0, 1, 2], [2, 3]], "at least 3"),
        (SQUARE, np.array([[0, 1, 2.5]]), "whole numbers"),
        (SQUARE, np.array([[0, 1, np.nan]]), "whole numbers"),
        ([["a", "b", "c"]] * 3, [[0, 1, 2]], "not numbers"),
        (SQUARE + 1j, [[0, 1, 2]], "complex"),
        (SQUARE.astype(complex), [[0, 1, 2]], "complex"),
        (SQUARE, np.array([0, 1, 2]), "(m, 3)"),
        (SQUARE, None, "(m, 3)"),
        (SQUARE, 3, "(m, 3)"),
        (SQUARE, [["a", "b", "c"]], "whole numbers"),
        (SQUARE, np.array([["a", "b", "c"]]), "whole numbers"),
        (SQUARE, np.zeros((2, 3, 3), int), "(2, 3, 3)"),
    ],
)
def test_bad_input_raises_mesh_error_naming_the_mesh(vertices, faces, words):
    with pytest.raises(MeshError) as info:
        Mesh(vertices, faces, name="my-shape")
    assert "my-shape" in str(info.value) and words in str(info.value)


@pytest.mark.filterwarnings("error")  # no "invalid value encountered in cast" on the way
@pytest.mark.parametrize("faces", [np.array([[0, 1, 1e20]]), [[0, 1, 1e20]], [[0, 1, 2, 1e20]], np.array([[0, 1, -1e20]])])
def test_huge_float_face_index_is_reported_as_given(faces):
    with pytest.raises(MeshError) as info:
        Mesh(SQUARE, faces, name="my-shape")
    message = str(info.value)
    assert "my-shape" in message and "1e+20" in message
    assert "9223372036854775808" not in message  # the int64 overflow of a blind cast


def test_missing_file(tmp_path):
    with pytest.raises(MeshError, match="nothere.obj"):
        Mesh.load(tmp_path / "nothere.obj")
    with pytest.raises(MeshError, match="no such file"):
        Mesh.load(tmp_path / "nothere.off")
    with pytest.raises(MeshError, match="is a folder"):  # not "no such file"
        Mesh.load(tmp_path)


@pytest.mark.parametrize(
    "filename, content",
    [
        ("garbage.off", "this is not an off file\n1 2\n"),
        ("garbage.ply", "ply\nnonsense\n"),
        ("empty.obj", ""),
        ("noise.obj", bytes(range(256)) * 4),
        ("mesh.unknownext", "v 0 0 0\n"),
        ("points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
    ],
)
def test_unreadable_file_raises_mesh_error(tmp_path, filename, content):
    path = tmp_path / filename
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(MeshError, match=filename.replace(".", r"\.")):
        Mesh.load(path)


def test_obj_with_uv_seams_keeps_vertices(tmp_path):
    # Vertex 2 carries two UVs and vertex 3 three: a loader splitting seams would add vertices.
    text = "v 0 0 0\nv 1 0 0\nv 9 9 9\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\n"
    text += "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt .5 .5\nvt .2 .2\nvn 0 0 1\n"
    text += "f 1/1/1 2/2/1 4/3/1 5/4/1\nf 2/5/1 6/6/1 7/1/1 4/2/1\n"
    path = tmp_path / "seams.obj"
    path.write_text(text)
    m = Mesh.load(path)
    assert m.name == "seams.obj"
    assert m.n_vertices == 7
    np.testing.assert_array_equal(m.vertices[2], [9, 9, 9])
    assert m.n_faces == 4 and np.isclose(m.area, 2.0)
    assert set(m.faces.ravel()) == {0, 1, 3, 4, 5, 6}
    assert m.report()["unreferenced_vertices"] == 1


@pytest.mark.parametrize(
    "attributes, corner",
    [
        ("vt 0 0\nvt 1 0\nvt 1 1\n", "{i}/{i}"),
        ("vn 0 0 1\n", "{i}//1"),
        ("vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n", "{i}/{i}/1"),
    ],
)
def test_obj_with_uvs_or_normals_keeps_trailing_unused_vertices(tmp_path, attributes, corner):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [9, 9, 9], [8, 8, 8]], float)
    text = "".join(f"v {x:g} {y:g} {z:g}\n" for x, y, z in v[:3]) + attributes
    text += "f " + " ".join(corner.format(i=i) for i in (1, 2, 3)) + "\n"
    text += "".join(f"v {x:g} {y:g} {z:g}\n" for x, y, z in v[3:])  # after the last face, used by none
    path = tmp_path / "trailing.obj"
    path.write_text(text)
    m = Mesh.load(path)
    np.testing.assert_array_equal(m.vertices, v)
    np.testing.assert_array_equal(m.faces, [[0, 1, 2]])
    assert m.report()["unreferenced_vertices"] == 2


def test_obj_negative_indices_are_relative_to_the_vertices_read_so_far(tmp_path):
    # -1 is the latest 'v' line above the face, not the last one in the file.
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf -3 -2 -1\n"
    text += "v 1 1 0\nv 2 0 0\nf -4/1 -1/1 -2/1\nf 2 -2 3\nv 7 7 7\n"
    path = tmp_path / "relative.obj"
    path.write_text(text)
    m = Mesh.load(path)
    assert m.n_vertices == 6
    np.testing.assert_array_equal(m.vertices[5], [7, 7, 7])
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [1, 4, 3], [1, 3, 2]])
    assert np.isclose(m.area, 1.5)


def test_obj_quads_mixed_with_triangles_are_fan_triangulated(tmp_path):
    # vertex 4 and the last vertex are loose; a quad, two triangles, a triangle and a pentagon
    v = np.vstack([SQUARE[:4], [[6, 6, 6], [2, 0, 0], [2, 1, 0], [0.5, 1.5, 0], [9, 9, 9]]])
    polygons = [[0, 1, 2, 3], [1, 5, 6], [1, 6, 2], [3, 2, 7], [6, 7, 3, 0, 5]]
    text = "".join(f"v {x:g} {y:g} {z:g}\n" for x, y, z in v) + "vt 0 0\n"
    text += "".join("f " + " ".join(f"{i + 1}/1" for i in p) + "\n" for p in polygons)
    path = tmp_path / "mixed.obj"
    path.write_text(text)
    m = Mesh.load(path)
    np.testing.assert_array_equal(m.vertices, v)
    np.testing.assert_array_equal(m.faces, Mesh(v, polygons).faces)
    np.testing.assert_array_equal(m.faces[:2], [[0, 1, 2], [0, 2, 3]])
    assert m.n_faces == 2 + 1 + 1 + 1 + 3


@pytest.mark.filterwarnings("ignore:.*looks truncated")  # few faces on 12 vertices: the warning is right
@settings(max_examples=40)
@given(
    st.lists(st.lists(st.integers(0, 11), min_size=3, max_size=6), min_size=1, max_size=6),
    st.lists(st.booleans(), min_size=36, max_size=36),
    st.sampled_from(["", "/1", "//1", "/1/1"]),
    st.integers(0, 3),
)
def test_obj_polygons_load_as_constructed(tmp_path_factory, polygons, negative, suffix, n_trailing):
    """Any mix of n-gons, absolute and relative indices, UV/normal references and trailing vertices."""
    rng = np.random.default_rng(len(polygons))
    v = rng.standard_normal((12 + n_trailing, 3)).round(6)
    flags = iter(negative)
    corners = [[f"{i - 12 if next(flags) else i + 1}{suffix}" for i in p] for p in polygons]
    text = "".join(f"v {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in v[:12]) + "vt 0 0\nvn 0 0 1\n"
    text += "".join("f " + " ".join(c) + "\n" for c in corners)
    text += "".join(f"v {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in v[12:])
    path = tmp_path_factory.mktemp("obj") / "polygons.obj"
    path.write_text(text)
    m = Mesh.load(path)
    np.testing.assert_array_equal(m.vertices, v)
    np.testing.assert_array_equal(m.faces, Mesh(v, polygons).faces)


@pytest.mark.parametrize("ext", ["off", "obj"])
def test_save_load_round_trip(tmp_path, asym, ext):
    loose = Mesh(np.vstack([asym.vertices, [[7.0, 7.0, 7.0]]]), asym.faces, name="with-loose")
    path = tmp_path / f"shape.{ext}"
    loose.save(path)
    back = Mesh.load(path)
    assert back.n_vertices == loose.n_vertices
    np.testing.assert_allclose(back.vertices, loose.vertices, rtol=1e-8, atol=1e-9)
    np.testing.assert_array_equal(back.faces, loose.faces)


def test_save_refuses_unknown_format(tmp_path):
    with pytest.raises(MeshError, match="tet"):
        Mesh(TET_V, TET_F, name="tet").save(tmp_path / "x.stl")


def test_load_ply_and_off_polygons_keep_order(tmp_path):
    header = "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
    header += "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    body = "".join(f"{x:g} {y:g} {z:g}\n" for x, y, z in SQUARE) + "4 0 1 2 3\n"
    (tmp_path / "q.ply").write_text(header + body)
    (tmp_path / "q.off").write_text("OFF\n5 1 0\n" + "".join(f"{x:g} {y:g} {z:g}\n" for x, y, z in SQUARE) + "4 0 1 2 3\n")
    for name in ("q.ply", "q.off"):
        m = Mesh.load(tmp_path / name)
        np.testing.assert_array_equal(m.vertices, SQUARE)
        assert m.n_faces == 2 and np.isclose(m.area, 1.0)
        assert m.report()["unreferenced_vertices"] == 1


@pytest.mark.parametrize("faces, expected", [
    ("3 0 1 2\n3 0 2 3\n", [[0, 1, 2], [0, 2, 3]]),
    ("3 0 1 2 255 0 0\n3 0 2 3 0 255 0\n", [[0, 1, 2], [0, 2, 3]]),  # colours after the indices
    ("3 0 1 2\n4 0 1 2 3\n", [[0, 1, 2], [0, 1, 2], [0, 2, 3]]),  # a quad among triangles
])
def test_load_off_faces_as_written(tmp_path, faces, expected):
    """Triangles by the fast reader; colours after coordinates or indices and other polygons by the general one."""
    coloured = "".join(f"{x:g} {y:g} {z:g} 0.5 0.5 0.5 1\n" for x, y, z in SQUARE[:4])
    plain = "".join(f"{x:g} {y:g} {z:g}\n" for x, y, z in SQUARE[:4])
    for vertices in (plain, coloured):
        (tmp_path / "t.off").write_text(f"OFF\n4 {len(faces.splitlines())} 0\n" + vertices + faces)
        m = Mesh.load(tmp_path / "t.off")
        np.testing.assert_array_equal(m.vertices, SQUARE[:4])
        np.testing.assert_array_equal(m.faces, expected)


@pytest.mark.parametrize("faces, expected", [
    ("f 1 2 3\nf 1 3 4\n", [[0, 1, 2], [0, 2, 3]]),
    ("f 1/1/1 2/2/2 3/3/3\nf 1//1 3//3 4//4\n", [[0, 1, 2], [0, 2, 3]]),  # texture and normal indices
    ("f 1 2 3 4\n", [[0, 1, 2], [0, 2, 3]]),  # a quad
    ("f -4 -3 -2\nf 1 3 -1\n", [[0, 1, 2], [0, 2, 3]]),  # relative indices
])
def test_load_obj_faces_as_written(tmp_path, faces, expected):
    """Plain lines by the fast reader; vertex colours, relative indices by the general one: the same mesh."""
    for colour in ("", " 0.5 0.5 0.5"):
        vertices = "".join(f"v {x:g} {y:g} {z:g}{colour}\n" for x, y, z in SQUARE[:4])
        (tmp_path / "t.obj").write_text("o square\nvt 0 0\nvn 0 0 1\n" + vertices + "s off\n" + faces)
        m = Mesh.load(tmp_path / "t.obj")
        np.testing.assert_array_equal(m.vertices, SQUARE[:4])
        np.testing.assert_array_equal(m.faces, expected)


@pytest.mark.parametrize("name, text, message", [
    ("bare.obj", "v\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "vertex 1 has 0 coordinates"),
    ("short.obj", "v 0 0\nv 1 0 0 1\nv 0 1 0\nf 1 2 3\n", "vertex 1 has 2 coordinates"),  # 6 numbers in all
    ("noface.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf\nf 1 2 3\n", "0 vertices"),
    ("zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "index 0"),
    ("shifted.off", "OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2 3\n0 1 2\n", "0 vertices"),  # 8 numbers in all
    ("junk.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0 junk\n3 0 1 2\n", "junk"),
    ("tail.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0x\n3 0 1 2\n", "0x"),  # numpy 1 would stop at the x
    ("tailface.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2x\n", "2x"),
    ("tail.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0x\nf 1 2 3\n", "0x"),
])
def test_load_rejects_malformed_lines(tmp_path, name, text, message):
    """A line the fast readers would misread (its numbers fit only in total) goes to the line-by-line reader's error."""
    (tmp_path / name).write_text(text)
    with pytest.raises(MeshError, match=message):
        Mesh.load(tmp_path / name)


def test_load_tabs_and_double_spaces(tmp_path):
    (tmp_path / "t.obj").write_text("v\t0 0 0\nv  1 0 0\nv 1 1 0\nv 0 1 0\nf 1  2 3\nf\t1 3 4\n")
    (tmp_path / "t.off").write_text("OFF\n4 2 0\n0\t0 0\n1  0 0\n1 1 0\n0 1 0\n3  0 1 2\n3\t0 2 3\n")
    (tmp_path / "u.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\u00a04\n")  # a no-break space
    for name in ("t.obj", "t.off", "u.obj"):
        m = Mesh.load(tmp_path / name)
        np.testing.assert_array_equal(m.vertices, SQUARE[:4])
        np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3]])


def _report(vertices, faces):
    r = Mesh(vertices, faces).report()
    keys = ("degenerate_faces", "unreferenced_vertices", "components", "boundary_edges", "non_manifold_edges")
    return {key: r[key] for key in keys}


def test_report_closed_tetrahedron():
    assert _report(TET_V, TET_F) == dict(degenerate_faces=0, unreferenced_vertices=0, components=1, boundary_edges=0,
                                         non_manifold_edges=0)


def test_report_grid_boundary(strip):
    r = strip[0].report()
    assert r["boundary_edges"] == 2 * (52 + 20)
    assert (r["components"], r["non_manifold_edges"], r["unreferenced_vertices"], r["degenerate_faces"]) == (1, 0, 0, 0)
    assert np.isclose(r["area"], 2.6)


def test_report_components_and_loose_vertices():
    v = np.vstack([TET_V, TET_V + 5, [[9, 9, 9], [8, 8, 8]]])
    r = _report(v, np.vstack([TET_F, TET_F + 4]))
    assert r == dict(degenerate_faces=0, unreferenced_vertices=2, components=2, boundary_edges=0, non_manifold_edges=0)


def test_report_non_manifold_fin():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    r = _report(v, [[0, 1, 2], [0, 1, 3], [0, 1, 4]])
    assert r == dict(degenerate_faces=0, unreferenced_vertices=0, components=1, boundary_edges=6, non_manifold_edges=1)


def test_report_degenerate_faces():
    v = np.vstack([TET_V, [[0.5, 0.5, 0.0]], [[3, 3, 3]]])  # vertex 4 lies on edge 1-2
    faces = np.vstack([TET_F, [[1, 2, 4]], [[5, 5, 0]]])  # zero area, repeated vertex
    r = Mesh(v, faces).report()
    assert r["degenerate_faces"] == 2
    assert r["unreferenced_vertices"] == 2  # used by degenerate faces only
    assert r["components"] == 1
    assert np.isclose(r["area"], Mesh(TET_V, TET_F).area)


@pytest.mark.parametrize("extra", [[0, 0, 1], [2, 1, 1], [3, 1, 3], [2, 2, 2]])
def test_report_ignores_edges_of_faces_with_a_repeated_vertex(extra):
    """A face like [0, 0, 1] has no area and no real edges: the tetrahedron stays closed and manifold."""
    r = _report(TET_V, np.vstack([TET_F, [extra]]))
    assert r == dict(degenerate_faces=1, unreferenced_vertices=0, components=1, boundary_edges=0, non_manifold_edges=0)


def test_repr_and_counts(sphere):
    assert sphere.n_vertices == 2562 and sphere.n_faces == 5120
    assert "2562" in repr(sphere)
    assert fc.Mesh(sphere.vertices, sphere.faces).report()["boundary_edges"] == 0
