"""Functional maps as values: C with its two bases, and the algebra of §5.2 and §5.6 (Figures 1 and 5).

Maps between the same pair of bases form a vector space (sum, difference, scalar multiple, interpolation);
maps compose by matrix product (A: M -> N, B: N -> L gives B @ A: M -> L with C = C_B C_A), have inverses and
an identity. Every operation checks that the bases agree and raises MapError otherwise: a map is never
silently broadcast or truncated onto another basis.
"""

from __future__ import annotations

import numbers

import numpy as np

from ..spectral.basis import Basis
from ..errors import MapError, OptionError
from .pointwise import fmap_from_pointwise, pointwise_from_fmap

__all__ = ["FunctionalMap", "interpolate", "same_basis"]


def same_basis(a: Basis, b: Basis, k: int) -> bool:
    """True when the first ``k`` functions of two bases are the same functions on the same mesh.

    The same object, a truncation of it, or an equal copy (equal mass, eigenvalues and eigenvectors) all
    count; a basis of another mesh or a differently scaled one does not.
    """
    if a is b:
        return True
    if a.n_vertices != b.n_vertices or a.k < k or b.k < k:
        return False
    return bool(
        np.array_equal(a.mass, b.mass)
        and np.array_equal(a.evals[:k], b.evals[:k])
        and np.array_equal(a.evecs[:, :k], b.evecs[:, :k])
    )


def _orthonormality_error(C) -> float:
    """||C^T C - I||_F / sqrt(k) over the smaller side of C (0 for orthonormal columns or rows)."""
    G = C.T @ C if C.shape[1] <= C.shape[0] else C @ C.T
    return float(np.linalg.norm(G - np.eye(len(G))) / np.sqrt(len(G)))


class FunctionalMap:
    """A functional map ``C`` (k_target x k_source) from ``source_basis`` to ``target_basis``.

    The target coefficients of a source function with coefficients ``a`` are ``C @ a`` (the project's
    convention). ``C`` may use fewer functions than a basis holds (its leading functions). Bases are kept
    by reference; use the same Basis objects (or equal copies) for maps that are combined.
    """

    __array_priority__ = 1000  # ndarray * FunctionalMap must not broadcast elementwise: see __rmul__

    def __init__(self, C, source_basis: Basis, target_basis: Basis):
        if not isinstance(source_basis, Basis) or not isinstance(target_basis, Basis):
            raise MapError("a FunctionalMap needs a source and a target fmaps_core.Basis.")
        C = np.array(C, dtype=float)
        if C.ndim != 2 or C.size == 0:
            raise MapError(f"C must be a non-empty (k_target, k_source) matrix, got shape {C.shape}.")
        if not np.all(np.isfinite(C)):
            raise MapError("C holds NaN or infinite values.")
        kt, ks = C.shape
        if kt > target_basis.k or ks > source_basis.k:
            raise MapError(
                f"C is {kt}x{ks} but the target basis has {target_basis.k} and the source basis {source_basis.k} functions."
            )
        self.C = C
        self.source_basis = source_basis
        self.target_basis = target_basis

    # ------------------------------------------------------------------------------------- construction
    @classmethod
    def identity(cls, basis: Basis, k: int | None = None) -> "FunctionalMap":
        """The identity map of a shape onto itself in its first ``k`` functions (all by default)."""
        k = basis.k if k is None else k
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or not 1 <= k <= basis.k:
            raise MapError(f"identity needs 1 <= k <= {basis.k} (the basis size), got {k!r}.")
        return cls(np.eye(int(k)), basis, basis)

    @classmethod
    def from_point_map(cls, target_to_source, source_basis: Basis, target_basis: Basis, k_source=None, k_target=None):
        """The functional map of a point map, by projection (:func:`fmap_from_pointwise`)."""
        C = fmap_from_pointwise(target_to_source, source_basis, target_basis, k_source, k_target)
        return cls(C, source_basis, target_basis)

    def to_point_map(self, method: str = "auto", n_threads: int = 1) -> np.ndarray:
        """target_to_source point map of this map (§6.1, :func:`pointwise_from_fmap`)."""
        return pointwise_from_fmap(self.C, self.source_basis, self.target_basis, method, n_threads)

    # ------------------------------------------------------------------------------------------- shape
    @property
    def shape(self) -> tuple:
        return self.C.shape

    @property
    def k_source(self) -> int:
        return self.C.shape[1]

    @property
    def k_target(self) -> int:
        return self.C.shape[0]

    def _check_same_space(self, other, what):
        if not isinstance(other, FunctionalMap):
            raise MapError(f"{what} needs two FunctionalMaps, got {type(other).__name__}.")
        if other.C.shape != self.C.shape:
            raise MapError(f"{what}: maps of shapes {self.C.shape} and {other.C.shape} do not fit; truncate one first.")
        if not same_basis(self.source_basis, other.source_basis, self.k_source):
            raise MapError(f"{what}: the two maps start from different source bases.")
        if not same_basis(self.target_basis, other.target_basis, self.k_target):
            raise MapError(f"{what}: the two maps end in different target bases.")

    def truncate(self, k_target: int, k_source: int) -> "FunctionalMap":
        """The leading k_target x k_source block: the same map restricted to fewer functions."""
        kt, ks = self.C.shape
        if not (1 <= k_target <= kt and 1 <= k_source <= ks):
            raise MapError(f"cannot truncate a {kt}x{ks} map to {k_target}x{k_source}.")
        return FunctionalMap(self.C[:k_target, :k_source], self.source_basis, self.target_basis)

    # ----------------------------------------------------------------------------- vector space (§5.6)
    def _new(self, C):
        return FunctionalMap(C, self.source_basis, self.target_basis)

    def __add__(self, other):
        if not isinstance(other, FunctionalMap):
            return NotImplemented
        self._check_same_space(other, "sum")
        return self._new(self.C + other.C)

    def __sub__(self, other):
        if not isinstance(other, FunctionalMap):
            return NotImplemented
        self._check_same_space(other, "difference")
        return self._new(self.C - other.C)

    def __neg__(self):
        return self._new(-self.C)

    def __mul__(self, alpha):
        if isinstance(alpha, (bool, np.bool_)) or not isinstance(alpha, numbers.Real):
            if isinstance(alpha, np.ndarray) and alpha.ndim == 0:
                return self * float(alpha)
            raise MapError(f"a functional map is multiplied by a real number only, got {type(alpha).__name__}; "
                           "use @ to compose maps.")
        if not np.isfinite(alpha):
            raise MapError(f"cannot scale a functional map by {alpha}.")
        return self._new(float(alpha) * self.C)

    __rmul__ = __mul__

    def __truediv__(self, alpha):
        if isinstance(alpha, numbers.Real) and not isinstance(alpha, (bool, np.bool_)) and alpha != 0:
            return self * (1.0 / float(alpha))
        raise MapError(f"a functional map is divided by a non-zero real number only, got {alpha!r}.")

    def interpolate(self, other, alpha: float) -> "FunctionalMap":
        """alpha * self + (1 - alpha) * other, both maps between the same bases (§5.6)."""
        self._check_same_space(other, "interpolation")
        if not isinstance(alpha, numbers.Real) or not np.isfinite(alpha):
            raise MapError(f"alpha must be a real number, got {alpha!r}.")
        return self._new(alpha * self.C + (1.0 - alpha) * other.C)

    # -------------------------------------------------------------------------------- composition (§5.6)
    def __matmul__(self, other):
        """self @ other: first ``other`` (M -> N), then ``self`` (N -> L); C = C_self C_other."""
        if not isinstance(other, FunctionalMap):
            if isinstance(other, np.ndarray):
                raise MapError("FunctionalMap @ array: compose with a FunctionalMap, or move coefficients with .C @ a.")
            return NotImplemented
        if self.k_source != other.k_target:
            raise MapError(
                f"composition: the second map starts from {self.k_source} functions but the first ends in "
                f"{other.k_target}; truncate them to the same size."
            )
        if not same_basis(self.source_basis, other.target_basis, self.k_source):
            raise MapError("composition: the first map's target basis is not the second map's source basis "
                           "(the maps do not meet on the same shape, or its basis was computed another way, "
                           "e.g. with another k or scale; build both maps on the same Basis).")
        return FunctionalMap(self.C @ other.C, other.source_basis, self.target_basis)

    def orthogonality_error(self) -> float:
        """||C^T C - I||_F / sqrt(k) (over the smaller side): 0 for the map of an isometry (§5.4 Remark)."""
        return _orthonormality_error(self.C)

    def inverse(self, method: str = "auto", tol: float = 1e-6) -> "FunctionalMap":
        """The map back from target to source (§5.6), shape (k_source, k_target).

        method "transpose": C^T, the inverse of an orthonormal C (maps of isometries); "pinv": the
        Moore-Penrose pseudo-inverse (least-squares inverse, singular values below 1e-10 of the largest
        dropped); "auto" (default) takes the transpose when :meth:`orthogonality_error` <= ``tol``, where
        the two agree, and the pseudo-inverse otherwise.
        """
        if method == "auto":
            method = "transpose" if self.orthogonality_error() <= tol else "pinv"
        if method == "transpose":
            Ci = self.C.T.copy()
        elif method == "pinv":
            Ci = np.linalg.pinv(self.C, rcond=1e-10)
        else:
            raise OptionError(f"inverse method must be 'auto', 'transpose' or 'pinv', got {method!r}.")
        return FunctionalMap(Ci, self.target_basis, self.source_basis)

    def distance_from_identity(self) -> float:
        """||C - I||_F / ||I||_F for a map of a shape onto itself (same basis on both sides)."""
        kt, ks = self.C.shape
        if kt != ks or not same_basis(self.source_basis, self.target_basis, ks):
            raise MapError("distance from identity needs a square map of a shape onto itself (the same basis twice).")
        return float(np.linalg.norm(self.C - np.eye(ks)) / np.sqrt(ks))

    # ------------------------------------------------------------------------------ functions (§8.3)
    def transfer(self, functions) -> np.ndarray:
        """Source vertex functions (n_s,) or (n_s, d) moved to the target through C alone, no point map (§8.3)."""
        f = np.asarray(functions, dtype=float)
        n = self.source_basis.n_vertices
        if f.ndim not in (1, 2) or f.shape[0] != n:
            raise MapError(f"functions must have shape ({n},) or ({n}, d) (one value per source vertex), got {f.shape}.")
        if not np.all(np.isfinite(f)):
            raise MapError("the functions to transfer hold NaN or infinite values.")
        return self.target_basis.reconstruct(self.C @ self.source_basis.project(f, self.k_source))

    def __repr__(self) -> str:
        return (f"FunctionalMap({self.k_target}x{self.k_source}, source {self.source_basis.n_vertices} vertices, "
                f"target {self.target_basis.n_vertices} vertices)")


def interpolate(A: FunctionalMap, B: FunctionalMap, alpha: float) -> FunctionalMap:
    """alpha * A + (1 - alpha) * B (both maps between the same bases)."""
    if not isinstance(A, FunctionalMap):
        raise MapError(f"interpolate needs FunctionalMaps, got {type(A).__name__}.")
    return A.interpolate(B, alpha)
