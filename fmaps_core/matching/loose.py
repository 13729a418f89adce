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
from ..spectral.basis import Basis

__all__ = ["extended_basis", "in_faces", "on_surface", "restricted_basis", "restricted_inputs", "with_loose"]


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


def restricted_inputs(landmarks, regions, used_s: np.ndarray, used_t: np.ndarray) -> tuple:
    """Landmarks and regions in the vertex numbering of the meshes without loose vertices."""
    def renumber(used):
        index = np.full(len(used), -1, dtype=np.int64)
        index[used] = np.arange(int(used.sum()))
        return index

    is_, it = renumber(used_s), renumber(used_t)
    if landmarks is not None and len(landmarks):
        lm = np.asarray(landmarks, dtype=np.int64)
        if (is_[lm[:, 0]] < 0).any() or (it[lm[:, 1]] < 0).any():
            raise OptionError("a landmark is at a vertex in no face: put landmarks on the surface.")
        landmarks = np.column_stack([is_[lm[:, 0]], it[lm[:, 1]]])
    if regions is not None and len(regions):
        out = []
        for rs, rt in regions:
            ms, mt = np.zeros(len(used_s), bool), np.zeros(len(used_t), bool)
            ms[np.asarray(rs)] = True  # index lists and boolean masks alike
            mt[np.asarray(rt)] = True
            out.append((ms[used_s], mt[used_t]))
        regions = out
    return landmarks, regions


def extended_basis(basis: Basis, mesh: Mesh, used: np.ndarray) -> Basis:
    """A basis of the surface vertices on the whole mesh: loose vertices take their nearest surface vertex's values."""
    if used.all():
        return basis
    evecs = np.empty((mesh.n_vertices, basis.k))
    evecs[used] = basis.evecs
    near = nearest_neighbors(mesh.vertices[~used], mesh.vertices[used], "kdtree")
    evecs[~used] = basis.evecs[near]
    mass = np.zeros(mesh.n_vertices)
    mass[used] = basis.mass
    return Basis(basis.evals, evecs, mass)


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
    return type(match)(match.C, T, extended_basis(match.source_basis, src, used_s),  # a Match (result.py imports this module)
                       extended_basis(match.target_basis, tgt, used_t), timings=match.timings, info=info)
