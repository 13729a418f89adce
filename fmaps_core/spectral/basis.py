"""Laplace-Beltrami eigenbasis: the first k eigenpairs, mass-orthonormal, deterministic, cacheable."""

from __future__ import annotations

import json
import os

import numpy as np

from ..errors import BasisError, MapError, OptionError
from ..geometry.clean import operator_surface
from ..geometry.mesh import Mesh
from ..geometry.neighbors import nearest_neighbors
from ..parallel import fork_map
from .eigensolver import eigenpairs
from .laplacian import laplacian

__all__ = ["Basis", "compute_basis", "compute_bases", "spread_to_loose"]

_CACHE_VERSION = 4  # 3: what the entry was built from, and a checksum, stored with it; 4: no doubled faces or flaps


class Basis:
    """First k eigenpairs of L phi = lambda M phi on one mesh.

    ``evecs`` (n, k) are orthonormal under the lumped mass ``mass`` (n,): ``evecs.T @ (mass[:, None] * evecs)
    = I``. ``evals`` (k,) ascending. Vertices outside every usable face carry zero mass and copy the basis
    values of their nearest usable vertex, so every input vertex has a value.
    """

    def __init__(self, evals, evecs, mass):
        self.evals = np.asarray(evals, float)
        self.evecs = np.asarray(evecs, float)
        self.mass = np.asarray(mass, float)
        self._cache = {}  # derived data of refinement steps (vertex samples, factorisations)
        if self.evecs.shape != (len(self.mass), len(self.evals)):
            raise MapError(
                f"basis arrays do not agree: evecs {self.evecs.shape}, mass {self.mass.shape}, evals {self.evals.shape}."
            )

    @property
    def k(self) -> int:
        """Number of eigenpairs."""
        return len(self.evals)

    @property
    def n_vertices(self) -> int:
        """Number of mesh vertices (rows of ``evecs``)."""
        return len(self.mass)

    @property
    def area(self) -> float:
        """Total area: the sum of the lumped masses."""
        return float(self.mass.sum())

    def truncate(self, k: int) -> Basis:
        """The first k eigenpairs."""
        if k > self.k:
            raise MapError(f"basis has {self.k} eigenfunctions, {k} were asked for.")
        return Basis(self.evals[:k], self.evecs[:, :k], self.mass)

    def project(self, functions, k: int | None = None) -> np.ndarray:
        """Spectral coefficients Phi^T M f of vertex functions (n,) or (n, d)."""
        k = self.k if k is None else k
        f = np.asarray(functions, float)
        mf = self.mass * f if f.ndim == 1 else self.mass[:, None] * f
        return self.evecs[:, :k].T @ mf

    def reconstruct(self, coefficients) -> np.ndarray:
        """Vertex values Phi a of spectral coefficients (k,) or (k, d)."""
        a = np.asarray(coefficients, float)
        return self.evecs[:, : a.shape[0]] @ a

    def diffused(self, functions, t: float) -> np.ndarray:
        """Vertex functions (n,) or (n, d) after heat diffusion for time t, in the basis (spreads about 2 sqrt(t))."""
        decay = np.exp(-self.evals * t)
        coefficients = self.project(functions)
        return self.reconstruct(decay * coefficients if coefficients.ndim == 1 else decay[:, None] * coefficients)

    def scaled_to_unit_area(self) -> Basis:
        """The same basis for the mesh scaled to unit area: scale-free eigenvalues and descriptors."""
        a = self.area
        return Basis(self.evals * a, self.evecs * np.sqrt(a), self.mass / a)

    def checksum(self) -> str:
        """SHA-256 of the three arrays (little-endian float64), as stored by :meth:`save`."""
        import hashlib

        h = hashlib.sha256()
        for a in (self.evals, self.evecs, self.mass):
            h.update(np.asarray(a.shape, "<i8").tobytes())
            h.update(np.ascontiguousarray(a, "<f8").tobytes())
        return h.hexdigest()

    def save(self, path, built_from: dict | None = None) -> None:
        """An npz with the arrays, their checksum, the format version and ``built_from`` (what made it)."""
        meta = json.dumps({"version": _CACHE_VERSION, "checksum": self.checksum(), **(built_from or {})})
        np.savez(path, evals=self.evals, evecs=self.evecs, mass=self.mass, version=_CACHE_VERSION, meta=meta)

    @classmethod
    def load(cls, path, built_from: dict | None = None) -> Basis:
        """The basis :meth:`save` wrote, checked: checksum, finite values, and ``built_from`` if given.

        Raises MapError for anything that does not match (another mesh's entry, fewer eigenpairs than
        named, edited or truncated arrays, NaN); the cache then recomputes.
        """
        try:
            with np.load(path, allow_pickle=False) as d:
                arrays = {key: np.array(d[key]) for key in ("evals", "evecs", "mass", "meta")}
            meta = json.loads(str(arrays.pop("meta")))
            basis = cls(arrays["evals"], arrays["evecs"], arrays["mass"])
        except MapError:
            raise
        except Exception as exc:  # not an npz, missing arrays, truncated: one kind of error
            raise MapError(f"{path}: not a basis file ({type(exc).__name__}: {exc}).") from None
        if not isinstance(meta, dict) or meta.get("version") != _CACHE_VERSION:
            raise MapError(f"{path}: basis format version {meta.get('version') if isinstance(meta, dict) else None}, "
                           f"expected {_CACHE_VERSION}.")
        if meta.get("checksum") != basis.checksum():
            raise MapError(f"{path}: the arrays do not match their checksum (edited or damaged).")
        if not (np.all(np.isfinite(basis.evals)) and np.all(np.isfinite(basis.evecs)) and np.all(np.isfinite(basis.mass))):
            raise MapError(f"{path}: the basis has NaN or infinite values.")
        for key, value in (built_from or {}).items():
            if meta.get(key) != value:
                raise MapError(f"{path}: built from {key}={meta.get(key)!r}, expected {value!r}.")
        return basis

    def __repr__(self) -> str:
        return f"Basis(k={self.k}, n_vertices={self.n_vertices})"


def _fix_signs(evecs, mass):
    """Deterministic signs: positive mass-weighted third moment (so the constant mode is positive)."""
    skew = mass @ (evecs * evecs * evecs)  # (not evecs**3: a float power is 20x slower)
    first = evecs[np.argmax(np.abs(evecs), axis=0), np.arange(evecs.shape[1])]
    sign = np.where(np.abs(skew) > 1e-10, np.sign(skew), np.sign(first))
    sign[sign == 0] = 1.0
    return evecs * sign


def compute_basis(
    mesh: Mesh,
    k: int = 100,
    *,
    weights: str = "auto",
    mass: str = "voronoi",
    cache_dir=None,
) -> Basis:
    """First ``k`` Laplace-Beltrami eigenpairs of ``mesh`` (default 100, as in the paper).

    ``weights`` is "cotangent", "uniform" (the paper's unweighted variant), "robust" (intrinsic Delaunay
    Laplacian of the tufted cover, Sharp & Crane 2020) or "auto" (default: robust when the mesh has
    non-manifold edges or zero-area faces, cotangent otherwise); coincident vertices are welded for the
    operator and get their representative's values with zero mass. ``mass`` is "voronoi"
    (Meyer et al. 2002) or "barycentric". With ``cache_dir`` the result is stored on disk under a hash
    of the geometry and options and reused.
    """
    if not isinstance(mesh, Mesh):
        raise OptionError(f"compute_basis needs a fmaps_core.Mesh, got {type(mesh).__name__}.")
    if int(k) != k or k < 1:
        raise OptionError(f"k must be a positive whole number, got {k!r}.")
    k = int(k)
    cache_path = None
    if cache_dir is not None:
        try:
            os.makedirs(cache_dir, exist_ok=True)
        except OSError as exc:
            raise OptionError(f"cache_dir {cache_dir}: cannot use it as a folder ({exc.strerror}).") from None
        key = f"{mesh.geometry_hash()}_k{k}_{weights}_{mass}_v{_CACHE_VERSION}.npz"
        cache_path = os.path.join(os.fspath(cache_dir), key)
        built_from = {"geometry": mesh.geometry_hash(), "n_vertices": mesh.n_vertices, "k": k,
                      "weights": weights, "mass": mass}
        if os.path.isfile(cache_path):
            try:
                cached = Basis.load(cache_path, built_from)
                # k eigenpairs, or all of them when the mesh's usable vertices (positive mass) are fewer
                if cached.n_vertices == mesh.n_vertices and cached.k == min(k, int(np.count_nonzero(cached.mass > 0))):
                    return cached
            except MapError:
                pass  # an entry that does not match what it claims is recomputed and replaced

    # Coincident vertices welded, unusable faces dropped; duplicates then count as loose vertices below.
    welded, faces, weights = operator_surface(mesh, weights)
    active = np.zeros(mesh.n_vertices, dtype=bool)
    active[faces.ravel()] = True
    if active.sum() < 3 or len(faces) == 0 or welded.degenerate_faces().all():
        raise BasisError(f"{mesh.name}: no usable (non-degenerate) faces; the mesh has no surface to analyse.")
    index = np.full(mesh.n_vertices, -1, dtype=np.int64)
    index[active] = np.arange(int(active.sum()))
    sub_vertices = mesh.vertices[active]
    sub_faces = index[faces]
    # Work at unit size (centred, largest extent 1) so huge or tiny coordinates cannot overflow; the
    # stiffness is scale-free, the mass scales by s^2, so eigenvalues scale by 1/s^2, eigenvectors by 1/s.
    centre = sub_vertices.mean(axis=0)
    s = float(np.abs(sub_vertices - centre).max())
    if not np.isfinite(s) or s == 0.0:
        raise BasisError(f"{mesh.name}: all usable vertices coincide (or overflow); the mesh has no extent.")
    L, m = laplacian((sub_vertices - centre) / s, sub_faces, weights=weights, mass=mass)
    if not (np.all(np.isfinite(L.data)) and np.all(np.isfinite(m)) and m.min() > 0):
        raise BasisError(f"{mesh.name}: the Laplacian is not finite (degenerate geometry); clean the mesh and retry.")
    n_active = len(sub_vertices)
    k_eff = min(k, n_active)
    w, v = eigenpairs(L, m, k_eff, mesh.name)
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(v))):
        raise BasisError(f"{mesh.name}: the eigensolver returned non-finite values; clean the mesh and retry.")
    w = np.maximum(w, 0.0)
    w[0] = 0.0 if w[0] < 1e-8 * max(w[-1], 1e-300) else w[0]
    v = _fix_signs(v, m)
    with np.errstate(over="ignore", under="ignore"):
        w, v, m = w / s**2, v / s, m * s**2  # back to the mesh's own size
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(v)) and m[m > 0].size):
        raise BasisError(f"{mesh.name}: coordinates of size {s:.3g} overflow the area computation; scale the mesh down.")

    basis = spread_to_loose(Basis(w, v, m), mesh.vertices, active)
    if cache_path is not None:
        tmp = f"{cache_path}.{os.getpid()}.tmp.npz"
        try:
            basis.save(tmp, built_from)
            os.replace(tmp, cache_path)
        except OSError:
            pass  # a cache that cannot be written is only a slower next run
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
    return basis


def spread_to_loose(basis: Basis, vertices, used) -> Basis:
    """A basis of the vertices ``used`` (a mask of ``vertices``) on all of them.

    Each other vertex takes the values of its nearest used vertex in space, with zero mass, so integrals
    are unchanged. The basis itself when every vertex is used.
    """
    used = np.asarray(used, bool)
    if used.all():
        return basis
    evecs = np.empty((len(used), basis.k))
    evecs[used] = basis.evecs
    evecs[~used] = basis.evecs[nearest_neighbors(vertices[~used], vertices[used], "kdtree")]
    mass = np.zeros(len(used))
    mass[used] = basis.mass
    return Basis(basis.evals, evecs, mass)


def compute_bases(meshes, k: int = 100, *, n_jobs: int = 1, **kwargs) -> list:
    """:func:`compute_basis` for several meshes; with ``n_jobs`` > 1 in forked processes (:func:`fork_map`)."""
    return fork_map(lambda mesh: compute_basis(mesh, k, **kwargs), meshes, n_jobs)


def unit_basis(mesh, basis, k, weights, cache_dir, role):
    """A mesh's basis scaled to unit area: the one given (checked against the mesh) or a new one."""
    if basis is None:
        basis = compute_basis(mesh, k, weights=weights, cache_dir=cache_dir)
    elif basis.n_vertices != mesh.n_vertices:
        raise OptionError(f"{role} basis has {basis.n_vertices} vertices, the {role} mesh {mesh.n_vertices}.")
    return basis.scaled_to_unit_area()


def unit_bases(src, tgt, k, source_basis=None, target_basis=None, n_jobs=1, laplacian_weights="cotangent", cache_dir=None):
    """Bases of both meshes scaled to unit area, computing those not given (in n_jobs processes)."""
    both = source_basis is None and target_basis is None  # a process only pays for two eigenproblems
    return tuple(fork_map(lambda job: unit_basis(*job), [(src, source_basis, k, laplacian_weights, cache_dir, "source"),
                                            (tgt, target_basis, k, laplacian_weights, cache_dir, "target")],
                          n_jobs if both else 1))


def extend_basis(basis: Basis, vertices, n) -> Basis:
    """A basis of a part of a mesh on the whole mesh: zero values and zero mass off the part (``vertices``)."""
    evecs = np.zeros((n, basis.k))
    evecs[vertices] = basis.evecs
    mass = np.zeros(n)
    mass[vertices] = basis.mass
    return Basis(basis.evals, evecs, mass)
