"""The result of a match: the functional map C, the point map and what produced them, saved as npz."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np

from ..errors import MapError
from ..maps.fmap import FunctionalMap
from .bases import match_bases
from .proxy import DEFAULT_ABOVE, DEFAULT_VERTICES, LEGACY_VERTICES

__all__ = ["Match"]

_FORMAT_VERSION = 1


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def _parts_summary(info) -> str:
    """One line per target part of a multi-part match: how it was mapped."""
    return "\n".join(
        f"target part {r['part']} ({r['vertices']} vertices, {100 * r['area_share']:.1f}% of the area): {r['treatment']}"
        + (f" -> source part {r['source_part']}" if r.get("source_part") is not None else "")
        for r in info["parts"]
    )


class Match:
    """Result of :func:`match`: the functional map and the point map, with what produced them.

    ``C`` (k_t, k_s) maps spectral coefficients of source functions to target coefficients in
    ``source_basis`` / ``target_basis`` (the Laplace-Beltrami bases of the two meshes scaled to unit
    area). ``target_to_source[i]`` is the source vertex matched to target vertex i, so a source function
    ``f`` pulls back to the target as ``f[target_to_source]``.
    """

    def __init__(self, C, target_to_source, source_basis=None, target_basis=None, timings=None, info=None):
        self.C = np.asarray(C, float)
        self.target_to_source = np.asarray(target_to_source, dtype=np.int64)
        self.source_basis = source_basis
        self.target_basis = target_basis
        self.timings = dict(timings or {})
        self.info = dict(info or {})
        self.confidence = None  # (n_target,) in [0, 1], set by match (see quality.py); info["quality"] has the verdict

    @property
    def fmap(self) -> FunctionalMap:
        """C with its two bases as a :class:`FunctionalMap` (map algebra, inverse, transfer)."""
        if self.source_basis is None or self.target_basis is None:
            raise MapError("this Match has no bases (loaded without them); use pull_back or recompute the bases.")
        return FunctionalMap(self.C, self.source_basis, self.target_basis)

    def transfer(self, functions) -> np.ndarray:
        """Move source vertex functions (n_s,) or (n_s, d) to the target through C, no point map (§8.3)."""
        return self.fmap.transfer(functions)

    def pull_back(self, functions) -> np.ndarray:
        """Source vertex functions composed with the point map: f[target_to_source]."""
        return np.asarray(functions)[self.target_to_source]

    def summary(self) -> str:
        kt, ks = self.C.shape
        C = self.C
        sq = min(kt, ks)
        ortho = np.linalg.norm(C[:sq, :sq].T @ C[:sq, :sq] - np.eye(sq)) / np.sqrt(sq)
        n_t = len(self.target_to_source)
        n_hit = len(np.unique(self.target_to_source))
        coverage = n_hit / max(self.info.get("source_vertices", n_t), 1)
        lines = [
            f"C: {kt} x {ks}, orthonormality error {ortho:.3f}, diagonal share {np.sum(np.diag(C)**2) / max(np.sum(C**2), 1e-300):.2f}",
            f"point map: {n_t} target vertices -> {n_hit} distinct source vertices ({100 * coverage:.0f}% of the source)",
        ]
        if "chosen" in self.info:
            lines.append(f"candidate chosen: {self.info['chosen']} ({self.info.get('reason', '')})")
        proxy = self.info.get("proxy")
        if proxy:
            sizes = " / ".join("none" if n is None else f"{n:,}" for n in (proxy["source_vertices"], proxy["target_vertices"]))
            lines.append(f"matched on proxies of {sizes} vertices (source / target)"
                         + (", one proxy for both: the meshes have the same faces" if proxy.get("shared") else ""))
        if "parts" in self.info:
            lines.append(_parts_summary(self.info))
        return "\n".join(lines)

    def save(self, path) -> None:
        """Write an npz with C, target_to_source, the eigenvalues and the options (bases not included)."""
        extra = {}
        if self.source_basis is not None:
            extra["source_evals"] = self.source_basis.evals
        if self.target_basis is not None:
            extra["target_evals"] = self.target_basis.evals
        if self.confidence is not None:
            extra["confidence"] = self.confidence
        np.savez_compressed(
            path,
            C=self.C,
            target_to_source=self.target_to_source,
            info=np.array(json.dumps(_jsonable(self.info))),
            timings=np.array(json.dumps(self.timings)),
            format_version=_FORMAT_VERSION,
            **extra,
        )

    @classmethod
    def load(cls, path) -> "Match":
        """A saved Match without its bases; :func:`match_bases` rebuilds the ones C is expressed in."""
        path = os.fspath(path)
        if not os.path.exists(path) and os.path.exists(path + ".npz"):
            path += ".npz"  # numpy adds the extension on save
        try:
            with np.load(path) as d:
                C, T = d["C"], d["target_to_source"]
                info = json.loads(str(d["info"])) if "info" in d else {}
                timings = json.loads(str(d["timings"])) if "timings" in d else {}
                confidence = d["confidence"] if "confidence" in d else None
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            raise MapError(f"{path}: not a fmaps match file ({exc}).") from None
        loaded = cls(C, T, timings=timings, info=info)
        loaded.confidence = confidence
        return loaded

    def rebuild_bases(self, source, target, **options):
        """Set and return the bases C is expressed in, e.g. after :meth:`load`: :func:`match_bases` with
        k = max(C.shape) and the proxy size, threshold and sharing this match recorded (a proxy match saved
        before they were recorded used 12000 and 50000, and no shared proxy). ``options``: laplacian_weights,
        cache_dir, n_jobs."""
        proxy = self.info.get("proxy") or {}
        size = proxy.get("proxy_vertices", LEGACY_VERTICES if proxy else DEFAULT_VERTICES)
        above = proxy.get("proxy_above", self.info.get("proxy_above", DEFAULT_ABOVE))
        self.source_basis, self.target_basis = match_bases(source, target, max(self.C.shape), proxy_vertices=size,
                                                           proxy_above=above, proxy_shared=proxy.get("shared", False),
                                                           **options)
        return self.source_basis, self.target_basis

    def __repr__(self) -> str:
        return f"Match(C={self.C.shape}, target_vertices={len(self.target_to_source)})"
