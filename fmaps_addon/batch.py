"""Pipeline entry point.

``python -m fmaps_addon.batch scene.blend --source A --targets B C --vertex-groups --out result.blend`` (with the
bpy module, or ``blender -b --python-expr`` calling :func:`main`).

Opens the file, runs the operators' own all-or-nothing path (tasks.py: every target solved before any is
written) for every target, prints each target's verdict and saves to --out (never over the input unless
--out names it). Every path, object and option is checked before any solve: bad input is one
``fmaps batch: error:`` line and exit status 2, nothing saved. With --require-good a verdict other than
"good" is exit status 3, nothing saved.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

EXIT_BAD_INPUT = 2
EXIT_NOT_GOOD = 3
PROG = "fmaps batch"


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        """One line on stderr and exit status 2 (argparse's usage text left out)."""
        print(f"{PROG}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def _parser():
    from . import properties
    from ._core import fc

    declared = fc.matching.options.declared
    tp = properties.TransferProperties

    def choices(items):
        return [item[0] for item in items]

    def default(name):
        return properties.default(tp, name)

    p = _Parser(prog="python -m fmaps_addon.batch", description=__doc__.splitlines()[0])
    p.add_argument("blend", help="input .blend file")
    p.add_argument("--source", required=True, help="name of the source mesh object")
    p.add_argument("--targets", nargs="+", required=True, help="names of the target mesh objects")
    p.add_argument("--vertex-groups", action="store_true", help="transfer the source's vertex groups (see --groups)")
    p.add_argument("--groups", default=default("group_pattern"), metavar="PATTERN",
                   help=f"glob pattern of the vertex groups to transfer, e.g. '*.L' [{default('group_pattern')}]")
    p.add_argument("--method", choices=choices(properties.METHOD_ITEMS), default=default("transfer_method"),
                   help=f"how vertex groups move [{default('transfer_method')}]; see fmaps_addon.api.transfer_vertex_groups")
    p.add_argument("--max-influences", type=int, default=default("max_influences"),
                   help=f"largest weights kept per vertex, 0: all [{default('max_influences')}]")
    p.add_argument("--normalize", action=argparse.BooleanOptionalAction, default=default("normalize"),
                   help="scale each vertex's transferred weights to sum 1")
    p.add_argument("--mode", choices=choices(properties.BLEND_ITEMS), default=default("blend_mode"),
                   help=f"replace the target's groups, mix with them by --factor, or add --factor [{default('blend_mode')}]")
    p.add_argument("--factor", type=float, default=default("mix_factor"),
                   help=f"share of the transferred weights in mix and add [{default('mix_factor')}]")
    p.add_argument("--locked", choices=choices(properties.LOCK_ITEMS), default=default("lock_handling"),
                   help=f"locked target groups: skip them or overwrite them [{default('lock_handling')}]")
    p.add_argument("--allow-doubtful", action="store_true",
                   help="write vertex groups even through a map whose verdict is 'failed'")
    orientation = declared("orientation")
    p.add_argument("--orientation", choices=list(orientation.choices), default=orientation.default,
                   help=f"which maps are wanted [{orientation.default}]")
    p.add_argument("--evaluated", action="store_true",
                   help="use the meshes with shape keys and deform modifiers applied (same vertex count only)")
    p.add_argument("--segmentation", nargs="?", const="", default=None, metavar="ATTRIBUTE",
                   help="transfer the source's segments (from this INT point attribute, or the strongest vertex group "
                        "matching --groups per vertex)")
    p.add_argument("--coordinates", action="store_true", help="write the coordinate colours (Figure 7)")
    p.add_argument("--confidence", action="store_true", help="write the colour attribute fmaps_confidence on each target")
    p.add_argument("--k", type=int, default=declared("k").default)
    p.add_argument("--k-precise", type=int, default=declared("k_precise").default, metavar="N",
                   help=f"precise map: refine it again on every vertex in bases of N functions, above --k "
                        f"(e.g. {properties.PRECISE_SIZE}): part borders more exact between bodies of one kind, about "
                        f"2.3x the time at {properties.PRECISE_SIZE} [off]; a stored map made otherwise is computed again")
    proxy, above = declared("proxy_vertices").default, declared("proxy_above").default
    p.add_argument("--proxy-vertices", type=int, default=proxy,
                   help=f"proxy size for meshes above {above:,} vertices [{proxy}]: fewer is faster, more is finer")
    p.add_argument("--require-good", action="store_true",
                   help=f"exit status {EXIT_NOT_GOOD} and nothing saved when any target's verdict is not good")
    p.add_argument("--out", required=True, help="output .blend file")
    return p


def _check_paths(args, error):
    """The input file and the --out folder, before Blender opens anything."""
    if not args.blend.lower().endswith(".blend"):
        error(f"{args.blend}: not a .blend file.")
    if not os.path.isfile(args.blend):
        error(f"{args.blend}: no such file.")
    with open(args.blend, "rb") as f:
        magic = f.read(7)
    if magic != b"BLENDER" and magic[:2] != b"\x1f\x8b" and magic[:4] != b"\x28\xb5\x2f\xfd":
        error(f"{args.blend}: not a .blend file (it does not start as one).")
    if not args.out.lower().endswith(".blend"):
        error(f"--out {args.out}: the output must be a .blend file.")
    folder = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(folder):
        error(f"--out {args.out}: no folder {folder}.")
    if not os.access(folder, os.W_OK):
        error(f"--out {args.out}: the folder {folder} cannot be written to.")


def _check_objects(args, objects, error):
    """Every named object exists, is a mesh and appears once; the source is not a target."""
    from . import api
    from ._core import fc

    missing = [n for n in [args.source, *args.targets] if n not in objects]
    if missing:
        error(f"{args.blend}: no object named {', '.join(missing)}.")
    if args.source in args.targets:
        error(f"{args.source}: the source cannot be its own target.")
    twice = sorted({n for n in args.targets if args.targets.count(n) > 1})
    if twice:
        error(f"{', '.join(twice)}: named more than once in --targets.")
    for name in [args.source, *args.targets]:
        try:
            api.check_mesh_object(objects[name])
        except fc.FmapsError as exc:
            error(str(exc))


def _options(args):
    return {"k": args.k, "k_precise": args.k_precise, "orientation": args.orientation, "evaluated": args.evaluated,
            "proxy_vertices": args.proxy_vertices, "write_confidence": args.confidence,
            "group_pattern": args.groups, "transfer_method": args.method, "max_influences": args.max_influences,
            "normalize": args.normalize, "blend_mode": args.mode, "mix_factor": args.factor,
            "lock_handling": args.locked, "allow_doubtful": args.allow_doubtful,
            "segment_attribute": args.segmentation or None}


def main(argv=None) -> int:
    """Run the batch command; returns the exit status (0, 2 bad input, 3 a verdict not good with --require-good)."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)

        def error(message):
            parser.error(message)

        _check_paths(args, error)
        return _run(args, error)
    except SystemExit as exc:
        return int(exc.code or 0) if isinstance(exc.code, int) else EXIT_BAD_INPUT


def _run(args, error):
    import bpy

    from . import quality, tasks
    from ._core import fc

    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.blend))
    except RuntimeError as exc:
        error(f"{args.blend}: Blender cannot open it ({str(exc).strip().splitlines()[-1]}).")
    objects = bpy.data.objects
    _check_objects(args, objects, error)
    src, targets = objects[args.source], [objects[n] for n in args.targets]
    kinds = [k for k, on in (("vertex_groups", args.vertex_groups), ("segmentation", args.segmentation is not None),
                             ("coordinates", args.coordinates)) if on] or ["compute"]
    options = _options(args)
    t = time.perf_counter()
    try:
        for kind in kinds:  # every cheap check of every kind before any solve
            tasks.check(kind, src, targets, options)
        verdicts = {}
        for kind in kinds:
            work = tasks.read(kind, src, targets, options)  # after the first kind the stored maps are used
            results = tasks.solve(work)
            for name, m in tasks.used_maps(work, results):
                verdicts[name] = quality.verdict(m)
            if args.require_good and any(v != "good" for v, _ in verdicts.values()):
                break
            for level, text in tasks.write(work, results, verify=False):
                print(f"{level}: {text}" if level != "INFO" else f"{args.source} -> {text}")
    except fc.FmapsError as exc:
        error(str(exc))
    for name, (v, reasons) in verdicts.items():
        print(f"{args.source} -> {name}: verdict {v}" + (f" ({'; '.join(reasons)})" if reasons else ""))
    if args.require_good and any(v != "good" for v, _ in verdicts.values()):
        bad = ", ".join(n for n, (v, _) in verdicts.items() if v != "good")
        print(f"{PROG}: not good: {bad}; nothing was saved (--require-good).", file=sys.stderr)
        return EXIT_NOT_GOOD
    bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(args.out), copy=True)
    print(f"wrote {args.out} ({time.perf_counter() - t:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
