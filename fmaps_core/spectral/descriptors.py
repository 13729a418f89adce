"""Point descriptors: HKS, WKS, landmark and region functions (§5.3) from the spectrum; local surface heights."""

from __future__ import annotations

import numpy as np

from .basis import Basis
from ..errors import OptionError
from ..geometry.differential import face_normals
from ..geometry.grid import radius_pairs
from .operators import orientation_sign

__all__ = ["hks", "wks", "landmark_functions", "region_functions", "normalize_functions", "height_functions",
           "vertex_normals"]


def _positive(basis: Basis):
    """Eigenpairs with strictly positive eigenvalue (the constant modes carry no shape information)."""
    keep = basis.evals > 1e-8 * max(basis.evals[-1], 1e-300)
    if keep.sum() < 2:
        raise OptionError("the basis has fewer than two non-constant eigenfunctions; use a larger k.")
    return basis.evals[keep], basis.evecs[:, keep]


def hks(basis: Basis, n_scales: int = 100, times=None) -> np.ndarray:
    """Heat kernel signature (Sun et al. 2009), (n, n_scales), each column divided by its heat trace.

    Times are log-spaced over [4 ln10 / lambda_max, 4 ln10 / lambda_min] unless given.
    """
    evals, evecs = _positive(basis)
    if times is None:
        times = np.geomspace(4 * np.log(10) / evals[-1], 4 * np.log(10) / evals[0], n_scales)
    times = np.asarray(times, float)
    coef = np.exp(-np.outer(evals, times))  # (k, t)
    return (evecs**2 @ coef) / coef.sum(axis=0)


def wks(basis: Basis, n_energies: int = 100, variance: float = 7.0) -> np.ndarray:
    """Wave kernel signature (Aubry et al. 2011), (n, n_energies), normalised per energy.

    Energies are spread over the log-spectrum, the band width is ``variance`` times the spacing.
    """
    evals, evecs = _positive(basis)
    log_e = np.log(evals)
    e_min, e_max = log_e[0], log_e[-1]
    # Equal eigenvalues (a perfectly regular shape) give a zero band; any width then sees them alike.
    sigma = variance * (e_max - e_min) / n_energies if e_max > e_min else 1.0
    energies = np.linspace(e_min + 2 * sigma, e_max - 2 * sigma, n_energies)
    coef = np.exp(-((energies[None, :] - log_e[:, None]) ** 2) / (2 * sigma**2))  # (k, e)
    return (evecs**2 @ coef) / coef.sum(axis=0)


def landmark_functions(basis: Basis, indices, radius: float = 0.05, times=None) -> np.ndarray:
    """Heat kernel maps centred at landmark vertices, (n, len(indices) * n_times).

    ``radius`` is the confidence radius as a fraction of sqrt(area): the heat kernel at time
    t = radius^2 * area / 4 spreads about that far (Ovsjanikov et al. 2010). Each column is scaled
    to a maximum of 1 so that landmarks weigh alike.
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


def region_functions(n_vertices: int, regions) -> np.ndarray:
    """Indicator functions of vertex sets (segments), (n, len(regions)): the §5.3 segment constraint."""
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


def normalize_functions(functions, mass) -> np.ndarray:
    """Scale each column to unit L2 norm under the mass (zero columns stay zero)."""
    f = np.asarray(functions, float)
    norms = np.sqrt((mass[:, None] * f**2).sum(axis=0))
    return f / np.where(norms > 0, norms, 1.0)


def vertex_normals(vertices, faces, face_geometry=None) -> np.ndarray:
    """Unit area-weighted vertex normals, pointing outward (positive signed volume) whatever the winding.

    ``face_geometry``: the (normals, areas) of :func:`geometry.face_normals`, when already at hand.
    """
    n, area = face_normals(vertices, faces) if face_geometry is None else face_geometry
    weighted = np.tile(n * area[:, None], (3, 1))  # each face's weighted normal, once per corner
    corners = np.asarray(faces).T.ravel()
    vn = np.stack([np.bincount(corners, weighted[:, a], len(vertices)) for a in range(3)], axis=1)
    vn *= orientation_sign(vertices, faces)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.where(norm > 0, vn / np.where(norm > 0, norm, 1.0), 0.0)


def height_functions(vertices, faces, basis: Basis, radii=(0.04, 0.08, 0.16), n_queries: int = 2000,
                     n_probes: int = 1000, k: int = 50, seed: int = 0) -> np.ndarray:
    """Mean height of the surface above the tangent plane within ball radii r, / r, smoothed (n, len(radii)).

    An integral invariant (Manay et al. 2006, Pottmann et al. 2007): extrinsic, so it sees what the
    intrinsic spectrum cannot, e.g. a kneecap from the hollow of a knee or a face from the back of a
    head, the front/back mix-ups of near-symmetric bodies; unchanged by rigid motion, and by scale since
    radii are fractions of sqrt(area). Computed at ``n_queries`` fixed random vertices (ball averages over
    ``n_probes`` others, mass-weighted, only those facing the same side so a thin part's far side does
    not count), then fitted in the first ``k`` eigenfunctions of ``basis`` by least squares, which
    gives every vertex a smooth value at a cost independent of the mesh size.
    """
    v = np.asarray(vertices, float)
    mass = basis.mass
    face_geometry = face_normals(v, faces)
    x = (v - v.mean(axis=0)) / np.sqrt(max(float(face_geometry[1].sum()), 1e-300))
    normals = vertex_normals(v, faces, face_geometry)
    rng = np.random.default_rng(seed)
    live = np.flatnonzero(mass > 0)
    queries = np.sort(rng.choice(live, size=min(n_queries, len(live)), replace=False))
    probes = np.sort(rng.choice(live, size=min(n_probes, len(live)), replace=False))
    # All (query, probe) pairs within the largest radius at once; the smaller balls are subsets.
    radii = sorted(float(r) for r in radii)
    rows, cols, dist = radius_pairs(x[queries], x[probes], radii[-1])
    cols = probes[cols]
    at = queries[rows]
    keep = np.einsum("ij,ij->i", normals[at], normals[cols]) > 0
    rows, cols, dist, at = rows[keep], cols[keep], dist[keep], at[keep]
    w = mass[cols]
    h = np.einsum("ij,ij->i", x[cols] - x[at], normals[at])
    values = np.zeros((len(queries), len(radii)))
    for c, r in enumerate(radii):
        inside = dist <= r
        num = np.bincount(rows[inside], (w * h)[inside], len(queries))
        den = np.bincount(rows[inside], w[inside], len(queries))
        values[:, c] = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0) / r
    k = min(k, basis.k, len(queries))
    sw = np.sqrt(mass[queries])[:, None]
    coef = np.linalg.lstsq(sw * basis.evecs[queries, :k], sw * values, rcond=None)[0]
    return basis.evecs[:, :k] @ coef
