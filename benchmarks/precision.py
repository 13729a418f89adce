"""The precision stage on FAUST-LPS -> FAUST pairs across subjects: geodesic error, skin weights, cost.

    python benchmarks/precision.py --data ../shared/data --base ../wt-precision-base [--seeds 0 1] [--pairs 12]
        [--k-precise 150] [--speed-repeats 3] [--plot docs/images/precision_curves.png]

Pairs: a FAUST-LPS source (8000 vertices, remeshed) onto a FAUST target of another subject (a // 10 != b // 10),
drawn with ``numpy.random.default_rng(seed)``, ``--pairs`` per seed. LPS vertex i < 6890 is FAUST vertex i, so
the true source vertex of target vertex i is i.

Each map comes from a separate process that imports fmaps from a given checkout: ``--base`` (the code to compare
with, e.g. a worktree of main) with default options, and this checkout with ``k_precise``. Each process also
computes the barycentric points the add-on pulls weights back with
(``fmaps_core.maps.weights.barycentric_points`` of that checkout).

Error: geodesic distance on the source between the matched and the true source vertex, / sqrt(source area),
x100, over every 7th target vertex (heat-method geodesics). For a vertex-to-point map, a point in a triangle
gets the barycentric interpolation of the three corners' distances from the true vertex.

Skin weights (every target vertex), moved with the add-on's barycentric pull-back, then limited to 4 influences
and normalised as the add-on does: 16 bones at geodesic farthest-point seeds of the source;
hard part groups (each vertex on its nearest bone, weight 1): the share of weight on the true part;
smooth weights (exp(-(d / 0.1 sqrt(area))^2) per bone, 4 influences, normalised): the misplaced share,
half the L1 distance to the source's weights at the true vertex. Data Transfer's nearest-vertex mode with the
meshes laid over each other, as Blender needs, is the nearest source vertex in 3-D.

Speed: the whole ``fmaps match`` process on the camel gallop 01 -> 02 (about 5k vertices), median of
``--speed-repeats`` runs, each checkout with default options and this one with ``--k-precise``.
Writes bench_out/precision/ (figures only, never mesh data).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
N_BONES = 16
SAMPLE_STEP = 7
N_TRUE = 6890  # FAUST vertices; LPS vertex i < 6890 is FAUST vertex i


def pairs(seed: int, n: int) -> list:
    """n (source LPS index, target FAUST index) pairs across subjects, drawn with the seed."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        a, b = (int(x) for x in rng.integers(0, 30, 2))
        if a // 10 != b // 10 and (a, b) not in out:
            out.append((a, b))
    return out


def paths(data, a, b):
    return (os.path.join(data, "faust_lps8k", f"tr_reg_{a:03d}.off"), os.path.join(data, "faust", f"tr_reg_{b:03d}.off"))


def worker(args) -> None:
    """In a child process: match with the checkout on sys.path, save T, C's size and the barycentric points."""
    sys.path.insert(0, args.worker)
    import fmaps_core as fc
    from fmaps_core.maps import weights

    kw = json.loads(args.kw)
    src, tgt = (fc.Mesh.load(p) for p in paths(args.data, *args.pair))
    t = time.perf_counter()
    m = fc.match(src, tgt, **kw)
    seconds = time.perf_counter() - t
    corners, bary = weights.barycentric_points(m.C, m.source_basis, m.target_basis, m.target_to_source, src.faces)
    np.savez(args.save, T=m.target_to_source, corners=corners, bary=bary, k=m.C.shape[0], seconds=seconds)


def run_variant(root, data, pair, kw, save):
    if not os.path.exists(save):
        subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", root, "--data", data, "--pair",
                        *map(str, pair), "--kw", json.dumps(kw), "--save", save], check=True,
                       env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    return dict(np.load(save))


def geodesic_farthest(geo, n, start=0):
    """n farthest-point seeds in geodesic distance, and the distances from them (n_vertices, n)."""
    seeds = [start]
    d = geo.distances([start])[:, 0]
    cols = [d]
    for _ in range(n - 1):
        seeds.append(int(np.argmax(np.minimum.reduce(cols))))
        cols.append(geo.distances([seeds[-1]])[:, 0])
    return np.array(seeds), np.stack(cols, axis=1)


def skin_scores(fc, weights, hard, smooth, moved_at):
    """(share on the true part, misplaced share of smooth weights) for one way of moving weights."""
    true = np.arange(N_TRUE)
    h = weights.limit_and_normalize(moved_at(hard))
    s = weights.limit_and_normalize(moved_at(smooth))
    share = h[true, hard[true].argmax(1)].mean()
    misplaced = 0.5 * np.abs(s - smooth[true]).sum(1).mean()
    return float(share), float(misplaced)


def evaluate(args):
    sys.path.insert(0, ROOT)
    from scipy.spatial import cKDTree

    import fmaps_core as fc
    from fmaps_core.maps import weights

    out = os.path.join(ROOT, "bench_out", "precision")
    os.makedirs(out, exist_ok=True)
    variants = [("main", args.base, {}), ("precise", ROOT, {"k_precise": args.k_precise})]
    sample = np.arange(0, N_TRUE, SAMPLE_STEP)
    rows, errors = [], {name: [] for name, _, _ in variants}
    errors.update({name + " points": [] for name, _, _ in variants})
    for seed in args.seeds:
        for a, b in pairs(seed, args.pairs):
            sp, tp = paths(args.data, a, b)
            src, tgt = fc.Mesh.load(sp), fc.Mesh.load(tp)
            geo = fc.HeatGeodesics(src)
            scale = 100 / np.sqrt(src.area)
            D = geo.distances(sample) * scale  # (n_s, samples): distance from each true vertex
            _, bone_d = geodesic_farthest(geo, N_BONES)
            bone_d /= np.sqrt(src.area)
            hard = np.eye(N_BONES)[bone_d.argmin(1)]
            smooth = weights.limit_and_normalize(np.exp(-(bone_d / 0.1) ** 2))
            row = {"seed": seed, "source": a, "target": b}
            cols = np.arange(len(sample))
            for name, root, kw in variants:
                tag = name + str(kw.get("k_precise", ""))
                r = run_variant(root, args.data, (a, b), kw, os.path.join(out, f"{tag}_{a:03d}_{b:03d}.npz"))
                e_v = D[r["T"][sample], cols]
                e_p = (D[r["corners"][sample], cols[:, None]] * r["bary"][sample]).sum(1)
                errors[name].append(e_v)
                errors[name + " points"].append(e_p)
                share, mis = skin_scores(fc, weights, hard, smooth,
                                         lambda w, r=r: weights.pull_back_barycentric(w, r["corners"], r["bary"]))
                row[name] = {"error": float(e_v.mean()), "error_points": float(e_p.mean()), "share": share,
                             "misplaced": mis, "seconds": float(r["seconds"]), "k": int(r["k"])}
            nearest = cKDTree(src.vertices).query(tgt.vertices)[1]  # Data Transfer NEAREST, meshes overlaid
            share, mis = skin_scores(fc, weights, hard, smooth, lambda w, nearest=nearest: w[nearest])
            row["data_transfer"] = {"share": share, "misplaced": mis}
            rows.append(row)
            print(f"seed {seed} LPS {a:03d} -> FAUST {b:03d}: error main {row['main']['error']:.3f}, "
                  f"precise {row['precise']['error']:.3f} (ratio {row['precise']['error'] / row['main']['error']:.3f}); "
                  f"share {row['main']['share']:.3f} / {row['precise']['share']:.3f}, "
                  f"misplaced {row['main']['misplaced']:.3f} / {row['precise']['misplaced']:.3f}, "
                  f"Data Transfer {share:.3f} / {mis:.3f}", flush=True)
    report(rows, errors, variants, args, out, fc)


def report(rows, errors, variants, args, out, fc):
    names = [n for n, _, _ in variants]
    print("\nper seed: mean error (vertex map / barycentric points), worst ratio precise/main, skin weights")
    summary = {}
    for seed in args.seeds + ["all"]:
        sel = [r for r in rows if seed == "all" or r["seed"] == seed]
        s = {n: {key: float(np.mean([r[n][key] for r in sel])) for key in ("error", "error_points", "share", "misplaced",
                                                                           "seconds")} for n in names}
        s["data_transfer"] = {key: float(np.mean([r["data_transfer"][key] for r in sel])) for key in ("share", "misplaced")}
        ratios = [r["precise"]["error"] / r["main"]["error"] for r in sel]
        s["worst_ratio"], s["pairs"] = float(max(ratios)), len(sel)
        summary[str(seed)] = s
        print(f"seed {seed} ({len(sel)} pairs): " + "; ".join(
            f"{n} {s[n]['error']:.3f} / {s[n]['error_points']:.3f}, share {100 * s[n]['share']:.1f}%, "
            f"misplaced {100 * s[n]['misplaced']:.1f}%, {s[n]['seconds']:.1f} s" for n in names)
            + f"; Data Transfer share {100 * s['data_transfer']['share']:.1f}%, misplaced "
              f"{100 * s['data_transfer']['misplaced']:.1f}%; worst ratio {s['worst_ratio']:.3f}")
    thresholds = np.linspace(0, 10, 41)
    curves = {n: fc.cumulative_curve(np.concatenate(e), thresholds)[1].tolist() for n, e in errors.items()}
    print("\ncumulative share of target vertices within an error (x100 / sqrt(area)):")
    print("error  " + " ".join(f"{n:>15}" for n in curves))
    for i in range(0, len(thresholds), 4):
        print(f"{thresholds[i]:5.2f}  " + " ".join(f"{curves[n][i]:15.3f}" for n in curves))
    with open(os.path.join(out, f"precision{args.k_precise}.json"), "w") as fh:
        json.dump({"pairs": rows, "summary": summary, "thresholds": thresholds.tolist(), "curves": curves}, fh, indent=1)
    if args.plot:
        plot_curves(args.plot, thresholds, curves, len(rows), args.k_precise)


def plot_curves(path, thresholds, curves, n_pairs, k_precise):
    """The cumulative curves as a PNG (figures only)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    labels = {"main": "default options", "precise": f"k_precise={k_precise}",
              "precise points": f"k_precise={k_precise}, barycentric points"}
    for n, lab in labels.items():
        ax.plot(thresholds, curves[n], label=lab)
    ax.set_xlabel("geodesic error x100 / sqrt(area)")
    ax.set_ylabel("share of target vertices")
    ax.set_title(f"FAUST-LPS -> FAUST across subjects, {n_pairs} pairs")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    print(f"wrote {path}")


def speed(args):
    camel = os.path.join(args.data, "pyfm", "camel_gallop")
    src, tgt = os.path.join(camel, "camel-gallop-01.off"), os.path.join(camel, "camel-gallop-02.off")
    out = os.path.join(ROOT, "bench_out", "precision")
    os.makedirs(out, exist_ok=True)
    result = {}
    for name, root, extra in (("main", args.base, []), ("this", ROOT, []),
                              ("precise", ROOT, ["--k-precise", str(args.k_precise)])):
        cmd = [sys.executable, "-m", "fmaps_core", "match", src, tgt, "--out", os.path.join(out, "camel.npz")] + extra
        env = dict(os.environ, PYTHONPATH=root, OPENBLAS_NUM_THREADS="1")
        subprocess.run(cmd, cwd=root, env=env, check=True, capture_output=True)  # warm-up (bytecode)
        times = []
        for _ in range(args.speed_repeats):
            t = time.perf_counter()
            subprocess.run(cmd, cwd=root, env=env, check=True, capture_output=True)
            times.append(time.perf_counter() - t)
        result[name] = float(np.median(times))
        print(f"camel 01 -> 02, whole fmaps match process, {name}: {result[name]:.2f} s (median of {len(times)})",
              flush=True)
    with open(os.path.join(out, f"speed{args.k_precise}.json"), "w") as fh:
        json.dump(result, fh, indent=1)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    p.add_argument("--base", help="checkout of the code to compare with (e.g. a worktree of main)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--pairs", type=int, default=12, help="pairs per seed")
    p.add_argument("--k-precise", type=int, default=150)
    p.add_argument("--speed-repeats", type=int, default=3)
    p.add_argument("--skip-speed", action="store_true")
    p.add_argument("--skip-accuracy", action="store_true")
    p.add_argument("--plot", help="write the cumulative curves as a PNG here")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--pair", type=int, nargs=2, help=argparse.SUPPRESS)
    p.add_argument("--kw", help=argparse.SUPPRESS)
    p.add_argument("--save", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        return worker(args)
    if not args.base:
        p.error("--base: a checkout of the code to compare with is needed (e.g. git worktree add ../base main)")
    args.base = os.path.abspath(args.base)
    if not args.skip_accuracy:
        evaluate(args)
    if not args.skip_speed:
        speed(args)


if __name__ == "__main__":
    main()
