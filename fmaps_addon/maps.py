"""The map's side that needs no Blender (numpy and fmaps_core only, so the background solve can run it off the main thread).

A new Match with the add-on's record of what it was made from (``info["blender"]``), why a stored one no longer
fits, the geometry and hint keys, and the bases kept in memory for this session.

api.compute_map and the operators' background solve (tasks.py) both make their map with :func:`new_match`, so what
they store cannot drift apart.
"""

from __future__ import annotations

import hashlib
import json
import time

import numpy as np

from ._core import fc

__all__ = ["ANY_PRECISION", "bases", "cached_bases", "forget_bases", "geometry_key", "hint_key", "made_k_precise", "mismatch",
           "new_match", "remember"]

ANY_PRECISION = "any"  # for mismatch / map_status: a stored map fits whatever its precision stage (Refine Map, queries)


def geometry_key(mesh):
    """What a stored map and the cached bases are keyed on: a hash of the mesh's vertices and faces."""
    return mesh.geometry_hash()[:16]


def hint_key(names, regions, landmarks):
    """A hash of the ``fmaps:`` hint constraints (api.hint_constraints' names, regions and landmarks)."""
    h = hashlib.sha1(json.dumps(names).encode())
    for a, b in regions:
        h.update(np.packbits(a).tobytes())
        h.update(np.packbits(b).tobytes())
    h.update(np.ascontiguousarray(landmarks, dtype=np.int64).tobytes())
    return h.hexdigest()[:16]


_BASES = {}  # (geometry key, k) -> unit-area Basis of a whole mesh, for this session: the eigenproblem is the slow part
_MATCH_BASES = {}  # (source key, target key, basis options) -> the bases a map's C is expressed in (fmaps_core.match_bases)
_BASES_KEPT = 8


def _keep(cache, key, value):
    if key not in cache:
        if len(cache) >= _BASES_KEPT:
            cache.pop(next(iter(cache)))
        cache[key] = value
    return cache[key]


def forget_bases():
    """Drop the bases kept in memory (as in a new session; those cached on disk stay)."""
    _BASES.clear()
    _MATCH_BASES.clear()


def _pair_key(src, tgt, m):
    options = m.basis_options()
    layer = options.pop("layer", None)  # a dict: kept as a sorted tuple
    return (geometry_key(src), geometry_key(tgt), tuple(sorted(options.items())),
            None if layer is None else tuple(sorted(layer.items())))


def cached_bases(src, tgt, k):
    """The whole-mesh bases this session already has, as match()'s source_basis / target_basis."""
    return {nm: _BASES.get((geometry_key(m), int(k))) for nm, m in (("source_basis", src), ("target_basis", tgt))}


def remember(src, tgt, result):
    """Keep the bases of a fresh match: per pair, and per mesh where they are the whole mesh's own.

    Kept under their own size: a precise match's bases have k_precise functions, and given to a match of size k
    they would change its descriptors.
    """
    _keep(_MATCH_BASES, _pair_key(src, tgt, result), (result.source_basis, result.target_basis))
    if {"parts", "proxy", "holes"} & result.info.keys():  # bases of other meshes than these: parts, proxies, closed holes
        return
    if result.info.get("denoise", 0) or result.info.get("layer"):  # of copies made for the pair: not the meshes' own
        return
    for mesh, basis in ((src, result.source_basis), (tgt, result.target_basis)):
        # A mesh with holes is matched closed or not depending on its partner: its basis is the pair's, not its own.
        if not fc.matching.holes.holes_of(mesh):
            _keep(_BASES, (geometry_key(mesh), basis.k), basis)


def bases(m, src, tgt, cache_dir=None):
    """The bases ``m``'s C lives in, set on ``m``.

    The meshes' own, or their main parts' or proxies' (meshes in several parts or above 50k vertices), rebuilt
    deterministically (or read from ``cache_dir``) when the map was stored in an earlier session; with the basis
    options the map was made with, or C would be read in other bases.
    """
    if m.source_basis is None or m.target_basis is None:
        key = _pair_key(src, tgt, m)
        if key not in _MATCH_BASES:
            options = m.basis_options()
            # The meshes' own bases only for a map of the meshes as given (a denoised map's are of smoothed copies, a
            # layered one's of an offset copy).
            own = cached_bases(src, tgt, options["k"]) if not (options.get("denoise") or options.get("layer")) else {}
            _keep(_MATCH_BASES, key, fc.match_bases(src, tgt, **options, cache_dir=cache_dir, **own))
        m.source_basis, m.target_basis = _MATCH_BASES[key]
    return m.source_basis, m.target_basis


def _given_bases(src, tgt, k, cache_dir):
    """The cached bases to hand to match: both, or none when either is missing or the two show a layer.

    Match puts no layer on given bases (they are of the meshes as given) and closes no hole in a mesh whose basis
    it is given, so the check is made here as match makes it; a mesh not cached is left to match (its holes, parts
    and proxy are match's to handle; the disk cache spares the eigensolve of the other).
    """
    given = cached_bases(src, tgt, k)
    if given["source_basis"] is None or given["target_basis"] is None:
        return {}
    layer = fc.spectral.layer.layer_of(given["source_basis"], given["target_basis"], src, tgt,
                                       fc.matching.options.BasisOptions.laplacian_weights, cache_dir)
    return {} if layer is not None else given


def new_match(src, tgt, source_name, hints, *, k, orientation, evaluated, proxy_vertices, k_precise=None,
              cache_dir=None, progress=None):
    """A fresh Match of the fmaps_core meshes ``src`` -> ``tgt``, its bases set; nothing is written.

    ``hints``: the hint constraints (names, regions, landmarks). ``k_precise``: fmaps_core.match's precision stage
    (None: off); C and the bases are then of that size. ``info["blender"]`` says what the map was made from (to
    tell later whether it still fits the objects, see :func:`mismatch`) and when (``created``).
    ``progress``: fmaps_core.match's ``progress(stage, fraction)`` hook; what it raises ends the match.
    """
    t = time.perf_counter()
    names, regions, landmarks = hints
    k_precise = None if k_precise is None else int(k_precise)
    # Decided here as match decides it, so that a noisy pair, whose operators are of smoothed copies, is not
    # handed the cached bases of the meshes as given.
    denoise = fc.geometry.smooth.pair_steps(src, tgt, None)
    result = fc.match(src, tgt, k=k, k_precise=k_precise, orientation=orientation, regions=regions or None,
                      proxy_vertices=int(proxy_vertices), landmarks=landmarks if len(landmarks) else None,
                      cache_dir=cache_dir, progress=progress, denoise=denoise,
                      **(_given_bases(src, tgt, k, cache_dir) if denoise == 0 else {}))
    remember(src, tgt, result)
    result.info["blender"] = {
        "source": source_name,
        "orientation": orientation,
        "evaluated": bool(evaluated),
        "proxy_vertices": int(proxy_vertices),  # the setting; basis_options has the size a proxy used, if any
        "k_precise": k_precise,  # the precision stage asked for (None: off); a request with another is not served
        "source_geometry": geometry_key(src),
        "target_geometry": geometry_key(tgt),
        "version": fc.__version__,
        "hints": list(names),
        "landmarks": np.asarray(landmarks).tolist(),
        "hint_key": hint_key(names, regions, landmarks),
        "refined": [],
        "seconds": time.perf_counter() - t,
        "created": time.time(),  # seconds since the epoch: the panel shows the map's age
    }
    return result


def made_k_precise(made):
    """The precision stage a stored map was made with, from its ``info["blender"]``: k_precise, or None (off).

    Records written before the add-on offered the stage have no entry: they were made without it.
    """
    value = made.get("k_precise")
    if value is None:
        return None
    try:
        return int(value)
    except (TypeError, ValueError):  # an edited record: a size no request asks for, so the map is made again
        return str(value)


def _precision_changed(asked, made):
    """The report's words for a stored map made with another precision stage than the one asked for."""
    if made is None:
        return f"Precise Map on, {asked} functions; the stored map was made without it"
    if asked is None:
        return f"Precise Map off; the stored map was made with {made} precision functions"
    return f"Precise Map with {asked} functions; the stored map was made with {made}"


def mismatch(made, source_name, src, tgt, evaluated, hints, world_keys=None, k_precise=ANY_PRECISION):
    """None if a stored map still fits, else the sentence a report gives for computing a new map.

    It fits when its ``info["blender"]`` (``made``) names the source ``source_name`` and the meshes ``src``,
    ``tgt`` (read as api reads them), the evaluation setting, the hint constraints ``hints`` and, unless
    ``k_precise`` is ANY_PRECISION, the precision stage asked for (None: off). ``world_keys``: a function giving
    the two meshes' keys in world space, asked only when the keys differ (maps stored by earlier versions).
    """
    if made.get("source") != source_name:
        return f"the source changed (the stored map is from {made.get('source')})"
    keys = (made.get("source_geometry"), made.get("target_geometry"))
    now = (geometry_key(src), geometry_key(tgt))
    if keys != now and world_keys is not None and keys == tuple(world_keys()):
        return "the stored map was keyed on world-space geometry (an earlier version of the add-on)"
    if keys[0] != now[0]:
        return f"the source's geometry changed ({source_name})"
    if keys[1] != now[1]:
        return f"the target's geometry changed ({tgt.name})"
    if bool(made.get("evaluated", False)) != bool(evaluated):
        return "the settings changed (Shape Keys & Modifiers " + ("on" if evaluated else "off") + ")"
    if made.get("hint_key") != hint_key(*hints):
        return "the fmaps: hint groups changed"
    if k_precise != ANY_PRECISION:
        asked, had = None if k_precise is None else int(k_precise), made_k_precise(made)
        if had != asked:
            return f"the settings changed ({_precision_changed(asked, had)})"
    return None
