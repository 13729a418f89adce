"""Basis experiments of §5.1 (the paper's Figures 3 and 4) on the TOSCA cats.

The ground-truth point map of each cat pair is turned into a functional map C in the first n
eigenfunctions (n = 10 ... 300), C is turned back into a point map (§6.1), and the recovered map is
scored: geodesic distance on the source between the recovered and the true source vertex, divided by
sqrt(source area), averaged over a fixed random sample of target vertices (--samples, the same for every
n and Laplacian). This is done with the cotangent Laplacian and with the paper's unweighted (uniform)
one. Sparsity of C: the share of entries with |C| > 0.1 (bases scaled to unit area, so C of an
isometry is orthonormal).

Reads the meshes from --data (default ../shared/data); writes the plots (fig3_error_vs_n.png,
fig4_fmap_n100.png), the table (basis_experiments.md) and the raw numbers (basis_experiments.json) to
--out (default bench_out/basis), and caches the bases there (cache/), so a rerun skips the eigensolves.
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

# TOSCA ships two cats here; the ground truth is the identity (triangulations differ by edge flips).
PAIRS = [("cat0", "cat6"), ("cat6", "cat0")]
NS = [10, 20, 30, 40, 50, 75, 100, 150, 200, 300]
LAPLACIANS = ("cotangent", "uniform")
THRESHOLD = 0.1  # §5.1: "over 94% of the entries are below 0.1"


def sparsity(C, threshold=THRESHOLD):
    """Share of entries of C with |C| > threshold."""
    return float(np.mean(np.abs(C) > threshold))


def mean_edge_length(mesh):
    e = mesh.vertices[mesh.faces[:, [1, 2, 0]]] - mesh.vertices[mesh.faces]
    return float(np.linalg.norm(e, axis=2).mean())


def run_pair(source, target, source_bases, target_bases, ns, sample, keep_n=100):
    """Errors and sparsity of the ground-truth map represented in n eigenfunctions, per Laplacian and n.

    ``source_bases`` and ``target_bases`` map a Laplacian name to its basis (at least max(ns) functions);
    C itself is kept for n = ``keep_n`` (the heat map).
    """
    truth = np.arange(target.n_vertices)  # target_to_source; identity on the TOSCA cats
    maps, rows = [], []
    for w in LAPLACIANS:
        bs, bt = source_bases[w], target_bases[w]
        for n in ns:
            C = fc.fmap_from_pointwise(truth, bs, bt, k_source=n, k_target=n)
            maps.append(fc.pointwise_from_fmap(C, bs, bt))
            rows.append({"laplacian": w, "n": n, "share_above": sparsity(C), "C": C if n == keep_n else None})
    # One call for all maps: the heat method solves once per true vertex, shared by every map.
    geo = fc.HeatGeodesics(source)
    err = fc.geodesic_errors(source, np.concatenate([T[sample] for T in maps]), np.tile(truth[sample], len(maps)),
                             geodesics=geo).reshape(len(maps), len(sample))
    for row, e, T in zip(rows, err, maps, strict=True):
        row["error_mean"] = float(e.mean())
        row["error_median"] = float(np.median(e))
        row["exact_share"] = float(np.mean(T[sample] == truth[sample]))
    return rows


def table(results, ns):
    """Markdown table: mean error and share of |C| > 0.1 per n, both Laplacians, averaged over the pairs."""
    head = ("| n | error, cotangent | error, uniform | exact vertices, cotangent | exact vertices, uniform "
            "| share \\|C\\| > 0.1, cotangent | share \\|C\\| > 0.1, uniform |")
    lines = [head, "|" + "---|" * 7]
    for n in ns:
        cells = [str(n)]
        for key, fmt in (("error_mean", "{:.4f}"), ("exact_share", "{:.1%}"), ("share_above", "{:.2%}")):
            for w in LAPLACIANS:
                vals = [r[key] for rows in results.values() for r in rows if r["laplacian"] == w and r["n"] == n]
                cells.append(fmt.format(np.mean(vals)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(results, ns, ref, out, keep_n):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fmaps_core.render import draw_fmap

    fig, ax = plt.subplots(figsize=(6, 4.2))
    colors = {"cotangent": "tab:blue", "uniform": "tab:orange"}
    for w in LAPLACIANS:
        per_pair = np.array([[r["error_mean"] for r in rows if r["laplacian"] == w] for rows in results.values()])
        for e in per_pair:
            ax.plot(ns, e, ":", color=colors[w], lw=1, alpha=0.7)
        ax.plot(ns, per_pair.mean(axis=0), "o-", color=colors[w], label=f"{w} Laplacian (mean of {len(results)} pairs)")
    ax.axhline(ref, color="gray", ls="--", lw=1, label="mean edge length")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(ns)
    ax.set_xticklabels([str(n) for n in ns])
    ax.set_xlabel("number of eigenfunctions n")
    ax.set_ylabel("mean geodesic error / sqrt(area)")
    ax.set_title("Ground-truth map through C and back (TOSCA cats)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig3_error_vs_n.png"), dpi=120)
    plt.close(fig)

    pair = next(iter(results))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.8), layout="constrained")
    for ax, w in zip(axes, LAPLACIANS, strict=True):
        r = next(r for r in results[pair] if r["laplacian"] == w and r["n"] == keep_n)
        im = draw_fmap(ax, r["C"], title=f"{w} Laplacian: {r['share_above']:.1%} of entries > {THRESHOLD}")
    fig.suptitle(f"|C| of the ground-truth map {pair}, {keep_n} x {keep_n} eigenfunctions")
    fig.colorbar(im, ax=axes.tolist(), shrink=0.9)
    fig.savefig(os.path.join(out, f"fig4_fmap_n{keep_n}.png"), dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out", "basis"))
    ap.add_argument("--samples", type=int, default=1000, help="target vertices scored (fixed random sample)")
    ap.add_argument("--ns", default=",".join(map(str, NS)), help="numbers of eigenfunctions")
    args = ap.parse_args()
    ns = sorted(int(x) for x in args.ns.split(",") if x)
    keep_n = 100 if 100 in ns else ns[-1]  # the heat map: n = 100 as in the paper's Figure 4
    os.makedirs(args.out, exist_ok=True)
    t_start = time.perf_counter()

    names = sorted({name for pair in PAIRS for name in pair})
    meshes = {name: fc.Mesh.load(os.path.join(args.data, "tosca", f"{name}.off")) for name in names}
    bases, basis_seconds = {name: {} for name in names}, 0.0
    for name in names:
        for w in LAPLACIANS:
            t = time.perf_counter()
            # One eigensolve at the largest n, truncated for the others; unit area makes C scale-free.
            b = fc.compute_basis(meshes[name], max(ns), weights=w, cache_dir=os.path.join(args.out, "cache"))
            bases[name][w] = b.scaled_to_unit_area()
            basis_seconds += time.perf_counter() - t
    print(f"bases (k={max(ns)}, {len(names) * len(LAPLACIANS)} of them): {basis_seconds:.1f} s", flush=True)

    results = {}
    for s, t in PAIRS:
        source, target = meshes[s], meshes[t]
        if source.n_vertices != target.n_vertices:
            raise SystemExit(f"{s} and {t} differ in vertex count; the identity ground truth does not apply.")
        sample = np.sort(np.random.default_rng(0).choice(target.n_vertices, size=min(args.samples, target.n_vertices),
                                                         replace=False))
        tp = time.perf_counter()
        results[f"{s} -> {t}"] = rows = run_pair(source, target, bases[s], bases[t], ns, sample, keep_n)
        print(f"{s} -> {t}: {time.perf_counter() - tp:.1f} s; mean error by n (cotangent / uniform): "
              + ", ".join(f"{n}: {a['error_mean']:.4f}/{b['error_mean']:.4f}"
                          for n, a, b in zip(ns, rows[: len(ns)], rows[len(ns):], strict=True)), flush=True)

    ref = float(np.mean([mean_edge_length(m) / np.sqrt(m.area) for m in meshes.values()]))
    plot(results, ns, ref, args.out, keep_n)
    total = time.perf_counter() - t_start
    md = (f"{table(results, ns)}\n\nPairs: {', '.join(results)} (vertex i <-> i); {args.samples} sampled target "
          f"vertices; error = geodesic distance / sqrt(area), mean over pairs; a mean edge is {ref:.4f}. "
          f"Run time {total:.0f} s ({basis_seconds:.0f} s of it bases), single-threaded.\n")
    print("\n" + md)
    with open(os.path.join(args.out, "basis_experiments.md"), "w") as fh:
        fh.write(md)
    with open(os.path.join(args.out, "basis_experiments.json"), "w") as fh:
        json.dump({pair: [{k: v for k, v in r.items() if k != "C"} for r in rows] for pair, rows in results.items()},
                  fh, indent=1)
    print(f"wrote {args.out}/fig3_error_vs_n.png, fig4_fmap_n{keep_n}.png, basis_experiments.md, basis_experiments.json")


if __name__ == "__main__":
    main()
