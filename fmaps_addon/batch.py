"""Pipeline entry point: ``python -m fmaps_addon.batch scene.blend --source A --targets B C --vertex-groups
--out result.blend`` (with the bpy module, or ``blender -b --python-expr`` calling :func:`main`).

Opens the file, runs the headless actions for every target, saves to --out (never over the input unless
--out names it). One clear line and exit status 2 on bad input; nothing saved then.
"""

from __future__ import annotations

import argparse
import sys
import time


def _parser():
    from ._core import fc

    declared = fc.matching.options.declared
    p = argparse.ArgumentParser(prog="python -m fmaps_addon.batch", description=__doc__.splitlines()[0])
    p.add_argument("blend", help="input .blend file")
    p.add_argument("--source", required=True, help="name of the source mesh object")
    p.add_argument("--targets", nargs="+", required=True, help="names of the target mesh objects")
    p.add_argument("--vertex-groups", action="store_true", help="transfer all vertex groups of the source")
    p.add_argument("--method", choices=["barycentric", "nearest", "spectral"], default="barycentric",
                   help="how vertex groups move (default barycentric: see fmaps_addon.api.transfer_vertex_groups)")
    p.add_argument("--mode", choices=["replace", "mix", "add"], default="replace",
                   help="replace the target's groups [default], mix with them by --factor, or add --factor of the new")
    p.add_argument("--factor", type=float, default=0.5, help="share of the transferred weights in mix and add [0.5]")
    p.add_argument("--evaluated", action="store_true",
                   help="use the meshes with shape keys and deform modifiers applied (same vertex count only)")
    p.add_argument("--segmentation", nargs="?", const="", default=None, metavar="ATTRIBUTE",
                   help="transfer the source's segments (from this INT point attribute, or its vertex groups)")
    p.add_argument("--coordinates", action="store_true", help="write the coordinate colours (Figure 7)")
    p.add_argument("--k", type=int, default=declared("k").default)
    proxy, above = declared("proxy_vertices").default, declared("proxy_above").default
    p.add_argument("--proxy-vertices", type=int, default=proxy,
                   help=f"proxy size for meshes above {above:,} vertices [{proxy}]: fewer is faster, more is finer")
    p.add_argument("--out", required=True, help="output .blend file")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    import os

    import bpy

    from . import api
    from ._core import fc

    try:
        if not os.path.isfile(args.blend):
            raise api.AddonError(f"{args.blend}: no such file.")
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.blend))
        objects = bpy.data.objects
        missing = [n for n in [args.source, *args.targets] if n not in objects]
        if missing:
            raise api.AddonError(f"{args.blend}: no object named {', '.join(missing)}.")
        src = objects[args.source]
        for name in args.targets:
            t = time.perf_counter()
            tgt = objects[name]
            api.compute_map(src, tgt, k=args.k, evaluated=args.evaluated, proxy_vertices=args.proxy_vertices)
            done = ["map"]
            if args.vertex_groups:
                names = api.transfer_vertex_groups(src, tgt, k=args.k, method=args.method, mode=args.mode,
                                                   factor=args.factor, evaluated=args.evaluated)
                done.append(f"{len(names)} vertex groups")
            if args.segmentation is not None:
                labels = api.transfer_segmentation(src, tgt, attribute=args.segmentation or None, k=args.k,
                                                   evaluated=args.evaluated)
                done.append(f"{len(set(labels.tolist()))} segments")
            if args.coordinates:
                api.transfer_coordinates(src, tgt, k=args.k, evaluated=args.evaluated)
                done.append("coordinate colours")
            print(f"{args.source} -> {name}: {', '.join(done)} ({time.perf_counter() - t:.1f} s)")
        bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(args.out), copy=True)
    except fc.FmapsError as exc:
        print(f"fmaps batch: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
