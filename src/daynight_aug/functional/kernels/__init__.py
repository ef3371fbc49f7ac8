"""Fused CPU kernels (numba) behind the functional ops; CUDA and the tests use the torch ops.

Each kernel computes, in one pass over the pixels, what a chain of torch ops computes in many,
with the same math and the same counter-based uniforms (:mod:`daynight_aug._rng`), so a kernel
and its torch path agree to float rounding (tested). Kernels are compiled by numba on first use
and cached on disk (``cache=True``: no compiler is needed at run time, and a warm cache loads in
milliseconds); they release the GIL.

The kernels work on numpy arrays and depend only on numpy, numba (with its llvmlite, in which
intrinsics write their LLVM IR) and :mod:`daynight_aug.constants`;
:mod:`daynight_aug.functional.cpu` hands them torch tensors and decides when they run.
"""

from __future__ import annotations

try:  # numba is a dependency, but a broken or missing install must not break the library
    import numba
except ImportError:  # pragma: no cover - exercised by monkeypatching ``numba`` to None
    numba = None


def jit(function=None, *, error_model: str = "python"):
    """numba ``njit(cache=True, nogil=True)``, or the plain function where numba is missing.

    ``@jit(error_model="numpy")``: a float division by zero gives inf or NaN as in numpy and
    torch instead of raising, which also lets LLVM vectorise loops that divide.
    """
    if function is None:
        return lambda f: jit(f, error_model=error_model)
    if numba is None:  # pragma: no cover
        return function
    return numba.njit(cache=True, nogil=True, error_model=error_model)(function)
