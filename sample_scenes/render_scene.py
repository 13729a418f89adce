"""Render the transferred sample scene with Workbench and compare the add-on with Blender's Data Transfer.

    python sample_scenes/render_scene.py demo_out/result.blend --out demo_out

Three rows of the same three characters, each coloured by its skin weights (each bone's colour weighted by
its weight on the vertex): the source's weights (on the targets: the source's weights at the true
corresponding vertex, what a perfect transfer gives), the fmaps result (the batch command's), and Data
Transfer's (``bpy.ops.object.data_transfer``, vertex groups by nearest face interpolated, on copies of the
targets laid over the source as an artist would: it works by proximity). In the last two rows, red marks the
vertices with less than 80% of their weight on the right part (``WRONG_BELOW``). Writes ``scene.png``: the
Workbench renders composed with matplotlib, with the agreement figures written under each target.

Agreement: the share of each target vertex's weight on the right body part, averaged over the target's
vertices. Skin weights are soft (a vertex near the shoulder is part arm, part spine), so the right part of
each bone's weight is where the source has that bone's weight at the true corresponding vertex: the share
is sum over bones of min(w, w_true), 100% when the weights are the true ones; with one weight-1 group per
part it is the share of the weight on the true part (``correct_share``). Also printed: Data Transfer with
the characters where they stand, side by side, and how many segment labels are right.
"""

from __future__ import annotations

import argparse
import colorsys
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))

from characters import BONES  # noqa: E402
from make_scene import SEGMENT_ATTRIBUTE, SOURCE, TRUTH_ATTRIBUTE  # noqa: E402

GROUP_COLOR_ATTRIBUTE = "demo_group_color"
WRONG_COLOUR = (0.85, 0.05, 0.05)
WRONG_BELOW = 0.8
ROWS = (("truth", "Source weights (on the targets: at the true corresponding vertex)"),
        ("fmaps", "fmaps (python -m fmaps_addon.batch); red: under 80% of the weight on the right part"),
        ("datatransfer", "Blender Data Transfer (nearest face interpolated, targets laid over the source); red: as above"))


def bone_colours():
    return np.array([colorsys.hsv_to_rgb((0.618034 * (j + 1)) % 1.0, 0.65, 0.95) for j in range(len(BONES))])


def correct_share(weights, part):
    """Mean over vertices of the share of each vertex's weight on its true ``part`` (no weight counts 0)."""
    w = np.asarray(weights, float)
    total = w.sum(axis=1)
    on_part = w[np.arange(len(w)), part]
    return float(np.mean(np.divide(on_part, total, out=np.zeros_like(total), where=total > 0)))


def overlap(target_weights, true_weights):
    """Mean over target vertices of sum_b min(w_b, w_true_b): the share of the weight where it should be."""
    return float(np.minimum(target_weights, true_weights).sum(axis=1).mean())


def data_transfer(bpy, src, tgt, laid_over=True):
    """Data Transfer of every vertex group, nearest face interpolated, onto a copy of ``tgt``: laid over ``src``
    (same world matrix) or where ``tgt`` stands; the copy is returned where ``tgt`` stands."""
    copy = tgt.copy()
    copy.data = tgt.data.copy()
    copy.name = tgt.name + ("_DataTransfer" if laid_over else "_DataTransfer_in_place")
    copy.vertex_groups.clear()
    bpy.context.scene.collection.objects.link(copy)
    copy.matrix_world = (src if laid_over else tgt).matrix_world.copy()
    bpy.context.view_layer.update()
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    src.select_set(True)
    copy.select_set(True)
    bpy.context.view_layer.objects.active = src
    r = bpy.ops.object.data_transfer(data_type="VGROUP_WEIGHTS", vert_mapping="POLYINTERP_NEAREST",
                                     layers_select_src="ALL", layers_select_dst="NAME", use_create=True,
                                     mix_mode="REPLACE")
    assert r == {"FINISHED"}, r
    copy.matrix_world = tgt.matrix_world.copy()
    return copy


def _weights(mesh_io, obj):
    names = [b for b in BONES if b in obj.vertex_groups]
    full = np.zeros((len(obj.data.vertices), len(BONES)))
    full[:, [BONES.index(b) for b in names]] = mesh_io.read_vertex_groups(obj, names)
    return full


def _camera(bpy, objects):
    lo = np.min([np.array(o.matrix_world) @ np.r_[np.array(o.bound_box).min(axis=0), 1] for o in objects], axis=0)[:3]
    hi = np.max([np.array(o.matrix_world) @ np.r_[np.array(o.bound_box).max(axis=0), 1] for o in objects], axis=0)[:3]
    cam = bpy.data.objects.new("DemoCamera", bpy.data.cameras.new("DemoCamera"))
    bpy.context.scene.collection.objects.link(cam)
    cam.data.type = "ORTHO"
    res = bpy.context.scene.render
    aspect = res.resolution_x / res.resolution_y
    cam.data.ortho_scale = 1.08 * max(hi[0] - lo[0], (hi[2] - lo[2]) * aspect)
    centre = (lo + hi) / 2
    cam.location = (centre[0], lo[1] - 10.0, centre[2])  # in front (-Y), looking at the faces
    cam.rotation_euler = (np.pi / 2, 0.0, 0.0)
    bpy.context.scene.camera = cam
    return cam


def render(blend, out_dir, resolution=(1200, 560)):
    import bpy

    from fmaps_addon import api, mesh_io

    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(blend))
    src = bpy.data.objects[SOURCE]
    targets = [o for o in bpy.data.objects if o.type == "MESH" and TRUTH_ATTRIBUTE in o.data.attributes]
    labels = mesh_io.read_int_attribute(src.data, SEGMENT_ATTRIBUTE)
    source_weights = mesh_io.read_vertex_groups(src, BONES)
    colours = bone_colours()
    scores, shown = {}, {}
    for tgt in targets:
        truth = mesh_io.read_int_attribute(tgt.data, TRUTH_ATTRIBUTE)
        dt = data_transfer(bpy, src, tgt)
        in_place = data_transfer(bpy, src, tgt, laid_over=False)
        w = {"truth": source_weights[truth], "fmaps": _weights(mesh_io, tgt), "datatransfer": _weights(mesh_io, dt)}
        seg = mesh_io.read_int_attribute(tgt.data, api.SEGMENT_ATTRIBUTE)
        scores[tgt.name] = {
            "fmaps": overlap(w["fmaps"], w["truth"]),
            "datatransfer": overlap(w["datatransfer"], w["truth"]),
            "datatransfer in place": overlap(_weights(mesh_io, in_place), w["truth"]),
            "segments": None if seg is None else float(np.mean(seg == labels[truth])),
        }
        in_place.hide_render = True
        shown[tgt.name] = (tgt, dt, w)
        for row, _ in ROWS:
            rgb = w[row] @ colours + 0.5 * (1 - w[row].sum(axis=1, keepdims=True))  # no weight: grey
            if row != "truth":  # red where less than WRONG_BELOW of the vertex's weight is on the right part
                rgb[np.minimum(w[row], w["truth"]).sum(axis=1) < WRONG_BELOW] = WRONG_COLOUR
            mesh_io.write_color_attribute(tgt.data, f"{GROUP_COLOR_ATTRIBUTE}_{row}", rgb)
        dt.hide_render = True
    rgb = source_weights @ colours
    mesh_io.write_color_attribute(src.data, GROUP_COLOR_ATTRIBUTE, rgb)
    src.data.color_attributes.active_color = src.data.color_attributes[GROUP_COLOR_ATTRIBUTE]
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.film_transparent = True
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "VERTEX"
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.image_settings.file_format = "PNG"
    bpy.context.view_layer.update()
    cam = _camera(bpy, [src] + targets)
    frames = {}
    for row, _ in ROWS:
        for tgt in targets:
            tgt.data.color_attributes.active_color = tgt.data.color_attributes[f"{GROUP_COLOR_ATTRIBUTE}_{row}"]
        scene.render.filepath = os.path.join(os.path.abspath(out_dir), f"scene_{row}.png")
        bpy.ops.render.render(write_still=True)
        frames[row] = scene.render.filepath
    # Where each character stands in the picture (its centre's x, as a fraction of the width).
    half = cam.data.ortho_scale / 2
    where = {o.name: (o.matrix_world.translation.x - cam.location.x + half) / (2 * half) for o in [src] + targets}
    path = compose(frames, scores, where, os.path.join(os.path.abspath(out_dir), "scene.png"))
    return scores, [path] + list(frames.values())


def compose(frames, scores, where, path):
    """One picture of the three rows, with titles and the agreement figures under each target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    images = {row: plt.imread(frames[row]) for row, _ in ROWS}
    h, w = images[ROWS[0][0]].shape[:2]
    fig = plt.figure(figsize=(w / 100, 3 * (h / 100 + 0.5) + 0.3), dpi=100)
    n = len(ROWS)
    for i, (row, title) in enumerate(ROWS):
        ax = fig.add_axes([0, 1 - (i + 1) / n, 1, 1 / n - 0.02])
        im = images[row]
        ax.imshow(im[..., :3] * im[..., 3:] + (1 - im[..., 3:]) if im.shape[2] == 4 else im)  # on white
        ax.set_axis_off()
        ax.set_title(title, fontsize=13, loc="left", x=0.01)
        ax.text(where[SOURCE] * w, h - 10, f"{SOURCE} (source, rigged)", ha="center", va="bottom", fontsize=11)
        for name, s in scores.items():
            text = name if row == "truth" else f"{name}: {100 * s[row]:.1f}%\nof the weight on the right part"
            ax.text(where[name] * w, h - 10, text, ha="center", va="bottom", fontsize=11,
                    color="black" if row == "truth" else ("#1a7f37" if s[row] >= 0.9 else "#b42318"),
                    bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none", "pad": 1})
    fig.savefig(path, dpi=100)
    plt.close(fig)
    from PIL import Image  # matplotlib's own dependency

    # 256 colours: the same picture at a third of the size (smooth shading, few hues)
    Image.open(path).convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("blend")
    ap.add_argument("--out", default="demo_out")
    args = ap.parse_args(argv)
    scores, written = render(args.blend, args.out)
    for name, s in scores.items():
        extra = "" if s["segments"] is None else f"; segments right on {100 * s['segments']:.1f}% of vertices"
        print(f"{SOURCE} -> {name}: weight on the right body part: fmaps {100 * s['fmaps']:.1f}%, Data Transfer "
              f"{100 * s['datatransfer']:.1f}% laid over the source ({100 * s['datatransfer in place']:.1f}% with "
              f"the characters where they stand){extra}")
    print("wrote " + ", ".join(written))


if __name__ == "__main__":
    main()
