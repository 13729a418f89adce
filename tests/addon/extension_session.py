"""A fresh bpy session for test_extension.py: install the extension zip, enable it, run its operators.

``python extension_session.py EXTENSION.zip PAIR.npz OUT.json``. scipy, trimesh, fmaps_core and fmaps_addon
of the development environment are hidden first, so everything the add-on runs on must come from the zip
(the bundled wheels and the vendored fmaps_core). Results go to OUT.json for the test to check.
"""

import importlib.machinery
import importlib.util
import json
import os
import site
import sys
from pathlib import Path

VENV_SITE = {os.path.realpath(p) for p in site.getsitepackages()}


class HideDevelopmentCopies:
    """scipy/trimesh only from outside the venv's site-packages; no top-level fmaps_core/fmaps_addon."""

    @staticmethod
    def find_spec(name, path=None, target=None):
        if path is not None or name not in {"scipy", "trimesh", "fmaps_core", "fmaps_addon"}:
            return None
        search = [p for p in sys.path if os.path.realpath(p or ".") not in VENV_SITE]
        spec = None if name.startswith("fmaps") else importlib.machinery.PathFinder.find_spec(name, search)
        if spec is None:
            raise ModuleNotFoundError(f"{name} is hidden from the extension session", name=name)
        return spec


sys.meta_path.insert(0, HideDevelopmentCopies)

import bpy  # noqa: E402
import numpy as np  # noqa: E402

zip_path, pair_path, out_path = sys.argv[1:4]
bpy.ops.wm.read_factory_settings(use_empty=True)
installed = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
package = "bl_ext.user_default.fmaps"
pair = np.load(pair_path)


def mesh_object(name, v, f):
    me = bpy.data.meshes.new(name)
    me.from_pydata(v.tolist(), [], f.tolist())
    me.update()
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    return obj


src = mesh_object("Source", pair["source_v"], pair["source_f"])
tgt = mesh_object("Target", pair["target_v"], pair["target_f"])
tgt.rotation_euler, tgt.location = (0.3, -0.2, 1.1), (3.0, 0.0, 1.0)
names = [str(n) for n in pair["group_names"]]
for j, name in enumerate(names):
    w = pair["weights"][:, j]
    vg = src.vertex_groups.new(name=name)
    for i in np.flatnonzero(w > 0):
        vg.add([int(i)], float(w[i]), "REPLACE")
bpy.context.view_layer.update()
for o in (tgt, src):
    o.select_set(True)
bpy.context.view_layer.objects.active = src
bpy.context.scene.fmaps.k = int(pair["k"])

results = {"install": sorted(installed), "operators": sorted(n for n in dir(bpy.ops.object) if n.startswith("fmaps_"))}
results["compute_map"] = sorted(bpy.ops.object.fmaps_compute_map())
results["transfer_vertex_groups"] = sorted(bpy.ops.object.fmaps_transfer_vertex_groups())
api = sys.modules[f"{package}.api"]
T = np.empty(len(tgt.data.vertices), dtype=np.int32)
tgt.data.attributes[api.POINT_MAP_ATTRIBUTE].data.foreach_get("value", T)
weights = np.zeros((len(tgt.data.vertices), len(names)))
for v in tgt.data.vertices:
    for g in v.groups:
        weights[v.index, names.index(tgt.vertex_groups[g.group].name)] = g.weight
scipy_site = Path(sys.modules["scipy"].__file__).parents[1]
results.update(
    # Python tags of each scipy wheel Blender unpacked (one list per scipy-*.dist-info).
    scipy_wheel_tags=[sorted({line.split()[1].split("-")[0] for line in wheel.read_text().splitlines()
                              if line.startswith("Tag:")}) for wheel in scipy_site.glob("scipy-*.dist-info/WHEEL")],
    enabled=package in bpy.context.preferences.addons,
    extensions_dir=bpy.utils.user_resource("EXTENSIONS"),
    files={m: getattr(sys.modules.get(m), "__file__", None) for m in ("scipy", f"{package}.fmaps_core")},
    trimesh=importlib.util.find_spec("trimesh").origin,
    core_is_vendored=api.fc is sys.modules[f"{package}.fmaps_core"],
    top_level_core="fmaps_core" in sys.modules,
    point_map_type=tgt.data.attributes[api.POINT_MAP_ATTRIBUTE].data_type,
    record=json.loads(tgt[api.MAP_KEY]),
    target_to_source=T.tolist(),
    weights=weights.tolist(),
    bases_cache=api.basis_cache_dir(),
    extension_user_dir=bpy.utils.extension_path_user(package),
)
results["bases_cached"] = sorted(p.name for p in Path(results["bases_cache"]).glob("*.npz"))
with open(out_path, "w") as fh:
    json.dump(results, fh)
