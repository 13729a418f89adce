"""Evaluation: geodesic error of point maps (heat method) and the cumulative curve of Kim et al. 2011."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.sparse.linalg import splu

from ..errors import MapError
from ..geometry.differential import face_normals, gradient_matrix
from ..geometry.mesh import Mesh
from ..spectral.laplacian import laplacian

__all__ = ["HeatGeodesics", "geodesic_errors", "cumulative_curve"]


class HeatGeodesics:
    """Approximate geodesic distances by the heat method (Crane et al. 2013), factorised once per mesh.

    1. heat flow (M + t L) u = delta, t = h^2 with h the mean edge length; 2. X = -grad u / |grad u|;
    3. Poisson L phi = -div X; shift phi to 0 at the source. Several sources are solved at once, and
    both sparse factorisations are reused for every query on the mesh.

    Parameters
    ----------
    mesh : Mesh
        The surface; degenerate faces are left out.
    t_factor : float, optional
        Heat time as a multiple of h^2 (larger: smoother, less accurate distances).
    """

    def __init__(self, mesh: Mesh, t_factor: float = 1.0) -> None:
        v, f = mesh.vertices, mesh.faces[~mesh.degenerate_faces()]
        self.n = mesh.n_vertices
        L, mass = laplacian(v, f, mass="barycentric", n_vertices=self.n)
        mass = np.where(mass > 0, mass, mass[mass > 0].min() if (mass > 0).any() else 1.0)
        e = v[f[:, [1, 2, 0]]] - v[f]
        h = float(np.linalg.norm(e, axis=2).mean())
        self._heat = splu((sp.diags(mass) + t_factor * h * h * L).tocsc())
        # A tiny mass shift makes the Poisson system definite; the shift at the source removes it.
        self._poisson = splu((L + 1e-8 * sp.diags(mass) / max(mass.mean(), 1e-300) * L.diagonal().mean()).tocsc())
        self._G = gradient_matrix(v, f)
        _, self._areas = face_normals(v, f)
        self._m = len(f)

    def distances(self, sources: ArrayLike) -> np.ndarray:
        """Geodesic distances from each of the given vertices to every vertex.

        Parameters
        ----------
        sources : array_like of int, shape (s,)
            Vertex indices.

        Returns
        -------
        ndarray, shape (n_vertices, s)
            Column j holds the distances from ``sources[j]``, 0 there and non-negative.
        """
        src = np.asarray(sources, dtype=np.int64).ravel()
        b = len(src)
        rhs = np.zeros((self.n, b))
        rhs[src, np.arange(b)] = 1.0
        u = self._heat.solve(rhs)
        g = (self._G @ u).reshape(3, self._m, b)
        norm = np.sqrt((g * g).sum(axis=0))
        X = -g / np.where(norm > 0, norm, 1.0)
        # -div X integrated against hat functions = G^T A X (the weak form).
        rhs = self._G.T @ (np.tile(self._areas, 3)[:, None] * X.reshape(3 * self._m, b))
        phi = self._poisson.solve(rhs)
        phi -= phi[src, np.arange(b)][None, :]
        return np.maximum(phi, 0.0)

    def pairs(self, a: ArrayLike, b: ArrayLike, block: int = 256) -> np.ndarray:
        """Geodesic distance between vertices ``a[i]`` and ``b[i]`` for every i.

        One heat solve per distinct vertex of ``a``, ``block`` of them at a time (bounds the memory).

        Parameters
        ----------
        a, b : array_like of int, shape (p,)
            Vertex indices, paired by position.
        block : int, optional
            Number of distinct sources solved together.

        Returns
        -------
        ndarray, shape (p,)
        """
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        uniq, inverse = np.unique(a, return_inverse=True)
        out = np.empty(len(a))
        for s in range(0, len(uniq), block):
            chunk = uniq[s : s + block]
            d = self.distances(chunk)
            sel = (inverse >= s) & (inverse < s + len(chunk))
            out[sel] = d[b[sel], inverse[sel] - s]
        return out


def geodesic_errors(mesh: Mesh, predicted: ArrayLike, truth: ArrayLike, normalize: bool = True,
                    geodesics: HeatGeodesics | None = None) -> np.ndarray:
    """Geodesic distance on ``mesh`` between predicted and true vertices, per pair (the error of a map).

    For a target_to_source map, ``mesh`` is the source (where the matched vertices live):
    ``geodesic_errors(source, match.target_to_source[idx], true_source_vertex[idx])``.

    Parameters
    ----------
    mesh : Mesh
        Mesh on which both vertex arrays index.
    predicted, truth : array_like of int, shape (p,)
        Predicted and true vertices, paired by position.
    normalize : bool, optional
        Divide by sqrt(mesh area), the usual scale-free error (Kim et al. 2011).
    geodesics : HeatGeodesics, optional
        A solver already set up for ``mesh``, to reuse its factorisation across calls.

    Returns
    -------
    errors : ndarray, shape (p,)

    Raises
    ------
    MapError
        If the arrays differ in shape or hold vertices outside the mesh.
    """
    predicted = np.asarray(predicted, dtype=np.int64)
    truth = np.asarray(truth, dtype=np.int64)
    if predicted.shape != truth.shape:
        raise MapError(f"predicted and true maps have shapes {predicted.shape} and {truth.shape}.")
    for nm, x in (("predicted", predicted), ("true", truth)):
        if x.size and (x.min() < 0 or x.max() >= mesh.n_vertices):
            raise MapError(f"{nm} vertices outside {mesh.name} (0..{mesh.n_vertices - 1}).")
    geo = geodesics or HeatGeodesics(mesh)
    d = geo.pairs(truth, predicted)
    return d / np.sqrt(mesh.area) if normalize else d


def cumulative_curve(errors: ArrayLike, thresholds: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Share of correspondences with error at most each threshold (Kim et al. 2011; the paper's Figure 6).

    Parameters
    ----------
    errors : array_like, shape (p,)
        Per-correspondence errors, e.g. from :func:`geodesic_errors`.
    thresholds : array_like, shape (t,), optional
        Error thresholds (default: 51 values from 0 to 0.25).

    Returns
    -------
    thresholds : ndarray, shape (t,)
    fraction : ndarray, shape (t,)
        Fraction of ``errors`` at or below each threshold.
    """
    errors = np.asarray(errors, float)
    if thresholds is None:
        thresholds = np.linspace(0.0, 0.25, 51)
    thresholds = np.asarray(thresholds, float)
    return thresholds, (errors[None, :] <= thresholds[:, None]).mean(axis=1)
