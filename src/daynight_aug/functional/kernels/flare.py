"""Paper Eq. 4 and the light-source preparation of BrightnessPeak, fused per row (numba).

The math of :mod:`daynight_aug.functional.flare`'s torch ops, in float32, with ``log`` and
``exp`` from :mod:`.fastmath` (vectorised polynomials). Each kernel walks contiguous rows through small
row buffers, so every pass over a row stays in the L1 cache and LLVM vectorises it.

Eq. 4 (:func:`composite_`) computes the powers only where light is added (on a row, between
its first and its last pixel with light). Where no light is added the composite reduces to the
darkened image, ``min(max(max(s_d I, f) e ** (1 / g), f ** (1 / g)), 1)`` with ``f`` the pow
floor (``color.POW_FLOOR``) and ``e`` the exposure: no power at all, and every such pixel takes
it, so a pixel's value never depends on the light elsewhere on its row.
"""

from __future__ import annotations

import numpy as np

from ...constants import LUMA, POW_FLOOR
from . import jit
from .fastmath import exp1, log1, power_

_FLOOR = np.float32(POW_FLOOR)
_ENCODE_FLOOR = np.float32(1e-12)  # flare.encode_light_source's floor
_HEADROOM_FLOOR = np.float32(1e-6)  # flare.soft_add's
_EXPM1_TAYLOR_BELOW = np.float32(0.01)  # 1 - exp(-z) by its series below: no cancellation
_LUMA = tuple(np.float32(w) for w in LUMA)
_ONE = np.float32(1.0)
_HALF, _SIXTH, _TWENTY_FOURTH = np.float32(0.5), np.float32(1.0 / 6.0), np.float32(1.0 / 24.0)
_ZERO = np.float32(0.0)


@jit
def _lit_span(light):
    """``(first, stop)``: the first pixel of the row ``light`` with light and one past the last
    (``(n, n)`` for a row without light)."""
    n = light.size
    first = 0
    while first < n and light[first] == _ZERO:
        first += 1
    stop = n
    while stop > first and light[stop - 1] == _ZERO:
        stop -= 1
    return first, stop


@jit
def _channel_rows_(pixels, out):
    """``out[c, x] = pixels[x, c]``: a (W, 3) row of RGB pixels split into contiguous channel
    rows (one loop over the interleaved row, which LLVM vectorises)."""
    flat = pixels.reshape(-1)
    r, g, b = out[0], out[1], out[2]
    for x in range(r.size):
        r[x] = flat[3 * x]
        g[x] = flat[3 * x + 1]
        b[x] = flat[3 * x + 2]


@jit
def _compose_span_(row, lit, dst, d, g, inv_g, e, scale, floor_out, rolloff, work, power, headroom, linear):
    """Eq. 4 (:func:`composite_`) on one lit span: ``row`` (I), ``lit`` (light) and ``dst`` of
    equal length; ``work``, ``power``, ``headroom``, ``linear`` row buffers at least as long.
    Pixels of the span without light take the closed form (:func:`_darkened_`), so a pixel's
    value never depends on the light elsewhere on its row.

    The roll-off ``b + h (1 - exp(-x / h))``, ``h = max(1 - b, 1e-6)`` (``flare.soft_add``),
    takes ``1 - exp(-z)`` from its Taylor series where ``z < 0.01`` (no cancellation).

    At most one transcendental per loop (:mod:`.fastmath`), with the multiplies, floors and
    selects next to it: a loop with two is bound by the latency of its chain of dependent
    operations (the whole chain in one loop ran 2.3x slower, the roll-off's exp, series and
    log in one 20 % slower); with one, the out-of-order core overlaps successive elements.
    """
    n = row.size
    work, power, headroom, linear = work[:n], power[:n], headroom[:n], linear[:n]
    for i in range(n):
        work[i] = log1(max(row[i] * d, _FLOOR))
    if rolloff:
        for i in range(n):
            base = exp1(work[i] * g) * e  # (s_d I) ** g e
            h = max(_ONE - base, _HEADROOM_FLOOR)
            power[i], headroom[i] = base, h
            linear[i] = -(lit[i] * e) / h
        for i in range(n):
            work[i] = exp1(linear[i])
        for i in range(n):
            z = -linear[i]
            series = z * (_ONE - z * (_HALF - z * (_SIXTH - z * _TWENTY_FOURTH)))
            rise = series if z < _EXPM1_TAYLOR_BELOW else _ONE - work[i]
            work[i] = max(power[i] + headroom[i] * rise, _FLOOR)
    else:
        for i in range(n):
            power[i] = exp1(work[i] * g)
        for i in range(n):
            work[i] = max(power[i] * e + lit[i] * e, _FLOOR)
    for i in range(n):
        power[i] = log1(work[i])
    for i in range(n):
        darkened = min(max(max(row[i] * d, _FLOOR) * scale, floor_out), _ONE)
        encoded = min(max(exp1(power[i] * inv_g), _ZERO), _ONE)
        dst[i] = encoded if lit[i] != _ZERO else darkened


@jit
def _darkened_(row, dst, d, scale, floor_out):
    """Eq. 4 without light: ``dst = min(max(max(s_d I, 1e-8) scale, floor_out), 1)`` (module docstring)."""
    for x in range(row.size):
        dst[x] = min(max(max(row[x] * d, _FLOOR) * scale, floor_out), _ONE)


@jit
def composite_(image, light, out, darken, gamma, inv_gamma, exposure, rolloff):
    """Paper Eq. 4 on ``image`` (B, 3, H, W) and ``light`` (B, H, W, 3) (channels last: the
    layout the light placement writes), float32, into ``out`` (B, 3, H, W).

    ``out = clip(((s_d I) ** g e + roll(light e)) ** (1 / g), 0, 1)`` per element, ``roll`` the
    soft add of ``flare.soft_add`` when ``rolloff`` else a plain sum, with per-sample float32
    ``darken`` (s_d), ``gamma`` (g), ``inv_gamma`` (``float32(1 / g)``) and ``exposure`` (e).
    Outside each row's lit span (:func:`_lit_span`) the closed form of the module docstring.
    """
    batch, channels, height, width = image.shape
    lit_rows = np.empty((channels, width), np.float32)
    work = np.empty(width, np.float32)
    power = np.empty(width, np.float32)
    headroom = np.empty(width, np.float32)
    linear = np.empty(width, np.float32)
    for b in range(batch):
        d, g, inv_g, e = darken[b], gamma[b], inv_gamma[b], exposure[b]
        scale = np.float32(e ** inv_g)  # (x ** g e) ** (1 / g) = x e ** (1 / g)
        floor_out = np.float32(_FLOOR ** inv_g)
        for y in range(height):
            _channel_rows_(light[b, y], lit_rows)
            for c in range(channels):
                row, lit, dst = image[b, c, y], lit_rows[c], out[b, c, y]
                first, stop = _lit_span(lit)
                _darkened_(row[:first], dst[:first], d, scale, floor_out)
                _darkened_(row[stop:], dst[stop:], d, scale, floor_out)
                if stop > first:
                    _compose_span_(
                        row[first:stop], lit[first:stop], dst[first:stop], d, g, inv_g, e, scale, floor_out, rolloff,
                        work, power, headroom, linear,
                    )


@jit
def meter_(image, light, darken, gamma, sums):
    """Add to ``sums[b]`` (float64) the luminance-weighted sum over pixels of
    ``min((s_d I) ** g + light, 1)`` (``flare.auto_exposure``'s meter, before the mean);
    ``image`` (B, 3, H, W) and ``light`` (B, H, W, 3) as in :func:`composite_`."""
    batch, channels, height, width = image.shape
    base = np.empty(width, np.float32)
    scratch = np.empty(width, np.float32)
    lit_rows = np.empty((channels, width), np.float32)
    for b in range(batch):
        d, g = darken[b], gamma[b]
        totals = np.zeros(channels)
        for y in range(height):
            _channel_rows_(light[b, y], lit_rows)
            for c in range(channels):
                row, lit = image[b, c, y], lit_rows[c]
                for x in range(width):
                    base[x] = row[x] * d
                power_(base, g, _FLOOR, scratch, base)
                part = _ZERO
                for x in range(width):
                    part += min(base[x] + lit[x], _ONE)
                totals[c] += part
        for c in range(channels):
            sums[b] += _LUMA[c] * totals[c]


@jit
def prepare_light_(source, out, mean_luma, brightness, contrast, saturation, tinted, tint):
    """``flare.adjust_light_source`` then, if ``tinted``, ``flare.tint_light_source`` (``tint``
    (3,) float32 the colour over its luminance, ``rgb / Y(rgb)``) of one (3, S, S) light source
    into ``out`` (S, S, 3), channels last (the layout the blur and the warps take); scalar
    float32 factors, ``mean_luma`` before the brightness."""
    channels, height, width = source.shape
    bright, c, s = brightness, contrast, saturation
    shift = (_ONE - c) * bright * mean_luma
    rows = out.reshape(height, width * 3)  # flat pixel rows: LLVM vectorises the interleaved stores
    for y in range(height):
        r, g, b = source[0, y], source[1, y], source[2, y]
        pixels = rows[y]
        for x in range(width):
            xr = c * (r[x] * bright) + shift
            xg = c * (g[x] * bright) + shift
            xb = c * (b[x] * bright) + shift
            luma = (_ONE - s) * (_LUMA[0] * xr + _LUMA[1] * xg + _LUMA[2] * xb)
            pixels[3 * x] = max(s * xr + luma, _ZERO)
            pixels[3 * x + 1] = max(s * xg + luma, _ZERO)
            pixels[3 * x + 2] = max(s * xb + luma, _ZERO)
        if tinted:  # a loop of its own: a branch in the loop above stops its vectorisation
            for x in range(width):
                luma = _LUMA[0] * pixels[3 * x] + _LUMA[1] * pixels[3 * x + 1] + _LUMA[2] * pixels[3 * x + 2]
                pixels[3 * x], pixels[3 * x + 1], pixels[3 * x + 2] = luma * tint[0], luma * tint[1], luma * tint[2]


@jit
def encode_(light, out, exponent):
    """``out = max(x, 1e-12) ** exponent`` where ``x > 0``, else 0 (``flare.encode_light_source``)
    over a flat float32 array, in chunks that stay in the L1 cache (a light source's lit pixels
    span most of it: computing every chunk is faster than finding the lit ones)."""
    chunk = 4096
    work = np.empty(chunk, np.float32)
    values = np.empty(chunk, np.float32)
    for start in range(0, light.size, chunk):
        n = min(chunk, light.size - start)
        x, dst, v = light[start : start + n], out[start : start + n], values[:n]
        power_(x, exponent, _ENCODE_FLOOR, work, v)
        for i in range(n):
            dst[i] = v[i] if x[i] > _ZERO else _ZERO


@jit
def blur_(source, taps, channels, row, out):
    """Separable Gaussian blur of one channels-last image, zero outside: for each row, ``row`` =
    the rows of ``source`` around it weighted by ``taps`` (along y), then ``out``'s row = ``row``
    correlated with ``taps`` along x. ``source`` and ``out`` are (H, W * C) float32 with
    ``channels`` = C, ``row`` a (W * C,) scratch row; ``taps`` has odd length. Each output is
    ``sum_k taps[k] v[k]`` added from ``k = 0`` up, one rounded product and sum per tap, so the
    same bits on every CPU (OpenCV's ``sepFilter2D`` picks its SIMD code by CPU, with FMA on
    AVX2, and differs in the last bit). One scratch row: the pass stays in the L1/L2 cache."""
    height, width = source.shape
    radius = taps.size // 2
    for y in range(height):
        row[:] = _ZERO
        for k in range(max(0, radius - y), min(taps.size, height + radius - y)):
            _add_scaled_(row, taps[k], source[y + k - radius])
        out[y, :] = _ZERO
        for k in range(taps.size):
            shift = (k - radius) * channels
            lo, hi = max(0, -shift), min(width, width - shift)
            _add_scaled_(out[y, lo:hi], taps[k], row[lo + shift : hi + shift])


@jit
def _add_scaled_(acc, t, values):
    """``acc += t * values`` over 1-D float32 arrays of one length (a loop from 0 that LLVM
    vectorises; one rounded product and sum per element)."""
    for j in range(acc.size):
        acc[j] += t * values[j]
