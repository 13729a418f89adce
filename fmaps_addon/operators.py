"""Operators: active object = source, the other selected meshes = targets (as Data Transfer does).

Each operator has its own properties (the redo panel, scripts: ``bpy.ops.object.fmaps_transfer_vertex_groups(
k=60, group_pattern="*.L")``); a property the caller did not set takes the panel's value (``scene.fmaps``).
In the UI, Compute and the transfers solve in a worker thread (tasks.py) under a modal operator with a
timer: Blender stays usable, the status bar shows the stage, Esc cancels and writes nothing. Headless
(``bpy.app.background``) and from scripts they run synchronously in ``execute()``.
"""

from __future__ import annotations

import threading
import time
import warnings

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from . import api, properties, tasks
from ._core import fc

TIMER_SECONDS = 0.1



def _interactive():
    """True in Blender's UI, where a long solve must not block the window (tests patch this)."""
    return not bpy.app.background


def _targets(context):
    src = context.active_object
    return [o for o in context.selected_objects if o is not src and o.type == "MESH"]


def _not_meshes(context):
    src = context.active_object
    return [o.name for o in context.selected_objects if o is not src and o.type != "MESH"]


def _poll(cls, context):
    src = context.active_object
    if src is None or src.type != "MESH":
        cls.poll_message_set("The active object (the source) must be a mesh")
        return False
    if context.mode != "OBJECT":
        cls.poll_message_set("Switch to Object mode")
        return False
    if not _targets(context):
        cls.poll_message_set("Select the target meshes, then the source last (active)")
        return False
    return True


class _Settings:
    """Operator properties with the panel's values as defaults."""

    _options = ("k", "precise", "k_precise", "orientation", "evaluated", "proxy_vertices", "write_confidence")

    def _fill_from_scene(self, context):
        """Properties the caller did not set take the panel's values.

        Set on the operator, so the redo panel shows (and repeats) what was used.
        """
        settings = getattr(context.scene, "fmaps", None)
        for name in self._options:
            if settings is not None and not self.properties.is_property_set(name) and hasattr(settings, name):
                setattr(self, name, getattr(settings, name))

    def _option_values(self):
        """The options for tasks.py; the Precise Map toggle and its size become the core's ``k_precise``."""
        values = {name: getattr(self, name) for name in self._options}
        if "precise" in values:
            values["k_precise"] = properties.k_precise_option(values.pop("precise"), values["k_precise"])
        return values


class _SolveOperator(_Settings):
    """read (main thread) -> solve (here, or in a worker thread in the UI) -> write (main thread)."""

    bl_options = {"REGISTER", "UNDO"}
    _kind = None

    @classmethod
    def poll(cls, context):
        return _poll(cls, context)

    def _read(self, context):
        """tasks.read on the selection, with AddonWarnings (e.g. modifiers ignored) kept for the report."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", api.AddonWarning)
            work = tasks.read(self._kind, context.active_object, _targets(context), self._option_values())
        skipped = _not_meshes(context)
        if skipped:
            work.notes.insert(0, ("WARNING", f"not meshes, left out: {', '.join(skipped)}"))
        work.notes.extend(("WARNING", str(w.message)) for w in caught if issubclass(w.category, api.AddonWarning))
        return work

    def _finish(self, work, results, seconds, verify):
        try:
            lines = tasks.write(work, results, verify=verify)
        except fc.FmapsError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for level, text in lines:
            if level != "INFO":
                self.report({level}, text)
        self.report({"INFO"}, f"{self.bl_label}: {'; '.join(t for lv, t in lines if lv == 'INFO')} ({seconds:.1f} s)")
        return {"FINISHED"}

    def execute(self, context):
        self._fill_from_scene(context)
        t = time.perf_counter()
        wm = context.window_manager
        try:
            work = self._read(context)
            wm.progress_begin(0, len(work.jobs))
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always", api.AddonWarning)
                    progress = tasks.Progress(len(work.jobs), on_change=lambda p: wm.progress_update(p.value))
                    results = tasks.solve(work, progress)
            finally:
                wm.progress_end()
        except fc.FmapsError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        work.notes.extend(("WARNING", str(w.message)) for w in caught if issubclass(w.category, api.AddonWarning))
        return self._finish(work, results, time.perf_counter() - t, verify=False)

    # The UI: a window-manager timer drives reading (main thread), the solve (a worker thread) and writing
    # (main thread), one stage per tick so that the status bar shows each.

    def invoke(self, context, event):
        self._fill_from_scene(context)
        if not _interactive():
            return self.execute(context)
        try:  # the cheap checks at once: a wrong selection or pattern is refused before anything starts
            tasks.check(self._kind, context.active_object, _targets(context), self._option_values())
        except fc.FmapsError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._t0 = time.perf_counter()
        self._phase, self._work, self._outcome, self._thread = "read", None, {}, None
        self._progress = tasks.Progress(len(_targets(context)))
        wm = context.window_manager
        wm.progress_begin(0, self._progress.n)
        self._status(context, f"fmaps: reading {self._progress.n} target{'s' if self._progress.n > 1 else ''}")
        self._timer = wm.event_timer_add(TIMER_SECONDS, window=getattr(context, "window", None))
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._progress.cancel.set()  # the worker stops at its next stage and its result is dropped
            self._end(context)
            self.report({"WARNING"}, f"{self.bl_label}: cancelled; nothing was written.")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if self._phase == "read":
            try:
                self._work = self._read(context)  # bpy is read here, on the main thread, never in the worker
            except fc.FmapsError as exc:
                self._end(context)
                self.report({"ERROR"}, str(exc))
                return {"CANCELLED"}
            self._thread = threading.Thread(target=_solve_in_worker, args=(self._work, self._progress, self._outcome),
                                            name=f"fmaps {self._kind}", daemon=True)
            self._thread.start()
            self._phase = "solve"
            self._show(context)
            return {"PASS_THROUGH"}
        if self._phase == "solve":
            if self._thread.is_alive():
                self._show(context)
                return {"PASS_THROUGH"}
            if "results" not in self._outcome:
                self._end(context)
                if "error" in self._outcome:
                    self.report({"ERROR"}, self._outcome["error"])
                return {"CANCELLED"}
            self._phase = "write"
            context.window_manager.progress_update(self._progress.n)
            self._status(context, f"fmaps: writing {', '.join(self._work.target_names)}")
            return {"PASS_THROUGH"}
        self._end(context)
        return self._finish(self._work, self._outcome["results"], time.perf_counter() - self._t0, verify=True)

    def cancel(self, context):
        """Blender ends the modal operator (the window closes): stop the worker, write nothing."""
        self._progress.cancel.set()
        self._end(context)

    def _show(self, context):
        context.window_manager.progress_update(self._progress.value)
        self._status(context, self._progress.text(self._work.target_names) + "  (Esc to cancel)")

    @staticmethod
    def _status(context, text):
        if getattr(context, "workspace", None) is not None:
            context.workspace.status_text_set(text)
        if getattr(context, "area", None) is not None:
            context.area.tag_redraw()

    def _end(self, context):
        wm = context.window_manager
        if getattr(self, "_timer", None) is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        self._status(context, None)


def _solve_in_worker(work, progress, outcome):
    """The worker thread's body: numpy and fmaps_core only; the outcome is read by the modal operator."""
    try:
        outcome["results"] = tasks.solve(work, progress)
    except tasks.Cancelled:
        outcome["cancelled"] = True
    except fc.FmapsError as exc:
        outcome["error"] = str(exc)
    except Exception as exc:  # noqa: BLE001  (reported, not lost in a thread)
        import traceback

        traceback.print_exc()
        outcome["error"] = f"the solve failed: {type(exc).__name__}: {exc}"


class FMAPS_OT_compute_map(properties.MapProperties, _SolveOperator, bpy.types.Operator):
    """Compute the functional map from the active mesh to each selected mesh and store it on the target"""  # noqa: D400 (a Blender tooltip)

    bl_idname = "object.fmaps_compute_map"
    bl_label = "Compute Functional Map"
    _kind = "compute"


class FMAPS_OT_transfer_vertex_groups(properties.TransferProperties, properties.MapProperties, _SolveOperator,
                                      bpy.types.Operator):
    """Transfer the active mesh's vertex groups to each selected mesh through the functional map"""  # noqa: D400 (a Blender tooltip)

    bl_idname = "object.fmaps_transfer_vertex_groups"
    bl_label = "Transfer Vertex Groups"
    _kind = "vertex_groups"
    _options = _SolveOperator._options + properties.TRANSFER_OPTIONS

    def draw(self, context):
        """The redo panel.

        The transfer's settings, the mask picked among the first target's groups, then the settings of a new map.
        """
        layout = self.layout
        for name in ("group_pattern", "deform_only", "transfer_method", "blend_mode"):
            layout.prop(self, name)
        if self.blend_mode != "replace":
            layout.prop(self, "mix_factor")
        for name in ("max_influences", "normalize", "lock_handling", "allow_doubtful", "write_confidence"):
            layout.prop(self, name)
        target = next(iter(_targets(context)), None)
        if target is not None:
            layout.prop_search(self, "mask_group", target, "vertex_groups")
        else:
            layout.prop(self, "mask_group")
        layout.label(text="New map:")
        for name in ("k", "orientation", "proxy_vertices", "evaluated", "precise"):
            layout.prop(self, name)
        if self.precise:
            layout.prop(self, "k_precise")


class FMAPS_OT_transfer_coordinates(properties.MapProperties, _SolveOperator, bpy.types.Operator):
    """Colour the meshes by the source's XYZ moved through the functional map alone (no point map)"""  # noqa: D400 (a Blender tooltip)

    bl_idname = "object.fmaps_transfer_coordinates"
    bl_label = "Transfer Coordinates as Colours"
    _kind = "coordinates"


class FMAPS_OT_transfer_segmentation(properties.MapProperties, _SolveOperator, bpy.types.Operator):
    """Transfer the source's segments (strongest vertex group per vertex) through the functional map"""  # noqa: D400 (a Blender tooltip)

    bl_idname = "object.fmaps_transfer_segmentation"
    bl_label = "Transfer Segmentation"
    _kind = "segmentation"
    _options = _SolveOperator._options + ("group_pattern",)

    group_pattern: StringProperty(name="Groups", default="*", description="Vertex groups that are the segments (glob pattern)")


class _EachTarget(_Settings):
    """Quick operators, synchronous everywhere: every target checked, then each one run."""

    bl_options = {"REGISTER", "UNDO"}
    _options = ()

    @classmethod
    def poll(cls, context):
        return _poll(cls, context)

    def execute(self, context):
        self._fill_from_scene(context)
        src = context.active_object
        done = []
        t = time.perf_counter()
        targets = _targets(context)
        try:
            for obj in (src, *targets):  # every object checked before any is written
                api.check_mesh_object(obj)
            for tgt in targets:
                api.check_distinct(src, tgt)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", api.AddonWarning)
                for tgt in targets:
                    done.append(self.run(context, src, tgt))
        except fc.FmapsError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for w in caught:
            if issubclass(w.category, api.AddonWarning):
                self.report({"WARNING"}, str(w.message))
        skipped = _not_meshes(context)
        if skipped:
            self.report({"WARNING"}, f"not meshes, left out: {', '.join(skipped)}")
        self.report({"INFO"}, f"{self.bl_label}: {', '.join(done)} ({time.perf_counter() - t:.1f} s)")
        return {"FINISHED"}


class FMAPS_OT_refine_map(_EachTarget, bpy.types.Operator):
    """Refine the map stored on each selected mesh (ICP or ZoomOut); updates C and the point map"""  # noqa: D400 (a Blender tooltip)

    bl_idname = "object.fmaps_refine_map"
    bl_label = "Refine Map"
    _options = ("refine_method", "evaluated")

    refine_method: EnumProperty(name="Refine", items=properties.REFINE_ITEMS, default="icp")
    evaluated: BoolProperty(name="Shape Keys & Modifiers", default=False,
                            description="The stored map was made from the meshes as shown")

    def run(self, context, src, tgt):
        """Refine one target's map; the report's words for it."""
        C, _ = api.refine_map(src, tgt, method=self.refine_method, evaluated=self.evaluated)
        return f"{tgt.name} ({self.refine_method}, C {C.shape[0]}x{C.shape[1]})"


PREVIEW_KEY = "fmaps_preview"  # custom property on the target: its own C image (an ID pointer: saved with it)


def preview_image(obj):
    """The C image stored on ``obj`` by Preview C Matrix, or None."""
    img = obj.get(PREVIEW_KEY) if obj is not None else None
    return img if isinstance(img, bpy.types.Image) else None


class FMAPS_OT_preview_map(_EachTarget, bpy.types.Operator):
    """Show the C matrix stored on each selected mesh as a heat-map image (|C|), one image per target"""  # noqa: D400 (a Blender tooltip)

    bl_idname = "object.fmaps_preview_map"
    bl_label = "Preview C Matrix"
    bl_options = {"REGISTER"}

    def run(self, context, src, tgt):
        """Make one target's C image; the report's words for it."""
        img = api.preview_map(tgt)
        tgt[PREVIEW_KEY] = img  # each target keeps its own image (a user of it, so it is saved)
        context.scene.fmaps.preview_image = img
        return f"image {img.name!r} ({img.size[0]}x{img.size[1]})"


classes = (FMAPS_OT_compute_map, FMAPS_OT_refine_map, FMAPS_OT_preview_map, FMAPS_OT_transfer_vertex_groups,
           FMAPS_OT_transfer_coordinates, FMAPS_OT_transfer_segmentation)
