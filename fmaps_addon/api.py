"""Headless actions on Blender objects: compute, store, refine and preview a map; transfer vertex groups,
coordinates and segments through it."""

from __future__ import annotations

import json
import time

import numpy as np

from . import mesh_io, preview, weights
from ._core import fc

HINT_PREFIX = "fmaps:"  # vertex groups named alike on both meshes become region or landmark constraints
LANDMARK_MAX_VERTICES = 3  # a hint group this small on both meshes is a point (landmark), not a region
MAP_KEY = "fmaps_map"  # custom property on the target: C, its shape and what produced it
POINT_MAP_ATTRIBUTE = "fmaps_target_to_source"
AddonWarning = mesh_io.AddonWarning
limit_and_normalize = weights.limit_and_normalize


class AddonError(fc.FmapsError):
    """A selection or object that the add-on cannot work on."""


def check_mesh_object(obj):
    """Raise AddonError unless ``obj`` is a mesh object with vertices and faces (cheap: reads no geometry)."""
    if obj is None or obj.type != "MESH":
        raise AddonError(f"{getattr(obj, 'name', obj)}: not a mesh object; select mesh objects.")
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    if len(obj.data.vertices) == 0:
        raise AddonError(f"{obj.name}: the mesh is empty.")
    if len(obj.data.polygons) == 0:
        raise AddonError(f"{obj.name}: the mesh has no faces; functional maps need a surface.")


def _as_core_mesh(obj, evaluated=False):
    check_mesh_object(obj)
    # Object space with only the stretch of the transform (mesh_io.shape_matrix): moving, turning or scaling
    # an object keeps its geometry key, so its stored map and its cached bases.
    v, f = mesh_io.object_geometry(obj, evaluated, space="shape")
    return fc.Mesh(v, f, name=obj.name)


def _geometry_key(mesh):
    return mesh.geometry_hash()[:16]


_BASES = {}  # (geometry key, k) -> unit-area Basis of a whole mesh, for this session: the eigenproblem is the slow part
_MATCH_BASES = {}  # (source key, target key, k, proxy size, proxy shared) -> the bases a map's C is expressed in (fmaps_core.match_bases)
_BASES_KEPT = 8


def _keep(cache, key, value):
    if key not in cache:
        if len(cache) >= _BASES_KEPT:
            cache.pop(next(iter(cache)))
        cache[key] = value
    return cache[key]


def _pair_key(src, tgt, k, proxy_vertices, proxy_shared):
    return (_geometry_key(src), _geometry_key(tgt), int(k), int(proxy_vertices), bool(proxy_shared))


def _match_bases(src, tgt, k, proxy_vertices, proxy_shared):
    """The bases C lives in: the meshes' own, or their main parts' or proxies' (meshes in several parts or
    above 50k vertices), rebuilt deterministically when the map was stored in an earlier session; with the
    proxy size and sharing the map was made with, or C would be read in other bases."""
    key = _pair_key(src, tgt, k, proxy_vertices, proxy_shared)
    if key in _MATCH_BASES:
        return _MATCH_BASES[key]
    return _keep(_MATCH_BASES, key, fc.match_bases(src, tgt, k, proxy_vertices=int(proxy_vertices),
                                                   proxy_shared=bool(proxy_shared), cache_dir=basis_cache_dir(),
                                                   **_cached_bases(src, tgt, k)))


def _cached_bases(src, tgt, k):
    """The whole-mesh bases this session already has, as match()'s source_basis / target_basis."""
    return {nm: _BASES.get((_geometry_key(m), int(k))) for nm, m in (("source_basis", src), ("target_basis", tgt))}


def _remember(src, tgt, result, k, proxy_vertices):
    """Keep the bases of a fresh match: per pair, and per mesh where they are the whole mesh's own."""
    _keep(_MATCH_BASES, _pair_key(src, tgt, k, proxy_vertices, True), (result.source_basis, result.target_basis))
    if "parts" not in result.info and "proxy" not in result.info:
        _keep(_BASES, (_geometry_key(src), int(k)), result.source_basis)
        _keep(_BASES, (_geometry_key(tgt), int(k)), result.target_basis)


BASES_CACHE_ENV = "FMAPS_BASES_CACHE"  # a folder for the bases on disk; "off" for none
BASES_CACHE_BYTES = 500 * 2**20  # the oldest cached bases are deleted beyond this
_bases_cache_folder = []  # the folder found on the first call (bpy is asked once, on the main thread)


def basis_cache_dir():
    """The folder the Laplace-Beltrami bases are cached in on disk (fmaps_core's ``cache_dir``), keyed by
    geometry, so a reopened file or a new session does not pay the eigensolve again; None for no cache.

    The extension's user directory (``bpy.utils.extension_path_user(..., path="bases")``) when installed as
    an extension, else (running from source, tests) ``fmaps_bases`` in the temporary folder; the
    environment variable FMAPS_BASES_CACHE names another folder, or "off". Files beyond BASES_CACHE_BYTES,
    oldest first, are deleted on each call.
    """
    import os

    env = os.environ.get(BASES_CACHE_ENV)
    if env is not None:
        folder = None if env.strip().lower() in ("", "off", "none", "0") else env
    else:
        if not _bases_cache_folder:
            _bases_cache_folder.append(_default_cache_folder())
        folder = _bases_cache_folder[0]
    if folder is not None:
        prune_basis_cache(folder)
    return folder


def _default_cache_folder():
    import os
    import tempfile

    try:
        import bpy

        return bpy.utils.extension_path_user(__package__, path="bases", create=True)
    except (ImportError, ValueError, AttributeError, OSError):  # not an installed extension
        return os.path.join(tempfile.gettempdir(), "fmaps_bases")


def prune_basis_cache(folder, limit_bytes=None):
    """Delete the oldest cached bases (.npz, by modification time) in ``folder`` until the rest fit in
    ``limit_bytes`` [BASES_CACHE_BYTES]. Returns the names deleted."""
    import os

    limit = BASES_CACHE_BYTES if limit_bytes is None else int(limit_bytes)
    try:
        entries = [e for e in os.scandir(folder) if e.is_file() and e.name.endswith(".npz")]
        files = sorted(((e.stat().st_mtime, e.stat().st_size, e.path) for e in entries), reverse=True)
    except OSError:
        return []
    deleted, total = [], 0
    for _, size, path in files:  # newest first: keep while they fit
        total += size
        if total > limit:
            try:
                os.remove(path)
                deleted.append(os.path.basename(path))
            except OSError:
                pass
    return deleted


def check_distinct(source, target):
    """Raise AddonError when ``target`` is the source or shares its mesh data (a linked duplicate, Alt+D):
    writing to it would change the source."""
    if target is source:
        raise AddonError(f"{target.name}: the source cannot be its own target.")
    if target.data is source.data:
        raise AddonError(f"{target.name}: shares its mesh data with the source {source.name} (a linked duplicate); "
                         "results written to it would change the source. Make it single-user first "
                         "(Object > Relations > Make Single User).")


def _world_key(obj, evaluated):
    """The geometry key of maps stored before keys were taken in shape space (world coordinates)."""
    return _geometry_key(fc.Mesh(*mesh_io.object_geometry(obj, evaluated, space="world")))


def map_status(source, target, evaluated: bool = False, meshes=None, hints=None):
    """(record, None) if the target's stored map from ``source`` can be used (the record as
    :func:`stored_record` gives it), else (None, why): the sentence a report gives for computing a new map.

    Checked in order: a stored map at all, its source object, the source's and the target's geometry
    (object space: moving, turning or scaling either keeps the map), the Shape Keys & Modifiers setting and
    the ``fmaps:`` hint groups. ``meshes``: the two fmaps_core meshes if already read; ``hints``:
    :func:`hint_constraints` if already read.
    """
    raw = target.get(MAP_KEY)
    if raw is None:
        return None, "no map was stored"
    if POINT_MAP_ATTRIBUTE not in target.data.attributes:
        return None, "the stored point map is missing"
    try:
        record = json.loads(raw)
    except (TypeError, ValueError):
        return None, "the stored map cannot be read"
    src, tgt = meshes or (_as_core_mesh(source, evaluated), _as_core_mesh(target, evaluated))
    if record.get("source") != source.name:
        return None, f"the source changed (the stored map is from {record.get('source')})"
    keys = (record.get("source_geometry"), record.get("target_geometry"))
    if keys != (_geometry_key(src), _geometry_key(tgt)) and keys == (_world_key(source, evaluated), _world_key(target, evaluated)):
        return None, "the stored map was keyed on world-space geometry (an earlier version of the add-on)"
    if record.get("source_geometry") != _geometry_key(src):
        return None, f"the source's geometry changed ({source.name})"
    if record.get("target_geometry") != _geometry_key(tgt):
        return None, f"the target's geometry changed ({target.name})"
    if bool(record.get("evaluated", False)) != bool(evaluated):
        return None, ("the settings changed (Shape Keys & Modifiers " + ("on" if evaluated else "off") + ")")
    if hints is None:
        hints = hint_constraints(source, target, src.vertices, tgt.vertices)
    if record.get("hint_key") != _hint_key(*hints):
        return None, "the fmaps: hint groups changed"
    record["C"] = np.array(record["C"], dtype=np.float64).reshape(record["shape"])
    return record, None


def _medoid(vertices, members):
    """The member vertex nearest the members' centroid: the point a few painted vertices stand for."""
    pts = vertices[members]
    return int(members[np.argmin(((pts - pts.mean(axis=0)) ** 2).sum(axis=1))])


def hint_constraints(source, target, source_vertices=None, target_vertices=None):
    """Constraints from vertex groups named ``fmaps:<anything>`` on both meshes (weight > 0.5 is inside).

    A group with at most LANDMARK_MAX_VERTICES (3) vertices on both meshes is a landmark: the pair of
    vertices nearest each side's painted centroid (a point constraint, §5.1); a larger one is a region
    (§5.3). Returns (names, regions as (source mask, target mask) pairs, landmarks as (L, 2) index pairs).
    """
    names = sorted(g.name for g in source.vertex_groups
                   if g.name.startswith(HINT_PREFIX) and g.name in target.vertex_groups)
    if not names:
        return [], [], np.zeros((0, 2), dtype=np.int64)
    ws = mesh_io.read_vertex_groups(source, names) > 0.5
    wt = mesh_io.read_vertex_groups(target, names) > 0.5
    empty = [n for j, n in enumerate(names) if not ws[:, j].any() or not wt[:, j].any()]
    if empty:
        raise AddonError(f"hint group {', '.join(empty)} is empty on {source.name} or {target.name}; paint it on both.")
    if source_vertices is None:
        source_vertices = mesh_io.object_geometry(source, space="shape")[0]
    if target_vertices is None:
        target_vertices = mesh_io.object_geometry(target, space="shape")[0]
    regions, landmarks = [], []
    for j in range(len(names)):
        s, t = np.flatnonzero(ws[:, j]), np.flatnonzero(wt[:, j])
        if len(s) <= LANDMARK_MAX_VERTICES and len(t) <= LANDMARK_MAX_VERTICES:
            landmarks.append((_medoid(source_vertices, s), _medoid(target_vertices, t)))
        else:
            regions.append((ws[:, j], wt[:, j]))
    return names, regions, np.array(landmarks, dtype=np.int64).reshape(-1, 2)


def _hint_key(names, regions, landmarks):
    import hashlib

    h = hashlib.sha1(json.dumps(names).encode())
    for a, b in regions:
        h.update(np.packbits(a).tobytes())
        h.update(np.packbits(b).tobytes())
    h.update(np.ascontiguousarray(landmarks, dtype=np.int64).tobytes())
    return h.hexdigest()[:16]


def _write_map(source, target, C, T, record):
    target[MAP_KEY] = json.dumps({**record, "C": np.asarray(C).ravel().tolist(), "shape": list(np.shape(C))})
    mesh_io.write_int_attribute(target.data, POINT_MAP_ATTRIBUTE, T)


def compute_map(source, target, *, k: int = 100, orientation: str = "preserving", evaluated: bool = False, meshes=None,
                proxy_vertices: int = fc.matching.proxy.DEFAULT_VERTICES):
    """Functional map source -> target, stored on the target (custom data + INT point attribute).

    Vertex groups named ``fmaps:...`` on both meshes are constraints the map must keep: regions (e.g.
    ``fmaps:hand.L`` painted over the hand, §5.3) or, when only a vertex or a few are painted, landmarks.
    Meshes above 50,000 vertices are matched on proxies of about ``proxy_vertices`` vertices (fewer: faster,
    coarser).
    With ``evaluated`` the meshes are taken with shape keys and deform modifiers applied. Everything is
    computed before anything is written, so a failure leaves the target as it was. ``meshes``: the two
    fmaps_core meshes if already read. Returns the Match.
    """
    t = time.perf_counter()
    src, tgt = meshes or (_as_core_mesh(source, evaluated), _as_core_mesh(target, evaluated))
    hints, regions, landmarks = hint_constraints(source, target, src.vertices, tgt.vertices)
    result = fc.match(src, tgt, k=k, orientation=orientation, regions=regions or None, proxy_vertices=int(proxy_vertices),
                      landmarks=landmarks if len(landmarks) else None, cache_dir=basis_cache_dir(),
                      **_cached_bases(src, tgt, k))
    _remember(src, tgt, result, k, proxy_vertices)
    record = {
        "source": source.name,
        "k": int(k),
        "orientation": orientation,
        "evaluated": bool(evaluated),
        "proxy_vertices": int(proxy_vertices),
        "proxy_shared": True,
        "source_geometry": _geometry_key(src),
        "target_geometry": _geometry_key(tgt),
        "version": fc.__version__,
        "chosen": result.info.get("chosen", ""),
        "hints": hints,
        "landmarks": landmarks.tolist(),
        "hint_key": _hint_key(hints, regions, landmarks),
        "refined": [],
        "seconds": time.perf_counter() - t,
    }
    _write_map(source, target, result.C, result.target_to_source, record)
    return result


def stored_record(source, target, evaluated: bool = False, meshes=None):
    """The stored map's record (with ``C`` as an array) if it was made from this source, with both
    geometries, the evaluation setting and the hint groups unchanged; None otherwise. ``meshes``: the two
    fmaps_core meshes if already read."""
    raw = target.get(MAP_KEY)
    if raw is None or POINT_MAP_ATTRIBUTE not in target.data.attributes:
        return None
    record = json.loads(raw)
    src, tgt = meshes or (_as_core_mesh(source, evaluated), _as_core_mesh(target, evaluated))
    if (record.get("source") != source.name or record.get("source_geometry") != _geometry_key(src)
            or record.get("target_geometry") != _geometry_key(tgt)
            or bool(record.get("evaluated", False)) != bool(evaluated)
            or record.get("hint_key") != _hint_key(*hint_constraints(source, target, src.vertices, tgt.vertices))):
        return None
    record["C"] = np.array(record["C"], dtype=np.float64).reshape(record["shape"])
    return record


def _read_point_map(target):
    return mesh_io.read_int_attribute(target.data, POINT_MAP_ATTRIBUTE)


def stored_point_map(source, target, evaluated: bool = False):
    """The stored target_to_source map if still valid (see :func:`stored_record`); None otherwise."""
    return None if stored_record(source, target, evaluated) is None else _read_point_map(target)


class _Map:
    """What a transfer needs: C, the point map, the meshes and (on demand) their bases."""

    def __init__(self, C, T, src, tgt, bases=None, *, proxy_vertices, proxy_shared=True):
        self.C, self.T, self.src, self.tgt = C, T, src, tgt
        self._bases = bases
        self.proxy_vertices, self.proxy_shared = proxy_vertices, proxy_shared

    @classmethod
    def stored(cls, record, T, src, tgt):
        """The map of a stored record, its bases rebuilt on demand with the record's proxy size and sharing."""
        # Maps stored before the record held the proxy size were made with fc.matching.proxy.LEGACY_VERTICES, and those
        # stored before it held the sharing with a proxy of each mesh.
        return cls(record["C"], T, src, tgt, proxy_vertices=record.get("proxy_vertices", fc.matching.proxy.LEGACY_VERTICES),
                   proxy_shared=bool(record.get("proxy_shared", False)))

    @property
    def bases(self):
        if self._bases is None:
            self._bases = _match_bases(self.src, self.tgt, max(self.C.shape), self.proxy_vertices, self.proxy_shared)
        return self._bases

    def transfer(self, functions):
        """Source vertex functions moved to the target through C alone (§8.3), no point map."""
        return fc.transfer_function(self.C, *self.bases, functions)


def _current_map(source, target, k, orientation, evaluated, proxy_vertices):
    """The stored map if still valid, a freshly computed (and stored) one otherwise."""
    src, tgt = _as_core_mesh(source, evaluated), _as_core_mesh(target, evaluated)
    record = stored_record(source, target, evaluated, (src, tgt))
    if record is not None:
        return _Map.stored(record, _read_point_map(target), src, tgt)
    m = compute_map(source, target, k=k, orientation=orientation, evaluated=evaluated, meshes=(src, tgt),
                    proxy_vertices=proxy_vertices)
    return _Map(m.C, m.target_to_source, src, tgt, (m.source_basis, m.target_basis), proxy_vertices=proxy_vertices)


def select_groups(obj, names=None, pattern=None):
    """Group names to transfer: the given names, or those matching a glob ``pattern``, or all (hint groups
    ``fmaps:...`` are constraints, not weights, and are left out unless named)."""
    import fnmatch

    if names is not None:
        return list(names)
    all_names = [g.name for g in obj.vertex_groups if not g.name.startswith(HINT_PREFIX)]
    return [n for n in all_names if fnmatch.fnmatchcase(n, pattern)] if pattern else all_names


def moved_weights(m, source_weights, method: str = "barycentric"):
    """Source weights (n_s, d) moved onto the target by one of weights.TRANSFER_METHODS (see
    :func:`transfer_vertex_groups`)."""
    if method == "nearest":
        return np.asarray(source_weights, float)[m.T]
    bs, bt = m.bases
    if method == "barycentric":
        corners, bary = weights.barycentric_points(m.C, bs, bt, m.T, m.src.faces)
        return weights.pull_back_barycentric(source_weights, corners, bary)
    if method == "spectral":
        return weights.clip_unit(m.transfer(source_weights))
    raise AddonError(f"transfer method must be one of {', '.join(weights.TRANSFER_METHODS)}, got {method!r}.")


def transfer_vertex_groups(source, target, *, names=None, pattern=None, k: int = 100, orientation: str = "preserving",
                           max_influences: int = 4, normalize: bool = True, method: str = "barycentric",
                           mode: str = "replace", factor: float = 1.0, evaluated: bool = False,
                           proxy_vertices: int = fc.matching.proxy.DEFAULT_VERTICES):
    """Move the source's vertex groups onto the target; returns the names written.

    Groups: ``names``, or those matching the glob ``pattern`` (e.g. "*.L"), or all; matched by name, so
    ``hand.L`` lands in ``hand.L`` and the orientation-preserving map keeps it on the left side.
    ``method``: "barycentric" [default] evaluates the source weights at each target vertex's point on a
    source triangle (its matched vertex's neighbourhood, see weights.barycentric_points); "nearest" copies
    the matched vertex's weights; "spectral" moves them through C and clips to [0, 1]. Barycentric is the
    default because it is a convex combination of source weights: values stay in [0, 1], weights that sum
    to 1 still do, borders stay as sharp as on the source, and a target denser than the source gets smooth
    weights rather than the patches of "nearest". "spectral" needs no point map but blurs borders and rings
    (k functions cannot hold a step), so it suits soft masks more than skin weights.
    Per target vertex the ``max_influences`` largest weights are kept (0: all) and, with ``normalize``,
    scaled to sum 1 over the transferred groups. ``mode`` "replace" [default] overwrites the groups, "mix"
    blends (1 - factor) old + factor new, "add" adds factor new (clipped to 1). Uses the stored map while
    valid, computes one otherwise. Only the transferred groups are touched; missing ones are created.
    """
    if method not in weights.TRANSFER_METHODS:
        raise AddonError(f"transfer method must be one of {', '.join(weights.TRANSFER_METHODS)}, got {method!r}.")
    if mode not in weights.BLEND_MODES or not 0.0 <= factor <= 1.0:
        raise AddonError(f"mode must be one of {', '.join(weights.BLEND_MODES)} and factor in [0, 1], "
                         f"got {mode!r}, {factor}.")
    names = select_groups(source, names, pattern)
    missing = [n for n in names if n not in source.vertex_groups]
    if missing:
        raise AddonError(f"{source.name}: no vertex group named {', '.join(missing)}.")
    if not names:
        raise AddonError(f"{source.name}: no vertex groups to transfer" + (f" match '{pattern}'." if pattern else "."))
    m = _current_map(source, target, k, orientation, evaluated, proxy_vertices)
    new = limit_and_normalize(moved_weights(m, mesh_io.read_vertex_groups(source, names), method),
                              max_influences, normalize)
    if mode != "replace":
        present = [n for n in names if n in target.vertex_groups]
        old = np.zeros_like(new)
        if present:
            old[:, [names.index(n) for n in present]] = mesh_io.read_vertex_groups(target, present)
        new = weights.blend(old, new, mode, factor)
    mesh_io.write_vertex_groups(target, {name: new[:, j] for j, name in enumerate(names)})
    return names


def refine_map(source, target, *, method: str = "icp", k_start: int = 20, icp_iterations: int = 20,
               evaluated: bool = False):
    """Refine the stored map in place: spectral ICP on the whole C (§6.2), or ZoomOut restarted from its
    leading ``k_start`` x ``k_start`` block and grown back to the full size (Melzi et al. 2019).

    Needs a valid stored map (compute one first). Updates C and the point map; returns (C, target_to_source).
    """
    if method not in ("icp", "zoomout"):
        raise AddonError(f"refine method must be 'icp' or 'zoomout', got {method!r}.")
    src, tgt = _as_core_mesh(source, evaluated), _as_core_mesh(target, evaluated)
    record = stored_record(source, target, evaluated, (src, tgt))
    if record is None:
        raise AddonError(f"{target.name}: no valid stored map from {source.name}; compute the map first.")
    m = _Map.stored(record, None, src, tgt)
    bs, bt = m.bases
    if method == "icp":
        C, T = fc.icp(m.C, bs, bt, n_iter=icp_iterations)
    else:
        k = min(m.C.shape)
        k0 = max(2, min(int(k_start), k - 1))
        C, T = fc.zoomout(m.C[:k0, :k0], bs, bt, k_final=k)
    record["refined"] = list(record.get("refined", [])) + [method]
    _write_map(source, target, C, T, {kk: v for kk, v in record.items() if kk not in ("C", "shape")})
    return C, T


def preview_map(target):
    """The stored C as a heat map of |C| (like the paper's figures): an image datablock ``fmaps C <target>``,
    one pixel per entry, row 0 of C at the top. Returns the image."""
    raw = target.get(MAP_KEY)
    if raw is None:
        raise AddonError(f"{target.name}: no stored map; compute the map first.")
    record = json.loads(raw)
    C = np.array(record["C"], dtype=np.float64).reshape(record["shape"])
    return preview.c_matrix_image(C, f"fmaps C {target.name}")


COORDINATES_ATTRIBUTE = "fmaps_coordinates"


def transfer_coordinates(source, target, *, k: int = 100, orientation: str = "preserving", evaluated: bool = False,
                         proxy_vertices: int = fc.matching.proxy.DEFAULT_VERTICES):
    """The paper's Figure 7: source XYZ as colours, and their image on the target through C alone.

    Writes the FLOAT_COLOR point attribute ``fmaps_coordinates`` on both objects (source: its own
    coordinates scaled to [0, 1]; target: the same functions moved by C, no point map involved, clipped
    to [0, 1]; ``fmaps_core.transfer_coordinates``).
    """
    m = _current_map(source, target, k, orientation, evaluated, proxy_vertices)
    colours, moved = fc.transfer_coordinates(m.C, *m.bases, m.src.vertices)
    mesh_io.write_color_attribute(source.data, COORDINATES_ATTRIBUTE, colours)
    mesh_io.write_color_attribute(target.data, COORDINATES_ATTRIBUTE, moved)
    return moved


SEGMENT_ATTRIBUTE = "fmaps_segment"
SEGMENT_COLOR_ATTRIBUTE = "fmaps_segment_color"


def _segment_labels(obj, attribute=None, groups_pattern=None):
    """Per-vertex segment ids of the source: an INT point attribute, or the strongest vertex group."""
    n = len(obj.data.vertices)
    if attribute:
        labels = mesh_io.read_int_attribute(obj.data, attribute)
        if labels is None:
            raise AddonError(f"{obj.name}: no INT point attribute named {attribute!r}.")
        return labels
    names = select_groups(obj, None, groups_pattern)
    if not names:
        raise AddonError(f"{obj.name}: no vertex groups to use as segments.")
    w = mesh_io.read_vertex_groups(obj, names)
    return np.where(w.max(axis=1) > 0, w.argmax(axis=1), -1)


def _palette(labels):
    """A distinct colour per segment id (golden-ratio hues), grey for -1."""
    import colorsys

    out = np.full((len(labels), 3), 0.5)
    for s in np.unique(labels[labels >= 0]):
        out[labels == s] = colorsys.hsv_to_rgb((0.618034 * (s + 1)) % 1.0, 0.65, 0.95)
    return out


def transfer_segmentation(source, target, *, attribute=None, groups_pattern=None, k: int = 100,
                          orientation: str = "preserving", evaluated: bool = False,
                          proxy_vertices: int = fc.matching.proxy.DEFAULT_VERTICES):
    """The paper's Figure 12: source segments as indicator functions through C, argmax on the target.

    Segments come from an INT point attribute of the source or, by default, from its vertex groups (the
    strongest group per vertex; -1 where a vertex is in none). Writes ``fmaps_segment`` (INT) and ``fmaps_segment_color`` (FLOAT_COLOR)
    on both objects. Returns the target labels.
    """
    labels = _segment_labels(source, attribute, groups_pattern)
    m = _current_map(source, target, k, orientation, evaluated, proxy_vertices)
    # -1 (in no group) is a segment of its own; no point map involved.
    target_labels = fc.transfer_segmentation(m.C, *m.bases, labels).labels
    for obj, lab in ((source, labels), (target, target_labels)):
        mesh_io.write_int_attribute(obj.data, SEGMENT_ATTRIBUTE, lab)
        mesh_io.write_color_attribute(obj.data, SEGMENT_COLOR_ATTRIBUTE, _palette(lab))
    return target_labels
