"""The result of a match: the functional map C, the point map and what produced them (stored by :mod:`.stored`)."""

from __future__ import annotations

import numpy as np

from ..errors import MapError
from ..maps.fmap import FunctionalMap
from . import stored
from .bases import match_bases
from .proxy import DEFAULT_ABOVE, DEFAULT_VERTICES, LEGACY_VERTICES

__all__ = ["FORMAT_VERSION", "Match"]

FORMAT_VERSION = stored.FORMAT_VERSION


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
    area). ``basis_options`` (see :meth:`basis_options`) overrides what ``info`` implies about how to
    rebuild those bases. ``target_to_source[i]`` is the source vertex matched to target vertex i, so a source function
    ``f`` pulls back to the target as ``f[target_to_source]``.
    """

    def __init__(self, C, target_to_source, source_basis=None, target_basis=None, timings=None, info=None,
                 basis_options=None, confidence=None):
        self.C = np.asarray(C, float)
        self.target_to_source = np.asarray(target_to_source, dtype=np.int64)
        self.source_basis = source_basis
        self.target_basis = target_basis
        self.timings = dict(timings or {})
        self.info = dict(info or {})
        self._basis_options = None if basis_options is None else dict(basis_options)
        # (n_target,) in [0, 1], set by match (see quality.py); info["quality"] has the verdict
        self.confidence = None if confidence is None else np.asarray(confidence, float)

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
        """A few lines for people: the shape and orthonormality of C, the point map's coverage, the chosen candidate."""
        kt, ks = self.C.shape
        C = self.C
        sq = min(kt, ks)
        ortho = np.linalg.norm(C[:sq, :sq].T @ C[:sq, :sq] - np.eye(sq)) / np.sqrt(sq)
        n_t = len(self.target_to_source)
        n_hit = len(np.unique(self.target_to_source))
        coverage = n_hit / max(self.info.get("source_vertices", n_t), 1)
        lines = [
            f"C: {kt} x {ks}, orthonormality error {ortho:.3f}, "
            f"diagonal share {np.sum(np.diag(C)**2) / max(np.sum(C**2), 1e-300):.2f}",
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
        holes = self.info.get("holes") or {}
        for role in ("source", "target"):
            if holes.get(role):
                lines.append(f"{holes[role]} hole(s) of the {role} that the other mesh has not were closed for the match")
        if self.info.get("denoise"):
            lines.append(f"operators of both meshes built on copies smoothed by {self.info['denoise']} Taubin steps"
                         " (vertex noise; denoise=0 keeps the meshes as given)")
        layer = self.info.get("layer")
        if layer:
            other = "target" if layer["mesh"] == "source" else "source"
            h = layer["thickness"]
            lines.append(f"the {other} looks like the {layer['mesh']} under a layer {h:.4f} x sqrt(area) thick: the "
                         f"{layer['mesh']}'s operators were built on a copy offset outward by it" if h > 0 else
                         f"the {other} looks like the {layer['mesh']} deflated by {-h:.4f} x sqrt(area) through itself: "
                         f"the {layer['mesh']}'s operators were built on a copy offset inward by it")
        return "\n".join(lines)

    def basis_options(self) -> dict:
        """What :func:`match_bases` needs to rebuild the bases C is expressed in.

        k, denoise, layer, proxy_vertices, proxy_above and proxy_shared, as recorded, else as this match's ``info`` implies
        (a proxy match saved before the proxy size and sharing were recorded used 12000 vertices and a proxy
        of each mesh).
        """
        if self._basis_options is not None:
            return {"denoise": 0, "layer": None, **self._basis_options}  # recorded before denoising or layers: none
        proxy = self.info.get("proxy") or {}
        return {"k": int(max(self.C.shape)), "denoise": int(self.info.get("denoise", 0)), "layer": self.info.get("layer"),
                "proxy_vertices": int(proxy.get("proxy_vertices", LEGACY_VERTICES if proxy else DEFAULT_VERTICES)),
                "proxy_above": proxy.get("proxy_above", self.info.get("proxy_above", DEFAULT_ABOVE)),
                "proxy_shared": bool(proxy.get("shared", False))}

    def to_dict(self, *, arrays: bool = True, point_map: bool = True) -> dict:
        """The match as a plain dict (format version :data:`FORMAT_VERSION`; see :mod:`.stored` for the keys).

        ``arrays``: C and target_to_source as numpy arrays, else as lists (then the whole dict is JSON-able).
        ``point_map``: include target_to_source (the Blender add-on keeps it in a mesh attribute instead).
        The bases are not included; ``basis_options`` says how to rebuild them.
        """
        return stored.to_dict(self, arrays=arrays, point_map=point_map)

    @classmethod
    def from_dict(cls, d, *, target_to_source=None, where: str = "stored match", remedy: str | None = None) -> Match:
        """A Match from :meth:`to_dict`'s dict (or an npz's arrays), validated.

        ``target_to_source`` is used if the dict has none. Raises one :class:`MapError` naming ``where``,
        what is wrong and what to do (``remedy`` instead of the default advice to save or compute the match
        again).
        """
        return cls(**stored.from_dict(d, target_to_source=target_to_source, where=where, remedy=remedy))

    def save(self, path) -> None:
        """Write the npz of :meth:`to_dict` (C, target_to_source, info, timings, basis options; no bases)."""
        stored.save(self, path)

    @classmethod
    def load(cls, path) -> Match:
        """A saved Match without its bases (:meth:`rebuild_bases` rebuilds them); files of format version 1 too.

        A file that is not one gives one :class:`MapError` naming it and what is wrong.
        """
        return cls(**stored.load(path))

    def rebuild_bases(self, source, target, **options):
        """Set and return the bases C is expressed in, e.g. after :meth:`load`.

        They come from :func:`match_bases` with :meth:`basis_options`. ``options``: laplacian_weights,
        cache_dir, n_jobs.
        """
        self.source_basis, self.target_basis = match_bases(source, target, **self.basis_options(), **options)
        return self.source_basis, self.target_basis

    def __repr__(self) -> str:
        return f"Match(C={self.C.shape}, target_vertices={len(self.target_to_source)})"
