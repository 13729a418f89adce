"""The surface the Laplacian sees: coincident vertices welded, unusable faces dropped, operator chosen.

Nothing here changes the user's mesh: the operator is built on representatives and the basis code copies
values back to every input vertex (duplicates and loose vertices get their representative's values and
zero mass).
"""

from __future__ import annotations

import numpy as np

from ..errors import OptionError
from .mesh import Mesh

__all__ = ["operator_surface", "choose_weights"]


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
        The mesh with faces indexing weld representatives only (``mesh`` itself when nothing welds).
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
    weights = choose_weights(welded, weights)
    f = welded.faces
    if weights == "robust":
        faces = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    else:
        faces = f[~welded.degenerate_faces()]
    return welded, faces, weights
