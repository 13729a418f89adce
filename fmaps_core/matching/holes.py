"""A hole one mesh has and the other has not is damage: the match runs with such holes closed by fans.

A hole's rim changes the Laplacian (a free boundary where the surface it was cut from has none), the
descriptors and the heights around it; on bodies with holes in one of the two meshes only, that was enough
to turn a map front to back. Holes both meshes have (eyes, a mouth, a neck cut) are part of both shapes and
stay open: closing them too helped where the holes were identical, but where both meshes were damaged
differently it made some maps much worse (each fan moves with its own rim). A hole is a piece of the boundary
whose fan (triangles from the rim to the rim's centroid) covers at most CAP_SHARE of the area of the part it
bounds; wider openings (a sheet's rim, a bowl's) are the surface's own edges. Holes are paired across the
meshes by size (:func:`unshared`); the unpaired ones are closed. The fan centres are appended after the
input vertices, so every input index keeps its meaning; the result drops them again.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..geometry.mesh import Mesh, edge_uses
from ..geometry.neighbors import nearest_neighbors
from ..spectral.basis import Basis
from ..spectral.descriptors import region_functions

__all__ = ["CAP_SHARE", "SIZE_RATIO", "closed", "closed_match", "closed_pair", "cut_rows", "holes_of", "opened", "unshared"]

CAP_SHARE = 0.2  # a rim is a hole's when its fan's area is at most this share of its part's area
SIZE_RATIO = 2.0  # two holes, one in each mesh, are alike when their fan shares differ by at most this factor


def _directed_edges(faces: np.ndarray) -> np.ndarray:
    """(3m', 2) directed face edges in the faces' winding, without those of a repeated vertex."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).astype(np.int64)
    return directed[directed[:, 0] != directed[:, 1]]


def _has_rim(directed: np.ndarray, n: int) -> bool:
    """Whether some edge is in one face only (a sparse count, 4x faster than the sort :func:`_rims` needs)."""
    lo, hi = np.minimum(directed[:, 0], directed[:, 1]), np.maximum(directed[:, 0], directed[:, 1])
    return bool((coo_matrix((np.ones(len(directed), np.int32), (lo, hi)), shape=(n, n)).tocsr().data == 1).any())


def _rims(faces: np.ndarray, n: int) -> list:
    """The boundary's connected pieces as (e, 2) arrays of directed rim edges, in the faces' winding.

    A rim edge is an edge of one face only (a face wound against its neighbours makes no rim). A piece whose
    vertices do not each have as many rim edges in as out (a rim through non-manifold or inconsistently wound
    faces) is left out: a fan over it would not close it.
    """
    directed = _directed_edges(faces)
    if not _has_rim(directed, n):
        return []
    _, inverse, count = edge_uses(directed, n)
    rim = directed[count[inverse] == 1]
    _, piece = connected_components(coo_matrix((np.ones(len(rim)), (rim[:, 0], rim[:, 1])), shape=(n, n)),
                                    directed=True, connection="weak")
    balanced = np.bincount(rim[:, 0], minlength=n) == np.bincount(rim[:, 1], minlength=n)
    label = piece[rim[:, 0]]
    out = []
    for p in np.unique(label):
        edges = rim[label == p]
        if len(edges) >= 3 and balanced[edges[:, 0]].all():
            out.append(edges)
    return out


def holes_of(mesh: Mesh) -> list:
    """The mesh's holes as (rim edges (e, 2), rim centroid, share of its part's area the fan covers).

    Boundary pieces whose fan covers more than CAP_SHARE of their part are openings, not holes, and left out.
    """
    faces = np.asarray(mesh.faces, np.int64)
    if not _has_rim(_directed_edges(faces), mesh.n_vertices):  # welding adds no rim: a closed mesh stops here
        return []
    # On welded vertices, as the Laplacian sees the mesh: a seam of split vertices is no hole.
    faces = mesh.weld_map()[faces]
    rims = _rims(faces, mesh.n_vertices)
    if not rims:
        return []
    _, label = mesh.components()
    part_area = np.bincount(label[faces[:, 0]], mesh.face_areas(), label.max() + 1)
    v = mesh.vertices
    out = []
    for edges in rims:
        centre = v[np.unique(edges)].mean(axis=0)
        cap = 0.5 * np.linalg.norm(np.cross(v[edges[:, 0]] - centre, v[edges[:, 1]] - centre), axis=1).sum()
        share = cap / max(part_area[label[edges[0, 0]]], 1e-300)
        if share <= CAP_SHARE:
            out.append((edges, centre, share))
    return out


def unshared(holes_a: list, holes_b: list) -> tuple:
    """Which holes of each mesh the other has no hole like: (mask over holes_a, mask over holes_b).

    Like means a fan share within SIZE_RATIO of each other; pairs are taken largest first, each hole in one
    pair at most. Holes both meshes have (eyes, a mouth, a neck cut) are part of the shape and its match;
    the others are damage.
    """
    free_a, free_b = np.ones(len(holes_a), bool), np.ones(len(holes_b), bool)
    share_b = np.array([h[2] for h in holes_b])
    for i in np.argsort([-h[2] for h in holes_a]):
        ratio = np.abs(np.log(np.maximum(share_b, 1e-300) / max(holes_a[i][2], 1e-300)))
        ratio[~free_b] = np.inf
        if len(ratio) and ratio.min() <= np.log(SIZE_RATIO):
            free_a[i], free_b[np.argmin(ratio)] = False, False
    return free_a, free_b


def closed(mesh: Mesh, holes: list) -> Mesh:
    """The mesh with the given holes closed by fans (centre i is vertex n_vertices + i); itself for none.

    The fans wind against their rim's faces, so each closed hole is a consistently oriented patch.
    """
    if not holes:
        return mesh
    n = mesh.n_vertices
    # A fan face (b, a, centre) over each rim edge a -> b: every rim edge then has its reverse.
    fans = [np.column_stack([e[:, 1], e[:, 0], np.full(len(e), n + i)]) for i, (e, _, _) in enumerate(holes)]
    centres = np.array([centre for _, centre, _ in holes])
    return Mesh(np.vstack([mesh.vertices, centres]), np.vstack([mesh.faces, *fans]), name=mesh.name)


def closed_pair(src: Mesh, tgt: Mesh, close_source: bool = True, close_target: bool = True) -> tuple:
    """Both meshes with the holes the other has not closed (:func:`unshared`); each itself when none is.

    A mesh whose basis is given (``close_*=False``) stays as it is: the basis is of that mesh.
    """
    holes_s, holes_t = holes_of(src), holes_of(tgt)
    close_s, close_t = unshared(holes_s, holes_t)
    return (closed(src, [h for h, c in zip(holes_s, close_s, strict=True) if c and close_source]),
            closed(tgt, [h for h, c in zip(holes_t, close_t, strict=True) if c and close_target]))


def cut_rows(basis: Basis, n: int) -> Basis:
    """The basis on the first n vertices (the input's, without fan centres)."""
    return Basis(basis.evals, basis.evecs[:n], basis.mass[:n])


def closed_match(run, src: Mesh, tgt: Mesh, landmarks, regions, source_basis, target_basis):
    """``run(src, tgt, landmarks, regions, source_basis, target_basis)`` on the meshes with their holes closed.

    Landmarks keep their indices (the fan centres come after the input vertices); regions are checked on the
    input meshes and become masks with the centres in no region; a mesh whose basis is given is not closed.
    The Match is :func:`opened` again.
    """
    cs, ct = closed_pair(src, tgt, source_basis is None, target_basis is None)
    if cs is src and ct is tgt:
        return run(src, tgt, landmarks, regions, source_basis, target_basis)
    if regions is not None:
        regions = [(_padded(rs, src.n_vertices, cs.n_vertices), _padded(rt, tgt.n_vertices, ct.n_vertices))
                   for rs, rt in regions]
    return opened(run(cs, ct, landmarks, regions, source_basis, target_basis), src, tgt, cs, ct)


def _padded(region, n: int, n_closed: int) -> np.ndarray:
    """A region (index list or boolean mask, checked on the n input vertices) as a mask over n_closed vertices."""
    mask = np.zeros(n_closed, bool)
    mask[:n] = region_functions(n, [region])[:, 0] > 0
    return mask


def opened(match, src: Mesh, tgt: Mesh, closed_src: Mesh, closed_tgt: Mesh):
    """The Match of the closed meshes on ``src`` and ``tgt`` again: fan centres dropped from the maps and bases.

    A target vertex matched to a source fan centre takes the centre's nearest input vertex.
    """
    ns, nt = src.n_vertices, tgt.n_vertices
    T = np.array(match.target_to_source[:nt])
    centre = T >= ns
    if centre.any():
        on_surface = np.flatnonzero(src.referenced())
        nearest = nearest_neighbors(closed_src.vertices[ns:], src.vertices[on_surface], "kdtree")
        T[centre] = on_surface[nearest[T[centre] - ns]]
    holes = {"source": closed_src.n_vertices - ns, "target": closed_tgt.n_vertices - nt,
             "note": "holes one mesh has and the other has not: closed by a fan from the rim for the match"}
    info = dict(match.info, source_vertices=ns, target_vertices=nt, holes=holes)
    return type(match)(match.C, T, cut_rows(match.source_basis, ns), cut_rows(match.target_basis, nt),
                       timings=match.timings, info=info)
