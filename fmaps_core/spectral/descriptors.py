"""Point descriptors: HKS, WKS, landmark and region functions (§5.3) from the spectrum; local surface heights."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..errors import OptionError
from ..geometry.differential import face_normals
from ..geometry.grid import radius_pairs
from .basis import Basis
from .operators import orientation_sign

__all__ = ["hks", "wks", "landmark_functions", "region_functions", "normalize_functions", "height_functions", "ball_heights",
           "vertex_normals"]

_BLOCK_PAIRS = 1 << 17  # (query, probe) pairs of the ball heights held at once, as probes spread evenly would give


def _positive(basis: Basis):
    """Eigenpairs with strictly positive eigenvalue (the constant modes carry no shape information)."""
    keep = basis.evals > 1e-8 * max(basis.evals[-1], 1e-300)
    if keep.sum() < 2:
        raise OptionError("the basis has fewer than two non-constant eigenfunctions; use a larger k.")
    first = int(np.argmax(keep))
    if keep[first:].all():  # ascending eigenvalues (as computed): the kept ones are the last, a view, not a copy
        return basis.evals[first:], basis.evecs[:, first:]
    return basis.evals[keep], basis.evecs[:, keep]


def hks(basis: Basis, n_scales: int = 100, times: ArrayLike | None = None) -> np.ndarray:
    """Heat kernel signature (Sun et al. 2009), a point descriptor for the §5.3 constraints.

    HKS(x, t) = sum_i exp(-lambda_i t) phi_i(x)^2 over the non-constant eigenpairs, each column divided
    by its heat trace so that all times weigh alike.

    Parameters
    ----------
    basis : Basis
        Basis of the shape, with at least two non-constant eigenfunctions.
    n_scales : int, optional
        Number of times when ``times`` is not given.
    times : array_like, shape (t,), optional
        Diffusion times (default: ``n_scales`` log-spaced over [4 ln10 / lambda_max, 4 ln10 / lambda_min]).

    Returns
    -------
    ndarray, shape (n_vertices, t)
    """
    evals, evecs = _positive(basis)
    if times is None:
        times = np.geomspace(4 * np.log(10) / evals[-1], 4 * np.log(10) / evals[0], n_scales)
    times = np.asarray(times, float)
    coef = np.exp(-np.outer(evals, times))  # (k, t)
    return (evecs**2 @ coef) / coef.sum(axis=0)


def wks(basis: Basis, n_energies: int = 100, variance: float = 7.0) -> np.ndarray:
    """Wave kernel signature (Aubry et al. 2011), a point descriptor for the §5.3 constraints.

    Each energy e weighs the eigenfunctions by a Gaussian band exp(-(e - log lambda)^2 / (2 sigma^2))
    on the log-spectrum; energies are spread over the log-spectrum and sigma is ``variance`` times
    their spacing. Each column is divided by the sum of its band weights.

    Parameters
    ----------
    basis : Basis
        Basis of the shape, with at least two non-constant eigenfunctions.
    n_energies : int, optional
        Number of energies.
    variance : float, optional
        Band width in units of the energy spacing.

    Returns
    -------
    ndarray, shape (n_vertices, n_energies)
        Column e - 1 is energy e, from low to high frequency.
    """
    evals, evecs = _positive(basis)
    log_e = np.log(evals)
    e_min, e_max = log_e[0], log_e[-1]
    # Equal eigenvalues (a perfectly regular shape) give a zero band; any width then sees them alike.
    sigma = variance * (e_max - e_min) / n_energies if e_max > e_min else 1.0
    energies = np.linspace(e_min + 2 * sigma, e_max - 2 * sigma, n_energies)
    coef = np.exp(-((energies[None, :] - log_e[:, None]) ** 2) / (2 * sigma**2))  # (k, e)
    return (evecs**2 @ coef) / coef.sum(axis=0)


def landmark_functions(basis: Basis, indices: ArrayLike, radius: float = 0.05,
                       times: ArrayLike | None = None) -> np.ndarray:
    """Heat kernel maps centred at landmark vertices: the §5.3 landmark constraint.

    The heat kernel at time t = radius^2 * area / 4 spreads about ``radius`` sqrt(area) from its
    centre (Ovsjanikov et al. 2010), so ``radius`` is a confidence radius of the landmark. Each column
    is scaled to a maximum of 1 so that landmarks weigh alike.

    Parameters
    ----------
    basis : Basis
        Basis of the shape (the kernels are built in all its functions).
    indices : array_like of int, shape (L,)
        Landmark vertices; the same order on both shapes pairs them up.
    radius : float, optional
        Confidence radius as a fraction of sqrt(area).
    times : array_like, shape (t,), optional
        Heat times, overriding ``radius``.

    Returns
    -------
    ndarray, shape (n_vertices, t * L)
        One block of L columns per time, landmarks in the given order.

    Raises
    ------
    OptionError
        If an index is outside the mesh.
    """
    idx = np.asarray(indices, dtype=np.int64).ravel()
    if idx.size and (idx.min() < 0 or idx.max() >= basis.n_vertices):
        raise OptionError(f"landmark index out of range 0..{basis.n_vertices - 1}.")
    if times is None:
        times = [radius**2 * basis.area / 4.0]
    times = np.asarray(times, float)
    out = []
    for t in times:
        decay = np.exp(-basis.evals * t)
        f = basis.evecs @ (decay[:, None] * basis.evecs[idx].T)  # (n, L)
        f /= np.maximum(np.abs(f).max(axis=0), 1e-300)
        out.append(f)
    return np.concatenate(out, axis=1) if out else np.zeros((basis.n_vertices, 0))


def region_functions(n_vertices: int, regions: Sequence[ArrayLike]) -> np.ndarray:
    """Build indicator functions of vertex sets (segments): the §5.3 segment constraint.

    Parameters
    ----------
    n_vertices : int
        Number of vertices of the mesh.
    regions : sequence of array_like
        Each a boolean mask of shape (n_vertices,) or an array of vertex indices.

    Returns
    -------
    ndarray, shape (n_vertices, len(regions))
        1 inside each region, 0 outside.

    Raises
    ------
    OptionError
        If a mask has the wrong length or an index is outside the mesh.
    """
    out = np.zeros((n_vertices, len(regions)))
    for j, r in enumerate(regions):
        r = np.asarray(r)
        if r.dtype == bool:
            if r.shape != (n_vertices,):
                raise OptionError(f"region {j}: boolean mask must have {n_vertices} entries.")
            out[r, j] = 1.0
        else:
            r = r.astype(np.int64)
            if r.size and (r.min() < 0 or r.max() >= n_vertices):
                raise OptionError(f"region {j}: vertex index outside 0..{n_vertices - 1}.")
            out[r, j] = 1.0
    return out


def normalize_functions(functions: ArrayLike, mass: np.ndarray) -> np.ndarray:
    """Scale each column to unit L2 norm under the mass, so that every function weighs alike.

    Parameters
    ----------
    functions : array_like, shape (n_vertices, d)
    mass : ndarray, shape (n_vertices,)
        Lumped vertex masses.

    Returns
    -------
    ndarray, shape (n_vertices, d)
        Zero columns stay zero.
    """
    f = np.asarray(functions, float)
    norms = np.sqrt((mass[:, None] * f**2).sum(axis=0))
    return f / np.where(norms > 0, norms, 1.0)


def vertex_normals(vertices: ArrayLike, faces: ArrayLike, face_geometry: tuple | None = None) -> np.ndarray:
    """Compute unit area-weighted vertex normals, pointing outward whatever the winding.

    Outward means positive signed volume (:func:`~fmaps_core.spectral.operators.orientation_sign`).

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like of int, shape (m, 3)
    face_geometry : tuple of ndarray, optional
        The (normals (m, 3), areas (m,)) of :func:`~fmaps_core.geometry.differential.face_normals`,
        when already at hand.

    Returns
    -------
    ndarray, shape (n, 3)
        Unit normals; zero at vertices in no face of positive area.
    """
    n, area = face_normals(vertices, faces) if face_geometry is None else face_geometry
    weighted = np.tile(n * area[:, None], (3, 1))  # each face's weighted normal, once per corner
    corners = np.asarray(faces).T.ravel()
    vn = np.stack([np.bincount(corners, weighted[:, a], len(vertices)) for a in range(3)], axis=1)
    vn *= orientation_sign(vertices, faces)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.where(norm > 0, vn / np.where(norm > 0, norm, 1.0), 0.0)


def height_functions(vertices: ArrayLike, faces: ArrayLike, basis: Basis,
                     radii: Sequence[float] = (0.04, 0.08, 0.16), n_queries: int = 2000,
                     n_probes: int = 1000, k: int = 50, seed: int = 0) -> np.ndarray:
    """Mean height of the surface above the tangent plane within balls of radius r, divided by r, smoothed.

    An integral invariant (Manay et al. 2006, Pottmann et al. 2007): extrinsic, so it sees what the
    intrinsic spectrum cannot, e.g. a kneecap from the hollow of a knee or a face from the back of a
    head, the front/back mix-ups of near-symmetric bodies; unchanged by rigid motion, and by scale since
    radii are fractions of sqrt(area). Computed at ``n_queries`` fixed random vertices (ball averages over
    ``n_probes`` others, mass-weighted, only those facing the same side so a thin part's far side does
    not count), then fitted in the first ``k`` eigenfunctions of ``basis`` by least squares, which
    gives every vertex a smooth value at a cost independent of the mesh size.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like of int, shape (m, 3)
    basis : Basis
        Basis of the same mesh.
    radii : sequence of float, optional
        Ball radii as fractions of sqrt(area).
    n_queries, n_probes : int, optional
        Vertices where the heights are computed, and vertices averaged over in each ball.
    k : int, optional
        Eigenfunctions of the smoothing fit.
    seed : int, optional
        Seed of the fixed query and probe subsets.

    Returns
    -------
    ndarray, shape (n, len(radii))
        Columns in increasing radius.
    """
    v = np.asarray(vertices, float)
    face_geometry = face_normals(v, faces)
    x = (v - v.mean(axis=0)) / np.sqrt(max(float(face_geometry[1].sum()), 1e-300))
    normals = vertex_normals(v, faces, face_geometry)
    return ball_heights(x, normals, basis, basis.mass > 0, sorted(float(r) for r in radii), n_queries, n_probes, k, seed)


def ball_heights(x: np.ndarray, normals: np.ndarray, basis: Basis, where: np.ndarray, radii: Sequence[float],
                 n_queries: int, n_probes: int, k: int, seed: int = 0, plane: str = "vertex") -> np.ndarray:
    """Mean heights in balls (the core of :func:`height_functions`), smoothed in the first ``k`` eigenfunctions.

    Parameters
    ----------
    x : ndarray, shape (n, 3)
        Vertex positions in units of sqrt(area).
    normals : ndarray, shape (n, 3)
        Outward unit vertex normals.
    basis : Basis
        Basis of the same mesh; its masses weigh the probes.
    where : ndarray of bool, shape (n,)
        Vertices that may be queries and probes.
    radii : sequence of float
        Ball radii in increasing order, in units of sqrt(area).
    n_queries, n_probes, k, seed : int
        As in :func:`height_functions`.
    plane : {"vertex", "ball"}
        The plane through each query vertex is normal to its vertex normal, or to the mass-weighted mean
        normal of its ball ("ball": vertex noise, which tilts single normals, barely changes it).

    Returns
    -------
    ndarray, shape (n, len(radii))
    """
    mass = basis.mass
    rng = np.random.default_rng(seed)
    live = np.flatnonzero(where)
    queries = np.sort(rng.choice(live, size=min(n_queries, len(live)), replace=False))
    probes = np.sort(rng.choice(live, size=min(n_probes, len(live)), replace=False))
    values = np.zeros((len(queries), len(radii)))
    # Blocks of queries: their (query, probe) pairs stay in cache (a block's pairs come out in the order
    # the whole set's would, so the sums are the same).
    block = max(64, int(_BLOCK_PAIRS / max(len(probes) * np.pi * max(radii) ** 2, 1e-300)))  # unit area
    for s in range(0, len(queries), block):
        values[s:s + block] = _ball_values(x, normals, mass, queries[s:s + block], probes, radii, plane)
    k = min(k, basis.k, len(queries))
    sw = np.sqrt(mass[queries])[:, None]
    coef = np.linalg.lstsq(sw * basis.evecs[queries, :k], sw * values, rcond=None)[0]
    return basis.evecs[:, :k] @ coef


def _ball_values(x, normals, mass, queries, probes, radii, plane) -> np.ndarray:
    """(len(queries), len(radii)) mean heights over the probes in each ball, divided by the radius."""
    # All (query, probe) pairs within the largest radius at once; the smaller balls are subsets.
    rows, cols, dist = radius_pairs(x[queries], x[probes], max(radii))
    cols = probes[cols]
    at = queries[rows]
    keep = np.einsum("ij,ij->i", normals[at], normals[cols]) > 0  # not the far side of a thin part
    rows, cols, dist, at = rows[keep], cols[keep], dist[keep], at[keep]
    w = mass[cols]
    if plane == "vertex":
        h = np.einsum("ij,ij->i", x[cols] - x[at], normals[at])
    values = np.zeros((len(queries), len(radii)))
    for c, r in enumerate(radii):
        inside = dist <= r
        ri, wi = rows[inside], w[inside]
        if plane == "ball":
            n_ball = np.stack([np.bincount(ri, wi * normals[cols[inside], a], len(queries)) for a in range(3)], axis=1)
            n_ball /= np.maximum(np.linalg.norm(n_ball, axis=1, keepdims=True), 1e-300)
            hi = np.einsum("ij,ij->i", x[cols[inside]] - x[at[inside]], n_ball[ri])
        else:
            hi = h[inside]
        num = np.bincount(ri, wi * hi, len(queries))
        den = np.bincount(ri, wi, len(queries))
        values[:, c] = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0) / r
    return values
