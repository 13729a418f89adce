"""The packaged extension: the zip `make extension` builds installs and runs in a fresh bpy session.

The first run downloads the wheels this platform needs into wheels/ (ignored by git); later runs reuse them.
"""

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "sample_scenes"))
import build_extension  # noqa: E402
from bpy_helpers import skin_weights  # noqa: E402
from make_pair import make_pair  # noqa: E402

import fmaps_core as fc  # noqa: E402

MANIFEST = tomllib.loads((ROOT / "blender_manifest.toml").read_text())


@pytest.fixture(scope="module")
def blender_ext():
    return build_extension.blender_ext_module(build_extension.bpy_scripts_dir())


@pytest.fixture(scope="module")
def extension_zip(tmp_path_factory, blender_ext):
    """This platform's extension zip, built (and validated) by the code path of `make extension`."""
    platform = blender_ext.platform_from_this_system()
    [path] = build_extension.build([platform], out_dir=tmp_path_factory.mktemp("extension"))
    return path


# The Python of each supported Blender series: 4.2 to 5.0 run 3.11, 5.1 runs 3.13.
BLENDER_PYTHONS = {(4, 2, 13): (3, 11), (5, 0, 1): (3, 11), (5, 1, 0): (3, 13)}


def _wheel_tags(wheels):
    """(name, python tag) of each wheel file name."""
    return sorted((Path(w).name.split("-")[0], Path(w).name.split("-")[-3]) for w in wheels)


def test_manifest_bundles_scipy_and_trimesh_for_every_platform(blender_ext):
    assert MANIFEST["schema_version"] == "1.0.0" and MANIFEST["blender_version_min"] == "4.2.13"
    assert MANIFEST["license"] == ["SPDX:GPL-3.0-or-later"]
    assert sorted(MANIFEST["platforms"]) == ["linux-x64", "macos-arm64", "macos-x64", "windows-x64"]
    for platform in MANIFEST["platforms"]:
        wheels = build_extension.manifest_wheels_for([platform], MANIFEST, blender_ext)
        # One scipy per supported Python (Blender installs the one tagged with its own); numpy is Blender's own.
        assert _wheel_tags(wheels) == [("scipy", "cp311"), ("scipy", "cp313"), ("trimesh", "py3")], platform
        assert blender_ext.python_versions_from_wheels(wheels) == {(3, 11), (3, 13)}, wheels


@pytest.mark.parametrize("blender, python, accepted", [
    *[(b, py, True) for b, py in BLENDER_PYTHONS.items()],
    ((4, 2, 0), (3, 11), False),  # unpacks the wheels of every Python, so would import the cp313 scipy
    ((5, 2, 0), (3, 13), False),  # blender_version_max is exclusive: 5.2 is untested
    ((5, 1, 0), (3, 12), False),  # a Python no bundled scipy wheel is for
])
def test_blender_accepts_the_extension_exactly_where_it_is_supported(blender_ext, blender, python, accepted):
    """Blender's own install check (manifest versions + the Python versions it reads off the wheel names)."""
    item = {k: MANIFEST[k] for k in ("blender_version_min", "blender_version_max", "platforms")}
    pythons = blender_ext.python_versions_from_wheels(MANIFEST["wheels"])
    item["python_versions"] = [".".join(map(str, v)) for v in pythons]
    why = []
    skip = blender_ext.repository_filter_skip(item, filter_blender_version=blender, filter_platform="linux-x64",
                                              filter_python_version=(*python, 0), skip_message_fn=why.append,
                                              error_fn=pytest.fail)
    assert skip is not accepted, why


def test_zip_layout(extension_zip):
    import zipfile

    names = set(zipfile.ZipFile(extension_zip).namelist())
    addon = {p.name for p in (ROOT / "fmaps_addon").glob("*.py")}
    core = {f"fmaps_core/{p.name}" for p in (ROOT / "fmaps_core").glob("*.py")}
    assert "__init__.py" in addon and addon | core | {"blender_manifest.toml"} <= names
    wheels = [n for n in names if n.startswith("wheels/")]
    assert _wheel_tags(wheels) == [("scipy", "cp311"), ("scipy", "cp313"), ("trimesh", "py3")]
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]


def test_installed_extension_runs_its_operators(extension_zip, tmp_path):
    """Install + enable in a fresh session with only the zip's scipy/trimesh/fmaps_core importable, then run
    Compute Map and Transfer Vertex Groups on a generated pair and check what they wrote."""
    source, target, truth = make_pair(1500, 1700, bend=0.2)
    weights = skin_weights(source.vertices)
    names = list(weights)
    pair, out = tmp_path / "pair.npz", tmp_path / "out.json"
    np.savez(pair, source_v=source.vertices, source_f=source.faces, target_v=target.vertices,
             target_f=target.faces, group_names=np.array(names), weights=np.column_stack(list(weights.values())),
             k=100)
    home = tmp_path / "home"  # Blender's user resources (extensions, config) go here, never into the real home
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "FMAPS_BASES_CACHE", "BLENDER_USER_CONFIG",
                                                            "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS",
                                                            "BLENDER_USER_DATAFILES")}
    env.update(HOME=str(home), BLENDER_USER_RESOURCES=str(home / "blender"), OPENBLAS_NUM_THREADS="1")
    session = Path(__file__).with_name("extension_session.py")
    p = subprocess.run([sys.executable, str(session), str(extension_zip), str(pair), str(out)], capture_output=True,
                       text=True, cwd=tmp_path, env=env, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-4000:]
    got = json.loads(out.read_text())

    ext_dir = Path(got["extensions_dir"])
    assert ext_dir == home / "blender" / "extensions" and got["enabled"] and got["install"] == ["FINISHED"]
    assert got["operators"] == ["fmaps_compute_map", "fmaps_preview_map", "fmaps_refine_map", "fmaps_select_doubtful",
                                "fmaps_transfer_coordinates", "fmaps_transfer_segmentation",
                                "fmaps_transfer_vertex_groups"]
    # The add-on ran on the bundled wheels and its vendored fmaps_core, not on the development copies.
    assert Path(got["files"]["scipy"]).is_relative_to(ext_dir / ".local")
    assert Path(got["trimesh"]).is_relative_to(ext_dir / ".local")
    assert Path(got["files"]["bl_ext.user_default.fmaps.fmaps_core"]).is_relative_to(ext_dir / "user_default" / "fmaps")
    # Of the two scipy wheels in the zip Blender unpacked only the one for the Python it runs.
    assert got["scipy_wheel_tags"] == [[f"cp{sys.version_info[0]}{sys.version_info[1]}"]]
    assert got["core_is_vendored"] and not got["top_level_core"]

    assert got["compute_map"] == ["FINISHED"] and got["transfer_vertex_groups"] == ["FINISHED"]
    record = got["record"]
    assert np.shape(record["C"]) == (100, 100) and record["info"]["blender"]["source"] == "Source"
    assert record["format_version"] == 2 and record["info"]["blender"]["version"] == fc.__version__
    assert got["point_map_type"] == "INT"
    T = np.array(got["target_to_source"])
    assert T.shape == (len(target.vertices),)
    assert fc.geodesic_errors(source, T, truth).mean() < 0.05
    raw = np.column_stack([weights[n] for n in names])[truth]
    total = raw.sum(axis=1, keepdims=True)
    want = np.divide(raw, total, out=np.zeros_like(raw), where=total > 0)
    have = np.array(got["weights"])
    assert np.mean(np.abs(have - want), axis=0).max() < 0.05
    sums = have.sum(axis=1)
    assert np.allclose(sums[sums > 0], 1.0, atol=1e-5)
    # The bases went into the extension's own user directory, in the session's home.
    assert Path(got["bases_cache"]) == Path(got["extension_user_dir"]) / "bases"
    assert Path(got["bases_cache"]).is_relative_to(home) and len(got["bases_cached"]) == 2


def test_add_on_uses_the_standalone_core_in_development():
    """Outside an installed extension (no vendored copy) fmaps_addon falls back to the fmaps_core package."""
    from fmaps_addon import _core

    assert _core.fc is fc


def test_unknown_platform_is_one_clear_error(tmp_path):
    with pytest.raises(build_extension.BuildError, match="platform linux-riscv64 is not in blender_manifest.toml"):
        build_extension.build(["linux-riscv64"], out_dir=tmp_path)
    assert not list(tmp_path.iterdir())  # nothing staged or built
