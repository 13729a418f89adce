"""The version is defined once, in fmaps_core/_version.py; the package metadata and the Blender manifest follow it."""

import sys
import tomllib
from pathlib import Path

import pytest

import fmaps_core as fc
from fmaps_core import _version

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import build_extension  # noqa: E402


def test_package_version_is_the_one_in_version_py():
    assert fc.__version__ == _version.__version__ == build_extension.core_version()


def test_pyproject_reads_the_version_from_version_py():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "fmaps_core._version.__version__"}


def test_blender_manifest_carries_the_same_version():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["version"] == _version.__version__
    assert build_extension.check_manifest_version(manifest) == _version.__version__


def test_a_drifted_manifest_stops_the_build():
    with pytest.raises(build_extension.BuildError, match="says version = '0.0.9' but fmaps_core/_version.py"):
        build_extension.check_manifest_version({"version": "0.0.9"}, "0.1.0")


def test_py_typed_ships_with_the_package():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert (ROOT / "fmaps_core" / "py.typed").is_file()
    assert "py.typed" in project["tool"]["setuptools"]["package-data"]["fmaps_core"]
