"""Issue 20, case 15: the mesh readers say what is actually wrong (or read the file right)."""

import warnings

import numpy as np
import pytest

from fmaps_core import Mesh
from fmaps_core.errors import MeshError

TET_V = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
TET_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
PLY_HEAD = "ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"


def test_a_folder_is_not_called_missing(tmp_path):
    with pytest.raises(MeshError, match="is a folder"):
        Mesh.load(tmp_path)
    (tmp_path / "x.off").mkdir()
    with pytest.raises(MeshError, match="is a folder"):
        Mesh.load(tmp_path / "x.off")


def test_point_cloud_ply_is_called_a_point_cloud(tmp_path):
    path = tmp_path / "cloud.ply"
    path.write_text(PLY_HEAD.format(n=4) + "end_header\n" + TET_V)
    with pytest.raises(MeshError, match=r"cloud\.ply: a point cloud \(4 vertices, no faces\)"):
        Mesh.load(path)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_ply_header_promising_more_than_the_file_holds(tmp_path, fmt):
    path = tmp_path / "liar.ply"
    head = PLY_HEAD.format(n=100_000_000).replace("ascii", fmt)
    head += "element face 4\nproperty list uchar int vertex_indices\nend_header\n"
    body = TET_V + "".join(f"3 {a} {b} {c}\n" for a, b, c in TET_F)
    path.write_bytes(head.encode() + body.encode())
    with pytest.raises(MeshError, match="promises 100000000 vertices and 4 faces.*truncated"):
        Mesh.load(path)


def test_a_whole_ply_still_loads(tmp_path):
    path = tmp_path / "tet.ply"
    head = PLY_HEAD.format(n=4) + "element face 4\nproperty list uchar int vertex_indices\nend_header\n"
    path.write_text(head + TET_V + "".join(f"3 {a} {b} {c}\n" for a, b, c in TET_F))
    m = Mesh.load(path)
    assert (m.n_vertices, m.n_faces) == (4, 4)


@pytest.mark.parametrize("ext", ["obj", "off"])
def test_a_utf8_bom_does_not_drop_vertex_1(tmp_path, ext):
    path = tmp_path / f"bom.{ext}"
    if ext == "obj":
        text = "".join(f"v {ln}\n" for ln in TET_V.splitlines()) + "".join(f"f {a+1} {b+1} {c+1}\n" for a, b, c in TET_F)
    else:
        text = "OFF\n4 4 0\n" + TET_V + "".join(f"3 {a} {b} {c}\n" for a, b, c in TET_F)
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    m = Mesh.load(path)
    np.testing.assert_array_equal(m.vertices, np.array([ln.split() for ln in TET_V.splitlines()], float))
    np.testing.assert_array_equal(m.faces, TET_F)


def test_an_obj_cut_after_a_whole_line_is_flagged(tmp_path):
    n = 10
    v = np.array([(i % n, i // n, (i * 7) % 3) for i in range(n * n)], float)
    faces = [(r * n + c, r * n + c + 1, (r + 1) * n + c) for r in range(n - 1) for c in range(n - 1)]
    text = "".join(f"v {x:g} {y:g} {z:g}\n" for x, y, z in v)
    lines = [f"f {a+1} {b+1} {c+1}\n" for a, b, c in faces]
    whole = tmp_path / "whole.obj"
    whole.write_text(text + "".join(lines))
    cut = tmp_path / "cut.obj"
    cut.write_text(text + "".join(lines[: len(lines) // 3]))  # ends at a line end
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert Mesh.load(whole).n_faces == len(faces)
    with pytest.warns(UserWarning, match=r"cut\.obj: only \d+ of its 100 vertices are in a face.*truncated"):
        Mesh.load(cut)
