"""The Laplace-Beltrami bases cached on disk (fmaps_core's ``cache_dir``), keyed by geometry.

A reopened file or a new session does not pay the eigensolve again.
"""

from __future__ import annotations

__all__ = ["BASES_CACHE_BYTES", "BASES_CACHE_ENV", "basis_cache_dir", "prune_basis_cache"]

BASES_CACHE_ENV = "FMAPS_BASES_CACHE"  # a folder for the bases on disk; "off" for none
BASES_CACHE_BYTES = 500 * 2**20  # the oldest cached bases are deleted beyond this
_bases_cache_folder = []  # the folder found on the first call (bpy is asked once, on the main thread)


def basis_cache_dir():
    """The folder the bases are cached in on disk (fmaps_core's ``cache_dir``), or None for no cache.

    Keyed by geometry, so a reopened file or a new session does not pay the eigensolve again.

    The extension's user directory (``bpy.utils.extension_path_user(..., path="bases")``) when installed as
    an extension, else (running from source, tests) ``fmaps_bases`` in the temporary folder; the
    environment variable FMAPS_BASES_CACHE names another folder, or "off". Files beyond BASES_CACHE_BYTES,
    oldest first, are deleted on each call.
    """
    import os

    env = os.environ.get(BASES_CACHE_ENV)
    if env is not None:
        folder = None if env.strip().lower() in ("", "off", "none", "0") else env
    else:
        if not _bases_cache_folder:
            _bases_cache_folder.append(_default_cache_folder())
        folder = _bases_cache_folder[0]
    if folder is not None:
        prune_basis_cache(folder)
    return folder


def _default_cache_folder():
    import os
    import tempfile

    try:
        import bpy

        return bpy.utils.extension_path_user(__package__, path="bases", create=True)
    except (ImportError, ValueError, AttributeError, OSError):  # not an installed extension
        return os.path.join(tempfile.gettempdir(), "fmaps_bases")


def prune_basis_cache(folder, limit_bytes=None):
    """Delete the oldest cached bases in ``folder`` until the rest fit in ``limit_bytes``; returns the names deleted.

    Oldest by modification time, .npz files only; ``limit_bytes`` defaults to BASES_CACHE_BYTES.
    """
    import os

    limit = BASES_CACHE_BYTES if limit_bytes is None else int(limit_bytes)
    try:
        entries = [e for e in os.scandir(folder) if e.is_file() and e.name.endswith(".npz")]
        files = sorted(((e.stat().st_mtime, e.stat().st_size, e.path) for e in entries), reverse=True)
    except OSError:
        return []
    deleted, total = [], 0
    for _, size, path in files:  # newest first: keep while they fit
        total += size
        if total > limit:
            try:
                os.remove(path)
                deleted.append(os.path.basename(path))
            except OSError:
                pass
    return deleted
