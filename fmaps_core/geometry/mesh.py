"""Triangle meshes as fmaps sees them: validated, triangulated, vertex order and count untouched."""

from __future__ import annotations

import os
import warnings

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import MeshError, OptionError
from .grid import close_pairs
from .readers import check_ply, read_obj, read_off

__all__ = ["Mesh", "as_mesh", "edge_uses", "triangulate", "weld_duplicates"]


WELD_TOLERANCE = 1e-9  # relative to the largest extent of the mesh
# Squared coordinates (areas, distances) must stay inside float64, with room for sums: 1e100^2 = 1e200.
_MAX_COORDINATE = 1e100
_MIN_EXTENT = 1e-100


def weld_duplicates(vertices, tolerance: float = WELD_TOLERANCE) -> np.ndarray:
    """Representative per vertex: the lowest index among the vertices at the same position (within tolerance)."""
    v = np.asarray(vertices, float)
    n = len(v)
    extent = float(np.ptp(v, axis=0).max()) if n else 0.0
    if n > 1 and np.isfinite(extent) and extent > 0:
        v = (v - v.min(axis=0)) / extent  # unit size: no overflow or underflow at extreme coordinates
    pairs = close_pairs(v, max(tolerance, 0.0) if extent > 0 else 0.0) if n > 1 else np.zeros((0, 2), int)
    if len(pairs) == 0:
        return np.arange(n)
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    lowest = np.full(label.max() + 1, n, dtype=np.int64)
    np.minimum.at(lowest, label, np.arange(n))
    return lowest[label]


def edge_uses(edges, n: int) -> tuple:
    """Undirected keys of face edges (e, 2), either way round: (keys lo * n + hi ascending, index, uses).

    The index maps each edge to its key; uses counts the face edges of each key. One int64 key per edge
    (a * n + b sorts as (a, b)): np.unique with axis=0 sorts rows as structured records, several times slower.
    """
    e = np.asarray(edges, np.int64)
    lo, hi = np.minimum(e[:, 0], e[:, 1]), np.maximum(e[:, 0], e[:, 1])
    return np.unique(lo * max(int(n), 1) + hi, return_inverse=True, return_counts=True)


def triangulate(polygons, name: str = "mesh") -> np.ndarray:
    """Fan-triangulate faces given as an (m, 3+) array or a list of index sequences (n-gons)."""
    if isinstance(polygons, np.ndarray) and polygons.ndim == 2 and polygons.dtype != object:
        if polygons.shape[1] < 3:
            raise MeshError(f"{name}: faces need at least 3 vertices each, got shape {polygons.shape}.")
        if polygons.shape[1] == 3:
            return _as_index_array(polygons, name)
        polys = polygons.tolist()
    else:
        try:
            polys = [list(p) for p in polygons]
        except TypeError:
            raise MeshError(
                f"{name}: faces must be an (m, 3) array or a list of vertex-index lists, got {type(polygons).__name__}."
            ) from None
    tris = []
    for p in polys:
        if len(p) < 3:
            raise MeshError(f"{name}: a face has {len(p)} vertices; every face needs at least 3.")
        for j in range(1, len(p) - 1):
            tris.append((p[0], p[j], p[j + 1]))
    if not tris:
        return np.zeros((0, 3), dtype=np.int64)
    return _as_index_array(tris, name)


def _as_index_array(faces, name):
    try:
        faces = np.asarray(faces)
    except ValueError:
        raise MeshError(f"{name}: faces are ragged or nested; give one list of vertex indices per face.") from None
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise MeshError(f"{name}: faces must be vertex-index triples, got an array of shape {faces.shape}.")
    if faces.size and not np.issubdtype(faces.dtype, np.integer):
        if not np.issubdtype(faces.dtype, np.number) or np.iscomplexobj(faces):
            raise MeshError(f"{name}: face indices must be whole numbers, got {faces.dtype}.")
        if not np.all(np.isfinite(faces)) or np.any(faces != np.round(faces)):
            raise MeshError(f"{name}: face indices must be whole numbers.")
        if np.abs(faces).max() >= 2**62:
            worst = faces.ravel()[np.argmax(np.abs(faces).ravel())]
            raise MeshError(f"{name}: face index {worst:g} is far outside any mesh.")
    return faces.astype(np.int64, copy=False)


class Mesh:
    """A triangle mesh: ``vertices`` (n, 3) float64 and ``faces`` (m, 3) int64, validated on construction.

    Polygons (quads, n-gons) are fan-triangulated; vertices are never merged, dropped or reordered, so
    vertex ``i`` here is vertex ``i`` of the input. Problems that the solver handles internally (degenerate
    faces, unreferenced vertices, non-manifold edges) are not errors; see :meth:`report`.
    """

    def __init__(self, vertices, faces, name: str = "mesh"):
        self.name = str(name)
        if np.iscomplexobj(vertices):
            raise MeshError(f"{self.name}: vertex coordinates are complex numbers; give real coordinates.")
        try:
            v = np.asarray(vertices, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise MeshError(f"{self.name}: vertices are not numbers ({exc}).") from None
        if v.ndim != 2 or v.shape[1] != 3:
            raise MeshError(f"{self.name}: vertices must have shape (n, 3), got {v.shape}.")
        if len(v) == 0:
            raise MeshError(f"{self.name}: the mesh is empty (no vertices).")
        bad = ~np.isfinite(v).all(axis=1)
        if bad.any():
            raise MeshError(
                f"{self.name}: {int(bad.sum())} vertices have NaN or infinite coordinates "
                f"(first: vertex {int(np.flatnonzero(bad)[0])}); fix or remove them before matching."
            )
        size = float(np.abs(v).max())
        extent = float(np.ptp(v, axis=0).max())
        if size > _MAX_COORDINATE or 0 < extent < _MIN_EXTENT:
            raise MeshError(f"{self.name}: coordinates of size {size:.3g} (extent {extent:.3g}) are outside what areas "
                            f"and distances can be computed with ({_MIN_EXTENT:g}..{_MAX_COORDINATE:g}); rescale the "
                            "mesh (e.g. to unit size) and retry.")
        f = triangulate(faces, self.name)
        if len(f) == 0:
            raise MeshError(
                f"{self.name}: the mesh has no faces ({len(v)} vertices only); functional maps need a surface."
            )
        if f.min() < 0 or f.max() >= len(v):
            raise MeshError(
                f"{self.name}: face indices must lie in 0..{len(v) - 1}, found {int(f.min())}..{int(f.max())}."
            )
        self.vertices = np.ascontiguousarray(v)
        self.faces = np.ascontiguousarray(f)
        self.vertices.setflags(write=False)
        self.faces.setflags(write=False)
        self._weld = None  # (vertices, representatives), see weld_map
        self._hash = None  # (vertices, faces, hex digest), see geometry_hash

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path, name: str | None = None) -> Mesh:
        """Read OBJ, OFF, PLY (anything trimesh reads) keeping every vertex in file order."""
        path = os.fspath(path)
        name = name or os.path.basename(path)
        if os.path.isdir(path):
            raise MeshError(f"{name}: {path} is a folder; give a mesh file (OBJ, OFF, PLY).")
        if not os.path.isfile(path):
            raise MeshError(f"{name}: no such file: {path}")
        try:
            # OBJ and OFF by our own readers (every vertex kept, no trimesh import for the common case).
            if path.lower().endswith(".obj"):
                vertices, faces = read_obj(path, name)
            elif path.lower().endswith(".off"):
                vertices, faces = read_off(path, name)
            else:
                if path.lower().endswith(".ply"):
                    check_ply(path, name)
                import trimesh

                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    # process=False and maintain_order=True: no merging, no splitting by UV seams.
                    loaded = trimesh.load(path, process=False, maintain_order=True, force="mesh", skip_materials=True)
                vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))))
                faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))))
                faces = faces.reshape(-1, 3) if faces.size else np.zeros((0, 3), np.int64)
        except MeshError:
            raise
        except Exception as exc:  # parsers raise many kinds; the user needs one message
            raise MeshError(f"{name}: cannot read {path}: {exc}") from None
        return cls(vertices, faces, name=name)

    def save(self, path) -> None:
        """Write the mesh as OFF or OBJ (by extension), vertex order preserved."""
        path = os.fspath(path)
        ext = os.path.splitext(path)[1].lower()
        with open(path, "w") as fh:
            if ext == ".off":
                fh.write(f"OFF\n{self.n_vertices} {self.n_faces} 0\n")
                np.savetxt(fh, self.vertices, fmt="%.9g")
                np.savetxt(fh, np.column_stack([np.full(self.n_faces, 3), self.faces]), fmt="%d")
            elif ext == ".obj":
                np.savetxt(fh, self.vertices, fmt="v %.9g %.9g %.9g")
                np.savetxt(fh, self.faces + 1, fmt="f %d %d %d")
            else:
                raise MeshError(f"{self.name}: cannot write '{ext}' files; use .off or .obj.")

    # ------------------------------------------------------------------ properties
    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        """Number of triangles."""
        return len(self.faces)

    def weld_map(self) -> np.ndarray:
        """:func:`weld_duplicates` of the vertices, computed once (the arrays are read-only)."""
        if self._weld is None or self._weld[0] is not self.vertices:
            rep = weld_duplicates(self.vertices)
            rep.setflags(write=False)
            self._weld = (self.vertices, rep)
        return self._weld[1]

    def face_areas(self) -> np.ndarray:
        """Area of each triangle, shape (n_faces,)."""
        v = self.vertices
        f = self.faces
        return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)

    @property
    def area(self) -> float:
        """Total surface area (sum of the triangle areas)."""
        return float(self.face_areas().sum())

    def degenerate_faces(self) -> np.ndarray:
        """Mask of faces with a repeated vertex or (relatively) zero area."""
        f = self.faces
        repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
        a = self.face_areas()
        scale = np.median(a[~repeated]) if (~repeated).any() else 0.0
        return repeated | (a <= 1e-12 * max(scale, np.finfo(float).tiny))

    def referenced(self) -> np.ndarray:
        """Mask of vertices used by at least one non-degenerate face."""
        used = np.zeros(self.n_vertices, dtype=bool)
        used[self.faces[~self.degenerate_faces()].ravel()] = True
        return used

    def edges(self, include_degenerate: bool = True):
        """Unique undirected edges (e, 2) and how many faces use each."""
        f = self.faces if include_degenerate else self.faces[~self.degenerate_faces()]
        e = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        e = e[e[:, 0] != e[:, 1]]
        keys, _, counts = edge_uses(e, self.n_vertices)
        n = max(self.n_vertices, 1)
        return np.stack([keys // n, keys % n], axis=1).astype(e.dtype, copy=False), counts

    def components(self) -> tuple[int, np.ndarray]:
        """Connected components over faces: (count, label per vertex); unreferenced vertices are their own."""
        e, _ = self.edges()
        n = self.n_vertices
        adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        return connected_components(adj, directed=False)

    def report(self) -> dict:
        """What is unusual about this mesh; the solver copes with all of it, but users should know."""
        _, counts = self.edges(include_degenerate=False)
        degenerate = self.degenerate_faces()
        n_comp, labels = self.components()
        referenced = self.referenced()
        face_comp = labels[self.faces[:, 0]]
        n_surface_components = len(np.unique(face_comp[~degenerate])) if (~degenerate).any() else 0
        return {
            "name": self.name,
            "vertices": self.n_vertices,
            "faces": self.n_faces,
            "area": self.area,
            "degenerate_faces": int(degenerate.sum()),
            "unreferenced_vertices": int((~referenced).sum()),
            "components": int(n_surface_components),
            "boundary_edges": int((counts == 1).sum()),
            "non_manifold_edges": int((counts > 2).sum()),
            "duplicate_vertices": int(self.n_vertices - len(np.unique(self.weld_map()))),
        }

    def __repr__(self) -> str:
        return f"Mesh({self.name!r}, {self.n_vertices} vertices, {self.n_faces} faces)"

    def geometry_hash(self) -> str:
        """A stable hash of the vertex coordinates and faces (for caches), computed once (read-only arrays)."""
        import hashlib

        if self._hash is None or self._hash[0] is not self.vertices or self._hash[1] is not self.faces:
            h = hashlib.sha1()
            h.update(np.ascontiguousarray(self.vertices, dtype="<f8").tobytes())
            h.update(np.ascontiguousarray(self.faces, dtype="<i8").tobytes())
            self._hash = (self.vertices, self.faces, h.hexdigest())
        return self._hash[2]

    def transformed(self, matrix=None, scale: float = 1.0, translate=(0.0, 0.0, 0.0)) -> Mesh:
        """A copy moved by a 3x3 matrix, scale and translation (faces shared)."""
        v = self.vertices
        if matrix is not None:
            v = v @ np.asarray(matrix, float).T
        return Mesh(v * scale + np.asarray(translate, float), self.faces, name=self.name)


def as_mesh(obj, name: str) -> Mesh:
    """Accept a Mesh, a file path, or a (vertices, faces) pair."""
    if isinstance(obj, Mesh):
        return obj
    if isinstance(obj, (str, os.PathLike)):
        return Mesh.load(obj)
    if isinstance(obj, (tuple, list)) and len(obj) == 2:
        return Mesh(obj[0], obj[1], name=name)
    raise OptionError(f"{name}: expected a Mesh, a file path or (vertices, faces), got {type(obj).__name__}.")
