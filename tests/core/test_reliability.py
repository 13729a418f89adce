"""No lost files, no tracebacks, no hangs, no trusted garbage: the CLI and the cache under hostile input.

Small generated meshes (an icosphere of 162 vertices and a bumped copy) keep each run about a second.
Real signals, real processes, a real TCP listener that never answers, real file permissions (checked
as the user 'nobody' in a forked child where root would bypass them).
"""

import contextlib
import io
import os
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import fmaps_core as fc
from fmaps_core import cli
from fmaps_core.geometry.neighbors import nearest_neighbors
from fmaps_core.spectral.basis import Basis, compute_basis

sys.path.insert(0, str(Path(__file__).resolve().parent))
from processes import alive  # noqa: E402
from shapes import icosphere  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
K = 20


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main([str(a) for a in argv])
        except SystemExit as exc:  # argparse
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def _one_error_line(rc, stderr, *words):
    assert rc == 2, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fmaps: error: "), stderr
    for w in words:
        assert w.lower() in lines[0].lower(), lines[0]
    return lines[0]


def _listing(folder):
    return sorted(os.listdir(folder))


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("meshes")
    s = icosphere(2)
    v = s.vertices * (1 + 0.15 * s.vertices[:, [0]] ** 2) + [0, 0, 0.1] * s.vertices[:, [2]] ** 3
    fc.Mesh(s.vertices, s.faces).save(folder / "a.off")
    fc.Mesh(v, s.faces).save(folder / "b.off")
    return {"a": str(folder / "a.off"), "b": str(folder / "b.off"), "folder": folder, "n": s.n_vertices}


def _match(meshes, out, *extra):
    return _run(["match", meshes["a"], meshes["b"], "--out", out, "--k", K, "--jobs", 1, *extra])


# ------------------------------------------------------------------------------ 1: collection outputs
def test_collection_checks_every_output_before_any_work(meshes, tmp_path):
    shapes = tmp_path / "shapes"
    shapes.mkdir()
    for n in ("a", "b"):
        os.link(meshes[n], shapes / f"{n}.off")
    out = tmp_path / "O"
    (out / "b__to__a.npz").mkdir(parents=True)
    (out / "a__to__b.npz").write_text("OLD")
    rc, stdout, stderr = _run(["collection", shapes, "--out", out, "--jobs", 1, "--k", 20, "--consistency", "none"])
    _one_error_line(rc, stderr, "b__to__a.npz", "folder")
    assert stdout == ""  # refused before any work
    assert (out / "a__to__b.npz").read_text() == "OLD" and _listing(out) == ["a__to__b.npz", "b__to__a.npz"]


def test_collection_writes_a_new_folder_whole_and_reports_it(meshes, tmp_path):
    shapes = tmp_path / "shapes"
    shapes.mkdir()
    for n in ("a", "b"):
        os.link(meshes[n], shapes / f"{n}.off")
    out = tmp_path / "O"
    rc, stdout, stderr = _run(["collection", shapes, "--out", out, "--jobs", 1, "--k", 20, "--consistency", "none"])
    assert rc == 0, stderr
    assert _listing(out) == ["a__to__b.npz", "b__to__a.npz", "summary.csv", "summary.json"]
    assert _listing(tmp_path) == ["O", "shapes"]  # no staging folder left
    assert "wrote 2 maps and summary.csv, summary.json to" in stdout
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o777 & ~mask
    assert stat.S_IMODE(os.stat(out / "summary.json").st_mode) == 0o666 & ~mask


def test_collection_into_an_existing_folder_replaces_its_maps_and_keeps_the_rest(meshes, tmp_path):
    shapes = tmp_path / "shapes"
    shapes.mkdir()
    for n in ("a", "b"):
        os.link(meshes[n], shapes / f"{n}.off")
    out = tmp_path / "O"
    out.mkdir()
    (out / "a__to__b.npz").write_text("OLD")
    os.chmod(out / "a__to__b.npz", 0o640)
    (out / "notes.txt").write_text("mine")
    rc, stdout, stderr = _run(["collection", shapes, "--out", out, "--jobs", 1, "--k", 20, "--consistency", "none"])
    assert rc == 0, stderr
    assert _listing(out) == ["a__to__b.npz", "b__to__a.npz", "notes.txt", "summary.csv", "summary.json"]
    assert (out / "notes.txt").read_text() == "mine"
    assert stat.S_IMODE(os.stat(out / "a__to__b.npz").st_mode) == 0o640
    assert fc.Match.load(out / "a__to__b.npz").C.shape == (20, 20)
    assert _listing(tmp_path) == ["O", "shapes"]


# ------------------------------------------------------------------------------ 2, 12: inputs and outputs
@pytest.mark.parametrize("case", ["out-is-source", "out-is-target", "out-is-point-map", "out-empty", "point-map-empty",
                                  "out-is-a-device", "out-in-a-file", "out-is-landmarks"])
def test_outputs_are_checked_before_any_work(case, meshes, tmp_path):
    before = {p: Path(p).read_bytes() for p in (meshes["a"], meshes["b"])}
    marks = tmp_path / "marks.txt"
    marks.write_text("0 0\n")
    argv = {"out-is-source": ["--out", meshes["a"]],
            "out-is-target": ["--out", meshes["b"]],
            "out-is-point-map": ["--out", tmp_path / "x", "--point-map", tmp_path / "x"],
            "out-empty": ["--out", ""],
            "point-map-empty": ["--out", tmp_path / "m.npz", "--point-map", ""],
            "out-is-a-device": ["--out", "/dev/null"],
            "out-in-a-file": ["--out", Path(meshes["a"]) / "m.npz"],
            "out-is-landmarks": ["--out", marks, "--landmarks", marks]}[case]
    words = {"out-is-source": [meshes["a"], "input"], "out-is-target": [meshes["b"], "input"],
             "out-is-point-map": ["same file"], "out-empty": ["--out is empty"],
             "point-map-empty": ["--point-map is empty"], "out-is-a-device": ["/dev/null", "not a regular file"],
             "out-in-a-file": ["not a folder"], "out-is-landmarks": ["input"]}[case]
    t = time.perf_counter()
    rc, stdout, stderr = _run(["match", meshes["a"], meshes["b"], "--k", K, *argv])
    line = _one_error_line(rc, stderr, *words)
    assert ".tmp" not in line  # the user's path, not a hidden temporary file
    assert stdout == "" and time.perf_counter() - t < 2.0  # before loading or matching anything
    assert {p: Path(p).read_bytes() for p in before} == before
    assert marks.read_text() == "0 0\n"
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert sorted(os.listdir(tmp_path)) == ["marks.txt"]


# ------------------------------------------------------------------------------ 3: Dask scheduler deadlines
@pytest.fixture
def listener():
    """A real TCP listener: 'silent' accepts and never answers, 'other' answers like an SSH server."""
    servers = []

    def start(mode):
        srv = socket.socket()
        srv.bind(("127.0.0.1", 0))
        srv.listen(8)
        conns = []

        def serve():
            while True:
                try:
                    c, _ = srv.accept()
                except OSError:
                    return
                conns.append(c)
                if mode == "other":
                    c.sendall(b"SSH-2.0-OpenSSH_9.6\r\n")

        threading.Thread(target=serve, daemon=True).start()
        servers.append((srv, conns))
        return f"tcp://127.0.0.1:{srv.getsockname()[1]}"

    yield start
    for srv, conns in servers:
        srv.close()
        for c in conns:
            c.close()


@pytest.mark.parametrize("mode, words", [("silent", ["sent nothing"]), ("other", ["does not speak the Dask protocol"])])
def test_scheduler_that_does_not_answer_fails_in_seconds(mode, words, listener, meshes, tmp_path):
    pytest.importorskip("dask.distributed")
    address = listener(mode)
    t = time.perf_counter()
    rc, stdout, stderr = _run(["collection", meshes["a"], meshes["b"], "--out", tmp_path / "O", "--k", 10,
                               "--scheduler", address])
    assert time.perf_counter() - t < 15
    _one_error_line(rc, stderr, address, *words)
    assert not (tmp_path / "O").exists()


def test_scheduler_nobody_listens_on(meshes, tmp_path):
    pytest.importorskip("dask.distributed")
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    rc, _, stderr = _run(["collection", meshes["a"], meshes["b"], "--out", tmp_path / "O", "--k", 10,
                          "--scheduler", f"tcp://127.0.0.1:{port}"])
    _one_error_line(rc, stderr, "cannot reach the Dask scheduler")


# ------------------------------------------------------------------------------ 4: --k upper bound
@pytest.mark.parametrize("command", ["match", "improve", "collection"])
def test_k_above_the_vertex_count_is_refused_up_front(command, meshes, tmp_path):
    t2s = tmp_path / "t2s.txt"
    np.savetxt(t2s, np.arange(meshes["n"]), fmt="%d")
    argv = {"match": ["match", meshes["a"], meshes["b"], "--out", tmp_path / "m.npz"],
            "improve": ["improve", meshes["a"], meshes["b"], "--map", t2s, "--out", tmp_path / "t.txt"],
            "collection": ["collection", meshes["a"], meshes["b"], "--out", tmp_path / "O"]}[command]
    t = time.perf_counter()
    rc, _, stderr = _run([*argv, "--k", 100000, "--jobs", 1])
    _one_error_line(rc, stderr, "--k 100000", f"only {meshes['n']} vertices")
    assert time.perf_counter() - t < 5
    assert _listing(tmp_path) == ["t2s.txt"]


# ------------------------------------------------------------------------------ 5: the basis cache
def _built_from(mesh, k):
    return {"geometry": mesh.geometry_hash(), "n_vertices": mesh.n_vertices, "k": k, "weights": "auto",
            "mass": "voronoi"}


@pytest.mark.parametrize("damage", ["fewer-pairs-old-format", "fewer-pairs", "other-mesh", "wrong-vertex-count",
                                    "nan", "edited-arrays", "not-an-npz"])
def test_basis_cache_entries_that_do_not_match_are_recomputed(damage, meshes, tmp_path):
    a, b = fc.Mesh.load(meshes["a"]), fc.Mesh.load(meshes["b"])
    fresh = compute_basis(b, K, cache_dir=tmp_path)
    (entry,) = os.listdir(tmp_path)
    path = tmp_path / entry
    other = compute_basis(a, K)
    if damage == "fewer-pairs-old-format":  # the probe's case: 10 eigenpairs under a k=20 name, format 2
        np.savez(path, evals=fresh.evals[:10], evecs=fresh.evecs[:, :10], mass=fresh.mass, version=2)
    elif damage == "fewer-pairs":
        fresh.truncate(10).save(path, _built_from(b, K))
    elif damage == "other-mesh":  # the entries of two meshes swapped
        other.save(path, _built_from(a, K))
    elif damage == "wrong-vertex-count":
        Basis(fresh.evals, fresh.evecs[:-3], fresh.mass[:-3]).save(path, _built_from(b, K))
    elif damage == "nan":
        evecs = fresh.evecs.copy()
        evecs[5, 3] = np.nan
        Basis(fresh.evals, evecs, fresh.mass).save(path, _built_from(b, K))
    elif damage == "edited-arrays":
        with np.load(path) as d:
            arrays = dict(d)
        arrays["evals"] = arrays["evals"] * 2
        np.savez(path, **arrays)
    else:
        path.write_bytes(b"\x93NUMPY garbage")
    again = compute_basis(b, K, cache_dir=tmp_path)
    np.testing.assert_array_equal(again.evals, fresh.evals)
    np.testing.assert_array_equal(again.evecs, fresh.evecs)
    assert os.listdir(tmp_path) == [entry]  # replaced in place, no temporary file left
    np.testing.assert_array_equal(Basis.load(path, _built_from(b, K)).evecs, fresh.evecs)


def test_cli_with_a_poisoned_cache_gives_the_right_result(meshes, tmp_path):
    cache = tmp_path / "cache"
    rc, _, stderr = _match(meshes, tmp_path / "m1.npz", "--cache-dir", cache)
    assert rc == 0, stderr
    entries = sorted(os.listdir(cache))
    assert len(entries) == 2
    # Swap the two meshes' entries (same k, both well-formed).
    p0, p1 = cache / entries[0], cache / entries[1]
    d0, d1 = p0.read_bytes(), p1.read_bytes()
    p0.write_bytes(d1)
    p1.write_bytes(d0)
    rc, _, stderr = _match(meshes, tmp_path / "m2.npz", "--cache-dir", cache)
    assert rc == 0, stderr
    m1, m2 = fc.Match.load(tmp_path / "m1.npz"), fc.Match.load(tmp_path / "m2.npz")
    np.testing.assert_array_equal(m1.C, m2.C)
    np.testing.assert_array_equal(m1.target_to_source, m2.target_to_source)


# ------------------------------------------------------------------------------ 6: index files
@pytest.mark.parametrize("content, words", [(bytes(range(256)), "binary"), (b"\xff\xfe1 2\n", "not UTF-8"),
                                            (b"9" * 30 + b" 1\n", "far outside"), (b"9" * 5000 + b" 1\n", "far outside"),
                                            (b"\xef\xbb\xbf1 2 3\n", "pairs")])
@pytest.mark.parametrize("option", ["--landmarks", "--truth", "--map"])
def test_index_files_with_junk_give_one_line(option, content, words, meshes, tmp_path):
    f = tmp_path / "idx.txt"
    f.write_bytes(content)
    outdir = tmp_path / "out"
    outdir.mkdir()
    if option == "--map":
        argv = ["improve", meshes["a"], meshes["b"], "--map", f, "--out", outdir / "t.txt", "--k", K, "--jobs", 1]
    else:
        argv = ["match", meshes["a"], meshes["b"], option, f, "--out", outdir / "m.npz", "--k", K, "--jobs", 1]
    rc, _, stderr = _run(argv)
    if words == "pairs" and option != "--landmarks":  # one index per vertex: a count mismatch instead
        words = "indices for"
    _one_error_line(rc, stderr, str(f), words)
    assert _listing(outdir) == []


def test_collection_list_with_binary_bytes_gives_one_line(tmp_path):
    f = tmp_path / "list.txt"
    f.write_bytes(b"a.off\n\xff\xfe\x00b.off\n")
    rc, _, stderr = _run(["collection", f, "--out", tmp_path / "O"])
    _one_error_line(rc, stderr, str(f), "binary")


# ------------------------------------------------------------------------------ 7: extreme coordinates
@pytest.mark.parametrize("scale", [1e200, 1e155, 1e-200, 1e-155])
def test_extreme_coordinates_are_refused_with_a_rescale_hint(scale, tmp_path):
    s = icosphere(1)
    path = tmp_path / "s.off"
    with open(path, "w") as fh:  # written by hand: Mesh itself refuses such coordinates
        fh.write(f"OFF\n{s.n_vertices} {s.n_faces} 0\n")
        np.savetxt(fh, s.vertices * scale, fmt="%.17g")
        np.savetxt(fh, np.column_stack([np.full(s.n_faces, 3), s.faces]), fmt="%d")
    rc, _, stderr = _run(["match", path, path, "--out", tmp_path / "m.npz", "--k", K, "--jobs", 1])
    _one_error_line(rc, stderr, "s.off", "rescale")


def test_moderately_large_and_small_coordinates_still_match(meshes, tmp_path):
    a = fc.Mesh.load(meshes["a"])
    for scale in (1e60, 1e-60):
        path = tmp_path / f"s{scale:g}.off"
        fc.Mesh(a.vertices * scale, a.faces).save(path)
        rc, _, stderr = _run(["match", path, meshes["b"], "--out", tmp_path / "m.npz", "--k", K, "--jobs", 1])
        assert rc == 0, stderr
        assert np.all(np.isfinite(fc.Match.load(tmp_path / "m.npz").C))


# ------------------------------------------------------------------------------ 8: SIGTERM
def _forked_children(pid):
    """Children of ``pid`` that are forks of it (same command line; not a helper a library ran at import)."""
    def cmdline(p):
        try:
            with open(f"/proc/{p}/cmdline", "rb") as fh:
                return fh.read()
        except OSError:
            return None

    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            kids = [int(x) for x in fh.read().split()]
    except OSError:
        return []
    return [k for k in kids if cmdline(k) == cmdline(pid)]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers and /proc: Linux")
def test_sigterm_stops_the_forked_worker_and_leaves_nothing(tmp_path):
    big = icosphere(5)  # 10,242 vertices: the bases take a few seconds, in two processes
    src, tgt = tmp_path / "s.off", tmp_path / "t.off"
    big.save(src)
    fc.Mesh(big.vertices * [1.0, 1.1, 0.9], big.faces).save(tgt)
    out = tmp_path / "out"
    out.mkdir()
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "fmaps_core", "match", src, tgt, "--out", out / "m.npz",
                             "--point-map", out / "t.txt", "--k", "100", "--jobs", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path)
    for _ in range(2):  # "source ...", "target ...": the meshes are loaded, the bases come next
        assert proc.stdout.readline().startswith((b"source", b"target"))
    deadline = time.monotonic() + 60
    workers = []
    while not workers and time.monotonic() < deadline and proc.poll() is None:
        workers = _forked_children(proc.pid)
        time.sleep(0.02)
    assert workers, "the forked worker never started"
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 143, stderr
    assert stderr.decode().splitlines() == ["fmaps: terminated (SIGTERM); nothing written"]
    time.sleep(0.2)
    assert not any(alive(w) for w in workers), "the forked worker outlived the command"
    assert _listing(out) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc: Linux")
def test_sigterm_stops_a_collection_and_its_pool_workers(tmp_path):
    s = icosphere(4)
    paths = []
    for i, scale in enumerate(([1, 1, 1], [1, 1.1, 0.9], [0.9, 1, 1.1])):
        paths.append(tmp_path / f"m{i}.off")
        fc.Mesh(s.vertices * scale, s.faces).save(paths[-1])
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "fmaps_core", "collection", *paths, "--out", tmp_path / "O",
                             "--k", "60", "--jobs", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    assert proc.stdout.readline().startswith(b"3 shapes")
    deadline = time.monotonic() + 60
    workers = []
    while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
        workers = _forked_children(proc.pid)
        time.sleep(0.02)
    assert workers, "no pool worker started"
    time.sleep(0.3)
    t = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 143, stderr
    assert time.monotonic() - t < 10  # the pool's queued jobs are not run first
    time.sleep(0.2)
    assert not any(alive(w) for w in workers)
    assert sorted(os.listdir(tmp_path)) == ["m0.off", "m1.off", "m2.off"]  # no output, no staging folder


_HALF_SENT = """
import os, signal, struct, sys, time
from fmaps_core.collection import runners


class Stop(BaseException):
    pass


def stop(*_):
    raise Stop


def half_sent(task):  # the parent is stopped while this worker is in the middle of sending its result
    frame = sys._getframe()
    while "result_queue" not in frame.f_locals:
        frame = frame.f_back
    os.write(frame.f_locals["result_queue"]._writer.fileno(), struct.pack("!i", 1 << 20) + bytes(100))
    os.kill(os.getppid(), signal.SIGTERM)
    time.sleep(600)


signal.signal(signal.SIGTERM, stop)
runners._local_task = half_sent
runner = runners.LocalRunner([None], 2)
try:
    list(runner.run([("basis", 0, None, {}, os.getpid())]))
except Stop:
    runner.close(abort=True)
    print("stopped")
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork: Linux")
def test_a_worker_killed_while_sending_its_result_does_not_hang_the_exit():
    # The pool's thread is left reading a message that the killed worker will never finish.
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", _HALF_SENT], capture_output=True, env=env, timeout=30)
    assert (proc.returncode, proc.stdout) == (0, b"stopped\n"), proc.stderr.decode()


_SECOND_SIGNAL = """
import os, signal, sys, time
import concurrent.futures.process as cfp
from fmaps_core import cli
from fmaps_core.collection import runners

signal.signal(signal.SIGTERM, cli._on_sigterm)
pid_file, t0 = sys.argv[1], time.time()


def job(task):
    if task[1] == 0:  # worker A: busy; the parent is stopped meanwhile
        with open(pid_file, "w") as fh:
            fh.write(str(os.getpid()))
        time.sleep(0.5)
        os.kill(os.getppid(), signal.SIGTERM)
        time.sleep(600)
    time.sleep(max(0.0, t0 + 1.2 - time.time()))
    return bytes(20 << 20)  # worker B: a large result, being sent when the pool is stopped


def slow_broken(self, *a):  # widens the pool thread's window between its last read and its terminate()
    time.sleep(1.0)
    broken(self, *a)


def kill(self, n=[0]):  # the first kill is followed by a second signal, in the middle of the abort
    n[0] += 1
    if n[0] == 1:
        with open(pid_file) as fh:
            os.kill(int(fh.read()), signal.SIGKILL)
        os.kill(os.getpid(), signal.SIGTERM)
    os.kill(self.pid, signal.SIGKILL)


runners._local_task = job
broken = cfp.BrokenProcessPool.__init__
cfp.BrokenProcessPool.__init__ = slow_broken
cfp.mp.process.BaseProcess.kill = kill
runner = runners.LocalRunner([None], 2)
try:
    try:  # as map_collection does
        list(runner.run([("basis", i, None, {}, os.getpid()) for i in range(2)]))
    except BaseException:
        runner.close(abort=True)
        raise
    finally:
        runner.close()
except cli._Terminated:
    print("stopped")
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork: Linux")
def test_a_second_signal_during_the_abort_does_not_hang_the_exit(tmp_path):
    # Cut short, the abort left a worker that had the parent's SIGTERM handler, and the pool's thread waited for it.
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", _SECOND_SIGNAL, str(tmp_path / "pid")], capture_output=True, env=env,
                          timeout=30)
    assert (proc.returncode, proc.stdout) == (0, b"stopped\n"), proc.stderr.decode()


def test_sigterm_during_the_write_removes_the_temporary_files(meshes, tmp_path, monkeypatch):
    outdir = tmp_path / "out"
    outdir.mkdir()
    (outdir / "m.npz").write_bytes(b"OLD")
    real = np.savetxt

    def savetxt_then_signal(fh, *a, **kw):
        real(fh, *a, **kw)
        os.kill(os.getpid(), signal.SIGTERM)  # a real signal, in the middle of writing the outputs
        time.sleep(1)

    monkeypatch.setattr(np, "savetxt", savetxt_then_signal)
    rc, _, stderr = _match(meshes, outdir / "m.npz", "--point-map", outdir / "t.txt")
    assert rc == 143 and stderr.splitlines() == ["fmaps: terminated (SIGTERM); nothing written"]
    assert _listing(outdir) == ["m.npz"] and (outdir / "m.npz").read_bytes() == b"OLD"
    assert signal.getsignal(signal.SIGTERM) is not cli._on_sigterm  # the handler is put back


# ------------------------------------------------------------------------------ 11: modes
def test_new_outputs_follow_the_umask_and_existing_ones_keep_their_mode(meshes, tmp_path):
    old = os.umask(0o027)
    try:
        existing = tmp_path / "t.txt"
        existing.write_text("OLD")
        os.chmod(existing, 0o604)
        rc, _, stderr = _match(meshes, tmp_path / "m.npz", "--point-map", existing)
    finally:
        os.umask(old)
    assert rc == 0, stderr
    assert stat.S_IMODE(os.stat(tmp_path / "m.npz").st_mode) == 0o640
    assert stat.S_IMODE(os.stat(existing).st_mode) == 0o604
    assert existing.read_text() != "OLD"


def test_read_only_output_is_refused_not_replaced(meshes, tmp_path):
    ro = tmp_path / "m.npz"
    ro.write_bytes(b"OLD")
    os.chmod(ro, 0o444)
    rc, stdout, stderr = _match(meshes, ro)
    _one_error_line(rc, stderr, str(ro), "read-only")
    assert ro.read_bytes() == b"OLD" and stat.S_IMODE(os.stat(ro).st_mode) == 0o444


def _as_nobody(fn):
    """fn() in a forked child running as the user nobody; returns its (exit code, output)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        code = 99
        try:
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)
            rc, out, err = fn()
            os.write(w, (out + err).encode())
            code = rc
        finally:
            os._exit(code)
    os.close(w)
    with os.fdopen(r) as fh:
        text = fh.read()
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status), text


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="needs root to become nobody")
@pytest.mark.parametrize("case", ["read-only-file", "owner-only-file", "read-only-folder"])
def test_permissions_as_a_user_without_root_rights(case, meshes, tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(tmp_path, 0o755)
    os.chmod(shared, 0o777)
    for n in ("a", "b"):
        (shared / f"{n}.off").write_bytes(Path(meshes[n]).read_bytes())
        os.chmod(shared / f"{n}.off", 0o644)
    target = shared / "m.npz"
    if case == "read-only-folder":
        target = shared / "locked" / "m.npz"
        target.parent.mkdir()
        os.chmod(target.parent, 0o555)
    else:
        target.write_bytes(b"OLD")
        os.chmod(target, 0o444 if case == "read-only-file" else 0o600)  # 0600 root's: nobody cannot write it
    rc, text = _as_nobody(lambda: _run(["match", shared / "a.off", shared / "b.off", "--out", target, "--k", K,
                                        "--jobs", 1]))
    assert rc == 2, text
    assert text.startswith("fmaps: error: ") and text.count("\n") == 1 and str(target) in text, text
    if case == "read-only-folder":
        assert os.listdir(target.parent) == []
    else:
        assert target.read_bytes() == b"OLD" and sorted(os.listdir(shared)) == ["a.off", "b.off", "m.npz"]


# ------------------------------------------------------------------------------ 13: n_jobs equals serial
def test_threaded_nearest_neighbours_equal_serial_at_near_ties():
    rng = np.random.default_rng(0)
    Y = rng.standard_normal((2000, 30))
    a = rng.integers(0, 2000, 2000)
    X = (Y[a] + Y[(a + 1) % 2000]) / 2 + 1e-9 * rng.standard_normal((2000, 30))  # two points almost equally near
    serial = nearest_neighbors(X, Y, "brute", 1)
    for n_threads in (2, 3, 4):
        np.testing.assert_array_equal(nearest_neighbors(X, Y, "brute", n_threads), serial)


def test_jobs_1_and_2_give_the_same_bits(meshes, tmp_path):
    for j in (1, 2):
        rc, _, stderr = _run(["match", meshes["a"], meshes["b"], "--out", tmp_path / f"m{j}.npz", "--k", K, "--jobs", j])
        assert rc == 0, stderr
    m1, m2 = fc.Match.load(tmp_path / "m1.npz"), fc.Match.load(tmp_path / "m2.npz")
    assert m1.C.tobytes() == m2.C.tobytes()
    np.testing.assert_array_equal(m1.target_to_source, m2.target_to_source)


# ------------------------------------------------------------------------------ 14: option errors
@pytest.mark.parametrize("jobs", ["0", "-1", "two"])
def test_match_refuses_jobs_below_1_in_one_line(jobs, meshes, tmp_path):
    rc, _, stderr = _run(["match", meshes["a"], meshes["b"], "--out", tmp_path / "m.npz", "--jobs", jobs])
    _one_error_line(rc, stderr, "--jobs")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("argv", [["--refine", "bogus"], ["--k", "ten"], ["--frobnicate"]])
def test_a_bad_option_value_is_one_line_not_a_usage_block(argv, meshes, tmp_path):
    rc, stdout, stderr = _run(["match", meshes["a"], meshes["b"], "--out", tmp_path / "m.npz", *argv])
    _one_error_line(rc, stderr, "--help')")
    assert stdout == ""


# ------------------------------------------------------------------------------ 15: the mesh path
def test_a_folder_given_as_the_mesh_says_so(meshes, tmp_path):
    rc, _, stderr = _run(["match", tmp_path, meshes["b"], "--out", tmp_path / "m.npz"])
    _one_error_line(rc, stderr, "is a folder")


def test_a_real_scheduler_passes_the_probe():
    distributed = pytest.importorskip("dask.distributed")
    from fmaps_core.collection.dask_connect import connect_client

    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        client = connect_client(cluster.scheduler_address)
        try:
            assert client.submit(abs, -3).result(timeout=30) == 3
        finally:
            client.close()


def test_a_truncated_obj_gets_a_one_line_warning(meshes, tmp_path):
    a = fc.Mesh.load(meshes["a"])
    cut = tmp_path / "cut.obj"
    lines = [f"v {x!r} {y!r} {z!r}\n" for x, y, z in a.vertices.tolist()]
    lines += [f"f {p + 1} {q + 1} {r + 1}\n" for p, q, r in a.faces.tolist()[: a.n_faces // 5]]
    cut.write_text("".join(lines))  # cut after a whole line
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "fmaps_core", "match", cut, meshes["b"], "--out", tmp_path / "m.npz",
                           "--k", "100000"], capture_output=True, text=True, env=env, timeout=60)
    lines = proc.stderr.splitlines()
    assert len(lines) == 2 and lines[0].startswith("fmaps: warning: cut.obj: only ") and "truncated" in lines[0], proc.stderr
    assert lines[1].startswith("fmaps: error: --k 100000") and proc.returncode == 2
