"""Turned alternatives judged by the quality's figures: how often a right map dominates a turned one, and the reverse.

The evidence for the rival rule of the quality verdict (docs/method.md). Every map of a draw is matched as
`fmaps match` does, and the verification's refined maps are kept: each is judged by the quality's figures
(fmaps_core.matching.quality.Judge, on the meshes and bases of the match) and measured against the truth. Every
ordered pair of refined maps that are sent apart on most of the surface, one right (error below 5) and one
turned (above 10), is counted by which dominates on the compared figures (quality.beats).

Draws: the damage benchmark's (benchmarks/damage.py: --seed, --pairs, --kinds, --no-unrelated) or selection pairs
(benchmarks/selection_pairs.py: --selection-seed with --n, or --pairs-list). Reads the research meshes from
--data and writes --out (default bench_out/rivals.json, which git ignores); nothing derived from the meshes
goes into the repository.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)
# These imports need the sys.path entries above (the script runs from a checkout, not an install).
from damage import KINDS, draws, truth_geodesics  # noqa: E402
from faust_accuracy import template_symmetry  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from selection_pairs import pairs as selection_pairs  # noqa: E402

import fmaps_core as fc  # noqa: E402
from fmaps_core.matching import pipeline  # noqa: E402
from fmaps_core.matching.quality import COMPARED, Judge, beats  # noqa: E402
from fmaps_core.matching.verification import TURN_SHARE  # noqa: E402

RIGHT, TURNED = 5.0, 10.0


def _selection_draw(data, seed, n, given, samples):
    """Selection pairs as (name, "none", source, target, geo, sample), as damage.draws gives its maps."""
    sym = template_symmetry(data)
    for d, a, b in selection_pairs(seed, n, given):
        src = fc.Mesh.load(os.path.join(data, d, f"tr_reg_{a:03d}.off"))
        tgt = fc.Mesh.load(os.path.join(data, "faust", f"tr_reg_{b:03d}.off"))
        sample = np.sort(np.random.default_rng(31 * a + b).choice(6890, size=samples, replace=False))
        yield f"{d} {a:03d} -> faust {b:03d}", "none", src, tgt, truth_geodesics(src, sample, sym), sample


def _refined_maps(src, tgt):
    """fc.match(src, tgt) with the verification's result and the meshes and bases it ran on, or None."""
    seen = {}
    verified = pipeline.verified_maps

    def keep(src_, tgt_, sides, taken, options):
        out = verified(src_, tgt_, sides, taken, options)
        seen.update(result=out, src=src_, tgt=tgt_, bs=sides.bs, bt=sides.bt)
        return out

    pipeline.verified_maps = keep
    try:
        match = fc.match(src, tgt)
    finally:
        pipeline.verified_maps = verified
    return match, (seen if seen else None)


def measure(name, kind, src, tgt, geo, sample) -> dict:
    """The refined maps of one match: start, error, compared figures, the shares apart."""
    match, seen = _refined_maps(src, tgt)
    row = {"pair": name, "damage": kind, "verdict": match.info["quality"]["verdict"], "maps": []}
    if seen is None:
        return row
    judge = Judge(seen["src"], seen["tgt"], seen["bs"], seen["bt"])
    if judge.empty:
        return row
    row["chosen"], row["apart"] = seen["result"]["index"], seen["result"]["apart"]
    if geo is not None:  # the match's target may be renumbered (loose vertices out, holes closed): rows by position
        d_true, _, scale = geo
        dist, rows = cKDTree(seen["tgt"].vertices).query(tgt.vertices[sample])
        on = dist <= 1e-9 * np.sqrt(tgt.area)
        to_input = cKDTree(src.vertices).query(seen["src"].vertices)[1]
    for _, cand, C, T in seen["result"]["maps"]:
        figures = judge.figures(C, T)
        entry = {"start": cand["start"], **{key: figures[key] for key in COMPARED}}
        if geo is not None:
            entry["error"] = float(100 * d_true[to_input[T[rows[on]]], np.flatnonzero(on)].mean() / scale)
        row["maps"].append(entry)
    return row


def tally(rows) -> dict:
    """Ordered (right, turned) pairs of refined maps apart on most of the surface, and which dominates."""
    out = {"pairs": 0, "right_dominates": 0, "turned_dominates": 0}
    for r in rows:
        for i, a in enumerate(r["maps"]):
            for j, b in enumerate(r["maps"]):
                if "error" in a and a["error"] < RIGHT and b["error"] > TURNED and r["apart"][i][j] > TURN_SHARE:
                    out["pairs"] += 1
                    out["right_dominates"] += beats(a, b)
                    out["turned_dominates"] += beats(b, a)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out", "rivals.json"))
    ap.add_argument("--seed", type=int, default=5, help="damage draw")
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--no-unrelated", action="store_true")
    ap.add_argument("--selection-seed", type=int, default=None, help="selection pairs instead of a damage draw")
    ap.add_argument("--n", type=int, default=30, help="random selection pairs")
    ap.add_argument("--pairs-list", default=None, help="e.g. 'faust:18:7 faust_lps8k:21:28' (selection pairs)")
    ap.add_argument("--samples", type=int, default=500)
    args = ap.parse_args()
    if args.selection_seed is not None or args.pairs_list:
        maps = _selection_draw(args.data, args.selection_seed or 0, args.n, args.pairs_list, args.samples)
    else:
        maps = draws(args.data, args.pairs, args.seed, [k for k in args.kinds.split(",") if k], args.samples,
                     not args.no_unrelated)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    rows = []
    for name, kind, src, tgt, geo, sample in maps:
        rows.append(measure(name, kind, src, tgt, geo, sample))
        print(f"{name:28s} {kind:12s} {rows[-1]['verdict']:8s} "
              + ", ".join(f"{m['start']} {m.get('error', float('nan')):.1f}" for m in rows[-1]["maps"]), flush=True)
        with open(args.out, "w") as fh:
            json.dump(rows, fh, indent=1)
    t = tally(rows)
    print(f"\n{t['pairs']} ordered pairs (right < {RIGHT:g}, turned > {TURNED:g}, apart on most of the surface): "
          f"the right map dominates in {t['right_dominates']}, the turned one in {t['turned_dominates']}")


if __name__ == "__main__":
    main()
