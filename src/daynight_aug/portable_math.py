"""``exp``, ``log``, ``cos`` and ``sin`` in float64 with the same bits on every CPU.

libm and the vectorised math of torch and numpy pick an implementation by the CPU's instruction
set (SSE, AVX2, AVX-512, FMA, NEON), and those differ in the last bit. The functions here use only
float64 ``+ - * /`` (numpy's elementwise; Python's on small inputs, :data:`SCALAR_MAX`), exact
scaling by powers of two (``frexp``/``ldexp``) and rounding to an integer: operations IEEE 754
defines to be correctly rounded, which neither numpy nor Python fuses into an FMA. So their
results are a fixed function of their inputs on any IEEE machine. They are accurate to a few
float64 ulp (errors near 1e-16 relative), far below what the float32 values built from them can
resolve.

Method (the classic Cody & Waite range reductions, W. J. Cody and W. Waite, "Software Manual for
the Elementary Functions", 1980; the split of ``ln 2`` into a short head and a tail is fdlibm's):

* ``exp(x) = 2**k exp(r)``, ``k = rint(x / ln 2)``, ``r = x - k ln2_hi - k ln2_lo`` with
  ``|r| <= ln(2)/2``; ``exp(r)`` by its Taylor series to degree 13 (remainder < 2**-56).
* ``log(x) = e ln 2 + log(m)``, ``x = m 2**e`` with ``m`` in ``[sqrt(1/2), sqrt(2))``;
  ``log(m) = 2 atanh(s)``, ``s = (m - 1) / (m + 1)``, ``|s| <= 0.172``, series to ``s**25``
  (remainder < 2**-58).
* ``cos(2 pi t)`` and ``sin(2 pi t)``: the quadrant ``n = rint(4 t)`` and ``r = t - n / 4``
  (exact), then the Taylor series of ``cos`` and ``sin`` at ``x = 2 pi r``, ``|x| <= pi/4``, to
  degree 16 and 17 (remainder < 2**-57). An angle in radians is first divided by ``2 pi``.
"""

from __future__ import annotations

import math

import numpy as np

_LN2_HI = 6.93147180369123816490e-01  # ln 2 to 32 bits: k * _LN2_HI is exact for |k| < 2**20
_LN2_LO = 1.90821492927058770002e-10  # ln 2 - _LN2_HI
_INV_LN2 = 1.44269504088896338700e00
_SQRT_HALF = 0.70710678118654752440
_TWO_PI = 2 * math.pi  # exact double of the double nearest pi

# Series coefficients 1/n! and 1/(2n+1): each one correctly rounded division of exact integers.
_EXP_TERMS = tuple(1.0 / math.factorial(n) for n in range(14))
_ATANH_TERMS = tuple(1.0 / (2 * n + 1) for n in range(13))
_COS_TERMS = tuple((-1.0) ** n / math.factorial(2 * n) for n in range(9))
_SIN_TERMS = tuple((-1.0) ** n / math.factorial(2 * n + 1) for n in range(9))


# Inputs of at most this many elements (finite, and below the overflow of exp) are computed one
# value at a time as Python floats: the same IEEE 754 operations in the same order, so the same
# bits as numpy's, without numpy's cost of about 1 us per operation on a small array (a sampler
# draws a few values per image).
SCALAR_MAX = 16
_EXP_SCALAR_MAX = 709.0  # e**709 < 2**1024: no overflow (where numpy gives inf, math.ldexp raises)


def _horner(coefficients, x):
    """``sum_n coefficients[n] x**n`` by Horner's rule (one rounded ``*`` and ``+`` per term), of
    a float64 array or a Python float."""
    out = coefficients[-1] * x + coefficients[-2]
    for c in coefficients[-3::-1]:
        out = out * x + c
    return out


def _scalars(x: np.ndarray, bound: float = math.inf) -> list[float] | None:
    """The values of ``x`` as Python floats where it is small (:data:`SCALAR_MAX`) and every
    ``|value| < bound`` (NaN and Inf never); None: compute on the array."""
    if x.size > SCALAR_MAX:
        return None
    values = x.ravel().tolist()
    return values if all(abs(v) < bound for v in values) else None


def _array(values: list[float], shape: tuple) -> np.ndarray:
    """Python floats as a float64 array of ``shape``."""
    return np.array(values, dtype=np.float64).reshape(shape)


def exp(x) -> np.ndarray:
    """``e**x`` of float64 ``x`` (any shape): finite below 709; below -708 the result is
    subnormal or 0 (one rounding, by ``ldexp``)."""
    x = np.asarray(x, dtype=np.float64)
    values = _scalars(x, _EXP_SCALAR_MAX)
    if values is not None:
        return _array([_exp_float(v) for v in values], x.shape)
    k = np.rint(x * _INV_LN2)
    return np.ldexp(_exp_reduced(x, k), k.astype(np.int64))


def _exp_float(x: float) -> float:
    """:func:`exp` of one Python float (``round`` rounds half to even, as ``np.rint``)."""
    k = round(x * _INV_LN2)
    return math.ldexp(_exp_reduced(x, k), k)


def _exp_reduced(x, k):
    """``exp(r)`` of ``r = x - k ln 2`` (``k = rint(x / ln 2)``), ``|r| <= ln(2) / 2``."""
    r = (x - k * _LN2_HI) - k * _LN2_LO
    return _horner(_EXP_TERMS, r)


def log(x) -> np.ndarray:
    """Natural log of float64 ``x`` (any shape), finite ``x > 0``."""
    x = np.asarray(x, dtype=np.float64)
    values = _scalars(x)
    if values is not None:
        return _array([_log_float(v) for v in values], x.shape)
    m, e = np.frexp(x)  # x = m 2**e, m in [0.5, 1)
    low = m < _SQRT_HALF
    return _log_reduced(np.where(low, 2 * m, m), (e - low).astype(np.float64))


def _log_float(x: float) -> float:
    """:func:`log` of one Python float."""
    m, e = math.frexp(x)
    low = m < _SQRT_HALF
    return _log_reduced(2 * m if low else m, float(e - low))


def _log_reduced(m, e):
    """``log(m 2**e)`` for ``m`` in ``[sqrt(1/2), sqrt(2))`` and a float ``e``."""
    s = (m - 1.0) / (m + 1.0)  # m - 1 is exact (Sterbenz)
    log_m = 2.0 * s * _horner(_ATANH_TERMS, s * s)
    return e * _LN2_HI + (e * _LN2_LO + log_m)


def cos_sin_turns(t) -> tuple[np.ndarray, np.ndarray]:
    """``(cos(2 pi t), sin(2 pi t))`` of float64 ``t`` in turns (any shape, ``|t| < 2**51``:
    the reduction ``t - n / 4`` is then exact)."""
    t = np.asarray(t, dtype=np.float64)
    values = _scalars(t)
    if values is not None:
        pairs = [_cos_sin_float(v) for v in values]
        return _array([c for c, _ in pairs], t.shape), _array([s for _, s in pairs], t.shape)
    quadrant = np.rint(4.0 * t)
    table = _quadrant_table(t, quadrant)
    q = quadrant.astype(np.int64) % 4
    return np.choose(q, [c for c, _ in table]), np.choose(q, [s for _, s in table])


def _cos_sin_float(t: float) -> tuple[float, float]:
    """:func:`cos_sin_turns` of one Python float."""
    quadrant = round(4.0 * t)
    return _quadrant_table(t, quadrant)[quadrant % 4]


def _quadrant_table(t, quadrant):
    """``(cos, sin)(x + q pi/2)`` for ``q = 0, 1, 2, 3``, ``x = 2 pi (t - quadrant / 4)``:
    ``(cos, sin), (-sin, cos), (-cos, -sin), (sin, -cos)`` of ``x``."""
    x = _TWO_PI * (t - 0.25 * quadrant)
    x2 = x * x
    cos, sin = _horner(_COS_TERMS, x2), x * _horner(_SIN_TERMS, x2)
    return (cos, sin), (-sin, cos), (-cos, -sin), (sin, -cos)


def cos_sin(angle) -> tuple[np.ndarray, np.ndarray]:
    """``(cos, sin)`` of float64 ``angle`` in radians (any shape), via ``angle / (2 pi)`` turns."""
    return cos_sin_turns(np.asarray(angle, dtype=np.float64) / _TWO_PI)
