"""Shape collections: all-pairs maps, ICSM and map diffusion (fmaps_core.collection / consistency), CLI.

The collection is a family of five bent, rotated, vertex-shuffled copies of one left-right symmetric
shape, so every true map is known and so is its mirror (an isometry too: the classic failure).
"""

import csv
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.stats import ortho_group
from shapes import bend_z, creature, permuted, rotation

import fmaps_core as fc
from fmaps_core import OptionError, cli
from fmaps_core.collection.collection import map_collection
from fmaps_core.collection.consistency import confidences, cycle_scores, diffuse_maps, icsm

ROOT = Path(__file__).resolve().parents[3]
K = 30
FAST = dict(n_descriptors=50, sign_modes=0)  # matches take 0.2 s here; these shapes need no sign search
GOOD = 0.06  # mean geodesic error / sqrt(area) of a correct map (measured 0.01-0.04 here)
MIRROR = 0.15  # the mirror map is about 0.25 away from the true one


class Family:
    """Shapes s_a = bent copies of one base shape; vertex i of s_a is base vertex perm[a][i]."""

    def __init__(self, radii=(None, 3.0, 4.0, 2.5, 6.0), seed=0):
        base = creature(symmetric=True)
        rng = np.random.default_rng(seed)
        self.shapes, self.perm = [], []
        for a, r in enumerate(radii):
            v = base.vertices if r is None else bend_z(base.vertices, r)
            perm = rng.permutation(base.n_vertices)
            self.shapes.append(permuted(v @ rotation(rng.normal(size=3)).T, base.faces, perm, f"shape{a}"))
            self.perm.append(perm)
        self.inverse = [np.argsort(p) for p in self.perm]
        self.base_mirror = cKDTree(base.vertices).query(base.vertices * [-1, 1, 1])[1]
        # All geodesic distances on every shape (642 x 642), once: a map's error is then a lookup.
        self.distances = [fc.HeatGeodesics(s).distances(np.arange(s.n_vertices)) / np.sqrt(s.area) for s in self.shapes]

    def truth(self, a, b, mirror=False):
        """True target_to_source map from shape a to shape b (or its mirror image)."""
        base_of_target = self.base_mirror[self.perm[b]] if mirror else self.perm[b]
        return self.inverse[a][base_of_target]

    def error(self, pair, target_to_source, mirror=False):
        a, b = pair
        return float(self.distances[a][target_to_source, self.truth(a, b, mirror)].mean())


@pytest.fixture(scope="module")
def family():
    return Family()


@pytest.fixture(scope="module")
def events():
    return []


@pytest.fixture(scope="module")
def local(family, events):
    return map_collection(family.shapes, k=K, n_jobs=1, progress=lambda *e: events.append(e), **FAST)


def errors(family, stage_maps):
    return {p: family.error(p, m.target_to_source) for p, m in stage_maps.items()}


# ------------------------------------------------------------------------------- consistency maths
def consistent_maps(n, k, seed):
    Y = [ortho_group.rvs(k, random_state=seed + i) for i in range(n)]
    return Y, {(i, j): Y[j] @ Y[i].T for i in range(n) for j in range(n) if i != j}


def test_cycle_scores_single_out_the_bad_map_and_icsm_bypasses_it():
    Y, maps = consistent_maps(6, 8, seed=0)
    truth = dict(maps)
    maps[(2, 3)] = ortho_group.rvs(8, random_state=99)
    del maps[(4, 1)]  # a missing map: ICSM fills it in
    scores = cycle_scores(maps, 6, k_cycle=None)
    assert scores[(2, 3)] > 0.5
    assert max(s for p, s in scores.items() if p != (2, 3)) < 1e-10  # one bad cycle of four: the median ignores it
    new, paths, costs = icsm(maps, scores, 6)
    assert set(new) == set(truth)
    assert len(paths[(2, 3)]) == 3 and paths[(2, 3)][0] == 2 and paths[(2, 3)][-1] == 3
    assert len(paths[(4, 1)]) == 3 and paths[(0, 1)] == [0, 1]
    for p in truth:
        np.testing.assert_allclose(new[p], truth[p], atol=1e-10)
    conf = confidences(costs)
    assert conf[(2, 3)] < conf[(0, 1)]


@pytest.mark.parametrize("steps", [None, 3])
def test_diffusion_recovers_consistent_maps_from_noisy_ones(steps):
    Y, truth = consistent_maps(5, 6, seed=10)
    rng = np.random.default_rng(0)
    noisy = {p: C + 0.15 * rng.standard_normal(C.shape) for p, C in truth.items()}
    out = diffuse_maps(noisy, {p: 1.0 for p in noisy}, 5, steps=steps)
    before = np.mean([np.linalg.norm(noisy[p] - truth[p]) for p in truth])
    after = np.mean([np.linalg.norm(out[p] - truth[p]) for p in truth])
    assert after < 0.6 * before
    if steps is None:  # read from eigenvectors: exactly consistent and orthonormal
        np.testing.assert_allclose(out[(3, 1)] @ out[(0, 3)], out[(0, 1)], atol=1e-10)
        np.testing.assert_allclose(out[(0, 1)].T @ out[(0, 1)], np.eye(6), atol=1e-10)


def test_diffusion_keeps_unconnected_groups_apart():
    _, a = consistent_maps(3, 4, seed=20)
    _, b = consistent_maps(2, 4, seed=30)
    maps = {**a, **{(i + 3, j + 3): C for (i, j), C in b.items()}}
    out = diffuse_maps(maps, {p: 1.0 for p in maps}, 5)
    assert set(out) == set(maps)
    for p in maps:
        np.testing.assert_allclose(out[p], maps[p], atol=1e-10)


def test_bad_options():
    with pytest.raises(OptionError, match="consistency"):
        map_collection([creature(False), creature(False)], consistency="all")
    with pytest.raises(OptionError, match="at least 2"):
        map_collection([creature(False)])
    with pytest.raises(OptionError, match="steps"):
        diffuse_maps({(0, 1): np.eye(3)}, {(0, 1): 1.0}, 2, steps=0)


def test_a_missing_dask_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import now fails as if not installed
    with pytest.raises(OptionError, match="pip install"):
        map_collection([creature(False), creature(False)], scheduler="tcp://127.0.0.1:1")


# ------------------------------------------------------------------------------- collections of meshes
def test_all_pairs_maps_with_progress(family, local, events):
    n = len(family.shapes)
    for stage in ("initial", "icsm", "diffusion"):
        assert len(local.maps[stage]) == n * (n - 1)
        assert max(errors(family, local.maps[stage]).values()) < GOOD
    assert len(local.bases) == n and all(b.k == K for b in local.bases)
    stages = [e[0] for e in events]
    assert stages.count("basis") == n and stages.count("match") == n * (n - 1)
    assert events[-1][:3] == ("diffusion", n * (n - 1), n * (n - 1))
    assert not local.failures and all(len(local.paths[p]) == 2 for p in local.maps["initial"])


def test_maps_made_through_proxies_are_read_in_each_shapes_basis(family):
    """A pair matched on proxies has its C in the proxies' bases; the collection holds and composes maps in
    each shape's own basis, so it projects the point map there: C pulls the map back with the same error."""
    shapes = family.shapes[:3]
    result = map_collection(shapes, k=K, n_jobs=1, consistency="none", proxy_above=400, proxy_vertices=300, **FAST)
    for p, m in result.maps["initial"].items():
        assert m.info["proxy"]["source_vertices"] < 400
        assert m.source_basis is result.bases[p[0]] and m.target_basis is result.bases[p[1]]
        np.testing.assert_allclose(m.C, fc.fmap_from_pointwise(m.target_to_source, result.bases[p[0]], result.bases[p[1]]))
        from_C = fc.pointwise_from_fmap(m.C, result.bases[p[0]], result.bases[p[1]])
        assert family.error(p, from_C) < 1.5 * family.error(p, m.target_to_source) + 0.02


def test_icsm_and_diffusion_repair_a_flipped_pair(family, local):
    """The map 0 -> 1 replaced by its mirror: the 3-cycles expose it, ICSM and diffusion repair it."""
    maps = local.functional_maps("initial")
    bad = (0, 1)
    maps[bad] = fc.fmap_from_pointwise(family.truth(0, 1, mirror=True), local.bases[0], local.bases[1], K, K)
    fixed = map_collection(family.shapes, k=K, n_jobs=1, initial_maps=maps, **FAST)
    assert fixed.scores[bad] > 3 * max(s for p, s in fixed.scores.items() if p != bad)
    before = family.error(bad, fixed.maps["initial"][bad].target_to_source)
    assert before > MIRROR
    assert fixed.paths[bad][0] == 0 and fixed.paths[bad][-1] == 1 and len(fixed.paths[bad]) > 2
    for stage in ("icsm", "diffusion"):
        after = family.error(bad, fixed.maps[stage][bad].target_to_source)
        assert after < GOOD < before
        assert max(errors(family, fixed.maps[stage]).values()) < GOOD


def test_a_failed_pair_is_recorded_and_filled_in(family, local, tmp_path):
    """One pair's match fails, one shape has no surface: both are recorded, the rest carries on."""
    flat = fc.Mesh(np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)]), [[0, 1, 2], [2, 3, 4]], name="flat")
    shapes = family.shapes + [flat]
    given = {p: C for p, C in local.functional_maps("initial").items() if p != (0, 1)}
    res = map_collection(shapes, k=K, n_jobs=1, initial_maps=given, pair_options={(0, 1): {"k_init": 1}},
                         consistency="icsm", **FAST)
    assert "OptionError" in res.failures[(0, 1)] and res.status((0, 1)) == "composed"
    assert family.error((0, 1), res.maps["icsm"][(0, 1)].target_to_source) < GOOD
    assert "BasisError" in res.basis_failures[5]
    assert all(res.status(p) == "failed" for p in res.failures if 5 in p) and len(res.failures) == 1 + 2 * 5
    assert all(p in res.maps["icsm"] for p in local.maps["initial"])
    res.save(tmp_path)
    rows = {(r["source"], r["target"]): r for r in csv.DictReader(open(tmp_path / "summary.csv"))}
    assert rows[("shape0", "shape1")]["status"] == "composed" and rows[("flat", "shape0")]["status"] == "failed"
    assert len(list(tmp_path.glob("*.npz"))) == 20
    strict = json.loads((tmp_path / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert strict["basis_failures"]["flat"].startswith("BasisError")


def test_save_writes_one_file_per_pair(local, tmp_path):
    local.save(tmp_path)
    files = sorted(tmp_path.glob("*.npz"))
    assert len(files) == 20
    back = fc.Match.load(tmp_path / "shape2__to__shape4.npz")
    np.testing.assert_array_equal(back.target_to_source, local.final[(2, 4)].target_to_source)

    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stages"] == ["initial", "icsm", "diffusion"] and len(summary["pairs"]) == 20
    assert all(r["status"] == "ok" and r["icsm_score"] > 0 for r in summary["pairs"])


def test_dask_local_cluster_gives_the_local_maps(family, monkeypatch):
    distributed = pytest.importorskip("dask.distributed")  # in the test extra; skipped only without it
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    shapes = family.shapes[:3]
    pool = map_collection(shapes, k=K, n_jobs=2, **FAST)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            remote = map_collection(shapes, k=K, scheduler=client, **FAST)
    for stage in ("initial", "icsm", "diffusion"):
        assert set(remote.maps[stage]) == set(pool.maps[stage])
        for p, m in pool.maps[stage].items():
            np.testing.assert_array_equal(remote.maps[stage][p].target_to_source, m.target_to_source)
            np.testing.assert_allclose(remote.maps[stage][p].C, m.C, atol=1e-12)
    assert all(np.allclose(a.evecs, b.evecs) for a, b in zip(remote.bases, pool.bases, strict=True))


# ------------------------------------------------------------------------------- command line
def test_cli_collection(tmp_path, capsys):
    folder = tmp_path / "shapes"
    folder.mkdir()
    base = creature(symmetric=False, subdivisions=2)
    for a, r in enumerate((None, 3.0, 4.0)):
        v = base.vertices if r is None else bend_z(base.vertices, r)
        fc.Mesh(v, base.faces).save(folder / f"s{a}.off")
    out = tmp_path / "maps"
    assert cli.main(["collection", str(folder), "--out", str(out), "--jobs", "1", "--k", "20"]) == 0
    assert "wrote 6 maps" in capsys.readouterr().out
    assert len(list(out.glob("*.npz"))) == 6 and (out / "summary.csv").exists()
    # The same shapes as a list file, relative to it; and errors: one line, exit 2.
    (tmp_path / "list.txt").write_text("shapes/s0.off\nshapes/s2.off\n")
    assert cli.main(["collection", str(tmp_path / "list.txt"), "--out", str(out), "--jobs", "1", "--k", "20",
                     "--consistency", "none"]) == 0
    capsys.readouterr()
    (tmp_path / "empty").mkdir()
    assert cli.main(["collection", str(tmp_path / "empty"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fmaps: error:") and "at least 2 meshes" in err and len(err.splitlines()) == 1
    assert cli.main(["collection", str(folder), "--out", str(out / "summary.csv")]) == 2
    assert "not a folder" in capsys.readouterr().err
