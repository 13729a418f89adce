"""Laplace-Beltrami eigenbasis: the first k eigenpairs, mass-orthonormal, deterministic, cacheable."""

from __future__ import annotations

import json
import os

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..errors import BasisError, MapError, OptionError
from ..geometry.clean import operator_surface
from ..geometry.mesh import Mesh
from ..geometry.neighbors import nearest_neighbors
from ..parallel import fork_map
from .laplacian import laplacian

__all__ = ["Basis", "compute_basis", "compute_bases", "spread_to_loose"]

_SLICE = 50  # eigenpairs per shift-invert solve (see _sliced)
_OVERLAP = 10  # pairs below its predecessor's top that a slice aims to reach
_SPARE = 5  # pairs a slice asks beyond those it needs: the spacing it is placed by is a guess within ~20 %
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


def _eigs(L, mass, k, name):
    n = L.shape[0]
    if n <= max(3 * k, 400):
        # Small meshes: dense generalized symmetric solve, all pairs at once.
        try:
            w, v = scipy.linalg.eigh(L.toarray(), np.diag(mass))
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise BasisError(f"{name}: the Laplace-Beltrami eigenproblem failed ({exc}); clean the mesh and retry.") from None
        return w[:k], v[:, :k]
    area = mass.sum()
    # Shift-invert around a small negative shift: L + s M is positive definite even with several
    # components (several zero eigenvalues), and the smallest eigenvalues converge first.
    sigma = -1e-3 / area
    v0 = np.random.default_rng(0).standard_normal(n)  # fixed start vector: deterministic result
    # The mass is diagonal, so L x = lambda M x is the standard problem (D L D) y = lambda y with
    # D = M^(-1/2), x = D y: ARPACK then needs no M products and M-inner products (10% faster).
    d = 1.0 / np.sqrt(mass)
    D = sp.diags(d)
    S = (D @ L @ D).tocsc()
    try:
        try:
            w, y = _sliced(S, k, sigma, v0)
        except _Unsliced:  # the slices did not meet: the whole range in one solve
            w, y = _shift_invert(S, sigma, k, v0)
        v = d[:, None] * y
    except (sla.ArpackNoConvergence, sla.ArpackError, RuntimeError) as exc:
        raise BasisError(
            f"{name}: the Laplace-Beltrami eigensolver did not converge for k={k} ({exc}); "
            "try a smaller k or clean the mesh (degenerate or duplicate faces)."
        ) from None
    return w, v


class _Unsliced(Exception):
    """Two slices of the spectrum did not overlap as they must; solved in one piece instead."""


def _shift_invert(S, sigma: float, k: int, v0):
    """The k eigenpairs of S nearest sigma, ascending, by ARPACK in shift-invert mode.

    The shifted matrix comes from a symmetric-mode LU (minimum degree on S + S^T): its factors are a third
    sparser than with scipy's default column ordering. Below the spectrum it is positive definite and
    diagonal pivots are safe; inside it, pivots are checked (a threshold of 0.1).
    """
    n = S.shape[0]
    lu = sla.splu((S - sigma * sp.identity(n, format="csc")).tocsc(), permc_spec="MMD_AT_PLUS_A",
                  diag_pivot_thresh=0.0 if sigma < 0 else 0.1, options={"SymmetricMode": True})
    OPinv = sla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    w, y = sla.eigsh(S, k=k, sigma=sigma, which="LM", v0=v0, tol=1e-9, OPinv=OPinv)
    order = np.argsort(w)
    return w[order], y[:, order]


def _sliced(S, k: int, sigma: float, v0):
    """The k smallest eigenpairs of S, ascending, in slices of about _SLICE eigenpairs.

    ARPACK's own work (orthogonalising and restarting its ~2k Lanczos vectors) grows as k^2 and is most of a
    solve's time, so two solves of 50 pairs take a fifth less than one of 100. A solve near a shift finds the
    eigenvalues between its lowest and highest, so a slice that reaches below its predecessor's top joins it.
    Each is centred where the eigenvalue spacing met so far (Weyl's law: lambda_i grows about linearly with i on
    a surface) puts its lowest pair _OVERLAP below that top; when it does not reach that far, it is solved once
    more about the spacing it found. The slices are joined at the widest gap among the pairs both hold, so
    that no cluster of close eigenvalues is split between two solves (their eigenvectors would not be
    orthogonal). A solve can miss copies of a repeated eigenvalue (a symmetric shape, several parts), so the
    result is checked by counting the eigenvalues below a gap above the k-th (:func:`_count_below`).
    """
    if k <= _SLICE + _OVERLAP:
        return _shift_invert(S, sigma, k, v0)
    w, y = _shift_invert(S, sigma, _SLICE, v0)
    while len(w) < k:
        top, count = w[-1], len(w)
        want = max(min(_SLICE, k - count), _OVERLAP) + _OVERLAP + _SPARE
        spacing = max(top, 1e-300) / count
        for _ in range(2):
            try:
                w2, y2 = _shift_invert(S, top + (want / 2 - _OVERLAP) * spacing, want, v0)
            except (sla.ArpackNoConvergence, sla.ArpackError, RuntimeError):  # a shift on an eigenvalue, say
                raise _Unsliced from None
            # Joints between known pairs j and j+1 at a real gap, with the new slice reaching pair j.
            joints = [j for j in range(max(count - 1 - 2 * _OVERLAP, 0), count - 1)
                      if w2[0] <= w[j] + _tolerance(w2) and _real_gap(w, j)]
            if joints:
                break
            spacing = (w2[-1] - w2[0]) / max(len(w2) - 1, 1)  # the density it met, for the second try
        else:
            raise _Unsliced
        j = max(joints, key=lambda i: (w[i + 1] - w[i]) / abs(w[i + 1]))
        new = w2 > 0.5 * (w[j] + w[j + 1])
        shared = count - 1 - j  # known pairs above the joint: the new slice's first ones must be those
        if new.sum() <= shared or not np.allclose(w2[new][:shared], w[j + 1:], rtol=1e-6, atol=_tolerance(w2)):
            raise _Unsliced
        w, y = np.concatenate([w[:j + 1], w2[new]]), np.hstack([y[:, :j + 1], y2[:, new]])
    # Complete up to a gap at or above the k-th pair when as many eigenvalues lie below it as were found.
    gaps = [i for i in range(k - 1, len(w) - 1) if _real_gap(w, i)]
    if not gaps or _count_below(S, 0.5 * (w[gaps[0]] + w[gaps[0] + 1])) != gaps[0] + 1:
        raise _Unsliced
    return w[:k], y[:, :k]


def _tolerance(w) -> float:
    return 1e-9 * max(abs(w[-1]), 1e-300)


def _real_gap(w, i: int) -> bool:
    """Whether eigenvalues i and i + 1 are apart by more than a cluster's spread (1e-6 relative)."""
    return w[i + 1] - w[i] > 1e-6 * max(abs(w[i + 1]), 1e-300)


def _count_below(S, x: float) -> int | None:
    """The number of eigenvalues of S below x, by Sylvester's law of inertia, or None.

    S - x I = P^T L D L^T P from a symmetric-mode LU with diagonal pivots (U = D L^T): as many eigenvalues lie
    below x as D has negative entries. None when the factorisation had to pivot off the diagonal.
    """
    n = S.shape[0]
    try:
        lu = sla.splu((S - x * sp.identity(n, format="csc")).tocsc(), permc_spec="MMD_AT_PLUS_A",
                      diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError:  # exactly singular: x is an eigenvalue
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    return int(np.count_nonzero(lu.U.diagonal() < 0))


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
    w, v = _eigs(L, m, k_eff, mesh.name)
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
