"""Set the thread count of the BLAS that numpy and scipy loaded (OpenBLAS), without extra packages.

The maps here multiply many small matrices, where BLAS threads cost more than they give, and the CLI
computes the two bases in two processes; so the CLI runs BLAS single-threaded. The library changes
the setting only for the span of work it spreads over processes itself (``n_jobs`` > 1), and puts it
back afterwards.
"""

from __future__ import annotations

import ctypes
from contextlib import contextmanager

_SETTERS = ("openblas_set_num_threads", "openblas_set_num_threads64_", "scipy_openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads")


def _loaded_openblas():
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "openblas" in line.lower() and "/" in line}
    except OSError:
        return []
    return sorted(paths)


def _controls():
    """(set, get) thread functions of every loaded OpenBLAS (numpy and scipy may each load their own)."""
    import numpy  # noqa: F401  (make sure the BLAS is loaded)
    import scipy.linalg  # noqa: F401

    out = []
    for path in _loaded_openblas():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _SETTERS:
            setter = getattr(lib, name, None)
            getter = getattr(lib, name.replace("_set_", "_get_"), None)
            if setter is not None and getter is not None:
                out.append((setter, getter))
                break
    return out


def set_blas_threads(n: int) -> int:
    """Set OpenBLAS threads in every loaded OpenBLAS; returns how many libraries took it (0: none found)."""
    controls = _controls()
    for setter, _ in controls:
        setter(int(n))
    return len(controls)


@contextmanager
def blas_threads(n: int):
    """OpenBLAS limited to ``n`` threads inside the block, each library's own setting restored after.

    Two processes each running a multi-threaded BLAS on two cores spin against each other: the
    eigensolver alone then takes 3x longer. Forked workers inherit the setting.
    """
    controls = _controls()
    before = [getter() for _, getter in controls]
    try:
        for setter, _ in controls:
            setter(int(n))
        yield
    finally:
        for (setter, _), old in zip(controls, before, strict=True):
            setter(int(old))
