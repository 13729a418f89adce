"""Damaged exports: accuracy, mirrors and the quality verdict of `fmaps match` on damaged FAUST targets.

Builds the damaged sets at run time from --data (default ../shared/data) and writes nothing derived from
the meshes into the repository (results go to --out, default bench_out/, which git ignores).

Pairs: --pairs random (source, target) pairs from a seeded RNG (--seed) over FAUST (6890 vertices) and
FAUST-LPS (8000 vertices, the first 6890 are FAUST's), identity ground truth on the FAUST vertices. Each
pair is matched undamaged and with each damage applied to the target (appended vertices have no truth):
loose vertices floating near the body, vertex noise, holes, small spheres stuck on and beside the body,
inflation and deflation along the normals by 1-2% of sqrt(area), a random rigid motion and scale, doubled
faces and non-manifold fins, and two combinations. Pairs without correspondence (TOSCA cat -> FAUST human,
lion -> human, human -> cat) are matched too: their verdict must never be "good".

Error: geodesic distance on the source between the matched and the true source vertex, x100 / sqrt(source
area), mean over a fixed random sample of the target's original vertices. Mirror: the map is closer to the
left/right mirrored truth (faust_accuracy.template_symmetry) than to the truth.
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
sys.path.insert(0, HERE)
# These imports need the sys.path entries above (the script runs from a checkout, not an install).
from faust_accuracy import faust, template_symmetry  # noqa: E402

import fmaps_core as fc  # noqa: E402
from fmaps_core.matching.quality import THRESHOLDS, verdict  # noqa: E402
from fmaps_core.spectral.descriptors import vertex_normals  # noqa: E402

BANDS = ((0, 5, "< 5"), (5, 10, "5-10"), (10, np.inf, "> 10"))


def _random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    a, b, c, d = q
    return np.array([[a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
                     [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
                     [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d]])


def _sphere(centre, radius, subdivisions=2):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(s.vertices) * radius + centre, np.asarray(s.faces)


def _append(v, f, pieces):
    for pv, pf in pieces:
        f = np.vstack([f, pf + len(v)]) if len(pf) else f
        v = np.vstack([v, pv])
    return v, f


def damage(mesh, kind, rng):
    """(vertices, faces) of ``mesh`` damaged by ``kind``; the first n_vertices vertices stay the originals."""
    v, f = mesh.vertices.copy(), mesh.faces.copy()
    s = np.sqrt(mesh.area)
    normals = vertex_normals(v, f)
    if kind == "loose":  # 30 vertices floating near the body
        at = rng.choice(len(v), 30, replace=False)
        return np.vstack([v, v[at] + normals[at] * rng.uniform(0.02, 0.1, (30, 1)) * s]), f
    if kind == "noise":  # Gaussian, a fifth of the mean edge length
        h = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()
        return v + rng.normal(scale=0.2 * h, size=v.shape), f
    if kind == "holes":  # faces within 0.04 sqrt(area) of 4 seeds removed (vertices stay)
        seeds = v[rng.choice(len(v), 4, replace=False)]
        centre = v[f].mean(axis=1)
        near = np.min(np.linalg.norm(centre[:, None] - seeds[None], axis=2), axis=1) < 0.04 * s
        return v, f[~near]
    if kind in ("parts", "combo"):  # 3 small spheres stuck on, 2 beside the body
        at = rng.choice(len(v), 5, replace=False)
        r = 0.015 * s
        offset = np.array([0.5, 0.5, 0.5, 2.5, 3.0])[:, None] * r
        v2, f2 = _append(v, f, [_sphere(v[a] + normals[a] * o, r) for a, o in zip(at, offset, strict=True)])
        if kind == "parts":
            return v2, f2
        # combo: parts + loose + noise + inflation + rigid motion
        h = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()
        n0 = len(v)
        v2[:n0] += normals * 0.01 * s + rng.normal(scale=0.1 * h, size=v.shape)
        at = rng.choice(n0, 20, replace=False)
        v2 = np.vstack([v2, v[at] + normals[at] * rng.uniform(0.02, 0.1, (20, 1)) * s])
        return (v2 @ _random_rotation(rng).T) * rng.uniform(0.3, 3.0) + rng.normal(size=3), f2
    if kind == "inflate":
        return v + normals * rng.uniform(0.01, 0.02) * s, f
    if kind == "deflate":
        return v - normals * rng.uniform(0.01, 0.02) * s, f
    if kind == "rigid":
        return (v @ _random_rotation(rng).T) * rng.uniform(0.1, 10.0) + rng.normal(scale=s, size=3), f
    if kind == "fins":  # 5% of the faces doubled (half with reversed winding), 30 fins on existing edges
        dup = f[rng.choice(len(f), len(f) // 20, replace=False)]
        dup[::2] = dup[::2, ::-1]
        e = f[rng.choice(len(f), 30, replace=False)][:, :2]
        tip = v[e].mean(axis=1) + rng.normal(size=(30, 3)) * 0.02 * s
        fins = np.column_stack([e, len(v) + np.arange(30)])
        return np.vstack([v, tip]), np.vstack([f, dup, fins])
    if kind == "holes+loose":
        v2, f2 = damage(mesh, "holes", rng)
        return damage(fc.Mesh(v2, f2), "loose", rng)
    raise ValueError(kind)


def _verdict(figures, row) -> dict:
    """The verdict of stored figures under today's thresholds, at best doubtful when the match left a rival (as
    ``quality.attach`` rules: the rival is the match's, not a figure)."""
    out = verdict(figures)
    if row.get("rival") and out["verdict"] == "good":
        out["verdict"] = "doubtful"
    return out


KINDS = ("loose", "noise", "holes", "parts", "inflate", "deflate", "rigid", "fins", "holes+loose", "combo")


def truth_geodesics(src, sample, sym) -> tuple:
    """(geodesics on ``src`` from the true images of the ``sample`` vertices, from their mirror images, sqrt(area))."""
    geo = fc.HeatGeodesics(src)
    return geo.distances(sample), geo.distances(sym[sample]), np.sqrt(src.area)


def draws(data, n_pairs: int, seed: int, kinds, samples: int = 500, unrelated: bool = True):
    """The maps of a draw: (pair name, damage, source, target, geo, sample) each, geo None without correspondence.

    geo: :func:`truth_geodesics` of the target's ``sample`` vertices. Pairs and damage come from one generator
    in sequence, so ``kinds`` changes the draw.
    """
    rng = np.random.default_rng(seed)
    sym = template_symmetry(data)
    for _ in range(n_pairs):
        a, b = rng.choice(30, 2, replace=False)
        lps_s, lps_t = rng.random(2) < 0.3
        src, tgt = fc.Mesh.load(faust(data, a, lps_s)), fc.Mesh.load(faust(data, b, lps_t))
        name = f"{'lps' if lps_s else 'faust'} {a:03d} -> {'lps' if lps_t else 'faust'} {b:03d}"
        sample = np.sort(rng.choice(6890, size=min(samples, 6890), replace=False))
        geo = truth_geodesics(src, sample, sym)
        yield name, "none", src, tgt, geo, sample
        for kind in kinds:
            v, f = damage(tgt, kind, rng)
            yield name, kind, src, fc.Mesh(v, f, name=f"{tgt.name}-{kind}"), geo, sample
    if unrelated:
        cat, lion = os.path.join(data, "tosca", "cat0.off"), os.path.join(data, "pyfm", "lion-00.off")
        human = faust(data, int(rng.integers(30)))
        for s_path, t_path, name in ((cat, human, "cat -> human"), (lion, human, "lion -> human"), (human, cat, "human -> cat")):
            yield name, "none", fc.Mesh.load(s_path), fc.Mesh.load(t_path), None, None
            yield name, "combo", fc.Mesh.load(s_path), fc.Mesh(*damage(fc.Mesh.load(t_path), "combo", rng)), None, None


def band(e):
    return next(name for lo, hi, name in BANDS if lo <= e < hi)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data"))
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out"))
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--no-unrelated", action="store_true", help="skip the pairs without correspondence")
    ap.add_argument("--denoise", type=int, default=None,
                    help="match's denoise (default: match's, both meshes smoothed when either is noisy; 0: as given)")
    ap.add_argument("--rescore", default=None,
                    help="damage_seed*.json files of earlier runs (comma list): their maps assessed again, the tables printed")
    ap.add_argument("--report", default=None, help="a damage_rescored.json or damage_seed*.json: the tables of its figures")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    if args.report:  # the verdicts of stored figures under today's thresholds, no assessment
        with open(args.report) as fh:
            rows = json.load(fh)
        for r in rows:
            r.update(_verdict(r["quality"], r))
        report(rows)
        return
    if args.rescore:
        rows = []
        for path in args.rescore.split(","):
            with open(path) as fh:
                rows += json.load(fh)
        from fmaps_core.matching.bases import match_bases
        from fmaps_core.matching.quality import assess

        for r in rows:  # the saved maps assessed again by today's code
            with np.load(r["maps"]) as d:
                src, tgt = fc.Mesh(d["sv"], d["sf"]), fc.Mesh(d["tv"], d["tf"])
                # as the match had them (maps saved before the steps were stored: decided again, as by default)
                steps = int(d["denoise"]) if "denoise" in d.files else None
                bs, bt = match_bases(src, tgt, max(d["C"].shape), denoise=steps)
                q, _ = assess(src, tgt, d["C"], d["T"], bs, bt)
            r.update(_verdict(q, r), quality={k: v for k, v in q.items() if k not in ("verdict", "reasons")})
        with open(os.path.join(args.out, "damage_rescored.json"), "w") as fh:
            json.dump(rows, fh, indent=1)
        report(rows)
        return
    kinds = [k for k in args.kinds.split(",") if k]
    rows = []
    out_json = os.path.join(args.out, f"damage_seed{args.seed}.json")

    def run(name, kind, src, tgt, truth_ok, geo, sample):
        t = time.perf_counter()
        m = fc.match(src, tgt, denoise=args.denoise)
        sec = time.perf_counter() - t
        row = {"pair": name, "damage": kind, "seconds": sec, "quality_seconds": m.timings.get("quality"),
               "verdict": m.info["quality"]["verdict"], "reasons": m.info["quality"]["reasons"],
               "quality": {k: v for k, v in m.info["quality"].items() if k not in ("verdict", "reasons")},
               "mean_confidence_all": float(m.confidence.mean()), "rival": m.info.get("rival")}
        if truth_ok:
            d_true, d_mirror, scale = geo
            cols = np.arange(len(sample))
            e = 100 * d_true[m.target_to_source[sample], cols] / scale
            em = 100 * d_mirror[m.target_to_source[sample], cols] / scale
            row.update(error=float(e.mean()), mirror=bool(em.mean() < e.mean()))
        row["maps"] = os.path.join(args.out, "damage_maps", f"seed{args.seed}_{len(rows):03d}.npz")
        os.makedirs(os.path.dirname(row["maps"]), exist_ok=True)  # for --rescore: the map and the meshes it joins
        np.savez(row["maps"], C=m.C, T=m.target_to_source, sv=src.vertices, sf=src.faces, tv=tgt.vertices, tf=tgt.faces,
                 denoise=m.info["denoise"])
        rows.append(row)
        q = row["quality"]
        print(f"{name:28s} {kind:12s} "
              + (f"error {row['error']:6.2f}{' MIRROR' if row['mirror'] else '       '}" if truth_ok else " " * 19)
              + f" {row['verdict']:8s} h {q['height_misfit']:.2f} d {q['descriptor_misfit']:.2f} o {q['ortho_error']:.2f} "
              f"t {q['tear']:.3f} c {q['coverage']:.2f} or {q['orientation']:.2f} low {q['low_confidence_share']:.2f} "
              f"({sec:.1f}s, quality {row['quality_seconds']:.2f}s)", flush=True)
        with open(out_json, "w") as fh:
            json.dump(rows, fh, indent=1)

    for name, kind, src, tgt, geo, sample in draws(args.data, args.pairs, args.seed, kinds, args.samples,
                                                   not args.no_unrelated):
        run(name, kind, src, tgt, geo is not None, geo, sample)
    report(rows)


def report(rows):
    truth = [r for r in rows if "error" in r]
    clean = {r["pair"]: r for r in truth if r["damage"] == "none"}
    print("\ndamage        pairs  mean error  undamaged  ratio  mirrors  > 10   good  doubtful  failed")
    for kind in ["none"] + list(KINDS):
        sel = [r for r in truth if r["damage"] == kind]
        if not sel:
            continue
        e = np.array([r["error"] for r in sel])
        base = np.array([clean[r["pair"]]["error"] for r in sel])
        v = [r["verdict"] for r in sel]
        print(f"{kind:12s} {len(sel):6d} {e.mean():11.2f} {base.mean():10.2f} {e.mean() / base.mean():6.2f} "
              f"{sum(r['mirror'] for r in sel):8d} {int((e > 10).sum()):5d} "
              f"{v.count('good'):6d} {v.count('doubtful'):9d} {v.count('failed'):7d}")
    bad = [r for r in truth if r["mirror"] or r["error"] > 10]
    if bad:
        print("\nmirrored or error > 10:")
        for r in bad:
            print(f"  {r['pair']} {r['damage']}: error {r['error']:.2f}{' mirror' if r['mirror'] else ''} -> {r['verdict']}")
    print("\nverdict x error band (maps with ground truth; 'none' = pairs without correspondence)")
    cols = [name for _, _, name in BANDS] + ["none"]
    print("           " + "".join(f"{c:>8s}" for c in cols))
    for verd in ("good", "doubtful", "failed"):
        counts = [sum(1 for r in truth if r["verdict"] == verd and band(r["error"]) == c) for c in cols[:-1]]
        counts.append(sum(1 for r in rows if "error" not in r and r["verdict"] == verd))
        print(f"{verd:10s} " + "".join(f"{n:8d}" for n in counts))
    low = [r for r in truth if r["error"] < 5]
    if low:
        print(f"good among error < 5: {100 * sum(r['verdict'] == 'good' for r in low) / len(low):.0f}%")
    sec = [r["quality_seconds"] / r["seconds"] for r in rows if r.get("quality_seconds")]
    if sec:
        print(f"quality assessment: median {100 * np.median(sec):.1f}% of the match time")
    print("thresholds (doubtful, failed):", ", ".join(f"{k} {v}" for k, v in THRESHOLDS.items()))


if __name__ == "__main__":
    main()
