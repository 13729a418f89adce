"""Build the Blender extension zips: ``python tools/build_extension.py [--platform linux-x64 ...]``.

The wheels listed in ``blender_manifest.toml`` are downloaded once into ``wheels/`` (ignored by git) with
``pip download --no-deps`` for the Python, ABI and platform in each wheel's name (so any Python fetches the
cp311 and cp313 wheels alike); ``build/extension/`` is staged with the manifest, the add-on at the zip root,
a vendored copy of ``fmaps_core`` inside it and the wheels of the chosen platforms; then Blender's own
extension CLI (``blender_ext.py``, shipped inside the bpy module, run with this Python) builds one zip per
platform into ``build/`` and validates each. Used by ``make extension`` and by tests/addon/test_extension.py.

The version is defined once, in ``fmaps_core/_version.py``; Blender reads the manifest's own literal
``version``, so the build refuses to run when the two differ (tests/test_version.py checks it as well).
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "blender_manifest.toml"
WHEEL_CACHE = ROOT / "wheels"
BUILD = ROOT / "build"
ADDON, CORE = "fmaps_addon", "fmaps_core"
VERSION_FILE = ROOT / CORE / "_version.py"


class BuildError(RuntimeError):
    """A step of the extension build that failed, with what to do about it."""


def core_version(path: Path = VERSION_FILE) -> str:
    """``__version__`` of ``fmaps_core/_version.py``, read without importing fmaps_core (or numpy)."""
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and [getattr(t, "id", None) for t in node.targets] == ["__version__"]:
            return ast.literal_eval(node.value)
    raise BuildError(f"{path}: no `__version__ = \"...\"` line.")


def check_manifest_version(manifest: dict, version: str | None = None) -> str:
    """The manifest's version, which must be fmaps_core's (``version``, default: read from _version.py)."""
    version = core_version() if version is None else version
    if manifest.get("version") != version:
        raise BuildError(f"{MANIFEST.name} says version = {manifest.get('version')!r} but fmaps_core/_version.py "
                         f"says {version!r}; set the manifest's version to {version!r}.")
    return version


def bpy_scripts_dir() -> Path:
    """``<bpy>/<version>/scripts`` of the installed bpy module, found without importing bpy."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy module is not installed; run `make extension` (it uses the .venv with bpy).")
    for location in spec.submodule_search_locations:
        found = sorted(Path(location).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if found:
            return found[-1].parents[3]
    raise BuildError("blender_ext.py not found inside the bpy module; is bpy 4.2 or newer installed?")


def blender_ext_module(scripts: Path):
    """Blender's extension CLI as a module (stdlib only), for its wheel-platform rules."""
    spec = importlib.util.spec_from_file_location("blender_ext", scripts / "addons_core/bl_pkg/cli/blender_ext.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def manifest_wheels_for(platforms, manifest: dict, blender_ext) -> list[str]:
    """The manifest's wheel paths that any of ``platforms`` installs (Blender's own matching rule)."""
    return [w for w in manifest.get("wheels", [])
            if any(blender_ext.blender_platform_compatible_with_wheel_platform_from_filepath(p, w) for p in platforms)]


def download_wheel(filename: str, cache: Path, python: str = sys.executable) -> Path:
    """The wheel ``filename`` from PyPI into ``cache`` (kept there: reruns do not download again)."""
    target = cache / filename
    if target.exists():
        return target
    name, version, *_, python_tag, abi_tag, platform_tags = filename[:-len(".whl")].split("-")
    cmd = [python, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:", "--dest", str(cache),
           f"{name}=={version}"]
    if platform_tags != "any":
        # Binary wheel: this exact interpreter, ABI and platform (one --platform per compressed tag).
        cmd += ["--implementation", python_tag[:2], "--python-version", python_tag[2:], "--abi", abi_tag]
        cmd += [arg for tag in platform_tags.split(".") for arg in ("--platform", tag)]
    cache.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0 or not target.exists():
        got = sorted(p.name for p in cache.glob(f"{name}-{version}-*.whl"))
        raise BuildError(f"pip could not fetch {filename} (got {got or 'nothing'}): {done.stderr.strip()[-400:]} "
                         "Fix the wheel list in blender_manifest.toml.")
    return target


def _with_list(text: str, key: str, values) -> str:
    """The manifest text with the top-level ``key = [...]`` list replaced by ``values``."""
    body = "".join(f'  "{v}",\n' for v in values)
    new, n = re.subn(rf"^{key} = \[.*?\]\n", f"{key} = [\n{body}]\n", text, count=1, flags=re.M | re.S)
    if n != 1:
        raise BuildError(f"{MANIFEST.name}: no top-level `{key} = [...]` list to fill in.")
    return new


def stage(platforms, wheels: list[Path], stage_dir: Path, manifest_text: str) -> Path:
    """``stage_dir`` = the extension's files: manifest, add-on modules at the root, ``fmaps_core/`` inside."""
    if stage_dir.exists():
        shutil.rmtree(stage_dir)
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(ROOT / ADDON, stage_dir, ignore=skip)
    shutil.copytree(ROOT / CORE, stage_dir / CORE, ignore=skip)  # found by fmaps_addon/_core.py
    (stage_dir / "wheels").mkdir()
    for w in wheels:
        try:
            os.link(w, stage_dir / "wheels" / w.name)
        except OSError:
            shutil.copy2(w, stage_dir / "wheels" / w.name)
    text = _with_list(manifest_text, "platforms", platforms)
    text = _with_list(text, "wheels", [f"./wheels/{w.name}" for w in wheels])
    (stage_dir / MANIFEST.name).write_text(text)
    return stage_dir


def _blender_ext(scripts: Path, *args) -> str:
    cli = scripts / "addons_core/bl_pkg/cli/blender_ext.py"
    tags = scripts / "modules/_bpy_internal/extensions/tags.py"  # the tag list Blender's own build enforces
    done = subprocess.run([sys.executable, str(cli), *args, "--valid-tags", str(tags)], capture_output=True,
                          text=True)
    if done.returncode != 0:
        raise BuildError(f"blender_ext {args[0]} failed: {(done.stdout + done.stderr).strip()}")
    return done.stdout


def build(platforms=None, *, out_dir: Path = BUILD, cache: Path = WHEEL_CACHE) -> list[Path]:
    """Build and validate one extension zip per platform (default: all the manifest lists); their paths."""
    scripts = bpy_scripts_dir()
    blender_ext = blender_ext_module(scripts)
    text = MANIFEST.read_text()
    manifest = tomllib.loads(text)
    check_manifest_version(manifest)
    known = manifest["platforms"]
    platforms = list(platforms or known)
    unknown = [p for p in platforms if p not in known]
    if unknown:
        raise BuildError(f"platform {', '.join(unknown)} is not in {MANIFEST.name} (it lists {', '.join(known)}).")
    wheels = [download_wheel(Path(w).name, cache) for w in manifest_wheels_for(platforms, manifest, blender_ext)]
    stage_dir = stage(platforms, wheels, out_dir / "extension", text)
    _blender_ext(scripts, "build", "--source-dir", str(stage_dir), "--output-dir", str(out_dir), "--split-platforms")
    zips = [out_dir / f"{manifest['id']}-{manifest['version']}-{p.replace('-', '_')}.zip" for p in platforms]
    for z in zips:
        _blender_ext(scripts, "validate", str(z))
    return zips


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", action="append", dest="platforms",
                    help="Blender platform to build (repeatable, e.g. linux-x64); default: every one in the manifest")
    ap.add_argument("--out", type=Path, default=BUILD, help="output folder for the zips (default: build/)")
    args = ap.parse_args(argv)
    try:
        zips = build(args.platforms, out_dir=args.out)
    except BuildError as exc:
        print(f"build_extension: error: {exc}", file=sys.stderr)
        return 2
    for z in zips:
        print(f"{z.relative_to(ROOT) if z.is_relative_to(ROOT) else z}  {z.stat().st_size / 1e6:.1f} MB (validated)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
