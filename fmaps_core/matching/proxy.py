"""Large meshes: match on a vertex-clustered proxy of a few thousand vertices, lift back to every vertex.

The proxy is a discrete geodesic Voronoi diagram of evenly spread seed vertices and its dual triangulation
(see :func:`cluster_proxy`); where it makes non-manifold edges the robust Laplacian ("auto" weights) takes
over. Two meshes with the same faces (poses of one base mesh) share one proxy (:func:`proxies`). Each
full-resolution target vertex is located on the target proxy (nearest point of a face around its own
cluster, barycentric coordinates); the proxy map carries those corners to the source proxy, the
barycentric combination of their images is a point near the source surface, and its nearest source vertex
is the match.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import MeshError
from ..geometry.mesh import Mesh
from ..geometry.neighbors import nearest_neighbors
from ..geometry.triangles import closest_on_triangles
from ..parallel import fork_map
from ..spectral.basis import Basis
from .options import ProxyOptions

__all__ = ["DEFAULT_ABOVE", "DEFAULT_VERTICES", "LEGACY_VERTICES", "Proxy", "check_proxy", "cluster_proxy", "lift_basis",
           "lift_point_map", "proxies", "same_connectivity", "shared_proxy"]

# Proxy size and threshold of match() and match_bases() (declared in options.py). A proxy match records the size it
# used in info["proxy"]["proxy_vertices"]; earlier builds used LEGACY_VERTICES and did not record it.
DEFAULT_VERTICES = ProxyOptions.proxy_vertices
LEGACY_VERTICES = 12000
DEFAULT_ABOVE = ProxyOptions.proxy_above

_BLOCK = 16384  # full-resolution vertices located on the proxy at once


@dataclass
class Proxy:
    """A proxy mesh, the cluster of every input vertex, and the barycentric location of every vertex on the proxy."""

    mesh: Mesh
    cluster: np.ndarray  # (n,) proxy vertex of each input vertex
    corners: np.ndarray  # (n, 3) proxy vertices of the face each input vertex lies on
    weights: np.ndarray  # (n, 3) barycentric weights on that face
    cell: float  # grid cell size
    seeds: np.ndarray  # (n_proxy,) input vertex of each proxy vertex

    def interpolation(self) -> sp.csr_matrix:
        """(n, n_proxy) sparse matrix: proxy vertex functions to input vertex functions."""
        n = len(self.cluster)
        rows = np.repeat(np.arange(n), 3)
        return sp.csr_matrix((self.weights.ravel(), (rows, self.corners.ravel())), shape=(n, self.mesh.n_vertices))


def _grid_cells(points, cell):
    key = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    dims = key.max(axis=0) + 1
    flat = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
    _, label = np.unique(flat, return_inverse=True)
    return label.ravel()


def _seeds(points, candidates, cell):
    """In every occupied grid cell, the candidate vertex nearest to the cell's mean: evenly spread seeds."""
    p = points[candidates]
    label = _grid_cells(p, cell)
    count = np.bincount(label)
    mean = np.stack([np.bincount(label, p[:, d]) for d in range(3)], axis=1) / count[:, None]
    d = np.linalg.norm(p - mean[label], axis=1)
    order = np.lexsort((d, label))
    return candidates[order[np.r_[True, label[order][1:] != label[order][:-1]]]]


def cluster_proxy(mesh: Mesh, n_vertices: int = DEFAULT_VERTICES) -> Proxy:
    """Proxy with about ``n_vertices`` vertices: geodesic Voronoi cells of evenly spread seed vertices.

    Seeds are one vertex per cell of a uniform grid (the cell size is searched for); every vertex joins
    the seed nearest along the mesh edges (multi-source Dijkstra), so the two sides of a thin part never
    merge; a face whose corners lie in three cells gives a proxy triangle (the dual of the Voronoi
    diagram, a discrete Delaunay triangulation). Proxy vertices are the seeds, so they lie on the surface.
    """
    from scipy.sparse.csgraph import dijkstra

    n = mesh.n_vertices
    rep = mesh.weld_map()
    welded = Mesh(mesh.vertices, rep[mesh.faces], name=mesh.name)
    faces = welded.faces[~welded.degenerate_faces()]
    v = mesh.vertices
    surface = np.zeros(n, dtype=bool)
    surface[faces.ravel()] = True
    candidates = np.flatnonzero(surface)
    cell = float(np.sqrt(max(welded.area, 1e-300) / n_vertices))
    for _ in range(6):  # occupied cells grow like area / cell^2; correct the cell size a few times
        count = int(_grid_cells(v[candidates], cell).max()) + 1
        if abs(count - n_vertices) <= 0.05 * n_vertices:
            break
        cell *= float(np.sqrt(count / n_vertices))
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    e = np.unique(e[:, 0] * n + e[:, 1])
    e = np.column_stack([e // n, e % n])
    graph = sp.csr_matrix((np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1) + 1e-300, (e[:, 0], e[:, 1])), shape=(n, n))
    seeds = _seeds(v, candidates, cell)
    owner = dijkstra(graph, directed=False, indices=seeds, min_only=True, return_predecessors=True)[2]
    unreached = candidates[owner[candidates] < 0]  # small parts whose cells gave their seed to another part
    if len(unreached):
        seeds = np.concatenate([seeds, _seeds(v, unreached, cell)])
        owner = dijkstra(graph, directed=False, indices=seeds, min_only=True, return_predecessors=True)[2]
    index = np.full(n, -1, dtype=np.int64)
    index[seeds] = np.arange(len(seeds))
    label = np.where(owner >= 0, index[np.maximum(owner, 0)], -1)
    label = label[rep]
    loose = label < 0
    if loose.any():
        label[loose] = nearest_neighbors(v[loose], v[seeds], "kdtree")
    pf = label[faces]
    pf = pf[(pf[:, 0] != pf[:, 1]) & (pf[:, 1] != pf[:, 2]) & (pf[:, 0] != pf[:, 2])]
    _, first = np.unique(np.sort(pf, axis=1), axis=0, return_index=True)
    pf = pf[np.sort(first)]
    pv = v[seeds]
    proxy = Mesh(pv, pf, name=f"{mesh.name}:proxy")
    corners, weights = _locate(v, label, pv, pf)
    return Proxy(proxy, label, corners, weights, cell, seeds)


def same_connectivity(a: Mesh, b: Mesh) -> bool:
    """Whether two meshes have the same faces on the same vertex indices and the same coincident vertices.

    Such meshes are poses or sculpts of one base mesh, welded alike (lips closed in one pose only are not
    the same surface).
    """
    return (a.n_vertices == b.n_vertices and a.faces.shape == b.faces.shape and bool(np.array_equal(a.faces, b.faces))
            and bool(np.array_equal(a.weld_map(), b.weld_map())))


def shared_proxy(proxy: Proxy, mesh: Mesh) -> Proxy:
    """``proxy`` of a mesh with ``mesh``'s faces, moved to ``mesh``'s positions.

    The same seeds, cells and triangles (see :func:`proxies` for why).
    """
    if mesh.n_vertices != len(proxy.cluster):
        raise MeshError(f"mesh {mesh.name!r} has {mesh.n_vertices} vertices, the mesh of this proxy {len(proxy.cluster)}: "
                        "a proxy is shared only between meshes with the same faces (see same_connectivity).")
    pv = mesh.vertices[proxy.seeds]
    corners, weights = _locate(mesh.vertices, proxy.cluster, pv, proxy.mesh.faces)
    return Proxy(Mesh(pv, proxy.mesh.faces, name=f"{mesh.name}:proxy"), proxy.cluster, corners, weights, proxy.cell,
                 proxy.seeds)


def proxies(src: Mesh, tgt: Mesh, size: int, above: int, shared: bool = True, n_jobs: int = 1):
    """(source proxy or None, target proxy or None, whether they are one proxy).

    A proxy for each mesh above ``above`` vertices; with ``shared``, two meshes of the same connectivity
    get one, moved to each. With ``n_jobs`` > 1, two proxies are built in two processes.
    """
    # Two proxies built apart are two samplings of the surfaces, and their discrete bases differ by more than
    # the pose does; one proxy leaves the pose as the only difference, as between the full meshes.
    if shared and src.n_vertices > above and same_connectivity(src, tgt):
        ps = cluster_proxy(src, size)
        return ps, shared_proxy(ps, tgt), True
    large = [mesh for mesh in (src, tgt) if mesh.n_vertices > above]
    built = iter(fork_map(lambda mesh: cluster_proxy(mesh, size), large, n_jobs))
    return (next(built) if src.n_vertices > above else None), (next(built) if tgt.n_vertices > above else None), False


def _locate(points, cluster, pv, pf):
    """Barycentric location of each point at its closest point on the proxy faces around its cluster."""
    n, n_p = len(points), len(pv)
    inc = sp.csr_matrix((np.ones(3 * len(pf)), (pf.ravel(), np.repeat(np.arange(len(pf)), 3))), shape=(n_p, len(pf)))
    inc.sort_indices()
    valence = np.diff(inc.indptr)
    width = max(int(valence.max()), 1) if len(pf) else 1
    pad = np.full((n_p, width), -1, dtype=np.int64)
    pos = np.arange(len(inc.indices)) - np.repeat(inc.indptr[:-1], valence)
    pad[np.repeat(np.arange(n_p), valence), pos] = inc.indices
    corners = np.repeat(cluster[:, None], 3, axis=1)
    weights = np.tile([1.0, 0.0, 0.0], (n, 1))
    for s in range(0, n, _BLOCK):
        p = points[s : s + _BLOCK]
        cand = pad[cluster[s : s + _BLOCK]]  # (b, width)
        valid = cand >= 0
        tri = pv[pf[np.where(valid, cand, 0)]]  # (b, width, 3, 3)
        w, d2 = closest_on_triangles(p[:, None, :], tri[:, :, 0], tri[:, :, 1], tri[:, :, 2])
        d = np.where(valid, d2, np.inf)
        best = np.argmin(d, axis=1)
        has = valid.any(axis=1)
        rows = np.flatnonzero(has)
        corners[s + rows] = pf[cand[rows, best[rows]]]
        weights[s + rows] = w[rows, best[rows]]
    return corners, weights


def lift_basis(basis: Basis, proxy: Proxy | None, mesh: Mesh) -> Basis:
    """A proxy basis interpolated to every vertex, with the lumped mass of the full mesh (near-orthonormal)."""
    if proxy is None:
        return basis
    from ..spectral.cotangent import mass_vector

    f = mesh.faces[~mesh.degenerate_faces()]
    mass = mass_vector(mesh.vertices, f, "barycentric")
    mass *= basis.area / max(mass.sum(), 1e-300)  # same total as the (unit-area) proxy basis
    return Basis(basis.evals, proxy.interpolation() @ basis.evecs, mass)


def lift_point_map(T_proxy, src: Mesh, ps: Proxy | None, tgt: Mesh, pt: Proxy | None, tear: float = 2.0) -> np.ndarray:
    """target_to_source on every vertex from the map between the proxies (or a proxy and a full mesh).

    Where the images of a face's corners are more than ``tear`` grid cells apart the map tears there
    and the heaviest corner's image is used instead of the barycentric mean.
    """
    T_proxy = np.asarray(T_proxy, dtype=np.int64)
    src_points = ps.mesh.vertices if ps else src.vertices
    if pt is None:
        images_idx = T_proxy[:, None]
        images = src_points[T_proxy][:, None, :]
        w = np.ones((tgt.n_vertices, 1))
    else:
        images_idx = T_proxy[pt.corners]
        images = src_points[images_idx]  # (n_t, 3, 3): where the three corners go
        w = pt.weights
    point = np.einsum("nc,ncd->nd", w, images)
    # Where the proxy map tears (corners sent far apart), the mean would fall off the surface: take the
    # image of the heaviest corner instead.
    spread = np.linalg.norm(images - images.mean(axis=1, keepdims=True), axis=2).max(axis=1)
    cell = ps.cell if ps else (pt.cell if pt else 1.0)
    torn = spread > tear * cell
    point[torn] = images[torn, np.argmax(w[torn], axis=1)]
    if ps is None:
        return nearest_neighbors(point, src.vertices, "kdtree")
    used = np.zeros(src.n_vertices, dtype=bool)
    used[src.faces.ravel()] = True
    surface = np.flatnonzero(used)
    return surface[nearest_neighbors(point, src.vertices[surface], "kdtree")]


def check_proxy(proxy_vertices, proxy_above, proxy_shared):
    """One clear error for a proxy size, threshold or sharing that cannot work (see :class:`ProxyOptions`)."""
    ProxyOptions(proxy_vertices, proxy_above, proxy_shared)
