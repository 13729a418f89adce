"""Output files of the command line: all checked before any work, then written all or nothing.

Every output is written to a hidden temporary file beside it and renamed over it only when all of a
command's outputs are complete. A new file gets the mode any tool's output gets (0666 less the umask),
an existing one keeps its mode. Before any work each output must be: in a folder that can be written
(or created), not an input, not another output, and a regular file or a new name; a read-only file is
refused rather than replaced. Errors name the user's path, never the temporary file.
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile

from .errors import FmapsError, OptionError

__all__ = ["check_outputs", "write_outputs", "check_folder_output", "write_folder"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def new_file_mode() -> int:
    """0666 less the umask: the mode ``open(path, 'w')`` gives a new file."""
    return 0o666 & ~_umask()


def _same(a, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _folder_error(folder):
    """Why files cannot be made in ``folder`` (created if missing), or None."""
    existing = folder
    while not os.path.exists(existing):
        parent = os.path.dirname(existing)
        if parent == existing:
            break
        existing = parent
    if not os.path.isdir(existing):
        return f"{existing} is not a folder"
    if existing != folder:
        return None if os.access(existing, os.W_OK | os.X_OK) else f"cannot create folders in {existing} (permission denied)"
    try:  # the real test (root passes os.access everywhere; a read-only file system does not)
        fd, probe = tempfile.mkstemp(prefix=".fmaps-probe.", dir=folder)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        return f"cannot write in the folder {folder} ({exc.strerror})"
    return None


def _file_error(path):
    """Why ``path`` cannot be replaced by a new file, or None (it is new, or a writable regular file)."""
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None  # new, or in a "folder" that is a file: the folder check says which
    except OSError as exc:
        return f"cannot use it ({exc.strerror})"
    if stat.S_ISDIR(st.st_mode):
        return "is a folder; give a file name"
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file (a device, pipe or socket); give a new file name"
    if not (st.st_mode & 0o222) or not os.access(path, os.W_OK):
        return "is read-only; make it writable (chmod u+w) or give another name"
    return None


def check_outputs(outputs, inputs=()) -> None:
    """Refuse, before any work, outputs ((path, option) pairs) that cannot be written as asked."""
    seen = []
    for path, option in outputs:
        if path is None:
            continue
        if not str(path).strip():
            raise OptionError(f"{option} is empty; give a file name.")
        path = os.fspath(path)
        for inp in inputs:
            if inp is not None and os.path.exists(inp) and _same(path, inp):
                raise OptionError(f"{path}: {option} names an input file ({inp}); give another name, the input would be lost.")
        for other, other_option in seen:
            if _same(path, other):
                raise OptionError(f"{path}: {option} and {other_option} name the same file; give two different names.")
        why = _file_error(path)
        if why is None:
            why = _folder_error(os.path.dirname(os.path.abspath(path)))
        if why is not None:
            raise OptionError(f"{path}: {why} ({option}); nothing was done.")
        seen.append((path, option))


def _stage(path, folder):
    """A new temporary file beside ``path`` with the mode the output will have."""
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    os.close(fd)
    keep_mode(tmp, path)
    return tmp


def keep_mode(tmp, path) -> None:
    """Give ``tmp`` the mode (and, as root, the owner) of ``path``, or the umask's mode if it is new."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        os.chmod(tmp, new_file_mode())
        return
    os.chmod(tmp, stat.S_IMODE(st.st_mode))
    if hasattr(os, "geteuid") and os.geteuid() == 0 and (st.st_uid, st.st_gid) != (0, 0):
        try:
            os.chown(tmp, st.st_uid, st.st_gid)
        except OSError:
            pass


def write_outputs(outputs) -> None:
    """Write every (path, write(fh)) to a temporary file first; rename them only when all are complete."""
    staged = []
    try:
        for path, write in outputs:
            folder = os.path.dirname(os.path.abspath(path))
            try:
                os.makedirs(folder, exist_ok=True)
                tmp = _stage(path, folder)
                staged.append((tmp, path))
                with open(tmp, "wb") as fh:
                    write(fh)
            except OSError as exc:
                raise OSError(exc.errno, exc.strerror, path) from None
        for tmp, path in staged:
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise OSError(exc.errno, exc.strerror, path) from None
    finally:
        for tmp, _ in staged:
            if os.path.exists(tmp):
                os.remove(tmp)


def check_folder_output(folder, names, inputs=(), option="--out") -> None:
    """An output folder and the files ``names`` it will get: checked before any work (see check_outputs)."""
    if not str(folder).strip():
        raise OptionError(f"{option} is empty; give a folder name.")
    folder = os.fspath(folder)
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise OptionError(f"{folder}: exists and is not a folder; {option} takes a folder.")
    why = _folder_error(folder) if os.path.isdir(folder) else _folder_error(os.path.dirname(os.path.abspath(folder)))
    if why is not None:
        raise OptionError(f"{folder}: {why} ({option}); nothing was done.")
    check_outputs([(os.path.join(folder, n), f"{option} file {n}") for n in names], inputs)


def write_folder(folder, save) -> list:
    """``save(staging)`` into a hidden folder beside ``folder``, then moved in; returns the names written.

    A new folder is renamed into place at once. Into an existing folder the files are moved one by one
    (each replaced atomically; other files there are left alone); if a move fails, the error says
    which files were already moved.
    """
    folder = os.path.abspath(os.fspath(folder))
    parent = os.path.dirname(folder)
    os.makedirs(parent, exist_ok=True)
    staging = tempfile.mkdtemp(prefix=f".{os.path.basename(folder)}.", suffix=".tmp", dir=parent)
    moved = []
    try:
        save(staging)
        names = sorted(os.listdir(staging))
        for name in names:
            keep_mode(os.path.join(staging, name), os.path.join(folder, name))
        if not os.path.exists(folder):
            os.chmod(staging, 0o777 & ~_umask())
            os.rename(staging, folder)
            return names
        for name in names:
            try:
                os.replace(os.path.join(staging, name), os.path.join(folder, name))
            except OSError as exc:
                done = f"; already written: {', '.join(moved)}" if moved else "; nothing written"
                raise FmapsError(f"{os.path.join(folder, name)}: {exc.strerror}{done}.") from None
            moved.append(name)
        return names
    finally:
        if os.path.isdir(staging):
            shutil.rmtree(staging, ignore_errors=True)
