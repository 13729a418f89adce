"""The artist's view of a map's quality.

The panel's rows for the active object's stored map (source, k, verdict, reasons, age) and the Select Doubtful
Vertices operator.
"""

import bpy
from bpy.props import FloatProperty

from . import quality


def draw_stored_map(layout, obj):
    """The stored map's rows in the panel.

    Source, k and age; the verdict (an alert row when not good) and its reasons. Nothing when ``obj`` holds no
    map.
    """
    info = quality.summary(obj)
    if info is None:
        return
    box = layout.box()
    if "error" in info:
        row = box.row()
        row.alert = True
        row.label(text=info["error"], icon="ERROR")
        return
    precise = " (precise)" if info["precise"] else ""
    box.label(text=f"Map on {obj.name}: from {info['source']}, k {info['k']}{precise}, {info['age']}")
    row = box.row()
    good = info["verdict"] in ("good", "unknown")
    row.alert = not good
    row.label(text=f"Verdict: {info['verdict']}", icon="CHECKMARK" if good else "ERROR")
    for reason in info["reasons"]:
        box.label(text=reason)
    if quality.stored_confidence(obj) is not None:
        box.operator("object.fmaps_select_doubtful")


class FMAPS_OT_select_doubtful(bpy.types.Operator):
    """Select the vertices of the active mesh where its stored map's confidence is below the threshold"""  # noqa: D400 (a Blender tooltip)

    bl_idname = "object.fmaps_select_doubtful"
    bl_label = "Select Doubtful Vertices"
    bl_options = {"REGISTER", "UNDO"}

    threshold: FloatProperty(name="Below", default=0.5, min=0.0, max=1.0,
                             description="Vertices whose map confidence is below this are selected")

    @classmethod
    def poll(cls, context):
        """An active mesh with a stored map's confidence."""
        obj = context.active_object
        if obj is None or obj.type != "MESH":
            cls.poll_message_set("The active object must be a mesh with a stored map")
            return False
        if obj.mode != "EDIT" and quality.stored_confidence(obj) is None:
            cls.poll_message_set("The active mesh has no stored map confidence: compute a map onto it first")
            return False
        return True

    def execute(self, context):
        """Select the doubtful vertices and report how many."""
        obj = context.active_object
        n = quality.select_below(obj, self.threshold)
        if n is None:
            self.report({"ERROR"}, f"{obj.name}: no stored map confidence; compute a map onto it first.")
            return {"CANCELLED"}
        total = len(obj.data.vertices)
        self.report({"INFO"}, f"{obj.name}: {n} of {total} vertices selected with confidence below {self.threshold:.2f}")
        return {"FINISHED"}


classes = (FMAPS_OT_select_doubtful,)
