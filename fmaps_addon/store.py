"""The map stored on a target object, in fmaps_core's one stored format.

The custom property ``fmaps_map`` holds ``Match.to_dict(arrays=False, point_map=False)`` as JSON (format
version 2; the keys are listed in fmaps_core/matching/stored.py), with the add-on's own record of what
the map was made from in ``info["blender"]`` and fmaps_core's verdict in ``info["quality"]``; the INT point
attribute ``fmaps_target_to_source`` holds the point map and the FLOAT point attribute ``fmaps_map_confidence``
the per-vertex confidence (when the match has one), where Blender keeps them with the vertices. Records
written by the add-on before this format (a JSON object with ``C`` flattened, ``shape`` and the add-on's keys
side by side) are read too.
"""

from __future__ import annotations

import json

import numpy as np

from . import mesh_io
from ._core import fc

__all__ = ["CONFIDENCE_VALUE_ATTRIBUTE", "MAP_KEY", "POINT_MAP_ATTRIBUTE", "read_match", "write_match"]

MAP_KEY = "fmaps_map"
POINT_MAP_ATTRIBUTE = "fmaps_target_to_source"
CONFIDENCE_VALUE_ATTRIBUTE = "fmaps_map_confidence"  # FLOAT, per target vertex in [0, 1]
_AGAIN = "compute the map again (Compute Functional Map) to replace it"
# The keys of the earlier record that fmaps_core's format holds elsewhere (C, info, basis_options).
_FORMER_CORE_KEYS = ("C", "shape", "proxy_vertices", "proxy_shared", "chosen")


def write_match(target, match) -> None:
    """Store ``match`` on ``target``: its stored dict as JSON and its point map as an INT attribute.

    Both are converted before either is written, so a failure leaves the target as it was.
    """
    text = json.dumps(match.to_dict(arrays=False, point_map=False))
    T = np.asarray(match.target_to_source)
    if T.shape != (len(target.data.vertices),):
        raise mesh_io.AddonError(f"{target.name}: the map has {len(T)} target vertices, the mesh "
                                 f"{len(target.data.vertices)}; {_AGAIN}.")
    confidence = None if match.confidence is None else np.clip(np.asarray(match.confidence, float), 0.0, 1.0)
    if confidence is not None and confidence.shape != T.shape:
        confidence = None
    target[MAP_KEY] = text
    mesh_io.write_int_attribute(target.data, POINT_MAP_ATTRIBUTE, T)
    if confidence is not None:
        mesh_io.write_float_attribute(target.data, CONFIDENCE_VALUE_ATTRIBUTE, confidence)
    else:  # a stale confidence would describe another map
        mesh_io.remove_attribute(target.data, CONFIDENCE_VALUE_ATTRIBUTE)


def _from_former_record(record, where):
    """The stored dict of a record from before fmaps_core's format (add-on 0.1): the same map and bases."""
    try:
        C = np.asarray(record["C"], dtype=np.float64).reshape(record["shape"])
    except (KeyError, TypeError, ValueError):
        raise mesh_io.AddonError(f"{where}: a record of an earlier version without a readable C and shape; "
                                 f"{_AGAIN}.") from None
    # Records that did not hold the proxy size were made with 12,000-vertex proxies, those that did not
    # hold the sharing with a proxy of each mesh; the add-on always used the default threshold.
    basis_options = {"k": int(max(C.shape)),
                     "proxy_vertices": int(record.get("proxy_vertices", fc.matching.proxy.LEGACY_VERTICES)),
                     "proxy_above": fc.matching.proxy.DEFAULT_ABOVE,
                     "proxy_shared": bool(record.get("proxy_shared", False))}
    blender = {k: v for k, v in record.items() if k not in _FORMER_CORE_KEYS}
    info = {"k": record.get("k", int(max(C.shape))), "chosen": record.get("chosen", ""), "blender": blender}
    return {"format_version": 1, "C": C, "info": info, "basis_options": basis_options,
            "timings": {"total": record["seconds"]} if isinstance(record.get("seconds"), (int, float)) else {}}


def read_match(target):
    """The Match stored on ``target`` (C, point map, info; no bases), or None if it has none.

    A record of an earlier add-on version is read as the same map. One that cannot be read at all raises
    AddonError saying to compute the map again.
    """
    raw = target.get(MAP_KEY)
    T = mesh_io.read_int_attribute(target.data, POINT_MAP_ATTRIBUTE)
    if raw is None or T is None:
        return None
    where = f"{target.name}: the stored map (custom property {MAP_KEY})"
    try:
        d = json.loads(raw)
    except (TypeError, ValueError):
        raise mesh_io.AddonError(f"{where} is not a JSON record; {_AGAIN}.") from None
    if isinstance(d, dict) and "format_version" not in d and "shape" in d:
        d = _from_former_record(d, where)
    try:
        m = fc.Match.from_dict(d, target_to_source=T, where=where, remedy=_AGAIN)
    except fc.MapError as exc:
        raise mesh_io.AddonError(str(exc)) from None
    confidence = mesh_io.read_float_attribute(target.data, CONFIDENCE_VALUE_ATTRIBUTE)
    if m.confidence is None and confidence is not None and confidence.shape == m.target_to_source.shape:
        m.confidence = np.clip(confidence, 0.0, 1.0)
    return m
