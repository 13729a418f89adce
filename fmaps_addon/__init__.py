"""fmaps: functional-map transfer between meshes for Blender (operators, sidebar panel, headless api)."""

import bpy

from . import operators


class FMAPS_PG_settings(bpy.types.PropertyGroup):
    k: bpy.props.IntProperty(name="Eigenfunctions", default=100, min=20, max=300,
                             description="Laplace-Beltrami eigenfunctions per mesh (the paper uses 100)")
    orientation: bpy.props.EnumProperty(
        name="Orientation",
        items=[("preserving", "Keep Left/Right", "Orientation-preserving map (characters)"),
               ("reversing", "Mirror", "Orientation-reversing map"),
               ("any", "Any", "No orientation criterion")],
        default="preserving",
    )
    group_pattern: bpy.props.StringProperty(name="Groups", default="*",
                                            description="Vertex groups to transfer (glob pattern, e.g. *.L)")
    max_influences: bpy.props.IntProperty(name="Max Influences", default=4, min=0, max=32,
                                          description="Largest weights kept per vertex (0: all)")
    normalize: bpy.props.BoolProperty(name="Normalize", default=True,
                                      description="Scale each vertex's transferred weights to sum 1")


class FMAPS_PT_main(bpy.types.Panel):
    bl_label = "Functional Maps"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "FMaps"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.fmaps
        layout.prop(settings, "k")
        layout.prop(settings, "orientation")
        layout.operator("object.fmaps_compute_map")
        box = layout.box()
        box.prop(settings, "group_pattern")
        box.prop(settings, "max_influences")
        box.prop(settings, "normalize")
        box.operator("object.fmaps_transfer_vertex_groups")
        layout.operator("object.fmaps_transfer_coordinates")
        layout.operator("object.fmaps_transfer_segmentation")


classes = (FMAPS_PG_settings, *operators.classes, FMAPS_PT_main)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.fmaps = bpy.props.PointerProperty(type=FMAPS_PG_settings)


def unregister():
    del bpy.types.Scene.fmaps
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
