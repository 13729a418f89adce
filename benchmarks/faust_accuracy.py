"""Accuracy, flips and speed of `fmaps match` on FAUST (and pyFM on the same pairs, same run).

Reads the research meshes from --data (default ../shared/data); writes nothing derived from them into
the repository (results go to --out, default bench_out/, which git ignores).

Error: geodesic distance on the source between the matched and the true source vertex, divided by
sqrt(source area), x100, averaged over a fixed random sample of target vertices (--samples, the same
vertices for every method). A pair counts as a left/right flip when the map is closer to the mirrored
ground truth (FAUST's template symmetry, from reflecting the most symmetric registration) than to the
ground truth itself.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
import fmaps_core as fc  # noqa: E402

# Across subjects (index // 10) and poses; subject 0->1, 1->2, 2->0, and within-subject pose changes.
FAUST_PAIRS = [(3, 17), (12, 25), (0, 11), (5, 28), (21, 9), (14, 2), (7, 23), (26, 13), (1, 19), (18, 4),
               (22, 15), (9, 27), (4, 8), (16, 10), (29, 20), (6, 24), (11, 1), (27, 5), (13, 16), (20, 29),
               (2, 6), (24, 18)]
LPS_PAIRS = [(3, 17), (12, 25), (0, 11), (5, 28), (21, 9), (14, 2), (7, 23), (26, 13), (1, 19), (18, 4)]


def faust(data, i, lps=False):
    return os.path.join(data, "faust_lps8k" if lps else "faust", f"tr_reg_{i:03d}.off")


def template_symmetry(data):
    """FAUST vertex i -> its left/right mirror vertex (all registrations share the template)."""
    best = None
    for i in range(30):
        v = fc.Mesh.load(faust(data, i)).vertices
        v = v - v.mean(axis=0)
        tree = cKDTree(v)
        for axis in range(3):
            r = v.copy()
            r[:, axis] *= -1
            d, idx = tree.query(r)
            if best is None or d.mean() < best[0]:
                best = (d.mean(), idx)
    return best[1]


def run_pyfm(python, source, target, out):
    subprocess.run([python, os.path.join(HERE, "pyfm_runner.py"), source, target, "--out", out],
                   check=True, capture_output=True)
    with np.load(out) as d:
        return d["target_to_source"], float(d["seconds"])


def whole_process(source, target, repeats):
    """Wall time and peak RSS of the whole `fmaps match` process (imports included), median of ``repeats``.

    As an installed package runs: with its bytecode compiled (PYTHONDONTWRITEBYTECODE, set on some
    machines, would make every run compile fmaps_core again, 0.04 s) and after one untimed run that
    writes it and warms the file cache.
    """
    env = {key: value for key, value in os.environ.items() if key != "PYTHONDONTWRITEBYTECODE"}
    times, peaks = [], []
    out = os.path.join("/tmp", f"fmaps_bench_{os.getpid()}.npz")
    for i in range(repeats + 1):
        t = time.perf_counter()
        p = subprocess.run(["/usr/bin/time", "-f", "%M", sys.executable, "-m", "fmaps_core", "match", source, target,
                            "--out", out], capture_output=True, text=True, env=env)
        if p.returncode != 0:
            raise RuntimeError(p.stderr)
        if i:
            times.append(time.perf_counter() - t)
            peaks.append(int(p.stderr.strip().splitlines()[-1]) / 1024)
    return float(np.median(times)), float(max(peaks))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out"))
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--ks", default="50,100,150", help="k values for the stability check")
    ap.add_argument("--methods", default="default", help="comma list of match methods: default, paper2012 (k=100)")
    ap.add_argument("--pyfm-python", default=os.path.join(ROOT, ".venv-pyfm", "bin", "python"))
    ap.add_argument("--no-pyfm", action="store_true")
    ap.add_argument("--speed-repeats", type=int, default=3)
    ap.add_argument("--only", choices=["accuracy", "speed"], default=None)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    use_pyfm = not args.no_pyfm and os.path.exists(args.pyfm_python)
    methods = [x for x in args.methods.split(",") if x]
    ks = [int(x) for x in args.ks.split(",") if x] if "default" in methods else []
    others = [m for m in methods if m != "default"]  # run at k=100
    rng = np.random.default_rng(0)
    rows = []
    if args.only != "speed":
        sym = template_symmetry(args.data)
        sample = np.sort(rng.choice(6890, size=min(args.samples, 6890), replace=False))
        jobs = [(a, b, False) for a, b in FAUST_PAIRS] + [(a, b, True) for a, b in LPS_PAIRS]
        for a, b, lps in jobs:
            src_path, tgt_path = faust(args.data, a, lps), faust(args.data, b)
            src, tgt = fc.Mesh.load(src_path), fc.Mesh.load(tgt_path)
            geo = fc.HeatGeodesics(src)
            bs = fc.compute_basis(src, max(ks + [100]))
            bt = fc.compute_basis(tgt, max(ks + [100]))

            # Distance fields from the true vertices and from their mirrors, once per pair; every
            # method's error is then a lookup.
            d_true = geo.distances(sample)
            d_mirror = geo.distances(sym[sample])
            scale = np.sqrt(src.area)
            cols = np.arange(len(sample))

            def score(T, d_true=d_true, d_mirror=d_mirror, cols=cols, scale=scale):  # bound now, not at call time
                e = d_true[T[sample], cols] / scale
                em = d_mirror[T[sample], cols] / scale
                return 100 * float(e.mean()), bool(em.mean() < e.mean())

            row = {"pair": f"{'lps' if lps else 'faust'} {a:03d} -> faust {b:03d}"}
            for k in ks:
                t = time.perf_counter()
                r = fc.match(src, tgt, k=k, source_basis=bs.truncate(k), target_basis=bt.truncate(k))
                row[f"k{k}_seconds"] = time.perf_counter() - t
                row[f"k{k}_error"], row[f"k{k}_flip"] = score(r.target_to_source)
                if k == 100:
                    row["chosen"] = r.info["chosen"]
            for meth in others:
                t = time.perf_counter()
                r = fc.match(src, tgt, k=100, method=meth, source_basis=bs.truncate(100), target_basis=bt.truncate(100))
                row[f"{meth}_seconds"] = time.perf_counter() - t
                row[f"{meth}_error"], row[f"{meth}_flip"] = score(r.target_to_source)
            if use_pyfm:
                T, sec = run_pyfm(args.pyfm_python, src_path, tgt_path, os.path.join(args.out, "pyfm_tmp.npz"))
                row["pyfm_error"], row["pyfm_flip"] = score(T)
                row["pyfm_seconds"] = sec
            rows.append(row)
            line = f"{row['pair']}: " + ", ".join(
                [f"k={k} {row[f'k{k}_error']:.2f}{' FLIP' if row[f'k{k}_flip'] else ''}" for k in ks]
                + [f"{m} {row[f'{m}_error']:.2f}{' FLIP' if row[f'{m}_flip'] else ''} ({row[f'{m}_seconds']:.1f}s)"
                   for m in others])
            if use_pyfm:
                line += f" | pyFM {row['pyfm_error']:.2f}{' FLIP' if row['pyfm_flip'] else ''} ({row['pyfm_seconds']:.1f}s)"
            print(line, flush=True)
        for group in ("faust", "lps"):
            sel = [r for r in rows if r["pair"].startswith(group)]
            if not sel:
                continue
            print(f"\n{group}: {len(sel)} pairs")
            for k in ks:
                e = np.array([r[f"k{k}_error"] for r in sel])
                print(f"  fmaps k={k}: mean {e.mean():.2f}, median {np.median(e):.2f}, "
                      f"flips {sum(r[f'k{k}_flip'] for r in sel)}, pairs above 10: {(e > 10).sum()}")
            for m in others:
                e = np.array([r[f"{m}_error"] for r in sel])
                print(f"  {m} k=100: mean {e.mean():.2f}, median {np.median(e):.2f}, flips {sum(r[f'{m}_flip'] for r in sel)}, "
                      f"pairs above 10: {(e > 10).sum()}")
            if use_pyfm:
                e = np.array([r["pyfm_error"] for r in sel])
                print(f"  pyFM      : mean {e.mean():.2f}, median {np.median(e):.2f}, flips {sum(r['pyfm_flip'] for r in sel)}, "
                      f"pairs above 10: {(e > 10).sum()}")
        with open(os.path.join(args.out, "faust_accuracy.json"), "w") as fh:
            json.dump(rows, fh, indent=1)

    if args.only != "accuracy":
        print("\nspeed: whole `fmaps match` process, median of", args.speed_repeats)
        cases = [
            ("5k: camel-gallop-01 -> 02", os.path.join(args.data, "pyfm", "camel_gallop", "camel-gallop-01.off"),
             os.path.join(args.data, "pyfm", "camel_gallop", "camel-gallop-02.off")),
            ("7-8k: lps 012 -> faust 025", faust(args.data, 12, True), faust(args.data, 25)),
            ("28k: TOSCA cat0 -> cat6", os.path.join(args.data, "tosca", "cat0.off"),
             os.path.join(args.data, "tosca", "cat6.off")),
        ]
        speed = {}
        for name, s, t in cases:
            sec, peak = whole_process(s, t, args.speed_repeats)
            r = fc.match(s, t)
            stages = ", ".join(f"{k} {v:.2f}" for k, v in r.timings.items())
            line = f"  {name}: {sec:.2f}s, peak {peak:.0f} MB  (in-process stages: {stages})"
            if use_pyfm:
                _, psec = run_pyfm(args.pyfm_python, s, t, os.path.join(args.out, "pyfm_tmp.npz"))
                line += f" | pyFM pipeline {psec:.2f}s, ratio {psec / sec:.1f}x"
                speed[name] = {"seconds": sec, "peak_mb": peak, "pyfm_seconds": psec}
            else:
                speed[name] = {"seconds": sec, "peak_mb": peak}
            print(line, flush=True)
        with open(os.path.join(args.out, "speed.json"), "w") as fh:
            json.dump(speed, fh, indent=1)


if __name__ == "__main__":
    main()
