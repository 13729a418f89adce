"""The connected parts of a mesh (a body with separate eyes, teeth, nails, clothes), covering every vertex."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import connected_components

from ..errors import MeshError
from .mesh import Mesh
from .neighbors import nearest_neighbors

__all__ = ["Part", "split_parts", "several_parts"]

@dataclass
class Part:
    """One connected part of a mesh, from :func:`split_parts`.

    Attributes
    ----------
    vertices : ndarray of int, shape (n_part,)
        Input vertex indices, ascending.
    faces : ndarray of int, shape (m_part, 3)
        Faces of the part, in input vertex indices.
    area : float
        Surface area of the part.
    centroid : ndarray, shape (3,)
        Area-weighted centroid of its faces.
    """

    vertices: np.ndarray
    faces: np.ndarray
    area: float
    centroid: np.ndarray

    def submesh(self, mesh: Mesh, label: str) -> Mesh:
        """Return the part as a Mesh of its own, vertices renumbered in ascending input order.

        Parameters
        ----------
        mesh : Mesh
            The mesh the part was split from.
        label : str
            Appended to the mesh's name, as ``"name:label"``.

        Returns
        -------
        Mesh
        """
        local = np.full(mesh.n_vertices, -1, dtype=np.int64)
        local[self.vertices] = np.arange(len(self.vertices))
        return Mesh(mesh.vertices[self.vertices], local[self.faces], name=f"{mesh.name}:{label}")


def split_parts(mesh: Mesh) -> list[Part]:
    """Split a mesh into its connected surface parts after welding coincident vertices.

    Faces without area join no part on their own; vertices in no face go with the part of their nearest
    surface vertex, so the parts cover every vertex exactly once.

    Parameters
    ----------
    mesh : Mesh

    Returns
    -------
    list of Part
        Largest area first.

    Raises
    ------
    MeshError
        If no face has positive area.
    """
    rep = mesh.weld_map()
    f = rep[mesh.faces]
    good = ~Mesh(mesh.vertices, f, name=mesh.name).degenerate_faces()
    if not good.any():
        raise MeshError(f"{mesh.name}: every face has zero area or a repeated vertex; "
                        "there is no surface to match. Fix the faces.")
    import scipy.sparse as sp

    n = mesh.n_vertices
    e = f[good][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    _, label = connected_components(sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    label = label[rep]  # duplicates join their representative's part
    on_surface = np.zeros(n, dtype=bool)
    on_surface[f[good].ravel()] = True
    on_surface = on_surface[rep]
    if not on_surface.all():
        nearest = nearest_neighbors(mesh.vertices[~on_surface], mesh.vertices[on_surface], "kdtree")
        label[~on_surface] = label[on_surface][nearest]
    v = mesh.vertices
    fa = mesh.faces[good]
    area = mesh.face_areas()[good]
    face_label = label[fa[:, 0]]
    uniq = np.unique(face_label)
    part_area = np.bincount(face_label, area, minlength=label.max() + 1)
    centre = v[fa].mean(axis=1)
    parts = []
    all_face_label = label[mesh.faces[:, 0]]
    for c in uniq:
        sel = face_label == c
        w = area[sel]
        cen = (centre[sel] * w[:, None]).sum(0) / max(w.sum(), 1e-300) if w.sum() > 0 else centre[sel].mean(0)
        parts.append(Part(np.flatnonzero(label == c), mesh.faces[all_face_label == c], float(part_area[c]), cen))
    parts.sort(key=lambda p: -p.area)
    return parts


def several_parts(src: Mesh, tgt: Mesh) -> tuple[list[Part], list[Part]] | None:
    """Split two meshes into parts, when there is more than one to handle.

    Parameters
    ----------
    src, tgt : Mesh
        Source and target meshes.

    Returns
    -------
    (list of Part, list of Part) or None
        The parts of both (see :func:`split_parts`) when either mesh has more than one, else None.
    """
    ps, pt = split_parts(src), split_parts(tgt)
    return (ps, pt) if len(ps) > 1 or len(pt) > 1 else None


