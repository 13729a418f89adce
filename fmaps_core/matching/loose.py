"""Vertices in no face (stray points of an export, the insides of deleted faces) are not surface.

The match runs on the meshes without them, so that they change nothing (not the samples, scores or heights a
route draws by vertex index); afterwards each takes the image and the basis values of its nearest surface
vertex, with zero mass, so the result covers every input vertex in its order.
"""

from __future__ import annotations

import numpy as np

from ..errors import OptionError
from ..geometry.mesh import Mesh
from ..geometry.neighbors import nearest_neighbors
from ..spectral.basis import Basis, spread_to_loose
from ..spectral.descriptors import region_functions

__all__ = ["in_faces", "on_surface", "renumbered_inputs", "restricted_basis", "restricted_inputs", "with_loose"]


def in_faces(mesh: Mesh) -> np.ndarray:
    """(n_vertices,) bool: the vertices of at least one face."""
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[np.asarray(mesh.faces).ravel()] = True
    return used


def on_surface(mesh: Mesh, used: np.ndarray) -> Mesh:
    """The mesh of its vertices in faces (``used``), renumbered in input order; the mesh itself when all are."""
    if used.all():
        return mesh
    index = np.full(mesh.n_vertices, -1, dtype=np.int64)
    index[used] = np.arange(int(used.sum()))
    return Mesh(mesh.vertices[used], index[mesh.faces], name=mesh.name)


def restricted_basis(basis: Basis | None, used: np.ndarray, role: str) -> Basis | None:
    """A given basis of the whole mesh, on its vertices in faces."""
    if basis is None or used.all():
        return basis
    if basis.n_vertices != len(used):
        raise OptionError(f"{role} basis has {basis.n_vertices} vertices, the {role} mesh {len(used)}.")
    return Basis(basis.evals, basis.evecs[used], basis.mass[used])


def renumbered_inputs(landmarks, regions, source_vertices, target_vertices, n_source: int, n_target: int) -> tuple:
    """Landmarks and regions in the numbering of a subset of each mesh's vertices (ascending index arrays).

    Returns (the landmarks on kept vertices, renumbered, or ``landmarks`` itself when there are none; the mask of
    the landmarks kept, or None; each region as a pair of boolean masks over the kept vertices).
    """
    def renumber(vertices, n):
        index = np.full(n, -1, dtype=np.int64)
        index[vertices] = np.arange(len(vertices))
        return index

    kept = None
    if landmarks is not None and len(landmarks):
        lm = np.asarray(landmarks, dtype=np.int64)
        a, b = renumber(source_vertices, n_source)[lm[:, 0]], renumber(target_vertices, n_target)[lm[:, 1]]
        kept = (a >= 0) & (b >= 0)
        landmarks = np.column_stack([a[kept], b[kept]])
    if regions is not None and len(regions):
        out = []
        for rs, rt in regions:  # index lists and boolean masks alike, checked on the input meshes
            ms, mt = region_functions(n_source, [rs])[:, 0] > 0, region_functions(n_target, [rt])[:, 0] > 0
            out.append((ms[source_vertices], mt[target_vertices]))
        regions = out
    return landmarks, kept, regions


def restricted_inputs(landmarks, regions, used_s: np.ndarray, used_t: np.ndarray) -> tuple:
    """Landmarks and regions in the vertex numbering of the meshes without loose vertices."""
    landmarks, kept, regions = renumbered_inputs(landmarks, regions, np.flatnonzero(used_s), np.flatnonzero(used_t),
                                                 len(used_s), len(used_t))
    if kept is not None and not kept.all():
        raise OptionError("a landmark is at a vertex in no face: put landmarks on the surface.")
    return landmarks, regions


def with_loose(match, src: Mesh, tgt: Mesh, used_s: np.ndarray, used_t: np.ndarray):
    """A Match of the meshes without loose vertices, on every vertex of ``src`` and ``tgt``."""
    source_index = np.flatnonzero(used_s)
    T = np.empty(tgt.n_vertices, dtype=np.int64)
    T[used_t] = source_index[match.target_to_source]
    if not used_t.all():
        T[~used_t] = T[used_t][nearest_neighbors(tgt.vertices[~used_t], tgt.vertices[used_t], "kdtree")]
    info = dict(match.info, source=src.name, target=tgt.name, source_vertices=src.n_vertices,
                target_vertices=tgt.n_vertices,
                loose={"source": int((~used_s).sum()), "target": int((~used_t).sum()),
                       "note": "vertices in no face: matched without them, each then mapped as its nearest surface vertex"})
    bs, bt = spread_to_loose(match.source_basis, src.vertices, used_s), spread_to_loose(match.target_basis, tgt.vertices, used_t)
    return type(match)(match.C, T, bs, bt, timings=match.timings, info=info)  # a Match (result.py imports this module)
