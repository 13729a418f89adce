"""Text inputs of the command line (index files, collection lists): read as bytes, parsed defensively.

Whatever a file holds (binary bytes, a NUL, numbers too large for any mesh, a UTF-8 BOM, Windows line
ends) the caller gets the parsed values or one :class:`OptionError` naming the file and the problem.
"""

from __future__ import annotations

from .errors import OptionError

__all__ = ["read_text", "load_indices"]

_MAX_INDEX = 2**62  # far beyond any mesh, and inside int64


def read_text(path, what) -> str:
    """The file's text (UTF-8, BOM dropped); binary content is an error, not a decode traceback."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except IsADirectoryError:
        raise OptionError(f"{path}: is a folder; the {what} must be a text file.") from None
    except OSError as exc:
        raise OptionError(f"{path}: cannot read {what} ({exc.strerror}).") from None
    nul = data.find(b"\0")
    if nul >= 0:
        raise OptionError(f"{path}: the {what} file is binary (a NUL byte at offset {nul}); give a text file.")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise OptionError(f"{path}: the {what} file is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                          f"{exc.start}); give a text file.") from None
    return text[1:] if text.startswith("\ufeff") else text


def _index(token, path, what):
    if len(token) > 20 and token.lstrip("+-").isdigit():  # (int() refuses 4,300+ digits with its own error)
        raise OptionError(f"{path}: cannot read {what}: index {token[:20]}... is far outside any mesh.")
    try:
        value = int(token)
    except ValueError:
        raise OptionError(f"{path}: cannot read {what}: indices must be whole numbers, got {token[:30]!r}.") from None
    if abs(value) >= _MAX_INDEX:
        raise OptionError(f"{path}: cannot read {what}: index {token[:20]}{'...' if len(token) > 20 else ''} "
                          "is far outside any mesh.")
    return value


def load_indices(path, what, columns):
    """Whole-number indices from a text file, ``columns`` per line; one clear error otherwise."""
    import numpy as np

    rows = [ln.split("#", 1)[0].split() for ln in read_text(path, what).splitlines()]
    rows = [r for r in rows if r]
    if columns == 1:  # one index per vertex: layout does not matter, the count is checked by the caller
        rows = [[x] for r in rows for x in r]
    elif not rows:
        raise OptionError(f"{path}: the {what} file is empty.")
    elif any(len(r) != columns for r in rows):
        raise OptionError(f"{path}: cannot read {what}: lines must be pairs of vertex indices 'source target'.")
    values = [[_index(x, path, what) for x in r] for r in rows]
    out = np.asarray(values, dtype=np.int64).reshape(-1, columns)
    return out[:, 0] if columns == 1 else out
