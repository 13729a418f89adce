"""The add-on against Blender's Data Transfer on posed pairs with known correspondence, and the cost of the
Blender layer against the solve on a 50k-vertex pair.

    python benchmarks/data_transfer.py [--data ../shared/data] [--out bench_out] [--skip-overhead]

Accuracy: the source carries one vertex group per body part (weight 1 inside, from a segmentation); after a
transfer, each target vertex's score is the share of its weight on the part of its true source vertex;
the figure is the mean over target vertices (1.0 = every weight on the right part). Methods: the add-on
(barycentric, nearest, spectral), Data Transfer with POLYINTERP_NEAREST and NEAREST (3D proximity, objects
where they are: the meshes overlap, as Data Transfer needs). Pairs: the generated characters (sample_scenes)
and FAUST poses (research data, read from --data, nothing derived is written but figures). FAUST is
segmented by the nearest of a few body-part seeds (farthest-point samples of the source).

Overhead: mesh read, vertex-group read and write, attribute writes (all that the add-on does in Blender)
against fmaps_core.match on the same pair, and the former per-vertex Python loop read for comparison.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "sample_scenes"))
from render_scene import correct_share  # noqa: E402

FAUST_PAIRS = [("faust", "tr_reg_000", "faust", "tr_reg_001"),  # same subject, another pose
               ("faust", "tr_reg_003", "faust", "tr_reg_017"),  # another subject and pose
               ("faust", "tr_reg_012", "faust", "tr_reg_025"),
               ("faust", "tr_reg_000", "faust_lps8k", "tr_reg_011")]  # other connectivity (first 6890 scored)
N_SEEDS = 10
N_LANDMARKS = 5


def farthest_points(vertices, n, start=0):
    """n vertex indices spread over the shape (Euclidean farthest-point sampling, deterministic)."""
    chosen = [start]
    d = np.linalg.norm(vertices - vertices[start], axis=1)
    for _ in range(n - 1):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(vertices - vertices[chosen[-1]], axis=1))
    return np.array(chosen)


def generated_pairs():
    from characters import make_character, true_map
    from make_scene import CHARACTERS, SOURCE
    from scipy.spatial import cKDTree

    n, props, pose, seed, _ = CHARACTERS[SOURCE]
    vs, fs, ps, _, ws = make_character(n, props, pose, seed)
    labels = ws.argmax(axis=1)
    for name, (n, props, pose, seed, _) in CHARACTERS.items():
        if name != SOURCE:
            vt, ft, pt, _, _ = make_character(n, props, pose, seed)
            partner = cKDTree(pt).query(ps)[1]  # source vertex -> target vertex at the same point
            yield (f"generated {SOURCE} -> {name} ({props}, {pose})", (vs, fs), (vt, ft), labels, true_map(pt, ps),
                   partner)


def faust_pairs(data):
    import fmaps_core as fc

    for sd, sn, td, tn in FAUST_PAIRS:
        src = fc.Mesh.load(os.path.join(data, sd, sn + ".off"))
        tgt = fc.Mesh.load(os.path.join(data, td, tn + ".off"))
        seeds = farthest_points(src.vertices, N_SEEDS)
        labels = np.argmin(np.linalg.norm(src.vertices[:, None] - src.vertices[seeds][None], axis=2), axis=1)
        scored = np.arange(min(tgt.n_vertices, 6890))  # lps8k: only the first 6890 have a partner
        yield (f"FAUST {sn} -> {td}/{tn}", (src.vertices, src.faces), (tgt.vertices, tgt.faces), labels,
               scored, np.arange(src.n_vertices))


def _data_transfer(bpy, src, tgt, mapping):
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    src.select_set(True)
    tgt.select_set(True)
    bpy.context.view_layer.objects.active = src
    r = bpy.ops.object.data_transfer(data_type="VGROUP_WEIGHTS", vert_mapping=mapping, layers_select_src="ALL",
                                     layers_select_dst="NAME", use_create=True, mix_mode="REPLACE")
    assert r == {"FINISHED"}, r


def accuracy(pairs, k):
    import bpy

    from fmaps_addon import api, mesh_io

    rows = []
    for label, (vs, fs), (vt, ft), labels, truth, partner in pairs:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        src = mesh_io.new_mesh_object("Source", vs, fs)
        parts = [f"part{j:02d}" for j in range(labels.max() + 1)]
        mesh_io.write_vertex_groups(src, {p: (labels == j).astype(float) for j, p in enumerate(parts)})
        # True part of each scored target vertex: the part of its true source vertex (FAUST: same index).
        if len(truth) == len(vt):
            scored, want = np.arange(len(vt)), labels[truth]
        else:
            scored, want = truth, labels[truth]
        row = {"pair": label, "source_vertices": len(vs), "target_vertices": len(vt)}
        t = time.perf_counter()
        for method in ("barycentric", "nearest", "spectral"):
            tgt = mesh_io.new_mesh_object(f"Target_{method}", vt, ft)
            if method != "barycentric":  # reuse the map computed for the first method
                tgt[api.MAP_KEY] = bpy.data.objects["Target_barycentric"][api.MAP_KEY]
                mesh_io.write_int_attribute(tgt.data, api.POINT_MAP_ATTRIBUTE,
                                            api.stored_point_map(src, bpy.data.objects["Target_barycentric"]))
            api.transfer_vertex_groups(src, tgt, k=k, method=method, max_influences=4)
            w = mesh_io.read_vertex_groups(tgt, parts)
            row[f"fmaps {method}"] = correct_share(w[scored], want)
            if method == "barycentric":
                row["fmaps seconds"] = time.perf_counter() - t
        # The hint workflow: one vertex per extremity painted as fmaps:* groups on both meshes (landmarks).
        tgt = mesh_io.new_mesh_object("Target_landmarks", vt, ft)
        for j, s in enumerate(farthest_points(vs, N_LANDMARKS)):
            src.vertex_groups.new(name=f"fmaps:point{j}").add([int(s)], 1.0, "REPLACE")
            tgt.vertex_groups.new(name=f"fmaps:point{j}").add([int(partner[s])], 1.0, "REPLACE")
        api.transfer_vertex_groups(src, tgt, names=parts, k=k, method="barycentric", max_influences=4)
        row[f"fmaps barycentric + {N_LANDMARKS} landmarks"] = correct_share(mesh_io.read_vertex_groups(tgt, parts)[scored], want)
        for mapping in ("POLYINTERP_NEAREST", "NEAREST"):
            tgt = mesh_io.new_mesh_object(f"Target_{mapping}", vt, ft)
            t = time.perf_counter()
            _data_transfer(bpy, src, tgt, mapping)
            row[f"Data Transfer {mapping} seconds"] = time.perf_counter() - t
            w = mesh_io.read_vertex_groups(tgt, parts)
            row[f"Data Transfer {mapping}"] = correct_share(w[scored], want)
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def _loop_read(obj, names):
    """The former per-vertex reader, for comparison."""
    out = np.zeros((len(obj.data.vertices), len(names)))
    col = {obj.vertex_groups[n].index: j for j, n in enumerate(names)}
    for v in obj.data.vertices:
        for g in v.groups:
            j = col.get(g.group)
            if j is not None:
                out[v.index, j] = g.weight
    return out


def overhead(n_source, n_target, k, repeats=3):
    """Blender-layer seconds (median of repeats) against the solve on one pair of about n vertices."""
    import bpy
    from characters import BONES, make_character

    import fmaps_core as fc
    from fmaps_addon import mesh_io, store

    bpy.ops.wm.read_factory_settings(use_empty=True)
    vs, fs, _, _, ws = make_character(n_source, "stocky", "rest", 1)
    vt, ft, _, _, _ = make_character(n_target, "lanky", "wave", 2)
    src, tgt = mesh_io.new_mesh_object("Source", vs, fs), mesh_io.new_mesh_object("Target", vt, ft)
    groups = {b: ws[:, j] for j, b in enumerate(BONES)}
    mesh_io.write_vertex_groups(src, groups)
    med = {}

    def timed(name, fn):
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t)
        med[name] = float(np.median(times))
        return out

    geo = timed("mesh read (both meshes, world space, triangles)",
                lambda: (mesh_io.object_geometry(src), mesh_io.object_geometry(tgt)))
    w = timed("vertex-group read (6 groups, bulk)", lambda: mesh_io.read_vertex_groups(src, list(BONES)))
    loop = timed("vertex-group read (6 groups, per-vertex loop, former)", lambda: _loop_read(src, list(BONES)))
    assert np.allclose(w, loop, atol=1e-6)
    t = time.perf_counter()
    m = fc.match(fc.Mesh(*geo[0]), fc.Mesh(*geo[1]), k=k)
    med["solve (fmaps_core.match)"] = time.perf_counter() - t
    weights = fc.maps.weights
    bary = weights.barycentric_points(m.C, m.source_basis, m.target_basis, m.target_to_source, fs)
    moved = weights.limit_and_normalize(weights.pull_back_barycentric(w, *bary))
    timed("map write (stored Match record + INT point map)", lambda: store.write_match(tgt, m))
    timed("vertex-group write (6 groups, bulk)",
          lambda: mesh_io.write_vertex_groups(tgt, {b: moved[:, j] for j, b in enumerate(BONES)}))
    timed("colour attribute write", lambda: mesh_io.write_color_attribute(tgt.data, "c", moved[:, :3]))
    timed("geometry hash (stored-map check, both meshes)",
          lambda: (fc.Mesh(*geo[0]).geometry_hash(), fc.Mesh(*geo[1]).geometry_hash()))
    layer = sum(v for kk, v in med.items() if not kk.startswith("solve") and "former" not in kk)
    return {"source_vertices": len(vs), "target_vertices": len(vt), "seconds": med,
            "blender_layer_seconds": layer, "ratio": layer / med["solve (fmaps_core.match)"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out"))
    ap.add_argument("--k", type=int, default=100)
    ap.add_argument("--skip-faust", action="store_true")
    ap.add_argument("--skip-overhead", action="store_true")
    ap.add_argument("--skip-accuracy", action="store_true")
    ap.add_argument("--overhead-vertices", type=int, nargs=2, default=(50000, 52000))
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    pairs = [] if args.skip_accuracy else list(generated_pairs())
    if not (args.skip_faust or args.skip_accuracy):
        pairs += list(faust_pairs(args.data))
    result = {"accuracy": accuracy(pairs, args.k)}
    if not args.skip_overhead:
        result["overhead"] = overhead(*args.overhead_vertices, args.k)
        print(json.dumps(result["overhead"], indent=1), flush=True)
    with open(os.path.join(args.out, "data_transfer.json"), "w") as fh:
        json.dump(result, fh, indent=1)
    if not pairs:
        return
    methods = [kk for kk in result["accuracy"][0] if kk.startswith(("fmaps ", "Data Transfer")) and "seconds" not in kk]
    print("\n| pair | " + " | ".join(methods) + " |\n|---|" + "---|" * len(methods))
    for r in result["accuracy"]:
        print(f"| {r['pair']} | " + " | ".join(f"{100 * r[m]:.1f}%" for m in methods) + " |")


if __name__ == "__main__":
    main()
