"""Branch-free float32 ``log`` and ``exp`` which LLVM vectorises (numba's scalar ``math.log`` /
``math.exp`` call libm once per element, 6-10x slower; numba has no SVML here): per-element
functions (:func:`log1`, :func:`exp1`) that a kernel's own loops call, so that a multiply, a
floor or the next step of a chain shares the loop, and row versions (:func:`log_`, :func:`exp_`,
:func:`power_`).

Range reduction by the float32 bit layout: ``log x = e log 2 + log1p(m - 1)`` with the mantissa
``m`` in ``[sqrt(1/2), sqrt(2))``, and ``exp x = 2**n exp(r)`` with ``|r| <= log(2) / 2``. The
polynomials are least-squares fits at Chebyshev nodes (degree 7 for log1p, 6 for exp: below
float32 rounding there, so higher degrees only cost time), written out as float32 constants so
that the kernels give the same bits on every CPU; error below 4e-7 absolute for log (relative
where |log x| > 1) and 2e-7 relative for exp (tested against float64, and against a numpy
transcription of the same operations bit for bit).

The float32 bit work (mantissa, exponent, ``2**n``) is done by LLVM intrinsics on ``i32``:
numba types ``int32 & int`` as int64, so bit operations written in Python run on sign-extended
64-bit lanes and then repack (half of the loop's instructions); on ``i32`` they vectorise
8 wide on AVX2 (``log`` 0.89 -> 0.53 ns per element, a power 1.46 -> 1.07 ns, AMD EPYC).

A loop that calls these must not write in place over the array it reads (LLVM then cannot prove
the two rows apart and runs the scalar loop), and must have no branch in its body (a
conditional expression is fine: it becomes a select).
"""

from __future__ import annotations

import numpy as np

from . import jit, numba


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
_ONE = np.float32(1.0)

if numba is not None:
    from numba.core import types
    from numba.extending import intrinsic

    def _i32(context, value):
        return context.get_constant(types.int32, value)

    def _upper(context, builder, bits):
        """(mantissa bits, 1 where the mantissa is above sqrt(2)'s) of float32 ``bits``, i32."""
        mantissa = builder.and_(bits, _i32(context, 0x7FFFFF))
        above = builder.icmp_signed(">", mantissa, _i32(context, _SQRT2_MANTISSA))
        return mantissa, builder.zext(above, context.get_value_type(types.int32))

    @intrinsic
    def mantissa(typingctx, x):
        """``m`` in [sqrt(1/2), sqrt(2)) with ``x = m 2**e`` (:func:`log1`'s range reduction) of a
        float32 ``x``: the mantissa bits under exponent 0, or -1 above sqrt(2)."""
        if x != types.float32:
            return None

        def codegen(context, builder, signature, args):
            i32, f32 = context.get_value_type(types.int32), context.get_value_type(types.float32)
            mantissa_bits, upper = _upper(context, builder, builder.bitcast(args[0], i32))
            m = builder.sub(builder.or_(mantissa_bits, _i32(context, 0x3F800000)), builder.shl(upper, _i32(context, 23)))
            return builder.bitcast(m, f32)

        return types.float32(types.float32), codegen

    @intrinsic
    def exponent(typingctx, x):
        """``e`` of :func:`mantissa` as float32 (the biased exponent field - 127, +1 above sqrt(2))."""
        if x != types.float32:
            return None

        def codegen(context, builder, signature, args):
            i32, f32 = context.get_value_type(types.int32), context.get_value_type(types.float32)
            bits = builder.bitcast(args[0], i32)
            _, upper = _upper(context, builder, bits)
            e = builder.add(builder.sub(builder.ashr(bits, _i32(context, 23)), _i32(context, 127)), upper)
            return builder.sitofp(e, f32)

        return types.float32(types.float32), codegen

    @intrinsic
    def scale2(typingctx, p, n):
        """``p 2**n`` for float32 ``p`` and integral float32 ``n``: ``n`` added to the exponent
        bits (:func:`exp1`'s last step; no check for overflow: ``exp1`` clamps its argument)."""
        if p != types.float32 or n != types.float32:
            return None

        def codegen(context, builder, signature, args):
            i32, f32 = context.get_value_type(types.int32), context.get_value_type(types.float32)
            shift = builder.shl(builder.fptosi(args[1], i32), _i32(context, 23))
            return builder.bitcast(builder.add(builder.bitcast(args[0], i32), shift), f32)

        return types.float32(types.float32, types.float32), codegen

else:  # pragma: no cover - numba missing: the kernels do not run, but the module imports

    def _bits(x):
        return np.array([x], np.float32).view(np.int32)[0]

    def mantissa(x):
        b = int(_bits(x))
        upper = 1 if (b & 0x7FFFFF) > _SQRT2_MANTISSA else 0
        return np.array([((b & 0x7FFFFF) | 0x3F800000) - (upper << 23)], np.int32).view(np.float32)[0]

    def exponent(x):
        b = int(_bits(x))
        upper = 1 if (b & 0x7FFFFF) > _SQRT2_MANTISSA else 0
        return np.float32((b >> 23) - 127 + upper)

    def scale2(p, n):
        return np.array([int(_bits(p)) + (int(n) << 23)], np.int64).astype(np.int32).view(np.float32)[0]


@jit
def horner(coefficients, t):
    """``sum_i c_i t**(n - i)`` of a float32 tuple ``coefficients`` (highest degree first), by
    Horner's rule: one multiply and one add per coefficient, in this order (no contraction)."""
    p = coefficients[0]
    for c in coefficients[1:]:
        p = p * t + c
    return p


@jit
def log1(x):
    """``log x`` of one positive, normal float32: ``e log 2 + log1p(m - 1)``, the mantissa
    ``m`` in ``[sqrt(1/2), sqrt(2))``; within 4e-7 absolute (relative where ``|log x| > 1``)."""
    return horner(_LOG1P, mantissa(x) - _ONE) + exponent(x) * _LN2


@jit
def exp1(x):
    """``exp x`` of one float32, the argument clamped to [-87, 88]: ``2**n exp(r)`` with
    ``|r| <= log(2) / 2``; within 2e-7 relative."""
    v = min(max(x, _EXP_LOW), _EXP_HIGH)
    n = np.float32(np.rint(v * _INV_LN2))
    r = (v - n * _LN2_HI) - n * _LN2_LO
    return scale2(horner(_EXP, r), n)


@jit
def log_(x, out):
    """``out[i] = log(x[i])`` for positive, normal float32 ``x`` (1-D); ``out`` another array."""
    for i in range(x.size):
        out[i] = log1(x[i])


@jit
def exp_(x, out):
    """``out[i] = exp(x[i])`` for float32 ``x`` (1-D), arguments clamped to [-87, 88]; ``out`` another array."""
    for i in range(x.size):
        out[i] = exp1(x[i])


@jit
def power_(x, exponent_, floor, scratch, out):
    """``out = max(x, floor) ** exponent_`` as ``exp(exponent_ log x)`` (``color.safe_pow``)
    over a float32 row ``x``; ``scratch`` and ``out`` at least as long as ``x`` (``out`` may be
    ``x``, ``scratch`` must be a third buffer). Two loops: the floor shares the log's, the
    multiply the exp's."""
    n = x.size
    work, dst = scratch[:n], out[:n]
    for i in range(n):
        work[i] = log1(max(x[i], floor))
    for i in range(n):
        dst[i] = exp1(work[i] * exponent_)
