"""Fused CPU kernels (numba) behind the functional ops; CUDA and the tests use the torch ops.

Each kernel computes, in one pass over the pixels, what a chain of torch ops computes in many,
with the same math and the same counter-based uniforms (:mod:`daynight_aug._rng`), so a kernel
and its torch path agree to float rounding (tested). Kernels are compiled by numba on first use
and cached on disk (``cache=True``: no compiler is needed at run time, and a warm cache loads in
milliseconds); they release the GIL.

:func:`enabled` says whether the kernels are used: numba imports, the environment variable
``DAYNIGHT_AUG_KERNELS`` is not ``"0"``, and no kernel has failed in this process. A kernel that
fails (numba missing a feature, an unwritable cache, ...) warns once and disables the kernels,
so callers fall back to their torch path: :func:`run` does that.
"""

from __future__ import annotations

import os
import warnings

import torch

try:  # numba is a dependency, but a broken or missing install must not break the library
    import numba
except ImportError:  # pragma: no cover - exercised by monkeypatching ``numba`` to None
    numba = None

ENV_SWITCH = "DAYNIGHT_AUG_KERNELS"
_failed: list[str] = []


def enabled() -> bool:
    """Whether the CPU kernels are used (see the module docstring)."""
    return numba is not None and os.environ.get(ENV_SWITCH, "1") != "0" and not _failed


def accepts(*tensors, dtypes=(torch.float32,)) -> bool:
    """Whether a CPU kernel may replace the torch ops on ``tensors``: the kernels are
    :func:`enabled`, and every tensor is on the CPU, of one of ``dtypes`` and without autograd
    history (a kernel gives no gradient: those take the torch path)."""
    return enabled() and all(t.device.type == "cpu" and t.dtype in dtypes and not t.requires_grad for t in tensors)


def run(kernel, *args) -> bool:
    """Run ``kernel(*args)`` (kernels write into output arrays) if the kernels are :func:`enabled`.

    Returns True if it ran, False if the kernels are disabled or it failed.

    A failure warns once (``RuntimeWarning``, naming the kernel and the error) and disables the
    kernels for the rest of the process; the caller then runs its torch path.
    """
    if not enabled():
        return False
    try:
        kernel(*args)
        return True
    except Exception as error:  # noqa: BLE001 - any numba failure means: use the torch path
        _failed.append(f"{getattr(kernel, '__name__', kernel)}: {error}")
        warnings.warn(
            f"daynight_aug: CPU kernel {getattr(kernel, '__name__', kernel)} failed ({type(error).__name__}: "
            f"{error}); using the torch path from now on",
            RuntimeWarning,
            stacklevel=2,
        )
        return False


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
