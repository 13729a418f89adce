"""Errors raised by fmaps_core: one clear message saying what is wrong, where, and what to do.

Every error derives from :class:`FmapsError`; those about bad input (mesh, map, option) are also
``ValueError``, so callers that catch ``ValueError`` keep working.
"""


class FmapsError(Exception):
    """Base class of every error fmaps_core raises on purpose."""


class MeshError(FmapsError, ValueError):
    """A mesh cannot be used as given (empty, no faces, NaN coordinates, bad indices, unreadable file)."""


class BasisError(FmapsError):
    """The Laplace-Beltrami eigenproblem could not be solved for a mesh."""


class MapError(FmapsError, ValueError):
    """A functional or point map does not fit the shapes or bases it is used with."""


class OptionError(FmapsError, ValueError):
    """An option passed to a function is out of its documented range."""
