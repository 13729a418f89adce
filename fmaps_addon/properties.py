"""The operators' properties and their choices, in one place.

The operators (operators.py), the panel's settings (``scene.fmaps``) and the batch command (batch.py) take their
defaults and choices from here and from fmaps_core's declared options (``fc.matching.options.declared``), never
from copied literals.
"""

from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ._core import fc

_DECLARED = fc.matching.options.declared  # the defaults, ranges and choices of fmaps_core's options
_K, _PROXY, _ORIENTATION = _DECLARED("k"), _DECLARED("proxy_vertices"), _DECLARED("orientation")
_LABELS = {"preserving": "Keep Left/Right", "reversing": "Mirror", "any": "Any"}  # the panel's names
ORIENTATION_ITEMS = [(v, _LABELS.get(v, v.title()), doc[:1].upper() + doc[1:]) for v, doc in _ORIENTATION.choices.items()]
METHOD_ITEMS = [("barycentric", "Barycentric", "Source weights at each target vertex's point on a source triangle: "
                 "stays in [0, 1], keeps borders sharp (default)"),
                ("nearest", "Nearest", "Weights of the matched source vertex (point map only, fastest)"),
                ("spectral", "Spectral", "Weights through C, clipped to [0, 1]: smooth, blurs borders")]
BLEND_ITEMS = [("replace", "Replace", "Overwrite the transferred groups"),
               ("mix", "Mix", "Blend: (1 - factor) existing + factor transferred"),
               ("add", "Add", "Existing + factor transferred, clipped to 1")]
LOCK_ITEMS = [("skip", "Skip Locked", "Locked target vertex groups keep their weights (default)"),
              ("overwrite", "Overwrite", "Locked target vertex groups are replaced too (they stay locked)")]
REFINE_ITEMS = [("icp", "ICP", "Spectral ICP on the stored map (§6.2)"),
                ("zoomout", "ZoomOut", "ZoomOut from the leading 20x20 block back to full size")]


WRITE_CONFIDENCE = BoolProperty(
    name="Confidence Colours", default=False,
    description="Write the colour attribute fmaps_confidence on each target: red where the map is doubtful, "
                "green where it is confident")
PRECISE_SIZE = 150  # the size measured in docs/benchmarks.md (precision stage): 200 gives no more and costs more
PRECISE = BoolProperty(
    name="Precise Map", default=False,
    description="After the match, refine the map again on every vertex in larger bases (Precision Functions): "
                "part borders land more exactly between different bodies of one kind (two people; not two species). "
                f"Costs about 2.3x the time at {PRECISE_SIZE} on a 5,000-vertex pair. For a new map; a stored map "
                "made without it (or with another size) is computed again")
K_PRECISE = IntProperty(
    name="Precision Functions", default=PRECISE_SIZE, min=_K.ui[0] + 1, max=2 * _K.ui[1],
    description=f"Eigenfunctions per mesh of the precise map, above Eigenfunctions ({PRECISE_SIZE}: the measured "
                "best; more costs more and gives no more)")
ALLOW_DOUBTFUL = BoolProperty(
    name="Write Anyway", default=False,
    description="Write the weights even when a map's verdict is 'failed' (the shapes seem too unlike to match); "
                "doubtful maps are always written, with a warning")


def default(owner, name):
    """The default of the property ``name`` declared on the class ``owner`` (for the batch command)."""
    return owner.__annotations__[name].keywords["default"]


class MapProperties:
    """The settings of a new map, on every operator that may compute one."""

    k: IntProperty(name="Eigenfunctions", default=_K.default, min=_K.ui[0], max=_K.ui[1],
                   description="Laplace-Beltrami eigenfunctions per mesh, for a new map (a stored one keeps its own)")
    orientation: EnumProperty(name="Orientation", items=ORIENTATION_ITEMS, default=_ORIENTATION.default,
                              description="Which maps are wanted, for a new map")
    evaluated: BoolProperty(name="Shape Keys & Modifiers", default=False,
                            description="Use the meshes as shown (shape keys, deform modifiers)")
    proxy_vertices: IntProperty(name="Proxy Size", default=_PROXY.default, min=_PROXY.ui[0], max=_PROXY.ui[1],
                                description=f"Meshes above {_DECLARED('proxy_above').default:,} vertices are matched "
                                            "on proxies of about this many vertices, for a new map")
    precise: PRECISE
    k_precise: K_PRECISE
    write_confidence: WRITE_CONFIDENCE


def k_precise_option(precise, k_precise):
    """The core's ``k_precise`` from the toggle and the size: the size when on, None (no precision stage) when off."""
    return int(k_precise) if precise else None


class TransferProperties:
    """The settings of Transfer Vertex Groups (and of the batch command's --vertex-groups)."""

    group_pattern: StringProperty(name="Groups", default="*", description="Vertex groups to transfer (glob pattern, e.g. *.L)")
    deform_only: BoolProperty(name="Deform Bones Only", default=False,
                              description="Only groups named after a deform bone of the source's armature (Armature modifier)")
    transfer_method: EnumProperty(name="Method", items=METHOD_ITEMS, default="barycentric")
    max_influences: IntProperty(name="Max Influences", default=4, min=0, max=32,
                                description="Largest weights kept per vertex (0: all)")
    normalize: BoolProperty(name="Normalize", default=True, description="Scale each vertex's transferred weights to sum 1")
    blend_mode: EnumProperty(name="Mode", items=BLEND_ITEMS, default="replace")
    mix_factor: FloatProperty(name="Factor", default=0.5, min=0.0, max=1.0,
                              description="Share of the transferred weights in Mix and Add")
    lock_handling: EnumProperty(name="Locked Groups", items=LOCK_ITEMS, default="skip")
    mask_group: StringProperty(name="Target Mask", default="",
                               description="A target vertex group: weights are written only where it is painted "
                                           "(blended by its weight); elsewhere the old weights stay. Empty: everywhere")
    allow_doubtful: ALLOW_DOUBTFUL


TRANSFER_OPTIONS = ("group_pattern", "transfer_method", "max_influences", "normalize", "blend_mode", "mix_factor",
                    "lock_handling", "deform_only", "mask_group", "allow_doubtful")

__all__ = ["ALLOW_DOUBTFUL", "BLEND_ITEMS", "K_PRECISE", "LOCK_ITEMS", "METHOD_ITEMS", "ORIENTATION_ITEMS", "PRECISE",
           "PRECISE_SIZE", "REFINE_ITEMS", "TRANSFER_OPTIONS", "WRITE_CONFIDENCE",
           "MapProperties", "TransferProperties", "default", "k_precise_option"]
