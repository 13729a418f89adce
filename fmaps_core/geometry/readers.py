"""Mesh files in: OFF and OBJ read in file order (every vertex kept), PLY headers checked before trimesh reads them."""

from __future__ import annotations

import os
import re
import warnings

import numpy as np

from ..errors import MeshError

__all__ = ["check_ply", "read_obj", "read_off"]


def read_off(path, name):
    """OFF vertices and polygons in file order (colours after the indices are ignored)."""
    with open(path, encoding="utf-8-sig", errors="replace") as fh:  # (-sig: a BOM is not text)
        lines = [ln.split("#", 1)[0].strip() for ln in fh]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0].upper().startswith("OFF"):
        raise MeshError(f"{name}: not an OFF file (the first line must start with OFF).")
    # Counts may follow on the header line ("OFF 4 4 0", or glued as in ModelNet's "OFF4 4 0").
    head = lines[0][3:].split()
    rest = lines[1:]
    if not head:
        if not rest:
            raise MeshError(f"{name}: the OFF file has no counts line.")
        head, rest = rest[0].split(), rest[1:]
    if len(head) < 2:
        raise MeshError(f"{name}: the OFF counts line needs vertex and face counts, got {' '.join(head)!r}.")
    n_v, n_f = int(head[0]), int(head[1])
    if len(rest) < n_v + n_f:
        raise MeshError(f"{name}: the OFF header promises {n_v} vertices and {n_f} faces, the file is shorter.")
    vertices = _numbers(rest[:n_v], float) if (_tokens(rest[:n_v]) == 3).all() else np.zeros(0)
    if vertices.size != 3 * n_v:  # every token a number (or an error), the first three of a line the vertex
        vertices = np.array(" ".join(rest[:n_v]).split(), dtype=float)
        if vertices.size != 3 * n_v:  # colours or normals after the coordinates
            vertices = np.array([ln.split()[:3] for ln in rest[:n_v]], dtype=float)
    face_lines = rest[n_v : n_v + n_f]
    if (_tokens(face_lines) == 4).all():  # "3 a b c" lines: triangles, nothing after the indices
        flat = _numbers(face_lines, np.int64)
        if flat.size == 4 * n_f and (flat[::4] == 3).all():
            return vertices.reshape(-1, 3), flat.reshape(-1, 4)[:, 1:]
    tokens = [ln.split() for ln in face_lines]
    return vertices.reshape(-1, 3), [[int(x) for x in t[1 : 1 + int(t[0])]] for t in tokens]


def _tokens(lines) -> np.ndarray:
    """The number of whitespace-separated tokens on each line (by counting single spaces where that is exact)."""
    text = "\n".join(lines)
    if not text.isascii() or any(c in text for c in ("\t", "  ", "\r", "\x0b", "\x0c")):
        return np.array([len(ln.split()) for ln in lines], dtype=np.int64)
    return np.array([ln.count(" ") + 1 for ln in lines], dtype=np.int64)


def _numbers(lines, dtype) -> np.ndarray:
    """The whitespace-separated numbers of some lines, by numpy's C parser (a tenth of a Python split's time).

    Shorter than all of them when a token is not a number of that type: the caller then reads line by line.
    """
    text = " ".join(lines)
    if np.issubdtype(dtype, np.integer) and any(c in text for c in ".eE"):
        return np.zeros(0, dtype)  # numpy would read "3.5" as 3
    with warnings.catch_warnings(record=True) as stopped:  # numpy 1 warns where it stops early, numpy 2 raises
        warnings.simplefilter("always", DeprecationWarning)
        try:
            numbers = np.fromstring(text, dtype=dtype, sep=" ")
        except ValueError:
            return np.zeros(0, dtype)
    return np.zeros(0, dtype) if stopped else numbers  # "3x" would be read as 3


def read_obj(path, name):
    """OBJ vertices and polygons in file order; every 'v' line is kept (trimesh drops trailing unused ones)."""
    with open(path, encoding="utf-8-sig", errors="replace") as fh:  # (-sig: a BOM is not vertex 1's)
        lines = [ln for ln in (raw.split("#", 1)[0].strip() for raw in fh) if ln]
    vertices, faces = _obj_arrays(lines)
    if vertices is None:
        vertices, faces = _obj_lines(lines, name)
    if lines and lines[-1].split()[0] == "f" and len(vertices) >= 8:
        # Faces last, and most vertices in none: the file was cut short after a whole line.
        used = np.zeros(len(vertices), bool)
        used[[i for f in faces for i in f if -len(vertices) <= i < len(vertices)]] = True
        if used.sum() < 0.5 * len(vertices):  # a warning: such a file can also be whole
            warnings.warn(f"{name}: only {int(used.sum())} of its {len(vertices)} vertices are in a face and the file "
                          "ends with faces: it looks truncated; if so, export it again.", stacklevel=3)
    return vertices, faces


def _obj_arrays(lines):
    """(vertices, faces) of plain 'v x y z' and 'f a[/..] b[/..] ...' lines by numpy's parser, or (None, None).

    None (read line by line instead) for anything else: colours after a vertex, relative (negative) or zero
    indices, a token that is not a number.
    """
    v = [ln for ln in lines if ln[0] == "v" and (len(ln) == 1 or ln[1].isspace())]
    f = [ln for ln in lines if ln[0] == "f" and (len(ln) == 1 or ln[1].isspace())]
    if not (_tokens(v) == 4).all() or any("-" in ln for ln in f):
        return None, None
    vertices = _numbers([ln[1:] for ln in v], float)
    counts = _tokens(f) - 1
    f = [ln[1:] for ln in f]
    if vertices.size != 3 * len(v) or (counts < 3).any():
        return None, None
    text = " ".join(f)
    flat = _numbers([re.sub(r"/\S*", "", text) if "/" in text else text], np.int64)  # each corner's vertex
    if flat.size != counts.sum() or (flat == 0).any():
        return None, None
    flat -= 1
    faces = flat.reshape(-1, 3) if (counts == 3).all() else np.split(flat, np.cumsum(counts)[:-1])
    return vertices.reshape(-1, 3), faces


def _obj_lines(lines, name):
    """(vertices, faces) of an OBJ's lines, one at a time: every form, and an error that says which line."""
    vertices, faces = [], []
    for line in lines:
        parts = line.split()
        if parts[0] == "v":
            if len(parts) < 4:
                raise MeshError(f"{name}: vertex {len(vertices) + 1} has {len(parts) - 1} coordinates; OBJ 'v' lines need 3.")
            vertices.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            idx = []
            for token in parts[1:]:
                i = int(token.split("/")[0])
                if i == 0:
                    raise MeshError(f"{name}: OBJ face index 0 is not valid (OBJ counts vertices from 1).")
                idx.append(i - 1 if i > 0 else len(vertices) + i)  # negative: relative to the end
            faces.append(idx)
    return np.asarray(vertices, float).reshape(-1, 3), faces


def check_ply(path, name):
    """What a PLY header promises, against the file: a point cloud or a truncated file, said as such."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return  # trimesh says what is wrong
    binary = b"format binary" in head[:end]
    counts, least = {}, {}  # per element: count, and the fewest bytes one can take
    element = None
    for line in head[:end].decode("ascii", "replace").splitlines():
        w = line.split()
        if len(w) == 3 and w[0] == "element" and w[2].isdigit():
            element, counts[w[1]], least[w[1]] = w[1], int(w[2]), 0
        elif len(w) >= 3 and w[0] == "property" and element is not None:
            # binary: the property's width (a list: its count byte at least); text: a digit and a space
            least[element] += (_PLY_WIDTHS.get(w[1], 1) if binary else 2)
    n_v, n_f = counts.get("vertex", 0), counts.get("face", 0)
    if n_v and not n_f:
        raise MeshError(f"{name}: a point cloud ({n_v} vertices, no faces); functional maps need a triangle surface.")
    body = os.path.getsize(path) - (end + len("end_header"))
    if sum(counts[e] * least[e] for e in counts) > body:
        raise MeshError(f"{name}: the PLY header promises {n_v} vertices and {n_f} faces, but only {body} bytes "
                        "follow it: the file is truncated or its header is wrong.")


_PLY_WIDTHS = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
               "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}
