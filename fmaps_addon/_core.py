"""The fmaps_core the add-on uses.

The copy vendored inside the installed extension (no pip at run time), else the standalone package (development,
tests, ``python -m fmaps_addon.batch``).
"""

import importlib.util

if importlib.util.find_spec(f"{__package__}.fmaps_core") is not None:
    from . import fmaps_core as fc
else:
    import fmaps_core as fc

__all__ = ["fc"]
