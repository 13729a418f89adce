"""The one stored form of a :class:`~fmaps_core.Match`: a plain dict, and the npz written from it.

Keys (format version 2):

``format``
    ``"fmaps match"``.
``format_version``
    2. Version 1 (npz files of fmaps 0.1 before this format) had no ``format`` nor ``basis_options``
    and stored ``info`` and ``timings`` the same way; it still loads.
``C``
    (k_t, k_s) float array: source coefficients to target coefficients, ``b = C @ a``.
``target_to_source``
    (n_t,) integer array, the source vertex matched to each target vertex; may be left out of a dict
    whose point map is kept elsewhere (the Blender add-on keeps it in a mesh attribute).
``info``
    dict, JSON-able: what produced the map (:func:`fmaps_core.match`'s record, ``info["proxy"]`` for a
    proxy match, ``info["parts"]`` for a multi-part one; the add-on adds ``info["blender"]``).
``timings``
    dict of seconds per stage.
``basis_options``
    dict: ``k``, ``proxy_vertices``, ``proxy_above``, ``proxy_shared``, the arguments of
    :func:`fmaps_core.match_bases` that rebuild the bases C is expressed in (bases are not stored).
``source_evals``, ``target_evals``
    (k,) arrays, the eigenvalues of the bases, when the match had them (informative only).
``confidence``
    (n_t,) float array in [0, 1], how far to trust the map at each target vertex (see quality.py), when
    the match has one; ``info["quality"]`` holds the verdict.

In the npz, ``info``, ``timings`` and ``basis_options`` are JSON strings and the rest arrays; in
:meth:`Match.to_dict` they are dicts and, with ``arrays=False``, the arrays are lists.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping

import numpy as np

from ..errors import MapError
from ..spectral.layer import valid_layer

__all__ = ["FORMAT", "FORMAT_VERSION", "from_dict", "load", "save", "to_dict"]

FORMAT = "fmaps match"
FORMAT_VERSION = 2
_JSON_KEYS = ("info", "timings", "basis_options")
_BASIS_KEYS = ("k", "proxy_vertices", "proxy_above", "proxy_shared", "denoise", "layer")
_AGAIN = "save the match again with fmaps_core (Match.save) or compute it again"


def _jsonable(x):
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def to_dict(match, *, arrays: bool = True, point_map: bool = True) -> dict:
    """:meth:`Match.to_dict`: the keys in this module's docstring."""
    out = {"format": FORMAT, "format_version": FORMAT_VERSION, "C": np.array(match.C, dtype=np.float64)}
    if point_map:
        out["target_to_source"] = np.array(match.target_to_source, dtype=np.int64)
    out.update(info=_jsonable(match.info), timings=_jsonable(match.timings), basis_options=match.basis_options())
    for name, basis in (("source_evals", match.source_basis), ("target_evals", match.target_basis)):
        if basis is not None:
            out[name] = np.array(basis.evals, dtype=np.float64)
    if point_map and match.confidence is not None:
        out["confidence"] = np.array(match.confidence, dtype=np.float64)
    if not arrays:
        out = _jsonable(out)
    return out


def _describe(a) -> str:
    if isinstance(a, str) or (isinstance(a, np.ndarray) and a.dtype.kind in "US"):
        return "a string"
    if isinstance(a, np.ndarray):
        return f"a {a.dtype} array of shape {a.shape}"
    return f"a {type(a).__name__}"


def _array(d, key, where):
    try:
        a = d[key]
        return a if isinstance(a, str) else np.asarray(a)
    except (ValueError, TypeError):  # ragged nested lists
        raise MapError(f"{where}: {key} is not an array (rows of different lengths?); {_AGAIN}.") from None


def _check_C(d, where):
    C = _array(d, "C", where)
    if isinstance(C, str) or C.dtype.kind not in "iuf" or C.ndim != 2 or C.size == 0:
        raise MapError(f"{where}: C must be a non-empty 2-D array of numbers (k_target, k_source), got {_describe(C)}; "
                       f"{_AGAIN}.")
    if not np.all(np.isfinite(C)):
        raise MapError(f"{where}: C has NaN or infinite entries; {_AGAIN}.")
    return C.astype(np.float64)


def _check_point_map(T, where, n_source):
    T = T if isinstance(T, str) else np.asarray(T)
    if isinstance(T, str) or T.dtype.kind not in "iu" or T.ndim != 1 or T.size == 0:
        raise MapError(f"{where}: target_to_source must be a non-empty 1-D array of whole numbers (one source vertex "
                       f"per target vertex), got {_describe(T)}; {_AGAIN}.")
    if T.min() < 0 or (n_source is not None and T.max() >= n_source):
        span = "negative" if n_source is None else f"outside 0..{n_source - 1} (the source's vertices)"
        raise MapError(f"{where}: target_to_source has {span} vertex indices (found {int(T.min())}..{int(T.max())}); "
                       f"{_AGAIN}.")
    return T.astype(np.int64)


def _check_dict(d, key, where, required=False):
    value = d.get(key)
    if value is None and not required:
        return None
    if not isinstance(value, Mapping):
        raise MapError(f"{where}: {key} must be a dict (a JSON object), got {_describe(value)}; {_AGAIN}.")
    return dict(value)


def _check_basis_options(opts, where):
    if opts is None:
        return None
    unknown = sorted(set(opts) - set(_BASIS_KEYS))
    if unknown:
        raise MapError(f"{where}: basis_options has unknown keys {', '.join(unknown)} (known: {', '.join(_BASIS_KEYS)}); "
                       f"{_AGAIN}.")

    def whole(v):
        return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))

    ok = (whole(opts.get("k", 1)) and opts.get("k", 1) >= 1 and whole(opts.get("proxy_vertices", 1))
          and whole(opts.get("denoise", 0)) and opts.get("denoise", 0) >= 0
          and (opts.get("proxy_above") is None or whole(opts["proxy_above"]))
          and isinstance(opts.get("proxy_shared", False), (bool, np.bool_)) and valid_layer(opts.get("layer")))
    if not ok:
        raise MapError(f"{where}: basis_options must hold whole numbers k, proxy_vertices, proxy_above (or null), a "
                       f"true/false proxy_shared and a layer (null or mesh and thickness), got {opts!r}; {_AGAIN}.")
    return opts


def from_dict(d, *, target_to_source=None, where: str = "stored match", remedy: str | None = None) -> dict:
    """Check a stored dict (version 1 or 2) and return the keyword arguments of ``Match(...)``.

    ``remedy`` replaces the advice that ends each message.
    """
    try:
        return _from_dict(d, target_to_source, where)
    except MapError as exc:
        if remedy is None:
            raise
        raise MapError(str(exc).replace(_AGAIN, remedy)) from None


def _from_dict(d, target_to_source, where):
    if not isinstance(d, Mapping):
        raise MapError(f"{where}: a stored match is a dict, got {_describe(d)}; {_AGAIN}.")
    if "format_version" not in d or "C" not in d:
        have = ", ".join(sorted(map(str, d))) or "nothing"
        raise MapError(f"{where}: not a fmaps match (it has {have}; a match has format_version, C and target_to_source); "
                       f"{_AGAIN}.")
    if d.get("format", FORMAT) != FORMAT:
        raise MapError(f"{where}: format is {d['format']!r}, not {FORMAT!r}; {_AGAIN}.")
    version = d["format_version"]
    if isinstance(version, np.ndarray) and version.shape == ():
        version = version.item()
    if isinstance(version, bool) or not isinstance(version, (int, np.integer)) or not 1 <= version <= FORMAT_VERSION:
        newer = isinstance(version, (int, np.integer)) and version > FORMAT_VERSION
        raise MapError(f"{where}: format version {version!r}, this fmaps_core reads 1 to {FORMAT_VERSION}; "
                       + ("update fmaps_core to read it." if newer else f"{_AGAIN}."))
    C = _check_C(d, where)
    info = _check_dict(d, "info", where) or {}
    n_source = info.get("source_vertices")
    n_source = int(n_source) if isinstance(n_source, (int, np.integer)) and not isinstance(n_source, bool) else None
    if target_to_source is None:
        if "target_to_source" not in d:
            raise MapError(f"{where}: no target_to_source (point map); {_AGAIN}.")
        target_to_source = _array(d, "target_to_source", where)
    T = _check_point_map(target_to_source, where, n_source)
    timings = _check_dict(d, "timings", where) or {}
    options = _check_basis_options(_check_dict(d, "basis_options", where), where)
    confidence = None
    if d.get("confidence") is not None:
        confidence = np.asarray(d["confidence"], dtype=float) if not isinstance(d["confidence"], str) else None
        if confidence is None or confidence.shape != T.shape or not np.all((confidence >= 0) & (confidence <= 1)):
            raise MapError(f"{where}: confidence must be {len(T)} values in [0, 1], one per target vertex; {_AGAIN}.")
    return {"C": C, "target_to_source": T, "info": info, "timings": timings, "basis_options": options,
            "confidence": confidence}


def save(match, path) -> None:
    """:meth:`Match.save`: the dict of :func:`to_dict` as an npz, its dicts as JSON strings."""
    d = to_dict(match)
    for key in _JSON_KEYS:
        d[key] = np.array(json.dumps(d[key]))
    d["format"] = np.array(d["format"])
    np.savez_compressed(path, **d)


def load(path) -> dict:
    """:meth:`Match.load`: read and check an npz; the keyword arguments of ``Match(...)``."""
    path = os.fspath(path)
    if not os.path.exists(path) and os.path.exists(path + ".npz"):
        path += ".npz"  # numpy adds the extension on save
    if os.path.isfile(path) and os.path.getsize(path) == 0:
        raise MapError(f"{path}: the file is empty, not a fmaps match file; {_AGAIN}.")
    try:
        with open(path, "rb") as fh:
            if fh.read(4) != b"PK\x03\x04":
                raise MapError(f"{path}: not a fmaps match file (not an npz archive); {_AGAIN}.")
        with np.load(path, allow_pickle=False) as z:
            raw = {key: z[key] for key in z.files}
    except MapError:
        raise
    except OSError as exc:
        raise MapError(f"{path}: cannot read the match file ({exc.strerror or exc}); check the path.") from None
    except (EOFError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise MapError(f"{path}: not a fmaps match file ({exc}); {_AGAIN}.") from None
    d = {}
    for key, value in raw.items():
        if key in _JSON_KEYS or key == "format":
            if value.shape != () or value.dtype.kind not in "US":
                raise MapError(f"{path}: {key} must be a JSON string in a fmaps match file, got {_describe(value)}; "
                               f"{_AGAIN}.")
            text = str(value)
            if key != "format":
                try:
                    text = json.loads(text)
                except ValueError as exc:
                    raise MapError(f"{path}: {key} is not valid JSON ({exc}); {_AGAIN}.") from None
            d[key] = text
        else:
            d[key] = value
    return from_dict(d, where=path)
