"""The operators' work in three steps, so that in the UI the slow middle one can run off the main thread.

1. :func:`read` (main thread): every Blender value the work needs, as numpy arrays and plain values.
2. :func:`solve` (any thread; numpy and fmaps_core only, no bpy): the maps and what moves through them.
3. :func:`write` (main thread): the results into the objects, every target only after all are solved.

A :class:`Progress` carries the stage from the solve to whoever shows it and a cancel flag the solve checks
between stages, fmaps_core.match's own stages included: a cancelled solve raises :class:`Cancelled` and nothing
is written.
"""

from __future__ import annotations

import threading

import numpy as np

from . import cache, maps, mesh_io, objects, quality, store
from ._core import fc

weights = fc.maps.weights
AddonError = mesh_io.AddonError

KINDS = ("compute", "vertex_groups", "coordinates", "segmentation")
LOCK_HANDLING = ("skip", "overwrite")


class Cancelled(Exception):
    """The solve was cancelled (Esc); its result is discarded."""


class Progress:
    """The stage a solve is at, for a status bar and a progress bar; ``cancel`` stops it at the next stage."""

    def __init__(self, n_targets, on_change=None):
        self.n = max(1, int(n_targets))
        self.cancel = threading.Event()
        self._lock = threading.Lock()
        self._state = (0, "reading", 0.0)
        self._on_change = on_change

    def stage(self, index, text, fraction=0.0):
        """Enter a stage of target ``index`` (0-based); raises Cancelled if the solve was cancelled."""
        if self.cancel.is_set():
            raise Cancelled()
        with self._lock:
            self._state = (int(index), str(text), float(fraction))
        if self._on_change is not None:
            self._on_change(self)

    @property
    def value(self):
        """Targets done, with the current one's fraction: for ``window_manager.progress_update``."""
        with self._lock:
            i, _, f = self._state
        return min(self.n, i + f)

    def text(self, target_names=()):
        """The status bar's text: the stage and which target of how many."""
        with self._lock:
            i, text, _ = self._state
        name = f" {target_names[i]}" if i < len(target_names) else ""
        return f"fmaps: {text}, target{name} {min(i + 1, self.n)} of {self.n}"


class Job:
    """One target's inputs: read on the main thread, then only numpy for the solve."""

    def __init__(self, target, mesh, hints, match, reason):
        self.target, self.name = target, target.name  # the object: for write() only
        self.mesh, self.hints = mesh, hints
        self.match, self.reason = match, reason  # the stored Match (no bases) if usable, else why not
        self.inputs = {}


class Work:
    """What read() found: the source, the jobs, the options and the report lines so far."""

    def __init__(self, kind, source, mesh, options, jobs, inputs, notes, cache_dir):
        self.kind, self.source, self.source_name, self.mesh = kind, source, source.name, mesh
        self.options, self.jobs, self.inputs, self.notes, self.cache_dir = options, jobs, inputs, notes, cache_dir

    @property
    def target_names(self):
        """The targets' names, in the order of the jobs."""
        return [j.name for j in self.jobs]


def deform_bone_names(source):
    """Names of the deform bones (``use_deform``) of the armatures the source's Armature modifiers use."""
    arms = [m.object for m in source.modifiers if m.type == "ARMATURE" and m.object is not None
            and m.object.type == "ARMATURE"]
    if not arms:
        raise AddonError(f"{source.name}: no Armature modifier with an armature; 'Deform Bones Only' needs one.")
    return {b.name for a in arms for b in a.data.bones if b.use_deform}


def transfer_names(source, options):
    """The source groups to transfer: those in "group_names", or matching the pattern; with deform_only, bones' only."""
    pattern = options.get("group_pattern") or "*"
    names = objects.select_groups(source, options.get("group_names"), pattern)
    missing = [n for n in names if n not in source.vertex_groups]
    if missing:
        raise AddonError(f"{source.name}: no vertex group named {', '.join(missing)}.")
    if not names:
        raise AddonError(f"{source.name}: no vertex groups to transfer"
                         + (f" match '{pattern}'." if pattern != "*" else "."))
    if options.get("deform_only"):
        bones = deform_bone_names(source)
        names = [n for n in names if n in bones]
        if not names:
            raise AddonError(f"{source.name}: no vertex group matching '{pattern}' is named after a deform bone.")
    return names


def _check_options(kind, options):
    if kind not in KINDS:
        raise AddonError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}.")
    if kind == "vertex_groups":
        if options.get("transfer_method", "barycentric") not in weights.TRANSFER_METHODS:
            raise AddonError(f"transfer method must be one of {', '.join(weights.TRANSFER_METHODS)}, "
                             f"got {options.get('transfer_method')!r}.")
        mode, factor = options.get("blend_mode", "replace"), float(options.get("mix_factor", 1.0))
        if mode not in weights.BLEND_MODES or not 0.0 <= factor <= 1.0:
            raise AddonError(f"mode must be one of {', '.join(weights.BLEND_MODES)} and factor in [0, 1], "
                             f"got {mode!r}, {factor}.")
        if options.get("lock_handling", "skip") not in LOCK_HANDLING:
            raise AddonError(f"lock handling must be one of {', '.join(LOCK_HANDLING)}, "
                             f"got {options.get('lock_handling')!r}.")


def check(kind, source, targets, options):
    """The cheap checks of read() (no geometry read): options, objects, group names. Raises AddonError."""
    _check_options(kind, options)
    for obj in (source, *targets):
        objects.check_mesh_object(obj)
    for tgt in targets:
        objects.check_distinct(source, tgt)
    if not targets:
        raise AddonError("no target meshes: select the targets, then the source last (active).")
    k, k_precise = int(options.get("k", fc.BasisOptions.k)), options.get("k_precise")
    quality.check_k_precise(k, k_precise)
    for obj in (source, *targets):  # too small to match: refused before anything is read or solved
        quality.check_matchable(obj, k, k_precise)
    if kind == "vertex_groups":
        names = transfer_names(source, options)
        for tgt in targets:
            mask = options.get("mask_group") or ""
            if mask and mask not in tgt.vertex_groups:
                raise AddonError(f"{tgt.name}: no vertex group named {mask!r} to use as the mask.")
        return names
    return None


def read(kind, source, targets, options):
    """Everything the solve needs, from Blender (main thread).

    Raises AddonError (or another FmapsError) on bad input before anything is computed; nothing is written here.
    """
    names = check(kind, source, targets, options)
    evaluated = bool(options.get("evaluated", False))
    cache_dir = cache.basis_cache_dir()  # asked here: bpy only on the main thread
    src = objects.as_core_mesh(source, evaluated)
    inputs, notes = {}, []
    if kind == "vertex_groups":
        inputs["names"] = names
        inputs["weights"] = mesh_io.read_vertex_groups(source, names)
    elif kind == "segmentation":
        inputs["labels"] = objects.segment_labels(source, options.get("segment_attribute"), options.get("group_pattern") or "*")
    jobs = []
    for obj in targets:
        tgt = objects.as_core_mesh(obj, evaluated)
        hints = objects.hint_constraints(source, obj, src.vertices, tgt.vertices)
        if kind == "compute":
            match, reason = None, None
        else:
            if options.get("refuse_unreadable"):
                store.read_match(obj)  # an unreadable record raises here rather than being replaced
            match, reason = objects.map_status(source, obj, evaluated, (src, tgt), hints,
                                               k_precise=options.get("k_precise"))
        job = Job(obj, tgt, hints, match, reason)
        if kind == "vertex_groups":
            job.inputs = _read_target_groups(source, obj, inputs["names"], options, notes)
        jobs.append(job)
    return Work(kind, source, src, dict(options), jobs, inputs, notes, cache_dir)


def _read_target_groups(source, obj, names, options, notes):
    """The target's side of a vertex-group transfer.

    Which groups are written, and the old weights the blend, the mask and the locked groups need.
    """
    locked = [n for n in names if n in obj.vertex_groups and obj.vertex_groups[n].lock_weight]
    skip = locked if options.get("lock_handling", "skip") == "skip" else []
    if skip:
        notes.append(("WARNING", f"{obj.name}: locked vertex group{'s' if len(skip) > 1 else ''} "
                                 f"{', '.join(skip)} left as {'they were' if len(skip) > 1 else 'it was'} "
                                 "(Lock Handling: Overwrite to replace locked groups)."))
    write = [n for n in names if n not in skip]
    if not write:
        raise AddonError(f"{obj.name}: every group to transfer is locked ({', '.join(skip)}); unlock them or "
                         "set Lock Handling to Overwrite.")
    mask_name = options.get("mask_group") or ""
    out = {"write": write, "skip": skip, "mask": None, "old": None, "locked_old": None}
    if mask_name:  # check() made sure the target has it
        out["mask"] = mesh_io.read_vertex_groups(obj, [mask_name])[:, 0]
    if options.get("blend_mode", "replace") != "replace" or mask_name:
        old = np.zeros((len(obj.data.vertices), len(write)))
        present = [n for n in write if n in obj.vertex_groups]
        if present:
            old[:, [write.index(n) for n in present]] = mesh_io.read_vertex_groups(obj, present)
        out["old"] = old
    if skip and options.get("normalize", True):
        out["locked_old"] = mesh_io.read_vertex_groups(obj, skip)
    return out


# fmaps_core.match's stages, in the status bar's words.
MATCH_STAGES = {"proxy": "building proxies", "sides": "bases and descriptors", "candidates": "candidate maps",
                "selection": "choosing a map", "refinement": "refining", "parts": "small parts",
                "lift": "lifting to every vertex", "quality": "judging the map"}
MATCH_SHARE = (0.1, 0.8)  # the share of a target's progress the core match reports in


def _new_map(work, job, progress, i):
    """A fresh Match for one job (bases set), made as api.compute_map makes it: by maps.new_match."""
    o = work.options
    why = f" ({job.reason})" if job.reason else ""
    low, high = MATCH_SHARE

    def stage(name, fraction):  # in this thread, between the core's stages: a cancel stops the match here
        progress.stage(i, f"matching: {MATCH_STAGES.get(name, name)}{why}", low + (high - low) * fraction)

    progress.stage(i, "matching" + why, low)
    return maps.new_match(work.mesh, job.mesh, work.source_name, job.hints, k=int(o.get("k", fc.BasisOptions.k)),
                          orientation=o.get("orientation", fc.MatchOptions.orientation),
                          evaluated=bool(o.get("evaluated", False)), cache_dir=work.cache_dir,
                          proxy_vertices=int(o.get("proxy_vertices", fc.ProxyOptions.proxy_vertices)),
                          k_precise=o.get("k_precise"), progress=stage)


def _moved_groups(work, job, m):
    """The new weights (n_t, len(write)) of one target's written groups."""
    names, data = work.inputs["names"], job.inputs
    o = work.options
    moved = objects.moved_weights(m, work.mesh, job.mesh, work.inputs["weights"],
                                  o.get("transfer_method", "barycentric"), work.cache_dir)
    new = weights.limit_and_normalize(moved, int(o.get("max_influences", 4)), bool(o.get("normalize", True)))
    keep = [names.index(n) for n in data["write"]]
    new = new[:, keep]
    if data["locked_old"] is not None:
        # Locked groups kept: the written groups share what the locked ones leave of each vertex's 1.
        room = np.clip(1.0 - data["locked_old"].sum(axis=1), 0.0, 1.0)
        total = new.sum(axis=1)
        new = new * np.divide(room, total, out=np.zeros_like(total), where=total > 0)[:, None]
    mode = o.get("blend_mode", "replace")
    if mode != "replace":
        new = weights.blend(data["old"], new, mode, float(o.get("mix_factor", 1.0)))
    if data["mask"] is not None:
        mask = np.clip(data["mask"], 0.0, 1.0)[:, None]  # outside the mask (weight 0) the old weights stay
        new = data["old"] + mask * (new - data["old"])
    return new


def solve(work, progress=None):
    """The maps and the transferred values of every job (numpy and fmaps_core only, any thread).

    Returns one dict per job: "map" (the new Match to store, or None when the stored one was used) and the
    outputs. Raises Cancelled when ``progress.cancel`` is set at a stage boundary.
    """
    progress = progress or Progress(len(work.jobs))
    results = []
    for i, job in enumerate(work.jobs):
        progress.stage(i, "reading the stored map" if job.match is not None else "starting", 0.0)
        if job.match is None:
            m = new_map = _new_map(work, job, progress, i)
        else:
            m, new_map = job.match, None
        out = {"map": new_map}
        needs_bases = work.kind in ("coordinates", "segmentation") or (
            work.kind == "vertex_groups" and work.options.get("transfer_method", "barycentric") != "nearest")
        if needs_bases and new_map is None:
            progress.stage(i, "bases of the stored map", 0.5)
            maps.bases(m, work.mesh, job.mesh, work.cache_dir)  # the eigensolve, or the cache on disk
        progress.stage(i, "transferring", 0.85)
        if work.kind == "vertex_groups":
            out["weights"] = _moved_groups(work, job, m)
        elif work.kind == "coordinates":
            out["colours"], out["moved"] = fc.transfer_coordinates(m.C, *maps.bases(m, work.mesh, job.mesh, work.cache_dir),
                                                                   work.mesh.vertices)
        elif work.kind == "segmentation":
            out["labels"] = fc.transfer_segmentation(m.C, *maps.bases(m, work.mesh, job.mesh, work.cache_dir),
                                                     work.inputs["labels"]).labels
        out["vertices"] = len(m.target_to_source)
        results.append(out)
    progress.stage(len(work.jobs) - 1, "solved", 1.0)
    return results


def _unchanged(work):
    """Check that the objects, found again by name, still have the geometry they were read with.

    The UI stays usable during a background solve, and a reference kept across an undo is not safe.
    """
    import bpy

    evaluated = bool(work.options.get("evaluated", False))
    work.source = _again(bpy, work.source_name)
    for job in work.jobs:
        job.target = _again(bpy, job.name)
    for obj, mesh in ((work.source, work.mesh), *((j.target, j.mesh) for j in work.jobs)):
        name = obj.name
        try:
            now = objects.as_core_mesh(obj, evaluated)
        except fc.FmapsError:
            now = None
        if now is None or maps.geometry_key(now) != maps.geometry_key(mesh):
            raise AddonError(f"{name}: its mesh changed during the solve; nothing was written. Run it again.")


def _again(bpy, name):
    obj = bpy.data.objects.get(name)
    if obj is None or obj.type != "MESH":
        raise AddonError(f"{name} was deleted or renamed during the solve; nothing was written.")
    return obj


def used_maps(work, results):
    """(target name, Match) of every job: the new map, or the stored one the job used."""
    return [(job.name, out["map"] if out["map"] is not None else job.match)
            for job, out in zip(work.jobs, results, strict=True)]


def refused_verdicts(kind, options):
    """The verdicts of a map that nothing is written through.

    ``options["refuse"]`` when given (the headless api's), else "failed" for a vertex-group transfer unless
    ``allow_doubtful`` (the operators' Write Anyway).
    """
    if options.get("refuse") is not None:
        return tuple(options["refuse"])
    return ("failed",) if kind == "vertex_groups" and not options.get("allow_doubtful", False) else ()


def write(work, results, verify=True):
    """Write every job's results (main thread).

    Returns report lines as (level, text), the notes of read() first, then per target its verdict's warning (if
    not good) and its INFO line. With ``verify`` the objects are checked first to be as they were read (a
    background solve). A map whose verdict is refused (:func:`refused_verdicts`) raises AddonError before anything
    is written.
    """
    if verify:
        _unchanged(work)
    refused = refused_verdicts(work.kind, work.options)
    if refused:
        refusal = quality.refusal(used_maps(work, results), refused, **work.options.get("refusal", {}))
        if refusal is not None:
            raise refusal
    lines = list(work.notes)
    source = work.source
    for (job, out), (_, m) in zip(zip(work.jobs, results, strict=True), used_maps(work, results), strict=True):
        tgt = job.target
        if out["map"] is not None:
            store.write_match(tgt, out["map"])
        if work.options.get("write_confidence", False) and m.confidence is not None:
            quality.write_confidence_colours(tgt.data, m.confidence)
        if work.kind == "compute":
            what = f"{job.name} ({out['vertices']} vertices)"
        elif work.kind == "vertex_groups":
            write_names = job.inputs["write"]
            mesh_io.write_vertex_groups(tgt, {n: out["weights"][:, j] for j, n in enumerate(write_names)})
            what = f"{job.name}: {len(write_names)} groups"
        elif work.kind == "coordinates":
            mesh_io.write_color_attribute(source.data, objects.COORDINATES_ATTRIBUTE, out["colours"])
            mesh_io.write_color_attribute(tgt.data, objects.COORDINATES_ATTRIBUTE, out["moved"])
            what = f"{job.name}: colour attribute {objects.COORDINATES_ATTRIBUTE}"
        else:
            labels = work.inputs["labels"]
            for obj, lab in ((source, labels), (tgt, out["labels"])):
                mesh_io.write_int_attribute(obj.data, objects.SEGMENT_ATTRIBUTE, lab)
                mesh_io.write_color_attribute(obj.data, objects.SEGMENT_COLOR_ATTRIBUTE, objects.palette(lab))
            what = f"{job.name}: {len(set(out['labels'].tolist()))} segments"
        if work.kind != "compute":
            if out["map"] is None:
                what += f" (stored map, k {max(job.match.C.shape)})"
            elif job.reason and job.reason != "no map was stored":
                what += f" (map recomputed: {job.reason})"
            else:
                what += " (new map)"
        lines.extend(quality.report_lines(job.name, m))
        lines.append(("INFO", f"{what}, verdict {quality.verdict(m)[0]}"))
    return lines


def run(kind, source, targets, options):
    """read, solve and write in this thread (headless, scripts); returns (report lines, Work, results per job)."""
    work = read(kind, source, targets, options)
    results = solve(work)
    return write(work, results, verify=False), work, results
