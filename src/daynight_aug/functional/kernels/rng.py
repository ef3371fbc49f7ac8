"""The counter-based RNG of :mod:`daynight_aug._rng` in numba: the same bits per element."""

from __future__ import annotations

import numpy as np

from ...constants import GAMMA, MIX_1, MIX_2, UNIFORM_BITS, UNIFORM_FLOOR
from . import jit

_GAMMA, _MIX_1, _MIX_2 = np.uint64(GAMMA), np.uint64(MIX_1), np.uint64(MIX_2)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_TOP = np.uint64(64 - UNIFORM_BITS)
_SCALE = np.float32(2.0**-UNIFORM_BITS)
_FLOOR = np.float32(UNIFORM_FLOOR)


@jit
def mix64(x):
    """SplitMix64 finaliser of a uint64 (wrapping arithmetic)."""
    x = (x ^ (x >> _S30)) * _MIX_1
    x = (x ^ (x >> _S27)) * _MIX_2
    return x ^ (x >> _S31)


@jit
def uniform(key, index):
    """Float32 uniform on (0, 1) of element ``index`` (int) of the stream with uint64 ``key``."""
    bits = mix64(key + np.uint64(index + 1) * _GAMMA) >> _TOP
    return max(np.float32(bits) * _SCALE, _FLOOR)


@jit
def stream_key(seed, stream):
    """``mix64(mix64(seed) + stream)``: the uint64 key of counter stream ``stream`` of the
    noise seed ``seed`` (uint64 bits of the int64 seed), as ``_rng.stream_keys``."""
    return mix64(mix64(seed) + np.uint64(stream))
