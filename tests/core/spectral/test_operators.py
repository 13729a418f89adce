"""Operators in a reduced basis: orientation-aware operators and the BLAS thread setting around them."""

import numpy as np

from fmaps_core import blas as _blas
from fmaps_core.spectral.operators import orientation_operators


def test_orientation_operators_per_function_size(asym, asym_basis):
    rng = np.random.default_rng(0)
    f = asym_basis.evecs[:, 1:4] @ rng.normal(size=(3, 3))
    full = orientation_operators(asym.vertices, asym.faces, asym_basis, f, 12, normalize=False)
    sized = orientation_operators(asym.vertices, asym.faces, asym_basis, f, [6, 12, 9], normalize=False)
    assert sized.shape == (3, 12, 12)
    for d, kd in enumerate((6, 12, 9)):
        np.testing.assert_allclose(sized[d, :kd, :kd], full[d, :kd, :kd], atol=1e-12)
        assert not sized[d, kd:].any() and not sized[d, :, kd:].any()
    # a reflection negates every operator (Ren et al. 2018)
    mirrored = asym.vertices * np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(orientation_operators(mirrored, asym.faces, asym_basis, f, 12, normalize=False), -full,
                               atol=1e-9 * np.abs(full).max())


def test_blas_threads_are_restored():
    controls = _blas._controls()
    assert controls, "numpy's OpenBLAS should be found"
    original = [get() for _, get in controls]
    try:
        _blas.set_blas_threads(2)
        with _blas.blas_threads(1):
            assert all(get() == 1 for _, get in controls)
        assert all(get() == 2 for _, get in controls)
    finally:
        for (set_, _), n in zip(controls, original, strict=True):
            set_(n)
