"""The batch command for TDs: its options, every bad input refused before any solve with one
``fmaps batch: error:`` line and exit status 2, each target's verdict in the report, --require-good."""

import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "core"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import shapes  # noqa: E402
from bpy_helpers import new_object, paint  # noqa: E402

import fmaps_core as fc  # noqa: E402
from fmaps_addon import batch, properties  # noqa: E402


@pytest.fixture(scope="module")
def blend(tmp_path_factory):
    """A saved scene: a body with groups, its shuffled twin (a good map), a bent tube (a failed one), an empty."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    body = shapes.creature(False, 3)
    perm = np.random.default_rng(0).permutation(body.n_vertices)
    src = new_object("Body", body)
    z = (body.vertices[:, 2] - body.vertices[:, 2].min()) / np.ptp(body.vertices[:, 2])
    paint(src, "top.L", np.clip((z - 0.6) / 0.4, 0, 1))
    paint(src, "bottom.R", np.clip((0.4 - z) / 0.4, 0, 1))
    new_object("Twin", fc.Mesh(body.vertices[perm], np.argsort(perm)[body.faces]))
    tv, tf = shapes.tube(16, 60, 0.15, 4.0)
    new_object("Tube", fc.Mesh(shapes.bend_z(tv, 1.0), tf))
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    path = tmp_path_factory.mktemp("batch") / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def _run(*args):
    return subprocess.run([sys.executable, "-m", "fmaps_addon.batch", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)


def test_the_options_take_the_operators_and_the_cores_defaults():
    args = batch._parser().parse_args(["x.blend", "--source", "A", "--targets", "B", "--out", "o.blend"])
    tp = properties.TransferProperties
    assert args.groups == properties.default(tp, "group_pattern")
    assert args.max_influences == properties.default(tp, "max_influences")
    assert args.normalize is properties.default(tp, "normalize")
    assert args.locked == properties.default(tp, "lock_handling")
    assert args.orientation == fc.matching.options.declared("orientation").default
    assert args.k == fc.matching.options.declared("k").default
    assert args.k_precise is None and args.k_precise == fc.matching.options.declared("k_precise").default
    locked = next(a for a in batch._parser()._actions if a.dest == "locked")
    assert locked.choices == [item[0] for item in properties.LOCK_ITEMS]


def test_a_good_target_with_the_options(blend, tmp_path):
    out = tmp_path / "good.blend"
    p = _run(blend, "--source", "Body", "--targets", "Twin", "--vertex-groups", "--groups", "*.L",
                "--max-influences", "1", "--no-normalize", "--locked", "overwrite", "--orientation", "any", "--k", "30",
                "--require-good", "--confidence", "--out", out)
    assert p.returncode == 0, p.stderr
    assert "Body -> Twin: 1 groups (new map), verdict good" in p.stdout
    assert "Body -> Twin: verdict good" in p.stdout
    check = f"""
import json, bpy
bpy.ops.wm.open_mainfile(filepath={str(out)!r})
t = bpy.data.objects["Twin"]
print(json.dumps([[g.name for g in t.vertex_groups], json.loads(t["fmaps_map"])["info"]["quality"]["verdict"],
                  json.loads(t["fmaps_map"])["info"]["blender"]["orientation"], "fmaps_confidence" in t.data.attributes]))
"""
    r = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == '[["top.L"], "good", "any", true]'


def test_k_precise_makes_and_stores_a_precise_map(blend, tmp_path):
    out = tmp_path / "precise.blend"
    p = _run(blend, "--source", "Body", "--targets", "Twin", "--vertex-groups", "--k", "30", "--k-precise", "40",
             "--out", out)
    assert p.returncode == 0, p.stderr
    assert "Body -> Twin: 2 groups (new map), verdict " in p.stdout
    check = f"""
import json, bpy
bpy.ops.wm.open_mainfile(filepath={str(out)!r})
t = bpy.data.objects["Twin"]
r = json.loads(t["fmaps_map"])
print(json.dumps([len(r["C"]), len(r["C"][0]), r["info"]["k_precise"], r["info"]["blender"]["k_precise"],
                  [g.name for g in t.vertex_groups]]))
"""
    r = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == '[40, 40, 40, 40, ["top.L", "bottom.R"]]'


def test_require_good_exits_3_and_writes_nothing(blend, tmp_path):
    out = tmp_path / "never.blend"
    p = _run(blend, "--source", "Body", "--targets", "Twin", "Tube", "--vertex-groups", "--k", "30",
                "--require-good", "--out", out)
    assert p.returncode == 3, p.stderr
    assert "Body -> Twin: verdict good" in p.stdout and "Body -> Tube: verdict failed (" in p.stdout
    assert p.stderr.strip().splitlines()[-1] == "fmaps batch: not good: Tube; nothing was saved (--require-good)."
    assert not out.exists()
    # Without it, a failed map writes no vertex groups: one error line, exit 2, nothing saved.
    p = _run(blend, "--source", "Body", "--targets", "Tube", "--vertex-groups", "--k", "30", "--out", out)
    assert p.returncode == 2 and not out.exists()
    (line,) = p.stderr.strip().splitlines()
    assert line.startswith("fmaps batch: error: the map failed (Tube: ")


@pytest.mark.parametrize("case", ["missing out folder", "not a blend", "no such file", "source as target",
                                  "not a mesh", "no such object", "out not a blend", "bad choice", "too small k",
                                  "k-precise not above k", "k-precise not a number"])
def test_bad_input_is_one_line_exit_2_before_any_solve(blend, tmp_path, case):
    out = tmp_path / "out.blend"
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    fake = tmp_path / "fake.blend"
    fake.write_text("not a blend file")
    args, want = {
        "missing out folder": ([blend, "--targets", "Twin", "--out", tmp_path / "nowhere" / "out.blend"],
                               f"--out {tmp_path / 'nowhere' / 'out.blend'}: no folder {tmp_path / 'nowhere'}."),
        "not a blend": ([text, "--targets", "Twin", "--out", out], f"{text}: not a .blend file."),
        "no such file": ([tmp_path / "gone.blend", "--targets", "Twin", "--out", out],
                         f"{tmp_path / 'gone.blend'}: no such file."),
        "source as target": ([blend, "--targets", "Twin", "Body", "--out", out], "Body: the source cannot be its own target."),
        "not a mesh": ([blend, "--targets", "Empty", "--out", out], "Empty: not a mesh object; select mesh objects."),
        "no such object": ([blend, "--targets", "Nobody", "--out", out], f"{blend}: no object named Nobody."),
        "out not a blend": ([blend, "--targets", "Twin", "--out", tmp_path / "out.txt"],
                            f"--out {tmp_path / 'out.txt'}: the output must be a .blend file."),
        "bad choice": ([blend, "--targets", "Twin", "--locked", "steal", "--out", out], None),
        "too small k": ([blend, "--targets", "Twin", "--k", "5000", "--out", out], None),
        "k-precise not above k": ([blend, "--targets", "Twin", "--k", "30", "--k-precise", "30", "--out", out],
                                  "precision functions (k_precise) must be a whole number above the eigenfunctions "
                                  "k = 30, got 30; set it higher or turn the precise map off."),
        "k-precise not a number": ([blend, "--targets", "Twin", "--k-precise", "many", "--out", out],
                                   "argument --k-precise: invalid int value: 'many'"),
    }[case]
    p = _run(*args[:1], "--source", "Body", *args[1:], "--vertex-groups")
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fmaps batch: error: "), lines
    if want is not None:
        assert lines[0] == f"fmaps batch: error: {want}"
    assert "Traceback" not in p.stderr and not out.exists()
    assert "verdict" not in p.stdout  # refused before any solve (a solve reports each target's verdict)
    if case == "not a blend":  # a file named .blend that is not one: refused as well
        p = _run(fake, "--source", "Body", "--targets", "Twin", "--out", out)
        assert p.returncode == 2
        assert p.stderr.strip() == f"fmaps batch: error: {fake}: not a .blend file (it does not start as one)."
