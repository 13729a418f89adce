"""fmaps: functional-map transfer between meshes for Blender (operators, sidebar panel, headless api)."""

import bpy

from . import doubtful, operators, properties
from ._core import fc

_K = fc.matching.options.declared("k")
_PROXY = fc.matching.options.declared("proxy_vertices")
_ABOVE = fc.matching.options.declared("proxy_above").default


class FMAPS_PG_settings(bpy.types.PropertyGroup):
    """The panel's settings (``scene.fmaps``): the defaults of the operators' own properties."""

    k: bpy.props.IntProperty(name="Eigenfunctions", default=_K.default, min=_K.ui[0], max=_K.ui[1],
                             description="Laplace-Beltrami eigenfunctions per mesh (the paper uses 100)")
    proxy_vertices: bpy.props.IntProperty(
        name="Proxy Size", default=_PROXY.default, min=_PROXY.ui[0], max=_PROXY.ui[1],
        description=f"Meshes above {_ABOVE:,} vertices are matched on proxies of about this many vertices and the "
                    "map lifted to every vertex: fewer is faster, more is finer. Used when a map is computed; a "
                    "stored map keeps the size it was made with until it is computed again")
    precise: properties.PRECISE
    k_precise: properties.K_PRECISE
    orientation: bpy.props.EnumProperty(
        name="Orientation",
        items=properties.ORIENTATION_ITEMS,
        default=fc.matching.options.declared("orientation").default,
    )
    group_pattern: bpy.props.StringProperty(name="Groups", default="*",
                                            description="Vertex groups to transfer (glob pattern, e.g. *.L)")
    max_influences: bpy.props.IntProperty(name="Max Influences", default=4, min=0, max=32,
                                          description="Largest weights kept per vertex (0: all)")
    normalize: bpy.props.BoolProperty(name="Normalize", default=True,
                                      description="Scale each vertex's transferred weights to sum 1")
    transfer_method: bpy.props.EnumProperty(
        name="Method",
        items=[("barycentric", "Barycentric", "Source weights at each target vertex's point on a source triangle: "
                "stays in [0, 1], keeps borders sharp (default)"),
               ("nearest", "Nearest", "Weights of the matched source vertex (point map only, fastest)"),
               ("spectral", "Spectral", "Weights through C, clipped to [0, 1]: smooth, blurs borders")],
        default="barycentric",
    )
    blend_mode: bpy.props.EnumProperty(
        name="Mode",
        items=[("replace", "Replace", "Overwrite the transferred groups"),
               ("mix", "Mix", "Blend: (1 - factor) existing + factor transferred"),
               ("add", "Add", "Existing + factor transferred, clipped to 1")],
        default="replace",
    )
    mix_factor: bpy.props.FloatProperty(name="Factor", default=0.5, min=0.0, max=1.0,
                                        description="Share of the transferred weights in Mix and Add")
    evaluated: bpy.props.BoolProperty(
        name="Shape Keys & Modifiers", default=False,
        description="Use the meshes as shown (shape keys, deform modifiers); topology-changing modifiers are ignored")
    refine_method: bpy.props.EnumProperty(
        name="Refine",
        items=[("icp", "ICP", "Spectral ICP on the stored map (§6.2)"),
               ("zoomout", "ZoomOut", "ZoomOut from the leading 20x20 block back to full size")],
        default="icp",
    )
    preview_image: bpy.props.PointerProperty(type=bpy.types.Image, name="C Matrix")
    # Defaults of the Transfer Vertex Groups operator's filters and locks.
    lock_handling: bpy.props.EnumProperty(name="Locked Groups", items=properties.LOCK_ITEMS, default="skip")
    allow_doubtful: properties.ALLOW_DOUBTFUL
    write_confidence: properties.WRITE_CONFIDENCE
    deform_only: bpy.props.BoolProperty(
        name="Deform Bones Only", default=False,
        description="Only groups named after a deform bone of the source's armature (Armature modifier)")
    mask_group: bpy.props.StringProperty(
        name="Target Mask", default="",
        description="A target vertex group: weights are written only where it is painted; elsewhere the old "
                    "weights stay. Empty: everywhere")


class FMAPS_PT_main(bpy.types.Panel):
    """The sidebar panel (N > FMaps): settings, operators, the active object's stored map and its C."""

    bl_label = "Functional Maps"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "FMaps"

    def draw(self, context):
        """The settings and operators, then the active object's stored map (verdict, reasons, age) and C."""
        layout = self.layout
        settings = context.scene.fmaps
        layout.prop(settings, "k")
        layout.prop(settings, "proxy_vertices")
        layout.prop(settings, "orientation")
        layout.prop(settings, "evaluated")
        row = layout.row(align=True)
        row.prop(settings, "precise")
        sub = row.row(align=True)
        sub.active = settings.precise
        sub.prop(settings, "k_precise", text="")
        layout.prop(settings, "write_confidence")
        layout.operator("object.fmaps_compute_map")
        row = layout.row(align=True)
        row.prop(settings, "refine_method", text="")
        row.operator("object.fmaps_refine_map")
        box = layout.box()
        box.prop(settings, "group_pattern")
        box.prop(settings, "transfer_method")
        box.prop(settings, "blend_mode")
        if settings.blend_mode != "replace":
            box.prop(settings, "mix_factor")
        box.prop(settings, "max_influences")
        box.prop(settings, "normalize")
        box.prop(settings, "deform_only")
        target = next((o for o in context.selected_objects if o is not context.active_object and o.type == "MESH"), None)
        if target is not None:
            box.prop_search(settings, "mask_group", target, "vertex_groups")
        else:
            box.prop(settings, "mask_group")
        box.prop(settings, "lock_handling")
        box.prop(settings, "allow_doubtful")
        box.operator("object.fmaps_transfer_vertex_groups")
        layout.operator("object.fmaps_transfer_coordinates")
        layout.operator("object.fmaps_transfer_segmentation")
        doubtful.draw_stored_map(layout, context.active_object)
        box = layout.box()
        box.operator("object.fmaps_preview_map")
        img = operators.preview_image(target) or operators.preview_image(context.active_object) or settings.preview_image
        if img is not None:
            box.template_icon(icon_value=img.preview_ensure().icon_id, scale=8.0)


classes = (FMAPS_PG_settings, *operators.classes, *doubtful.classes, FMAPS_PT_main)


def register():
    """Register the settings, operators and panel, and ``scene.fmaps``."""
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.fmaps = bpy.props.PointerProperty(type=FMAPS_PG_settings)


def unregister():
    """Remove what :func:`register` added."""
    del bpy.types.Scene.fmaps
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
