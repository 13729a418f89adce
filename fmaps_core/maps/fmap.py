"""Functional maps as values: C with its two bases, and the algebra of §5.2 and §5.6 (Figures 1 and 5).

Maps between the same pair of bases form a vector space (sum, difference, scalar multiple, interpolation);
maps compose by matrix product (A: M -> N, B: N -> L gives B @ A: M -> L with C = C_B C_A), have inverses and
an identity. Every operation checks that the bases agree and raises MapError otherwise: a map is never
silently broadcast or truncated onto another basis.
"""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MapError, OptionError
from ..spectral.basis import Basis
from .pointwise import fmap_from_pointwise, pointwise_from_fmap

__all__ = ["FunctionalMap", "interpolate", "same_basis"]


def same_basis(a: Basis, b: Basis, k: int) -> bool:
    """Tell whether the first ``k`` functions of two bases are the same functions on the same mesh.

    The same object, a truncation of it, or an equal copy (equal mass, eigenvalues and eigenvectors) all
    count; a basis of another mesh or a differently scaled one does not.

    Parameters
    ----------
    a, b : Basis
        The two bases.
    k : int
        Number of leading functions compared.

    Returns
    -------
    bool
        True when both have at least ``k`` functions and these agree exactly.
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
    """A functional map ``C`` from ``source_basis`` to ``target_basis``, with the algebra of §5.6.

    The target coefficients of a source function with coefficients ``a`` are ``b = C @ a`` (the
    project's convention). ``C`` may use fewer functions than a basis holds (its leading functions).
    Bases are kept by reference; use the same Basis objects (or equal copies) for maps that are combined.
    Maps support ``+``, ``-``, multiplication and division by a real number, and ``@`` for composition.

    Parameters
    ----------
    C : array_like, shape (k_target, k_source)
        The matrix; finite, non-empty, at most as large as the bases.
    source_basis, target_basis : Basis
        Bases of the source and target shapes.

    Attributes
    ----------
    C : ndarray, shape (k_target, k_source)
        The matrix (a float copy of the input).
    source_basis, target_basis : Basis
        As given.

    Raises
    ------
    MapError
        If the bases are not Basis objects, or C is not a finite matrix that fits them.
    """

    __array_priority__ = 1000  # ndarray * FunctionalMap must not broadcast elementwise: see __rmul__

    def __init__(self, C: ArrayLike, source_basis: Basis, target_basis: Basis) -> None:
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
    def identity(cls, basis: Basis, k: int | None = None) -> FunctionalMap:
        """Build the identity map of a shape onto itself in its first ``k`` functions.

        Parameters
        ----------
        basis : Basis
            Basis of the shape, used as source and target.
        k : int, optional
            Number of functions, ``1 <= k <= basis.k`` (default: all).

        Returns
        -------
        FunctionalMap
            ``C`` is the identity, shape (k, k).
        """
        k = basis.k if k is None else k
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or not 1 <= k <= basis.k:
            raise MapError(f"identity needs 1 <= k <= {basis.k} (the basis size), got {k!r}.")
        return cls(np.eye(int(k)), basis, basis)

    @classmethod
    def from_point_map(cls, target_to_source: ArrayLike, source_basis: Basis, target_basis: Basis,
                       k_source: int | None = None, k_target: int | None = None) -> FunctionalMap:
        """Build the functional map of a point map, by projection (:func:`fmap_from_pointwise`).

        Parameters
        ----------
        target_to_source : array_like of int, shape (n_target,)
            ``target_to_source[i]`` is the source vertex matched to target vertex i.
        source_basis, target_basis : Basis
            Bases of the two shapes.
        k_source, k_target : int, optional
            Number of source and target functions (default: all of each basis).

        Returns
        -------
        FunctionalMap
            ``C`` of shape (k_target, k_source).
        """
        C = fmap_from_pointwise(target_to_source, source_basis, target_basis, k_source, k_target)
        return cls(C, source_basis, target_basis)

    def to_point_map(self, method: str = "auto", n_threads: int = 1) -> np.ndarray:
        """Convert to a point map by nearest neighbours in the spectral embedding (§6.1).

        Parameters
        ----------
        method : {"auto", "brute", "clusters", "kdtree"}, optional
            Nearest-neighbour search, see :func:`pointwise_from_fmap`.
        n_threads : int, optional
            Threads for the products of the search; the result does not depend on it.

        Returns
        -------
        target_to_source : ndarray of int, shape (n_target,)
            ``target_to_source[i]`` is the source vertex matched to target vertex i.
        """
        return pointwise_from_fmap(self.C, self.source_basis, self.target_basis, method, n_threads)

    # ------------------------------------------------------------------------------------------- shape
    @property
    def shape(self) -> tuple:
        """Shape ``(k_target, k_source)`` of ``C``."""
        return self.C.shape

    @property
    def k_source(self) -> int:
        """Number of source functions (columns of ``C``)."""
        return self.C.shape[1]

    @property
    def k_target(self) -> int:
        """Number of target functions (rows of ``C``)."""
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

    def truncate(self, k_target: int, k_source: int) -> FunctionalMap:
        """Restrict the map to fewer functions: the leading k_target x k_source block of ``C``.

        Parameters
        ----------
        k_target, k_source : int
            New size, at least 1 and at most the current size.

        Returns
        -------
        FunctionalMap
            ``C`` of shape (k_target, k_source), on the same bases.
        """
        kt, ks = self.C.shape
        if not (1 <= k_target <= kt and 1 <= k_source <= ks):
            raise MapError(f"cannot truncate a {kt}x{ks} map to {k_target}x{k_source}.")
        return FunctionalMap(self.C[:k_target, :k_source], self.source_basis, self.target_basis)

    # ----------------------------------------------------------------------------- vector space (§5.6)
    def _new(self, C):
        return FunctionalMap(C, self.source_basis, self.target_basis)

    def __add__(self, other: FunctionalMap) -> FunctionalMap:
        """Sum of two maps between the same bases, of the same shape (§5.6)."""
        if not isinstance(other, FunctionalMap):
            return NotImplemented
        self._check_same_space(other, "sum")
        return self._new(self.C + other.C)

    def __sub__(self, other: FunctionalMap) -> FunctionalMap:
        """Difference of two maps between the same bases, of the same shape (§5.6)."""
        if not isinstance(other, FunctionalMap):
            return NotImplemented
        self._check_same_space(other, "difference")
        return self._new(self.C - other.C)

    def __neg__(self) -> FunctionalMap:
        """Map with ``-C``."""
        return self._new(-self.C)

    def __mul__(self, alpha: float) -> FunctionalMap:
        """Scale by a real number; maps compose with ``@``, never ``*``."""
        if isinstance(alpha, (bool, np.bool_)) or not isinstance(alpha, numbers.Real):
            if isinstance(alpha, np.ndarray) and alpha.ndim == 0:
                return self * float(alpha)
            raise MapError(f"a functional map is multiplied by a real number only, got {type(alpha).__name__}; "
                           "use @ to compose maps.")
        if not np.isfinite(alpha):
            raise MapError(f"cannot scale a functional map by {alpha}.")
        return self._new(float(alpha) * self.C)

    __rmul__ = __mul__

    def __truediv__(self, alpha: float) -> FunctionalMap:
        """Divide by a non-zero real number."""
        if isinstance(alpha, numbers.Real) and not isinstance(alpha, (bool, np.bool_)) and alpha != 0:
            return self * (1.0 / float(alpha))
        raise MapError(f"a functional map is divided by a non-zero real number only, got {alpha!r}.")

    def interpolate(self, other: FunctionalMap, alpha: float) -> FunctionalMap:
        """Interpolate linearly: ``alpha * self + (1 - alpha) * other`` (§5.6).

        Parameters
        ----------
        other : FunctionalMap
            Map between the same bases, of the same shape.
        alpha : float
            Weight of ``self``; values outside [0, 1] extrapolate.

        Returns
        -------
        FunctionalMap
        """
        self._check_same_space(other, "interpolation")
        if not isinstance(alpha, numbers.Real) or not np.isfinite(alpha):
            raise MapError(f"alpha must be a real number, got {alpha!r}.")
        return self._new(alpha * self.C + (1.0 - alpha) * other.C)

    # -------------------------------------------------------------------------------- composition (§5.6)
    def __matmul__(self, other: FunctionalMap) -> FunctionalMap:
        """Compose: ``self @ other`` is first ``other`` (M -> N), then ``self`` (N -> L); C = C_self C_other."""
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
        """Measure how far C is from orthonormal: ||C^T C - I||_F / sqrt(k) over its smaller side.

        Returns
        -------
        float
            0 for orthonormal columns (or rows), as for the map of an isometry (§5.4 Remark).
        """
        return _orthonormality_error(self.C)

    def inverse(self, method: str = "auto", tol: float = 1e-6) -> FunctionalMap:
        """Invert: the map back from target to source (§5.6).

        Parameters
        ----------
        method : {"auto", "transpose", "pinv"}, optional
            "transpose": C^T, the inverse of an orthonormal C (maps of isometries); "pinv": the
            Moore-Penrose pseudo-inverse (least-squares inverse, singular values below 1e-10 of the
            largest dropped); "auto" takes the transpose when :meth:`orthogonality_error` <= ``tol``,
            where the two agree, and the pseudo-inverse otherwise.
        tol : float, optional
            Orthogonality threshold of "auto".

        Returns
        -------
        FunctionalMap
            From ``target_basis`` to ``source_basis``, ``C`` of shape (k_source, k_target).

        Raises
        ------
        OptionError
            For an unknown ``method``.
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
        """Measure ||C - I||_F / ||I||_F for a map of a shape onto itself.

        Returns
        -------
        float
            0 for the identity.

        Raises
        ------
        MapError
            If the map is not square or its two bases differ.
        """
        kt, ks = self.C.shape
        if kt != ks or not same_basis(self.source_basis, self.target_basis, ks):
            raise MapError("distance from identity needs a square map of a shape onto itself (the same basis twice).")
        return float(np.linalg.norm(self.C - np.eye(ks)) / np.sqrt(ks))

    # ------------------------------------------------------------------------------ functions (§8.3)
    def transfer(self, functions: ArrayLike) -> np.ndarray:
        """Move source vertex functions to the target through C alone, with no point map (§8.3).

        The functions are projected onto the first ``k_source`` source functions, mapped by ``C`` and
        reconstructed in the first ``k_target`` target functions, so they arrive smoothed to that band.

        Parameters
        ----------
        functions : array_like, shape (n_source,) or (n_source, d)
            One value (or d values) per source vertex, finite.

        Returns
        -------
        ndarray, shape (n_target,) or (n_target, d)
        """
        f = np.asarray(functions, dtype=float)
        n = self.source_basis.n_vertices
        if f.ndim not in (1, 2) or f.shape[0] != n:
            raise MapError(f"functions must have shape ({n},) or ({n}, d) (one value per source vertex), got {f.shape}.")
        if not np.all(np.isfinite(f)):
            raise MapError("the functions to transfer hold NaN or infinite values.")
        return self.target_basis.reconstruct(self.C @ self.source_basis.project(f, self.k_source))

    def __repr__(self) -> str:
        """Size of the map and of the two meshes."""
        return (f"FunctionalMap({self.k_target}x{self.k_source}, source {self.source_basis.n_vertices} vertices, "
                f"target {self.target_basis.n_vertices} vertices)")


def interpolate(A: FunctionalMap, B: FunctionalMap, alpha: float) -> FunctionalMap:
    """Interpolate two maps between the same bases linearly: ``alpha * A + (1 - alpha) * B`` (§5.6).

    Parameters
    ----------
    A, B : FunctionalMap
        Maps between the same bases, of the same shape.
    alpha : float
        Weight of ``A``.

    Returns
    -------
    FunctionalMap
    """
    if not isinstance(A, FunctionalMap):
        raise MapError(f"interpolate needs FunctionalMaps, got {type(A).__name__}.")
    return A.interpolate(B, alpha)
