"""Branch-free float32 ``log`` and ``exp`` over arrays, which LLVM vectorises (numba's scalar
``math.log`` / ``math.exp`` call libm once per element, 6-10x slower; numba has no SVML here).

Range reduction by the float32 bit layout: ``log x = e log 2 + log1p(m - 1)`` with the mantissa
``m`` in ``[sqrt(1/2), sqrt(2))``, and ``exp x = 2**n exp(r)`` with ``|r| <= log(2) / 2``. The
polynomials are least-squares fits at Chebyshev nodes (degree 7 for log1p, 6 for exp: below
float32 rounding there, so higher degrees only cost time), written out as float32 constants so
that the kernels give the same bits on every CPU; error below 4e-7 absolute for log (relative where |log x| > 1) and 2e-7 relative
for exp (tested against float64).
"""

from __future__ import annotations

import numpy as np

from . import jit


# Least-squares fits at Chebyshev nodes (log1p on [sqrt(1/2) - 1, sqrt(2) - 1], degree 7; exp on
# [-ln(2)/2, ln(2)/2], degree 6), highest degree first, rounded to float32 and written out: a fit
# made at import would go through LAPACK and numpy's vectorised log1p/exp, whose last bits differ
# between CPUs. tests/test_kernels.py refits them.
_LOG1P = tuple(np.float32(c) for c in (
    0.11590763926506042, -0.18854333460330963, 0.20655708014965057, -0.24886178970336914,
    0.33299556374549866, -0.5000199675559998, 1.0000040531158447, 6.45382272068673e-08,
))
_EXP = tuple(np.float32(c) for c in (
    0.0013948619598522782, 0.008375159464776516, 0.041666217148303986, 0.16666415333747864, 0.5, 1.0, 1.0,
))
_LN2 = np.float32(0.6931471824645996)  # float32(ln 2)
_LN2_HI = np.float32(0.693359375)  # exact in few bits, so n * _LN2_HI is exact
_LN2_LO = np.float32(-0.00021219444170128554)  # float32(ln 2 - _LN2_HI)
_INV_LN2 = np.float32(1.4426950216293335)  # float32(1 / ln 2)
_EXP_LOW, _EXP_HIGH = np.float32(-87.0), np.float32(88.0)  # float32 normal range
_SQRT2_MANTISSA = 0x3504F3  # mantissa bits of float32(sqrt(2)): above them m is halved


@jit
def log_(x, out):
    """``out[i] = log(x[i])`` for positive, normal float32 ``x`` (1-D, contiguous).

    ``out`` must be another array: in place, LLVM cannot vectorise the loop (10x slower).
    """
    bits = x.view(np.int32)
    out_bits = out.view(np.int32)
    for i in range(x.size):
        b = bits[i]
        upper = np.int32(1) if (b & 0x7FFFFF) > _SQRT2_MANTISSA else np.int32(0)
        exponent = np.float32((b >> 23) - 127 + upper)
        out_bits[i] = ((b & 0x7FFFFF) | 0x3F800000) - (upper << 23)
        t = out[i] - np.float32(1.0)
        p = _LOG1P[0]
        p = p * t + _LOG1P[1]
        p = p * t + _LOG1P[2]
        p = p * t + _LOG1P[3]
        p = p * t + _LOG1P[4]
        p = p * t + _LOG1P[5]
        p = p * t + _LOG1P[6]
        p = p * t + _LOG1P[7]
        out[i] = p + exponent * _LN2


@jit
def exp_(x, out):
    """``out[i] = exp(x[i])`` for float32 ``x`` (1-D), arguments clamped to [-87, 88];
    ``out`` must be another array (see :func:`log_`)."""
    out_bits = out.view(np.int32)
    for i in range(x.size):
        v = min(max(x[i], _EXP_LOW), _EXP_HIGH)
        n = np.float32(np.rint(v * _INV_LN2))
        r = (v - n * _LN2_HI) - n * _LN2_LO
        p = _EXP[0]
        p = p * r + _EXP[1]
        p = p * r + _EXP[2]
        p = p * r + _EXP[3]
        p = p * r + _EXP[4]
        p = p * r + _EXP[5]
        p = p * r + _EXP[6]
        out[i] = p
        out_bits[i] += np.int32(n) << 23


@jit
def power_(x, exponent, floor, scratch, out):
    """``out = max(x, floor) ** exponent`` as ``exp(exponent log x)`` (``color.safe_pow``) over a
    float32 row ``x``; ``scratch`` and ``out`` at least as long as ``x`` (``out`` may be ``x``,
    ``scratch`` must be a third buffer)."""
    n = x.size
    work, dst = scratch[:n], out[:n]
    for i in range(n):
        work[i] = max(x[i], floor)
    log_(work, dst)
    for i in range(n):
        work[i] = dst[i] * exponent
    exp_(work, dst)
