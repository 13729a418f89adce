"""Operators: active object = source, the other selected meshes = targets (as Data Transfer does)."""

from __future__ import annotations

import time
import warnings

import bpy

from . import api
from ._core import fc


def _targets(context):
    src = context.active_object
    return [o for o in context.selected_objects if o is not src and o.type == "MESH"]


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


class _FmapsOperator:
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _poll(cls, context)

    def execute(self, context):
        settings = context.scene.fmaps
        src = context.active_object
        done = []
        t = time.perf_counter()
        wm = context.window_manager
        targets = _targets(context)
        wm.progress_begin(0, len(targets))
        try:
            for obj in (src, *targets):  # every object checked before any is written
                api.check_mesh_object(obj)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", api.AddonWarning)
                for i, tgt in enumerate(targets):
                    done.append(self.run(src, tgt, settings))
                    wm.progress_update(i + 1)
        except fc.FmapsError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        for w in caught:
            if issubclass(w.category, api.AddonWarning):
                self.report({"WARNING"}, str(w.message))
        self.report({"INFO"}, f"{self.bl_label}: {', '.join(done)} ({time.perf_counter() - t:.1f} s)")
        return {"FINISHED"}


class FMAPS_OT_compute_map(_FmapsOperator, bpy.types.Operator):
    """Compute the functional map from the active mesh to each selected mesh and store it on the target"""

    bl_idname = "object.fmaps_compute_map"
    bl_label = "Compute Functional Map"

    def run(self, src, tgt, settings):
        m = api.compute_map(src, tgt, k=settings.k, orientation=settings.orientation, evaluated=settings.evaluated,
                            proxy_vertices=settings.proxy_vertices)
        return f"{tgt.name} ({len(m.target_to_source)} vertices)"


class FMAPS_OT_transfer_vertex_groups(_FmapsOperator, bpy.types.Operator):
    """Transfer the active mesh's vertex groups to each selected mesh through the functional map"""

    bl_idname = "object.fmaps_transfer_vertex_groups"
    bl_label = "Transfer Vertex Groups"

    def run(self, src, tgt, settings):
        names = api.transfer_vertex_groups(
            src, tgt, pattern=settings.group_pattern or "*", k=settings.k, orientation=settings.orientation,
            max_influences=settings.max_influences, normalize=settings.normalize, method=settings.transfer_method,
            mode=settings.blend_mode, factor=settings.mix_factor, evaluated=settings.evaluated,
            proxy_vertices=settings.proxy_vertices,
        )
        return f"{tgt.name}: {len(names)} groups"


class FMAPS_OT_transfer_coordinates(_FmapsOperator, bpy.types.Operator):
    """Colour the meshes by the source's XYZ moved through the functional map alone (no point map)"""

    bl_idname = "object.fmaps_transfer_coordinates"
    bl_label = "Transfer Coordinates as Colours"

    def run(self, src, tgt, settings):
        api.transfer_coordinates(src, tgt, k=settings.k, orientation=settings.orientation, evaluated=settings.evaluated,
                                 proxy_vertices=settings.proxy_vertices)
        return f"{tgt.name}: colour attribute {api.COORDINATES_ATTRIBUTE}"


class FMAPS_OT_transfer_segmentation(_FmapsOperator, bpy.types.Operator):
    """Transfer the source's segments (strongest vertex group per vertex) through the functional map"""

    bl_idname = "object.fmaps_transfer_segmentation"
    bl_label = "Transfer Segmentation"

    def run(self, src, tgt, settings):
        labels = api.transfer_segmentation(src, tgt, groups_pattern=settings.group_pattern or "*",
                                           k=settings.k, orientation=settings.orientation,
                                           evaluated=settings.evaluated, proxy_vertices=settings.proxy_vertices)
        return f"{tgt.name}: {len(set(labels.tolist()))} segments"


class FMAPS_OT_refine_map(_FmapsOperator, bpy.types.Operator):
    """Refine the map stored on each selected mesh (ICP or ZoomOut); updates C and the point map"""

    bl_idname = "object.fmaps_refine_map"
    bl_label = "Refine Map"

    def run(self, src, tgt, settings):
        C, _ = api.refine_map(src, tgt, method=settings.refine_method, evaluated=settings.evaluated)
        return f"{tgt.name} ({settings.refine_method}, C {C.shape[0]}x{C.shape[1]})"


class FMAPS_OT_preview_map(_FmapsOperator, bpy.types.Operator):
    """Show the C matrix stored on each selected mesh as a heat-map image (|C|)"""

    bl_idname = "object.fmaps_preview_map"
    bl_label = "Preview C Matrix"
    bl_options = {"REGISTER"}

    def run(self, src, tgt, settings):
        img = api.preview_map(tgt)
        settings.preview_image = img
        return f"image {img.name!r} ({img.size[0]}x{img.size[1]})"


classes = (FMAPS_OT_compute_map, FMAPS_OT_refine_map, FMAPS_OT_preview_map, FMAPS_OT_transfer_vertex_groups, FMAPS_OT_transfer_coordinates,
           FMAPS_OT_transfer_segmentation)
