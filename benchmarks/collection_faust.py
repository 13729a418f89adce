"""A 10-shape FAUST collection (90 directed maps) through `map_collection`: time, errors before/after ICSM.

The paper's Figures 10 and 11 (§8.2, there on 11 SCAPE meshes): average geodesic error per pair of the
pairwise maps, after ICSM and after ICSM + map diffusion (+ ICP), and the cumulative error curves.
Wall time of the whole collection with 1 and 2 local workers (same run, same machine load). Then the
remeshed galloping camels (no ground truth, several non-manifold meshes) as a messier collection:
failures and the 3-cycle consistency of each stage.

Reads the research meshes from --data (default ../shared/data); writes PNGs, a Markdown table and a JSON
into --out (default bench_out/collection, ignored by git), nothing derived from the data into the repo.
Error: geodesic distance on the source between the matched and the true source vertex (identity ground
truth), / sqrt(source area), over a fixed random sample of --samples target vertices.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
import fmaps_core as fc  # noqa: E402
from fmaps_core import map_collection  # noqa: E402
from fmaps_core.blas import set_blas_threads  # noqa: E402
from fmaps_core.collection.consistency import cycle_scores  # noqa: E402

# Three subjects (index // 10), several poses each.
FAUST_SHAPES = [0, 4, 7, 11, 13, 16, 19, 22, 25, 28]
STAGES = ("initial", "icsm", "diffusion")
LABELS = {"initial": "pairwise maps", "icsm": "after ICSM", "diffusion": "ICSM + diffusion + ICP"}


def cpu_seconds():
    """CPU time of this process and its finished children (the local workers), user + system."""
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def stage_errors(result, dists, sample):
    """Per stage: {pair: per-vertex errors on the sample} (identity ground truth)."""
    cols = np.arange(len(sample))
    return {st: {p: dists[p[0]][m.target_to_source[sample], cols] for p, m in result.maps[st].items()}
            for st in result.maps}


def run_faust(args, out):
    paths = [os.path.join(args.data, "faust", f"tr_reg_{i:03d}.off") for i in FAUST_SHAPES[: args.n_shapes]]
    meshes = [fc.Mesh.load(p) for p in paths]
    rng = np.random.default_rng(0)
    sample = np.sort(rng.choice(meshes[0].n_vertices, size=args.samples, replace=False))
    opts = dict(k=args.k, icp_iterations=args.icp_iterations)
    runs, results = {}, {}
    for w in [int(x) for x in args.workers.split(",")]:
        t, cpu, load = time.perf_counter(), cpu_seconds(), os.getloadavg()[0]
        results[w] = map_collection(meshes, n_jobs=w, **opts)
        runs[w] = {"wall_s": time.perf_counter() - t, "cpu_s": cpu_seconds() - cpu, "load_before": load,
                   **{k: round(v, 2) for k, v in results[w].timings.items()}}
        print(f"FAUST {len(meshes)} shapes, {w} worker(s): {runs[w]['wall_s']:.1f}s {results[w].timings}", flush=True)
    ws = sorted(results)
    res = results[ws[-1]]
    same = all(np.array_equal(res.maps[st][p].target_to_source, results[ws[0]].maps[st][p].target_to_source)
               for st in res.maps for p in res.maps[st])
    t = time.perf_counter()
    dists = [fc.HeatGeodesics(m).distances(sample) / np.sqrt(m.area) for m in meshes]
    errs = stage_errors(res, dists, sample)
    print(f"geodesics {time.perf_counter() - t:.1f}s; maps identical across worker counts: {same}", flush=True)

    table = []
    for st in STAGES:
        per_pair = np.array([e.mean() for e in errs[st].values()])
        allv = np.concatenate(list(errs[st].values()))
        table.append({"stage": LABELS[st], "pairs": len(per_pair), "mean": 100 * per_pair.mean(),
                      "median_pair": 100 * np.median(per_pair), "worst_pair": 100 * per_pair.max(),
                      "pairs_over_10": int((per_pair > 0.10).sum()), "within_5": 100 * (allv <= 0.05).mean()})
    changed = sum(len(p) > 2 for p in res.paths.values())
    lines = ["| stage | pairs | mean error x100 | median pair | worst pair | pairs > 10 | % within 0.05 |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['stage']} | {r['pairs']} | {r['mean']:.2f} | {r['median_pair']:.2f} | {r['worst_pair']:.2f} | "
              f"{r['pairs_over_10']} | {r['within_5']:.1f} |" for r in table]
    lines += ["", f"ICSM replaced {changed} of {len(res.paths)} maps by compositions.", "",
              "| workers | wall time (s) | CPU time (s) | load average before | bases | match | icsm | diffusion |",
              "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {w} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['load_before']:.1f} | {r.get('bases', 0):.1f} | "
              f"{r.get('match', 0):.1f} | {r.get('icsm', 0):.2f} | {r.get('diffusion', 0):.1f} |"
              for w, r in runs.items()]
    if len(ws) > 1:
        lines.append(f"\nspeed-up {ws[-1]} vs {ws[0]} workers: {runs[ws[0]]['wall_s'] / runs[ws[-1]]['wall_s']:.2f}x")
    text = "\n".join(lines)
    print(text, flush=True)
    with open(os.path.join(out, "faust_table.md"), "w") as fh:
        fh.write(text + "\n")
    plots_faust(errs, res, out)
    return {"table": table, "runs": runs, "identical": same, "icsm_changed": changed,
            "per_pair": {st: {f"{a}->{b}": float(e.mean()) for (a, b), e in errs[st].items()} for st in errs}}


def plots_faust(errs, res, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pairs = sorted(errs["initial"], key=lambda p: errs["initial"][p].mean())
    fig, ax = plt.subplots(figsize=(9, 4))
    for st, style in zip(STAGES, ("o", "s", "^"), strict=True):
        ax.plot(range(len(pairs)), [100 * errs[st][p].mean() for p in pairs], style, ms=4, label=LABELS[st])
    ax.set_xlabel("map (sorted by the pairwise map's error)")
    ax.set_ylabel("mean geodesic error x100")
    ax.set_title(f"FAUST collection, {res.n} shapes, {len(pairs)} maps (cf. paper Fig. 10)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(out, "faust_per_pair.png"), dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 4))
    for st in STAGES:
        x, y = fc.cumulative_curve(np.concatenate(list(errs[st].values())))
        ax.plot(x, 100 * y, label=LABELS[st])
    ax.set_xlabel("geodesic error / sqrt(area)")
    ax.set_ylabel("% correspondences")
    ax.set_title("cumulative error (cf. paper Fig. 11)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "faust_cumulative.png"), dpi=110)
    plt.close(fig)


def run_camels(args, out):
    folder = os.path.join(args.data, "pyfm", "camel_gallop")
    paths = [os.path.join(folder, f) for f in sorted(os.listdir(folder)) if f.endswith(".off")][: args.n_shapes]
    meshes, load_errors = [], {}
    for p in paths:
        try:
            meshes.append(fc.Mesh.load(p))
        except fc.FmapsError as exc:
            load_errors[os.path.basename(p)] = str(exc)
    reports = {m.name: {k: v for k, v in m.report().items() if isinstance(v, (int, float, bool))} for m in meshes}
    t = time.perf_counter()
    res = map_collection(meshes, n_jobs=int(args.workers.split(",")[-1]), k=args.k, icp_iterations=args.icp_iterations)
    wall = time.perf_counter() - t
    n = res.n
    cyc = {st: cycle_scores(res.functional_maps(st), n, k_cycle=30) for st in res.maps}
    summary = {st: float(np.nanmedian(list(c.values()))) for st, c in cyc.items()}
    text = (f"camels: {len(meshes)} meshes loaded ({len(load_errors)} unreadable), wall {wall:.1f}s, "
            f"{len(res.failures)} failed pairs, {len(res.basis_failures)} failed bases; "
            f"median 3-cycle residual: " + ", ".join(f"{LABELS[s]} {v:.3f}" for s, v in summary.items()))
    print(text, flush=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    for st in res.maps:
        vals = np.sort([v for v in cyc[st].values() if np.isfinite(v)])
        ax.plot(vals, np.linspace(0, 100, len(vals)), label=LABELS[st])
    ax.set_xlabel("3-cycle residual of a map (k_cycle=30)")
    ax.set_ylabel("% maps")
    ax.set_title("camel gallop collection: consistency")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "camels_consistency.png"), dpi=110)
    plt.close(fig)
    return {"text": text, "wall_s": wall, "failures": {f"{a}->{b}": e for (a, b), e in res.failures.items()},
            "basis_failures": {res.names[i]: e for i, e in res.basis_failures.items()}, "load_errors": load_errors,
            "median_cycle_residual": summary, "mesh_reports": reports}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out", "collection"))
    ap.add_argument("--n-shapes", type=int, default=10)
    ap.add_argument("--k", type=int, default=50)
    ap.add_argument("--icp-iterations", type=int, default=5)
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--workers", default="1,2", help="local worker counts to time, comma-separated")
    ap.add_argument("--skip", choices=["faust", "camels"], default=None)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    set_blas_threads(1)
    report = {"args": vars(args)}
    if args.skip != "faust":
        report["faust"] = run_faust(args, args.out)
    if args.skip != "camels":
        report["camels"] = run_camels(args, args.out)
    with open(os.path.join(args.out, "collection.json"), "w") as fh:
        json.dump(report, fh, indent=1, default=float)
    print(f"outputs in {args.out}")


if __name__ == "__main__":
    main()
