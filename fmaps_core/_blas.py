"""Set the thread count of the BLAS that numpy and scipy loaded (OpenBLAS), without extra packages.

The maps here multiply many small matrices, where BLAS threads cost more than they give, and the CLI
computes the two bases in two processes; so the CLI runs BLAS single-threaded. Libraries never call
this on their users' behalf.
"""

from __future__ import annotations

import ctypes

_SETTERS = ("openblas_set_num_threads", "openblas_set_num_threads64_", "scipy_openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads")


def _loaded_openblas():
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "openblas" in line.lower() and "/" in line}
    except OSError:
        return []
    return sorted(paths)


def set_blas_threads(n: int) -> int:
    """Set OpenBLAS threads in every loaded OpenBLAS; returns how many libraries took it (0: none found)."""
    import numpy  # noqa: F401  (make sure the BLAS is loaded)
    import scipy.linalg  # noqa: F401

    done = 0
    for path in _loaded_openblas():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _SETTERS:
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(int(n))
                done += 1
                break
    return done
