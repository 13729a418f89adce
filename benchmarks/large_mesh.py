"""Large meshes: time, peak memory and accuracy of `fmaps_core.match` on subdivided FAUST pairs (proxy path)
against the full-resolution result on the original 6890-vertex shapes.

Midpoint subdivision (trimesh) keeps the original vertices first and the surface unchanged, so target vertex
i < 6890 still corresponds to source vertex i. A matched source vertex is scored at its nearest original
vertex: geodesic distance on the original source to the true vertex, / sqrt(area), x100, mean over the 6890
original target vertices. Every case runs in a fresh process, so the peak memory (ru_maxrss) is its own.

    python benchmarks/large_mesh.py --data ../shared/data [--pairs 12:25,0:5,L12:25] [--levels 2,3] [--direct-levels 2]

Two references: the match on the original meshes (x0), and at the --direct-levels the direct match on the
same large meshes without a proxy (proxy_above=None: minutes per pair, so not at every level).

Two FAUST meshes have the same connectivity, and so do their subdivisions: match() then gives both one proxy
("proxy, one for both"), and at the --separate-levels the pair is also matched with a proxy of each mesh
(proxy_shared=False, "proxy, one each"), the path of two meshes that do not share their faces. A pair
"L12:25" takes the source from faust_lps8k (remeshed, 8000 vertices): other connectivity, so one proxy each.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load(data, i, levels, folder="faust"):
    import trimesh

    import fmaps_core as fc

    m = fc.Mesh.load(os.path.join(data, folder, f"tr_reg_{i:03d}.off"))
    v, f = m.vertices, m.faces
    for _ in range(levels):
        v, f = trimesh.remesh.subdivide(v, f)
    return m, fc.Mesh(v, f, name=f"faust{i:03d}x{levels}")


def how(r):
    """How a case was matched, as the table says it."""
    if r["levels"] == 0:
        return "original"
    if not r["proxy"]:
        return "direct"
    return "proxy, one for both" if r["proxy"].get("shared") else "proxy, one each"


def child(args):
    from scipy.spatial import cKDTree

    import fmaps_core as fc

    a, b = args.pair.split(":")
    lps = a.startswith("L")  # an LPS source (other connectivity): its first 6890 vertices are FAUST's
    a, b = int(a.lstrip("L")), int(b)
    t = time.perf_counter()
    src0, src = load(args.data, a, args.levels, "faust_lps8k" if lps else "faust")
    tgt0, tgt = load(args.data, b, args.levels)
    t_load = time.perf_counter() - t
    t = time.perf_counter()
    options = {} if args.proxy_vertices is None else {"proxy_vertices": args.proxy_vertices}
    if args.direct:
        options = {"proxy_above": None}
    if args.separate:
        options["proxy_shared"] = False
    m = fc.match(src, tgt, **options)
    t_match = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # MiB (Linux reports KiB)
    pred = m.target_to_source[: tgt0.n_vertices]
    pred0 = cKDTree(src0.vertices).query(src.vertices[pred])[1]
    err = fc.geodesic_errors(src0, pred0, np.arange(tgt0.n_vertices)) * 100
    print(json.dumps({
        "pair": args.pair, "levels": args.levels, "direct": args.direct, "separate": args.separate,
        "vertices": [src.n_vertices, tgt.n_vertices],
        "load_s": t_load, "match_s": t_match, "peak_mib": peak, "mean_error": float(err.mean()),
        "median_error": float(np.median(err)), "proxy": m.info.get("proxy"), "timings": m.timings,
    }))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out"))
    ap.add_argument("--pairs", default="12:25,0:5,21:28,L12:25,L0:5,L21:28")
    ap.add_argument("--levels", default="2,3", help="subdivision levels: 2 gives 110k vertices, 3 gives 441k")
    ap.add_argument("--proxy-vertices", type=int, default=None)
    ap.add_argument("--direct-levels", default="2", help="levels also matched directly, without a proxy ('' for none)")
    ap.add_argument("--separate-levels", default="2", help="levels at which pairs of the same connectivity are also matched "
                    "with a proxy of each mesh ('' for none)")
    ap.add_argument("--reuse", default=None,
                    help="large_mesh.json of an earlier run: its cases of the pairs run are taken from it, "
                    "not rerun (direct matches take minutes each and are deterministic); proxy cases of a run "
                    "from before proxies could be shared are not")
    ap.add_argument("--direct", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--separate", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--pair", help=argparse.SUPPRESS)
    ap.add_argument("--level", dest="levels_one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        args.levels = args.levels_one
        return child(args)
    os.makedirs(args.out, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    rows = []
    earlier = []
    if args.reuse:
        with open(args.reuse) as fh:
            earlier = [dict(r, separate=r.get("separate", False)) for r in json.load(fh)
                       if not (r["proxy"] and "separate" not in r)]  # those proxies were one each, not recorded
    def levels(text):
        return [int(x) for x in text.split(",") if x]

    def case(r):
        return r["levels"], r["direct"], r["separate"]

    for pair in args.pairs.split(","):
        cases = [(0, False, False)] + [(x, False, False) for x in levels(args.levels)]
        if not pair.startswith("L"):  # an LPS source has other faces: its proxies are one each anyway
            cases += [(x, False, True) for x in levels(args.separate_levels)]
        cases += [(x, True, False) for x in levels(args.direct_levels)]
        cases += [case(r) for r in earlier if r["pair"] == pair and case(r) not in cases]
        for lev, direct, separate in cases:
            again = next((r for r in earlier if r["pair"] == pair and case(r) == (lev, direct, separate)), None)
            if again is not None:
                rows.append(dict(again, reused=True))
                continue
            cmd = [sys.executable, __file__, "--child", "--data", args.data, "--pair", pair, "--level", str(lev)]
            if args.proxy_vertices is not None:
                cmd += ["--proxy-vertices", str(args.proxy_vertices)]
            if direct:
                cmd += ["--direct"]
            if separate:
                cmd += ["--separate"]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{pair} x{lev}: FAILED\n{out.stderr[-2000:]}")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append(r)
            print(f"FAUST {pair} subdivided x{lev} ({r['vertices'][0]} / {r['vertices'][1]} vertices): "
                  f"match {r['match_s']:.1f} s, "
                  f"peak {r['peak_mib']:.0f} MiB, error mean {r['mean_error']:.2f} median {r['median_error']:.2f}"
                  + (f", {how(r)} {r['proxy']['source_vertices']} / {r['proxy']['target_vertices']} vertices"
                     if r["proxy"] else f" ({how(r)})"),
                  flush=True)

    with open(os.path.join(args.out, "large_mesh.json"), "w") as fh:
        json.dump(rows, fh, indent=1)
    def original(r):
        return next(x for x in rows if x["pair"] == r["pair"] and x["levels"] == 0)

    def direct(r):
        return next((x for x in rows if x["pair"] == r["pair"] and x["levels"] == r["levels"] and x["direct"]), None)

    print("\n| pair | vertices | match | match time | peak memory | mean error | vs original meshes | vs direct, same meshes |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        vs_direct = f"{r['mean_error'] / direct(r)['mean_error']:.2f}x" if direct(r) and r["proxy"] else "–"
        peak = "–" if r["peak_mib"] is None else f"{r['peak_mib']:.0f} MiB"
        when = " (earlier run)" if r.get("reused") else ""
        print(f"| FAUST {r['pair']} x{r['levels']} | {r['vertices'][0]:,} / {r['vertices'][1]:,} | {how(r)} | "
              f"{r['match_s']:.1f} s{when} | "
              f"{peak} | {r['mean_error']:.2f} | {r['mean_error'] / original(r)['mean_error']:.2f}x | {vs_direct} |")
    # Per pair, a match's error varies by tens of percent with any change of sampling (the direct matches on
    # subdivided meshes are 0.70-1.73x the originals'), so the summary also pools the pairs.
    # The default path (what match() does: shared proxies where the faces allow) and, apart, every match on a
    # proxy of each mesh (LPS sources, and the same-connectivity pairs told not to share).
    paths = (("default proxy path", lambda r: r["proxy"] and not r["separate"]),
             ("proxy, one each", lambda r: r["proxy"] and not r["proxy"].get("shared")))
    for name, which in paths:
        for label, ref in (("direct, same meshes", direct), ("original meshes", original)):
            both = [(r, ref(r)) for r in rows if which(r) and ref(r) is not None]
            if not both:
                continue
            ratios = np.array([r["mean_error"] / b["mean_error"] for r, b in both])
            pooled = sum(r["mean_error"] for r, _ in both) / sum(b["mean_error"] for _, b in both)
            print(f"{name} against {label}: {len(both)} cases, {int((ratios <= 1.1).sum())} within 10%, median ratio "
                  f"{np.median(ratios):.2f}, mean errors pooled {pooled:.2f}x (ratios {ratios.min():.2f}-{ratios.max():.2f})")


if __name__ == "__main__":
    main()
