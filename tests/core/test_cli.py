"""The command line, `fmaps match` (fmaps_core/cli.py), on a generated pair written to disk.

Most runs call ``fmaps_core.cli.main`` in-process; one runs ``python -m fmaps_core`` as a subprocess. The
pair comes from sample_scenes/make_pair.py (the demo generator), made small (800 / 900 vertices) so that one
match takes about a second.
"""

import contextlib
import importlib
import io
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import fmaps_core as fc
from fmaps_core import cli

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "sample_scenes"))
from make_pair import make_pair  # noqa: E402

N_SOURCE, N_TARGET = 800, 900
K = 30  # enough for shapes and plumbing; accuracy is checked at K_ACCURATE
K_ACCURATE = 60  # at k <= 45 this pair's match takes a rotated (orientation-preserving) symmetric map
ERROR_LINE = re.compile(r"geodesic error \(x100, normalised by sqrt\(area\)\): mean ([0-9.]+), median ([0-9.]+)")


# ---------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The generated pair on disk as OFF, with its true target_to_source map as text."""
    folder = tmp_path_factory.mktemp("pair")
    source, target, truth = make_pair(N_SOURCE, N_TARGET, bend=0.2)
    paths = {"source": folder / "source.off", "target": folder / "target.off", "truth": folder / "truth.txt"}
    source.save(paths["source"])
    target.save(paths["target"])
    np.savetxt(paths["truth"], truth, fmt="%d")
    return {**{k: str(v) for k, v in paths.items()}, "folder": folder, "truth_map": truth,
            "source_mesh": fc.Mesh.load(paths["source"])}


def _run(argv):
    """main(argv) in-process: (exit code, stdout, stderr).

    Warnings count as stderr, under Python's default filters, as they would in a terminal (pytest would
    otherwise collect them out of sight).
    """
    out, err = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught:
        warnings.resetwarnings()
        warnings.simplefilter("default")
        for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
            warnings.simplefilter("ignore", category)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main([str(a) for a in argv])
    shown = "".join(warnings.formatwarning(w.message, w.category, w.filename, w.lineno, w.line) for w in caught)
    return rc, out.getvalue(), shown + err.getvalue()


@pytest.fixture(scope="module")
def base_run(pair, tmp_path_factory):
    """One successful run with --point-map and --jobs 1; later tests compare against it."""
    folder = tmp_path_factory.mktemp("base")
    out, pm = folder / "match.npz", folder / "t2s.txt"
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", out, "--point-map", pm,
                               "--k", K, "--jobs", 1])
    return {"rc": rc, "stdout": stdout, "stderr": stderr, "out": out, "pm": pm, "folder": folder}


def _files(folder):
    return sorted(os.listdir(folder)) if os.path.isdir(folder) else []


def _assert_valid_match(path, k=K):
    m = fc.Match.load(path)
    assert m.C.shape == (k, k)
    assert np.all(np.isfinite(m.C))
    T = m.target_to_source
    assert T.shape == (N_TARGET,)
    assert np.issubdtype(T.dtype, np.integer)
    assert T.min() >= 0 and T.max() < N_SOURCE
    return m


def _assert_clean_failure(rc, stdout, stderr, outdir, message=None):
    """Exit 2, one 'fmaps: error:' line on stderr and nothing else there, nothing written."""
    assert rc == 2, (stdout, stderr)
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("fmaps: error: "), stderr
    assert "Traceback" not in stderr
    if message is not None:
        assert message.lower() in lines[0].lower(), lines[0]
    assert _files(outdir) == [], "a failed run left files behind"


# ---------------------------------------------------------------------------------------------- success
def test_match_writes_npz_and_point_map(base_run):
    assert base_run["rc"] == 0, base_run["stderr"]
    assert base_run["stderr"] == ""
    m = _assert_valid_match(base_run["out"])
    assert m.info["source_vertices"] == N_SOURCE and m.info["target_vertices"] == N_TARGET
    assert m.info["k"] == K and m.info["refine"] == "zoomout" and m.info["orientation"] == "preserving"
    assert "timings" not in m.info and "refine" in m.timings
    # The text point map is target_to_source, one source index per target vertex, in target vertex order.
    text = np.loadtxt(base_run["pm"], dtype=np.int64)
    np.testing.assert_array_equal(text, m.target_to_source)
    # Only the two outputs: the temporary files were renamed, none is left.
    assert _files(base_run["folder"]) == ["match.npz", "t2s.txt"]


def test_match_reports_what_it_did(base_run, pair):
    out = base_run["stdout"]
    assert f"source source.off: {N_SOURCE} vertices" in out
    assert f"target target.off: {N_TARGET} vertices" in out
    assert re.search(rf"C: {K} x {K}, orthonormality error", out)
    assert re.search(rf"point map: {N_TARGET} target vertices -> \d+ distinct source vertices", out)
    assert "candidate chosen:" in out and "stages: load" in out
    assert f"wrote {base_run['out']} and {base_run['pm']}" in out
    assert "geodesic error" not in out  # only with --truth


def test_cli_result_equals_library_match(base_run, pair):
    """The CLI passes its defaults to match() unchanged: same C and point map as the library call."""
    m_cli = fc.Match.load(base_run["out"])
    m_lib = fc.match(pair["source"], pair["target"], k=K)
    np.testing.assert_array_equal(m_cli.C, m_lib.C)
    np.testing.assert_array_equal(m_cli.target_to_source, m_lib.target_to_source)


def test_options_reach_the_match(pair, tmp_path):
    out = tmp_path / "m.npz"
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", out, "--k", K, "--k-init", 10,
                               "--refine", "none", "--orientation", "any", "--descriptors", "hks",
                               "--proxy-above", 400, "--proxy-vertices", 300])
    assert rc == 0, stderr
    m = _assert_valid_match(out)
    assert m.info["k_init"] == [10] and m.info["refine"] == "none"
    assert m.info["orientation"] == "any" and m.info["descriptors"] == "hks"
    assert m.info["proxy"]["proxy_vertices"] == 300 and m.info["proxy"]["proxy_above"] == 400
    # "any" drops the orientation solve: one energy start instead of two.
    assert [c["start"] for c in m.info["candidates"]].count("energy solve k=10") == 1
    assert _files(tmp_path) == ["m.npz"]  # no --point-map, no text file


def test_meshes_with_the_same_faces_share_a_proxy_unless_told(pair, tmp_path):
    """A pose of the source with its faces: one proxy for both by default, one each with --separate-proxies."""
    src = pair["source_mesh"]
    pose = tmp_path / "pose.off"
    fc.Mesh(src.vertices * [1.0, 1.2, 0.9], src.faces).save(pose)
    for extra, shared in (([], True), (["--separate-proxies"], False)):
        out = tmp_path / f"m{shared}.npz"
        rc, _, stderr = _run(["match", pair["source"], pose, "--out", out, "--k", K, "--k-init", 10, "--refine", "none",
                              "--proxy-above", 400, "--proxy-vertices", 300, *extra])
        assert rc == 0, stderr
        m = fc.Match.load(out)
        assert m.info["proxy"]["shared"] is shared and len(m.target_to_source) == src.n_vertices


def test_truth_prints_a_small_geodesic_error(pair, tmp_path):
    out = tmp_path / "m.npz"
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", out, "--truth", pair["truth"],
                               "--k", K_ACCURATE])
    assert rc == 0, stderr
    found = ERROR_LINE.findall(stdout)
    assert len(found) == 1, stdout
    mean, median = map(float, found[0])
    # Measured on this pair: mean 0.94, median 0.00 (x100, over sqrt(area)). A symmetric map scores ~47.
    assert mean < 3.0 and median < 1.0, stdout
    # The printed number is the geodesic error of the map that was written.
    m = _assert_valid_match(out, K_ACCURATE)
    err = fc.geodesic_errors(pair["source_mesh"], m.target_to_source, pair["truth_map"])
    assert abs(100 * err.mean() - mean) <= 0.006
    assert abs(100 * np.median(err) - median) <= 0.006


def test_landmarks_file_steers_the_match(pair, tmp_path):
    """Six true landmark pairs are enough for the small basis, which alone takes a symmetric map."""
    truth = pair["truth_map"]
    idx = np.linspace(0, N_TARGET - 1, 6).astype(int)
    lm = tmp_path / "landmarks.txt"
    np.savetxt(lm, np.column_stack([truth[idx], idx]), fmt="%d")  # 'source_index target_index' per line
    out = tmp_path / "m.npz"
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", out, "--truth", pair["truth"],
                               "--landmarks", lm, "--k", K])
    assert rc == 0, stderr
    mean, median = map(float, ERROR_LINE.findall(stdout)[0])
    assert mean < 4.0 and median < 1.0, stdout  # measured: mean 1.31, median 0.00
    _assert_valid_match(out)


def test_jobs_1_and_2_give_identical_outputs(base_run, pair, tmp_path):
    out, pm = tmp_path / "m.npz", tmp_path / "t2s.txt"
    rc, _, stderr = _run(["match", pair["source"], pair["target"], "--out", out, "--point-map", pm,
                          "--k", K, "--jobs", 2])
    assert rc == 0, stderr
    one, two = fc.Match.load(base_run["out"]), fc.Match.load(out)
    np.testing.assert_array_equal(one.C, two.C)
    np.testing.assert_array_equal(one.target_to_source, two.target_to_source)
    assert Path(pm).read_bytes() == Path(base_run["pm"]).read_bytes()
    assert one.info == two.info


def test_existing_outputs_are_replaced_on_success(pair, tmp_path):
    out, pm = tmp_path / "m.npz", tmp_path / "t2s.txt"
    out.write_bytes(b"old")
    pm.write_text("old\n")
    rc, _, stderr = _run(["match", pair["source"], pair["target"], "--out", out, "--point-map", pm,
                          "--k", K, "--refine", "none"])
    assert rc == 0, stderr
    m = _assert_valid_match(out)
    np.testing.assert_array_equal(np.loadtxt(pm, dtype=np.int64), m.target_to_source)
    assert _files(tmp_path) == ["m.npz", "t2s.txt"]


def test_python_dash_m_runs_the_cli(base_run, pair, tmp_path):
    out, pm = tmp_path / "m.npz", tmp_path / "t2s.txt"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "fmaps_core", "match", pair["source"], pair["target"], "--out", str(out),
         "--point-map", str(pm), "--k", str(K)],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert f"wrote {out}" in proc.stdout
    m = _assert_valid_match(out)
    # Same result as the in-process run (--jobs 2 here, the default, against --jobs 1 there).
    np.testing.assert_array_equal(m.C, fc.Match.load(base_run["out"]).C)
    assert pm.read_bytes() == Path(base_run["pm"]).read_bytes()


def test_usage_errors_exit_2(pair, tmp_path):
    for argv in (["match", pair["source"], pair["target"]],  # no --out
                 ["match", pair["source"], pair["target"], "--out", tmp_path / "m.npz", "--refine", "bogus"],
                 ["match", pair["source"], pair["target"], "--out", tmp_path / "m.npz", "--k", "ten"],
                 []):
        with pytest.raises(SystemExit) as exc:
            _run(argv)
        assert exc.value.code == 2
    assert _files(tmp_path) == []


# ---------------------------------------------------------------------------------------------- bad meshes
_V = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
BAD_MESHES = {
    # id: (file name, contents, words the error message must contain)
    "not-a-mesh-off": ("bad.off", "hello, I am not a mesh\n", "not an OFF file"),
    "not-a-mesh-ply": ("bad.ply", "hello, I am not a mesh\n", "cannot read"),
    "binary-junk-obj": ("bad.obj", bytes(range(256)) * 4, "empty"),
    "empty-off": ("empty.off", "", "not an OFF file"),
    "empty-obj": ("empty.obj", "", "empty"),
    "empty-ply": ("empty.ply", "", "cannot read"),
    "off-zero-counts": ("zero.off", "OFF\n0 0 0\n", "empty"),
    "off-short": ("short.off", "OFF\n4 4 0\n" + _V + "3 0 1 2\n", "shorter"),
    "off-vertices-only": ("novf.off", "OFF\n4 0 0\n" + _V, "no faces"),
    "obj-vertices-only": ("novf.obj", "".join(f"v {ln}\n" for ln in _V.splitlines()), "no faces"),
    "off-nan": ("nan.off", "OFF\n4 2 0\n0 0 0\n1 0 0\nnan 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n", "NaN"),
    "obj-inf": ("inf.obj", "v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n", "infinite"),
    "off-face-index-out-of-range": ("far.off", "OFF\n4 2 0\n" + _V + "3 0 1 2\n3 0 2 99\n", "0..3"),
    "obj-face-index-out-of-range": ("far.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "0..2"),
    "obj-negative-index-out-of-range": ("neg.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -9\n", "0..2"),
    "obj-face-index-zero": ("zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "index 0"),
    "off-non-numeric": ("word.off", "OFF\n3 1 0\n0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n", "cannot read"),
}


@pytest.mark.parametrize("side", ["source", "target"])
@pytest.mark.parametrize("case", sorted(BAD_MESHES))
def test_bad_mesh_fails_cleanly(case, side, pair, tmp_path):
    name, contents, message = BAD_MESHES[case]
    bad = tmp_path / "in" / name
    bad.parent.mkdir()
    bad.write_bytes(contents if isinstance(contents, bytes) else contents.encode())
    outdir = tmp_path / "out"
    outdir.mkdir()
    src, tgt = (bad, pair["target"]) if side == "source" else (pair["source"], bad)
    rc, stdout, stderr = _run(["match", src, tgt, "--out", outdir / "m.npz", "--point-map", outdir / "t2s.txt",
                               "--k", K])
    _assert_clean_failure(rc, stdout, stderr, outdir, message)
    assert name in stderr  # the message names the file
    assert _files(bad.parent) == [name]


def test_missing_file_fails_cleanly(pair, tmp_path):
    outdir = tmp_path / "out"
    outdir.mkdir()
    missing = tmp_path / "nowhere" / "shape.obj"
    for src, tgt in ((missing, pair["target"]), (pair["source"], missing)):
        rc, stdout, stderr = _run(["match", src, tgt, "--out", outdir / "m.npz", "--point-map", outdir / "t.txt"])
        _assert_clean_failure(rc, stdout, stderr, outdir, "no such file")
        assert str(missing) in stderr
    assert not (tmp_path / "nowhere").exists()


# ---------------------------------------------------------------------------------------------- bad option files
BAD_LANDMARKS = {
    "not-integers": ("1 x\n", "cannot read landmarks"),
    "three-columns": ("1 2 3\n4 5 6\n", "pairs of vertex indices"),
    "one-column": ("1\n2\n", "pairs of vertex indices"),
    "ragged": ("1 2\n3\n", "cannot read landmarks"),
    "source-index-negative": ("-1 0\n", "source index is outside 0..799"),
    "source-index-too-large": (f"{N_SOURCE} 0\n", "source index is outside 0..799"),
    "target-index-too-large": (f"0 {N_TARGET}\n", "target index is outside 0..899"),
}


@pytest.mark.parametrize("case", sorted(BAD_LANDMARKS) + ["missing"])
def test_bad_landmarks_fail_cleanly(case, pair, tmp_path):
    lm = tmp_path / "landmarks.txt"
    if case == "missing":
        message = "cannot read landmarks"
    else:
        contents, message = BAD_LANDMARKS[case]
        lm.write_text(contents)
    outdir = tmp_path / "out"
    outdir.mkdir()
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", outdir / "m.npz",
                               "--point-map", outdir / "t2s.txt", "--landmarks", lm, "--k", K])
    _assert_clean_failure(rc, stdout, stderr, outdir, message)


BAD_TRUTH = {
    "one-short": lambda t: t[:-1],
    "one-long": lambda t: np.append(t, 0),
    "source-length": lambda t: t[:N_SOURCE],
    "two-columns": lambda t: np.column_stack([t, t]),
}


@pytest.mark.parametrize("case", sorted(BAD_TRUTH) + ["not-integers", "missing"])
def test_bad_truth_fails_cleanly(case, pair, tmp_path):
    truth = tmp_path / "truth.txt"
    message = "target vertices"
    if case == "not-integers":
        truth.write_text("1\n2\nthree\n")
        message = "cannot read truth"
    elif case == "missing":
        message = "cannot read truth"
    else:
        np.savetxt(truth, BAD_TRUTH[case](pair["truth_map"]), fmt="%d")
    outdir = tmp_path / "out"
    outdir.mkdir()
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", outdir / "m.npz",
                               "--point-map", outdir / "t2s.txt", "--truth", truth, "--k", K])
    _assert_clean_failure(rc, stdout, stderr, outdir, message)
    if case != "not-integers" and case != "missing":
        assert f"for {N_TARGET} target vertices" in stderr


@pytest.mark.parametrize("argv, message", [(["--k-init", "1"], "k_init=1"), (["--k", "10"], "k_init"), (["--k", "-5"], "k=-5"),
                                           (["--k", "5000"], "only 800 vertices"),
                                           (["--k", "30", "--k-precise", "30"], "k_precise must be above k")],
                         ids=["k-init-1", "k-below-k-init", "k-negative", "k-above-vertices", "k-precise-not-above-k"])
def test_bad_sizes_fail_cleanly(argv, message, pair, tmp_path):
    outdir = tmp_path / "out"
    outdir.mkdir()
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", outdir / "m.npz", *argv])
    _assert_clean_failure(rc, stdout, stderr, outdir, message)


# ---------------------------------------------------------------------------------------------- old outputs kept
@pytest.mark.parametrize("failure", ["nan-source", "bad-landmarks", "truth-length"])
def test_failed_run_leaves_existing_outputs_untouched(failure, pair, tmp_path):
    out, pm = tmp_path / "m.npz", tmp_path / "t2s.txt"
    out.write_bytes(b"an older match")
    pm.write_text("1\n2\n3\n")
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (out, pm)}
    src, extra = pair["source"], []
    if failure == "nan-source":
        src = tmp_path / "nan.off"
        src.write_text(BAD_MESHES["off-nan"][1])
    elif failure == "bad-landmarks":
        (tmp_path / "lm.txt").write_text(f"0 {N_TARGET}\n")
        extra = ["--landmarks", tmp_path / "lm.txt"]
    else:
        np.savetxt(tmp_path / "truth.txt", pair["truth_map"][:-1], fmt="%d")
        extra = ["--truth", tmp_path / "truth.txt"]
    rc, _, stderr = _run(["match", src, pair["target"], "--out", out, "--point-map", pm, "--k", K, *extra])
    assert rc == 2 and stderr.startswith("fmaps: error: ")
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (out, pm)} == before
    inputs = {"nan-source": "nan.off", "bad-landmarks": "lm.txt", "truth-length": "truth.txt"}[failure]
    assert _files(tmp_path) == sorted(["m.npz", "t2s.txt", inputs])  # no temporary files either


def _interrupted_run(monkeypatch, tmp_path, module, name, extra):
    """Run the CLI with ``module.name`` raising KeyboardInterrupt; returns (rc, stderr, output folder)."""

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    # importlib: the package's 'match' attribute is the function, not the module
    monkeypatch.setattr(importlib.import_module(module), name, interrupted)
    outdir = tmp_path / "out"
    outdir.mkdir()
    rc, _, stderr = _run(["match", *extra[:2], "--out", outdir / "m.npz", *extra[2:]])
    return rc, stderr, outdir


def test_interrupt_writes_nothing(pair, tmp_path, monkeypatch):
    rc, stderr, outdir = _interrupted_run(monkeypatch, tmp_path, "fmaps_core.matching.api", "match",
                                          [pair["source"], pair["target"], "--point-map", tmp_path / "out" / "t2s.txt"])
    assert rc == 130
    assert stderr.strip() == "fmaps: interrupted; nothing written"
    assert _files(outdir) == []


# ------------------------------------------------------------------------------ regressions: failures after matching
@pytest.fixture()
def canned_match(base_run, monkeypatch):
    """Replace the pipeline by the base run's result, for failures that happen after matching."""
    match_module = importlib.import_module("fmaps_core.matching.api")  # the package's 'match' is the function

    m = fc.Match.load(base_run["out"])
    monkeypatch.setattr(match_module, "match", lambda *a, **kw: m)
    return m


def test_truth_with_out_of_range_indices_writes_nothing(pair, tmp_path):
    truth = pair["truth_map"].copy()
    truth[5] = 10**6
    np.savetxt(tmp_path / "truth.txt", truth, fmt="%d")
    outdir = tmp_path / "out"
    outdir.mkdir()
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", outdir / "m.npz",
                               "--point-map", outdir / "t2s.txt", "--truth", tmp_path / "truth.txt", "--k", K])
    _assert_clean_failure(rc, stdout, stderr, outdir, "outside")


@pytest.mark.parametrize("option", ["--landmarks", "--truth"])
def test_fractional_indices_are_rejected(option, pair, tmp_path, canned_match):
    f = tmp_path / "indices.txt"
    if option == "--landmarks":
        f.write_text("1.5 2.5\n")
    else:
        np.savetxt(f, pair["truth_map"] + 0.5, fmt="%.1f")
    outdir = tmp_path / "out"
    outdir.mkdir()
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", outdir / "m.npz", option, f])
    _assert_clean_failure(rc, stdout, stderr, outdir, "cannot read")


def test_empty_truth_file_prints_one_line(pair, tmp_path):
    (tmp_path / "truth.txt").write_text("")
    outdir = tmp_path / "out"
    outdir.mkdir()
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", outdir / "m.npz",
                               "--truth", tmp_path / "truth.txt", "--k", K])
    _assert_clean_failure(rc, stdout, stderr, outdir, "0 indices")


def test_empty_landmarks_file_is_an_error(pair, tmp_path, canned_match):
    (tmp_path / "lm.txt").write_text("")
    outdir = tmp_path / "out"
    outdir.mkdir()
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", outdir / "m.npz",
                               "--landmarks", tmp_path / "lm.txt"])
    _assert_clean_failure(rc, stdout, stderr, outdir, "landmarks")


def test_unwritable_point_map_writes_nothing(pair, tmp_path, canned_match):
    outdir = tmp_path / "out"
    (outdir / "t2s.txt").mkdir(parents=True)  # a folder where the point map should go
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", outdir / "m.npz",
                               "--point-map", outdir / "t2s.txt"])
    assert rc == 2 and stderr.startswith("fmaps: error: ")
    assert _files(outdir) == ["t2s.txt"]


def test_out_naming_a_folder_fails_cleanly(pair, tmp_path, canned_match):
    (tmp_path / "m.npz").mkdir()
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", tmp_path / "m.npz"])
    assert rc == 2 and stderr.startswith("fmaps: error: ") and len(stderr.splitlines()) == 1


def test_cache_dir_naming_a_file_fails_cleanly(pair, tmp_path):
    (tmp_path / "cache").write_text("")
    outdir = tmp_path / "out"
    outdir.mkdir()
    rc, stdout, stderr = _run(["match", pair["source"], pair["target"], "--out", outdir / "m.npz",
                               "--cache-dir", tmp_path / "cache", "--k", K, "--jobs", 1])
    _assert_clean_failure(rc, stdout, stderr, outdir)


def test_interrupt_after_writing_does_not_claim_nothing_written(pair, tmp_path, canned_match, monkeypatch):
    rc, stderr, outdir = _interrupted_run(monkeypatch, tmp_path, "fmaps_core.maps.evaluate", "geodesic_errors",
                                          [pair["source"], pair["target"], "--truth", pair["truth"]])
    assert rc == 130
    # Either nothing is written, or the message does not say so.
    assert _files(outdir) == [] or "nothing written" not in stderr


@pytest.mark.parametrize("header", ["OFF 4 4 0", "OFF4 4 0"])
def test_off_with_counts_on_the_header_line(header, tmp_path):
    tet = tmp_path / "tet.off"
    tet.write_text(f"{header}\n" + _V + "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    mesh = fc.Mesh.load(tet)  # trimesh reads both
    assert mesh.n_vertices == 4 and mesh.n_faces == 4


def test_match_flags_take_defaults_and_choices_from_the_options():
    from fmaps_core.matching.options import declared

    match_parser = next(a for a in cli._parser()._actions if a.dest == "command").choices["match"]
    actions = {a.dest: a for a in match_parser._actions}
    for name in ("k", "k_init", "descriptors", "refine", "orientation", "method", "proxy_vertices", "proxy_above"):
        assert actions[name].default == declared(name).default, name
    for name in ("descriptors", "refine", "orientation", "method"):
        assert actions[name].choices == list(declared(name).choices), name
