"""The chosen map, its error and the verification's work on random or given FAUST / FAUST-LPS pairs.

For comparing two versions of the selection on the same pairs: run it in each tree (``--root``), then
``--compare A.json B.json``. Reads the research meshes from --data (default ../shared/data); results go
to --out (default bench_out/selection_<seed>.json, which git ignores).

Random pairs (``--seed``, ``--n``): two distinct FAUST registrations, the source taken from FAUST-LPS
(8000 vertices, other connectivity) with probability 0.35, the target from FAUST. ``--pairs`` gives them
instead, as ``faust:16:2 faust_lps8k:21:28 ...``. Error: geodesic distance on the source between the
matched and the true source vertex over every 7th target vertex, / sqrt(source area) x 100.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def pairs(seed: int, n: int, given: str | None) -> list:
    if given:
        return [(d, int(a), int(b)) for d, a, b in (p.split(":") for p in given.split())]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        a, b = rng.choice(30, 2, replace=False)
        out.append(("faust_lps8k" if rng.random() < 0.35 else "faust", int(a), int(b)))
    return out


def run(args) -> None:
    sys.path.insert(0, args.root)
    import fmaps_core as fc

    out = args.out or os.path.join(os.path.dirname(HERE), "bench_out", f"selection_{args.seed}.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    results, geodesics = {}, {}
    for d, a, b in pairs(args.seed, args.n, args.pairs):
        S = fc.Mesh.load(os.path.join(args.data, d, f"tr_reg_{a:03d}.off"))
        T = fc.Mesh.load(os.path.join(args.data, "faust", f"tr_reg_{b:03d}.off"))
        t = time.perf_counter()
        m = fc.match(S, T, n_jobs=args.jobs)
        seconds = time.perf_counter() - t
        if (d, a) not in geodesics:
            geodesics[(d, a)] = fc.HeatGeodesics(S)
        idx = np.arange(T.n_vertices)[::7]  # FAUST-LPS's first 6890 vertices are FAUST's: the truth is i -> i
        err = 100 * fc.geodesic_errors(S, m.target_to_source[idx], idx, geodesics=geodesics[(d, a)]).mean()
        name = f"{d}{a:02d}->{b:02d}"
        results[name] = {"err": float(err), "sec": seconds, "timings": m.timings, "chosen": m.info["chosen"],
                         "verified": m.info["verified"], "verdict": m.info["quality"]["verdict"],
                         "rival": m.info.get("rival")}
        print(f"{name:20s} {err:6.2f} {seconds:5.1f}s {m.info['chosen']:36s} verified {len(m.info['verified'])} "
              f"{m.info['quality']['verdict']}", flush=True)
        with open(out, "w") as f:
            json.dump(results, f, indent=1, default=float)
    e = [r["err"] for r in results.values()]
    good = [r["verdict"] == "good" for r in results.values()]
    right = [g for x, g in zip(e, good, strict=True) if x < 5]
    wrong = [g for x, g in zip(e, good, strict=True) if x > 10]
    print(f"mean error {np.mean(e):.3f}, above 10: {len(wrong)} ({sum(wrong)} of them good), below 5: {len(right)} "
          f"({sum(right)} good), wrote {out}")


def compare(base_path: str, new_path: str) -> None:
    with open(base_path) as f:
        base = json.load(f)
    with open(new_path) as f:
        new = json.load(f)
    keys = [k for k in base if k in new]
    eb, en = np.array([base[k]["err"] for k in keys]), np.array([new[k]["err"] for k in keys])
    for k, x, y in zip(keys, eb, en, strict=True):
        flag = ("  worse by >10%" if y > 1.1 * x else "") + ("  NEW FAILURE" if y > 10 >= x else "")
        print(f"{k:20s} {x:6.2f} -> {y:6.2f}  verified {len(base[k]['verified'])} -> {len(new[k]['verified'])}{flag}")
    same = sum(base[k]["chosen"] == new[k]["chosen"] for k in keys)
    print(f"{len(keys)} pairs: mean {eb.mean():.3f} -> {en.mean():.3f}; same chosen map {same}; worse by >10%: "
          f"{int((en > 1.1 * eb).sum())}; new failures (> 10): {int(((en > 10) & (eb <= 10)).sum())}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=os.path.join(os.path.dirname(HERE), "..", "shared", "data"))
    p.add_argument("--root", default=os.path.dirname(HERE), help="tree whose fmaps_core is run")
    p.add_argument("--seed", type=int, default=31)
    p.add_argument("--n", type=int, default=30)
    p.add_argument("--pairs", help="e.g. 'faust:16:2 faust_lps8k:21:28' instead of random pairs")
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--out")
    p.add_argument("--compare", nargs=2, metavar=("BASE", "NEW"), help="compare two result files")
    args = p.parse_args()
    if args.compare:
        compare(*args.compare)
    else:
        run(args)


if __name__ == "__main__":
    main()
