"""Fixtures of every add-on test."""

import warnings

import pytest


@pytest.fixture(autouse=True)
def _addon_warnings_stay_in_the_worker():
    """The add-on's warnings a test raises are kept in its process (others pass on as usual).

    pytest-xdist rebuilds a warning's class in the controller process to report it, which there would import
    fmaps_addon and bpy, and bpy crashes that process when it exits. Tests that check a warning use
    pytest.warns, which sees it first.
    """
    from fmaps_addon.mesh_io import AddonWarning  # in the test's own process only

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    for w in caught:
        if not issubclass(w.category, AddonWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
