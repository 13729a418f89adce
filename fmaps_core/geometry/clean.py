"""The surface the Laplacian sees: vertices welded, unusable and doubled faces and flaps dropped, operator chosen.

Nothing here changes the user's mesh: the operator is built on representatives and the basis code copies
values back to every input vertex (duplicates and loose vertices get their representative's values and
zero mass).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import OptionError
from .differential import face_normals
from .mesh import Mesh, edge_uses

__all__ = ["FLAP_SHARE", "operator_surface", "choose_weights", "surface_faces"]

# A dangling piece of surface (with a free edge) that meets the rest only at edges of three or more faces or at
# vertices, with less than this share of the area of the largest piece it is joined to, is a flap (a fin, a stray
# triangle; on the damaged FAUST bodies and the messy camels 0.01-0.03 %), not a sheet of the model: its own
# vertices become loose for the operator.
FLAP_SHARE = 0.01


def choose_weights(mesh: Mesh, weights: str) -> str:
    """Resolve ``weights="auto"`` to the Laplacian the mesh needs.

    The robust Laplacian when the welded mesh has non-manifold edges or zero-area faces with three
    distinct vertices (where cotangent weights go negative or infinite), the cotangent one otherwise.

    Parameters
    ----------
    mesh : Mesh
        The welded mesh.
    weights : str
        "auto", or any other value, returned unchanged.

    Returns
    -------
    str
        "robust" or "cotangent" for "auto", else ``weights``.
    """
    if weights != "auto":
        return weights
    f = mesh.faces
    distinct = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    if (mesh.degenerate_faces() & distinct).any():
        return "robust"
    _, counts = mesh.edges(include_degenerate=False)
    return "robust" if (counts > 2).any() else "cotangent"


def surface_faces(vertices, faces) -> np.ndarray:
    """Mask of the faces that make the surface: one copy of each face (either winding), and no flaps.

    Faces with a repeated vertex are not judged here (kept). Pieces are the faces joined through edges of
    exactly two faces; a piece that shares a vertex with another (at an edge of three or more faces, or at a
    single vertex), has a free edge (of one face) and holds less than FLAP_SHARE of the area of the largest piece
    it is joined to is a flap. Separate parts (eyes, buttons) are judged on their own.
    """
    f = np.asarray(faces, np.int64)
    keep = np.ones(len(f), dtype=bool)
    s = np.sort(f, axis=1)
    distinct = np.flatnonzero((s[:, 0] != s[:, 1]) & (s[:, 1] != s[:, 2]))
    if len(distinct) == 0:
        return keep
    # One int64 key per face as in Mesh.edges; the first copy of a doubled face is kept.
    n = int(s.max()) + 1
    rows = s[distinct]
    _, first, copies = np.unique(rows, axis=0, return_index=True, return_counts=True) if n >= 2_000_000 else \
        np.unique((rows[:, 0] * n + rows[:, 1]) * n + rows[:, 2], return_index=True, return_counts=True)
    if (copies > 1).any():
        keep[distinct] = False
        keep[distinct[first]] = True
        distinct = np.sort(distinct[first])
    faces_in = distinct
    fi = f[faces_in]
    _, edge_of, uses = edge_uses(fi[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), n)
    # Pieces: faces linked through their edges of two faces (consecutive after sorting by edge).
    face_of = np.repeat(np.arange(len(faces_in)), 3)
    two = np.flatnonzero(uses[edge_of] == 2)
    pair = two[np.argsort(edge_of[two], kind="stable")]
    link = sp.coo_matrix((np.ones(len(pair) // 2), (face_of[pair[0::2]], face_of[pair[1::2]])),
                         shape=(len(faces_in), len(faces_in)))
    n_pieces, piece = connected_components(link, directed=False)
    if n_pieces == 1:
        return keep
    # A piece meets another where they share a vertex (at an edge of three faces, or at a single vertex: a
    # triangle across the inside, two fans on one vertex); pieces that meet, directly or not, make one part.
    pairs = np.unique(fi.ravel() * n_pieces + np.repeat(piece, 3))  # sorted by vertex, then piece
    at, of = pairs // n_pieces, pairs % n_pieces
    same = np.flatnonzero(at[1:] == at[:-1])
    meets = np.zeros(n_pieces, dtype=bool)
    meets[of[same]] = meets[of[same + 1]] = True
    _, part = connected_components(sp.coo_matrix((np.ones(len(same)), (of[same], of[same + 1])),
                                                 shape=(n_pieces, n_pieces)), directed=False)
    # Only a piece with a free edge (of one face) dangles: a closed piece, like a cap that a fin's loop cuts off
    # the body, is surface.
    free = np.zeros(n_pieces, dtype=bool)
    free[piece[face_of[uses[edge_of] == 1]]] = True
    piece_area = np.bincount(piece, face_normals(np.asarray(vertices, float), fi)[1], n_pieces)
    largest = np.zeros(part.max() + 1)
    np.maximum.at(largest, part, piece_area)
    flap = meets & free & (piece_area < FLAP_SHARE * largest[part])  # small against the largest of its own part
    keep[faces_in[flap[piece]]] = False
    return keep


def operator_surface(mesh: Mesh, weights: str) -> tuple[Mesh, np.ndarray, str]:
    """Prepare the surface the Laplacian is built on, for :func:`~fmaps_core.compute_basis`.

    The robust Laplacian keeps zero-area faces (it mollifies them, Sharp & Crane 2020 §4.5) and drops
    only faces with a repeated vertex; the others drop every degenerate face.

    Parameters
    ----------
    mesh : Mesh
        The user's mesh (not modified).
    weights : {"auto", "cotangent", "uniform", "robust"}
        Laplacian weights, "auto" resolved by :func:`choose_weights`.

    Returns
    -------
    welded : Mesh
        The mesh with faces indexing weld representatives only, without doubled faces and flaps
        (:func:`surface_faces`; ``mesh`` itself when nothing welds or is dropped).
    faces : ndarray of int, shape (m', 3)
        Faces to build the operator from.
    weights : str
        The resolved weights.

    Raises
    ------
    OptionError
        For an unknown ``weights``.
    """
    if weights not in ("auto", "cotangent", "uniform", "robust"):
        raise OptionError(f"weights must be 'auto', 'cotangent', 'uniform' or 'robust', got {weights!r}.")
    rep = mesh.weld_map()
    welded = mesh if np.array_equal(rep, np.arange(mesh.n_vertices)) else Mesh(mesh.vertices, rep[mesh.faces], name=mesh.name)
    # The Laplacian is chosen on the mesh as given: where flaps made it non-manifold, the robust one also copes
    # with the poor triangles that come with them (the messy camels, docs/benchmarks.md).
    weights = choose_weights(welded, weights)
    # Doubled faces and flaps are not surface: the operator is built without them.
    kept = surface_faces(welded.vertices, welded.faces)
    if not kept.all():
        welded = Mesh(welded.vertices, welded.faces[kept], name=mesh.name)
    f = welded.faces
    if weights == "robust":
        faces = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    else:
        faces = f[~welded.degenerate_faces()]
    return welded, faces, weights
