"""The fmaps version, defined here only: pyproject.toml reads it, blender_manifest.toml is checked against it."""

__version__ = "0.1.0"
