"""Persistence-based segmentation of a shape from its WKS at one energy (§7.1; Skraba et al. 2010).

The function is the wave kernel signature at a fixed, low energy: it peaks at the tips of protrusions
(hands, feet, head, tail), so its maxima seed segments and its 0-dimensional persistence says which
of them are real. Vertices are visited from the highest value down; each joins the cluster of its
highest already-visited neighbour (a discrete gradient ascent), and where two clusters meet (a saddle)
the one with the lower peak is merged into the other if its peak stands less than the threshold above
the saddle (ToMATo, Chazal et al. 2011, as used by Skraba et al. 2010).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from ..errors import OptionError
from ..geometry.mesh import Mesh, as_mesh
from ..geometry.neighbors import nearest_neighbors
from .basis import Basis, compute_basis
from .descriptors import wks

__all__ = ["Segmentation", "segment", "persistence_clusters"]


@dataclass
class Segmentation:
    """Result of :func:`segment`: one label per input vertex, in input order, and what made them.

    Attributes
    ----------
    labels : ndarray of int, shape (n_vertices,)
        Segment of each vertex, in 0..n_segments-1; segments are ordered by the height of their peak
        (highest first).
    seeds : ndarray of int, shape (n_segments,)
        Peak vertex of each segment.
    persistence : ndarray, shape (n_segments,)
        Height of each peak above the saddle where it first met a higher segment, as a fraction of the
        function's range (inf for the highest peak of each connected part).
    function : ndarray, shape (n_vertices,)
        The WKS values segmented.
    threshold : float
        Persistence below which peaks were merged (same units).
    energy : int
        The WKS energy used (1-based).
    info : dict
        "mesh" (name), "k" (basis size) and "area_fractions" (share of the area per segment).
    """

    labels: np.ndarray
    seeds: np.ndarray
    persistence: np.ndarray
    function: np.ndarray
    threshold: float
    energy: int
    info: dict = field(default_factory=dict)

    @property
    def n_segments(self) -> int:
        """Number of segments."""
        return len(self.seeds)

    def masks(self) -> list:
        """Return one boolean vertex mask per segment (for ``region_functions`` or ``match(regions=...)``).

        Returns
        -------
        list of ndarray of bool, shape (n_vertices,)
            In segment order.
        """
        return [self.labels == s for s in range(self.n_segments)]


def _vertex_graph(n_vertices, faces):
    """Symmetric CSR adjacency of the mesh's edges (its vertex graph)."""
    f = np.asarray(faces, dtype=np.int64)
    i = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    j = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    A = sp.coo_matrix((np.ones(len(i), bool), (i, j)), shape=(n_vertices, n_vertices)).tocsr()
    return (A + A.T).tocsr()


def persistence_clusters(function: ArrayLike, graph: sp.csr_matrix, threshold: float,
                         active: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Cluster a vertex function on a graph by 0-dimensional persistence (ToMATo, Chazal et al. 2011).

    Peaks less than ``threshold`` above the saddle where they meet a higher peak are merged into the
    higher cluster. Ties are broken by vertex index, so the result is deterministic.

    Parameters
    ----------
    function : array_like, shape (n,)
        Value per vertex.
    graph : scipy.sparse.csr_matrix, shape (n, n)
        Symmetric adjacency (only its sparsity pattern is used).
    threshold : float
        Merge threshold, in units of ``function`` (``inf``: the elder rule, every meeting merges).
    active : array_like of bool, shape (n,), optional
        Vertices taking part (default: all).

    Returns
    -------
    root : ndarray of int, shape (n,)
        Peak vertex of each vertex's cluster; -1 outside ``active``.
    first_meeting : ndarray, shape (n,)
        At each peak p, the function value at the saddle where p first met a higher peak (-inf if never:
        the highest peak of its connected part, and at vertices that are not peaks).
    """
    f = np.asarray(function, float)
    n = len(f)
    active = np.ones(n, bool) if active is None else np.asarray(active, bool)
    order = np.lexsort((np.arange(n), -f))
    order = order[active[order]]
    m = len(order)
    rank = np.full(n, m, dtype=np.int64)  # vertices outside `active` rank after every active one
    rank[order] = np.arange(m)
    # The loop runs in rank space on plain lists (numpy scalar access would dominate): cluster
    # roots are the ranks of their peaks, and a smaller rank is a higher value.
    ptr = graph.indptr.tolist()
    nb_rank = rank[graph.indices].tolist()
    values = f[order].tolist()
    parent = list(range(m))
    first = [-np.inf] * m
    met = [False] * m

    def find(x):
        root = x
        while parent[root] != root:
            root = parent[root]
        while parent[x] != root:  # path compression
            parent[x], x = root, parent[x]
        return root

    for r, v in enumerate(order.tolist()):
        higher = [u for u in nb_rank[ptr[v]:ptr[v + 1]] if u < r]
        if not higher:
            continue  # a new peak: its own root
        # Discrete gradient ascent: v joins the cluster of its highest visited neighbour.
        rv = parent[r] = find(min(higher))
        for u in higher:
            ru = find(u)
            if ru == rv:
                continue
            young, old = (ru, rv) if ru > rv else (rv, ru)
            if not met[young]:
                met[young] = True
                first[young] = values[r]
            if values[young] - values[r] < threshold:
                parent[young] = old
                rv = old
    root = np.full(n, -1, dtype=np.int64)
    root[order] = order[[find(r) for r in range(m)]]
    first_meeting = np.full(n, -np.inf)
    first_meeting[order] = first
    return root, first_meeting


def segment(
    mesh: Mesh | str | tuple,
    energy: int = 5,
    *,
    basis: Basis | None = None,
    k: int = 100,
    n_energies: int = 100,
    persistence: float = 0.06,
    cache_dir: str | os.PathLike | None = None,
) -> Segmentation:
    """Segment a mesh by the persistence of its WKS at one energy (§7.1).

    The WKS energies are log-spaced from the low to the high end of the spectrum, as in Aubry et al.'s
    code the paper used, so the paper's e = 5 is our fifth: a low-frequency band, carried mostly by the
    first few non-constant eigenfunctions. The energies spread over log lambda_1..log lambda_k, so the
    band moves a little with k; keep k = 100 as in the paper for comparable segments. The WKS of the
    unit-area basis is used, so the result does not change with rigid motion or scale. On human and
    animal bodies the persistence diagram has a wide gap between the peaks at the tips of limbs, head
    and tail and every other peak; the default threshold falls in it, giving one segment per
    protrusion. A function flat to 1% (a sphere) gives one segment per connected part. Loose vertices
    take the label of their nearest surface vertex.

    Parameters
    ----------
    mesh : Mesh, path or (vertices, faces)
        The shape; its edges are the graph, so a basis alone cannot be segmented.
    energy : int, optional
        Which WKS energy, 1-based, of ``n_energies`` energies of :func:`fmaps_core.wks`.
    basis : Basis, optional
        A precomputed Laplace-Beltrami basis of the mesh (else ``k`` eigenpairs are computed).
    k : int, optional
        Number of eigenpairs computed when ``basis`` is not given.
    n_energies : int, optional
        Number of WKS energies.
    persistence : float, optional
        Merge threshold as a fraction of the function's range, in [0, 1]: peaks that stand less than
        that above the saddle joining them to a higher peak are merged into it.
    cache_dir : str or path, optional
        Cache directory of :func:`~fmaps_core.compute_basis`.

    Returns
    -------
    Segmentation
        Labels per input vertex, seeds, persistence of each segment and the function segmented.

    Raises
    ------
    OptionError
        If ``mesh`` is a Basis, an option is out of range or the basis does not fit the mesh.
    """
    if isinstance(mesh, Basis):
        raise OptionError("segment needs the mesh (its edges are the graph); pass segment(mesh, basis=basis).")
    m = as_mesh(mesh, "mesh")
    if isinstance(energy, bool) or not isinstance(energy, (int, np.integer)) or not 1 <= energy <= n_energies:
        raise OptionError(f"energy must be a whole number in 1..{n_energies} (n_energies), got {energy!r}.")
    if not (np.isfinite(persistence) and 0 <= persistence <= 1):
        raise OptionError(f"persistence must be a fraction of the function's range in [0, 1], got {persistence!r}.")
    if basis is None:
        basis = compute_basis(m, k, cache_dir=cache_dir)
    elif basis.n_vertices != m.n_vertices:
        raise OptionError(f"{m.name}: the basis has {basis.n_vertices} vertices, the mesh {m.n_vertices}.")
    f = wks(basis.scaled_to_unit_area(), n_energies)[:, energy - 1]
    active = m.referenced()
    span = float(f[active].max() - f[active].min())
    if span < 0.01 * float(np.abs(f[active]).mean()):
        # Variation of under 1% is discretisation noise (a sphere's WKS, peaking at the icosahedron's
        # vertices): no protrusions, nothing to merge against, one segment per connected part.
        span = np.inf
    graph = _vertex_graph(m.n_vertices, m.faces)
    root, _ = persistence_clusters(f, graph, persistence * span, active)
    # The persistence diagram itself (elder rule, every meeting merges): how far each kept peak
    # stands above the saddle where it dies.
    _, first_meeting = persistence_clusters(f, graph, np.inf, active)
    peaks = np.unique(root[active])
    peaks = peaks[np.lexsort((peaks, -f[peaks]))]  # highest peak first
    lookup = np.full(m.n_vertices, -1, dtype=np.int64)
    lookup[peaks] = np.arange(len(peaks))
    labels = np.where(root >= 0, lookup[np.maximum(root, 0)], -1)
    if not active.all():
        nearest = nearest_neighbors(m.vertices[~active], m.vertices[active], "kdtree")
        labels[~active] = labels[active][nearest]
    pers = (f[peaks] - first_meeting[peaks]) / max(float(f[active].max() - f[active].min()), 1e-300)
    areas = np.bincount(labels, weights=basis.mass, minlength=len(peaks)) / max(basis.area, 1e-300)
    info = {"mesh": m.name, "k": basis.k, "area_fractions": areas.tolist()}
    return Segmentation(labels, peaks, pers, f, float(persistence), int(energy), info)
