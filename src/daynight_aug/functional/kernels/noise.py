"""The ImagingNoise chain fused in one loop nest per sample (numba).

Per element, in float32 unless stated (the order of :meth:`ImagingNoise._apply`'s torch path),
with ``log`` and ``exp`` from :mod:`.fastmath` (vectorised; within 4e-7 of libm):
gamma ISP in (``R = s_bit I**(1/g_n) / s_n``, as ``exp(log)``), shot noise (exact Poisson by
inversion below ``exact_below`` electrons, by a smaller code table than the torch path's and a
short search of the float64 CDF table where it is ambiguous, the same counts; Gaussian above),
read noise (Gaussian or Tukey lambda), row noise (one offset per sensor row,
``noise.sensor_rows``), an additive per-channel bias, rounding, gamma ISP out. Uniforms are the counter-based ones of :mod:`daynight_aug._rng`: element ``i`` of
stream ``s`` of sample ``b``, ``i`` the flat index ``(c H + y) W + x`` within the sample for the
shot and read streams, the sensor row for the row stream.
"""

from __future__ import annotations

import math

import numpy as np

from ...constants import (
    ISP_POW_FLOOR, NORMAL_CENTRAL, NORMAL_TAIL, NORMAL_TAIL_FROM, PACKED_CHANNELS, READ_GAUSSIAN, READ_NONE,
    SHIFT_TERMS, STREAM_READ, STREAM_ROW, STREAM_SHOT, TABLE_LAMBDA_STEP,
)
from . import jit
from .compress import append_where
from .fastmath import exp1, horner, log1, power_
from .rng import stream_key, uniform

_C = tuple(np.float32(c) for c in NORMAL_CENTRAL)
_T = tuple(np.float32(c) for c in NORMAL_TAIL)
_LOG4 = np.float32(math.log(4.0))
_TAIL_FROM = np.float32(NORMAL_TAIL_FROM)
_INV_STEP = np.float32(1.0 / TABLE_LAMBDA_STEP)
_POW_FLOOR = np.float32(ISP_POW_FLOOR)


@jit
def normal_quantile_(u, out):
    """``out = sqrt(2) erfinv(2u - 1)`` (``noise._normal_quantile``) over float32 arrays (``out``
    not ``u``)."""
    for i in range(u.size):
        out[i] = log1(u[i] * (np.float32(1.0) - u[i]))
    for i in range(u.size):
        v = -out[i] - _LOG4
        p = horner(_C, v - np.float32(2.5))
        q = horner(_T, math.sqrt(v) - np.float32(3.0))
        out[i] = (p if v < _TAIL_FROM else q) * (u[i] * np.float32(2.0) - np.float32(1.0))


@jit(error_model="numpy")  # lets the division by lam vectorise
def tukey_quantile_(u, lam, a, b, out):
    """``out = (u**lam - (1 - u)**lam) / lam`` (``noise._tukey_lambda_quantile``; the logistic
    for ``|lam| < 1e-6``) over float32 arrays; ``a``, ``b`` scratch. ``1 - u`` is exact on the
    grid of u, so ``log(1 - u)`` is as accurate as ``log1p(-u)``."""
    if abs(lam) < np.float32(1e-6):
        for i in range(u.size):
            out[i] = log1(u[i]) - log1(np.float32(1.0) - u[i])
        return
    for i in range(u.size):  # one transcendental per loop: they overlap across elements
        a[i] = log1(u[i]) * lam
    for i in range(u.size):
        b[i] = log1(np.float32(1.0) - u[i]) * lam
    for i in range(u.size):
        out[i] = exp1(a[i])
    for i in range(u.size):
        a[i] = exp1(b[i])
    for i in range(u.size):
        out[i] = (out[i] - a[i]) / lam


_AMBIGUOUS, _BRIGHT = np.int32(1), np.int32(2)  # flag bits of shot_noise_'s elements
_INV_FACTORIAL = tuple(1.0 / math.factorial(i) for i in range(9))
# margin for float64 rounding in the three-term CDF series (its terms are below 1, each rounding
# ~1e-16): a count is decided by the series only where u is farther than this from its bounds
_ROUNDING = 1e-13
_INV_INTEGER = tuple(1.0 / max(i, 1) for i in range(SHIFT_TERMS))


@jit
def exp_minus(h):
    """``exp(-h)`` in float64 for ``0 <= h < 1/32``: the Taylor series to degree 8, whose
    remainder ``h**9 / 9!`` is below 1e-19 (no libm call: a scalar ``math.exp`` costs ~50 ns)."""
    p = _INV_FACTORIAL[8]
    for i in range(7, -1, -1):
        p = p * -h + _INV_FACTORIAL[i]
    return p


@jit
def poisson_finish_(lam, u, column, cdf, columns, out, wide, at):
    """``out[j] = min{k >= column[j] - 7 : F(k; lam[j]) > u[j]}`` for the ``n`` elements of
    the 1-D ``lam``, ``u`` (float32) and ``column`` (CDF-table columns at or below the answers'),
    as ``noise._exact_poisson_finish``: with ``lam = lam_j + h``,
    ``F(k; lam) = sum_i P(i; h) F(k - i; lam_j)``, the terms ``i >= 7`` dropped (< 1e-14), in
    float64. ``cdf`` is the flattened CDF table, ``columns`` its row length; ``wide`` (4, n)
    float64 and ``at`` (n,) uint64 are work buffers. Each term is one pass over the elements,
    so their table reads overlap; the search up from the sums comes last."""
    n = lam.size
    h, weight, cdf_k, cdf_below = wide[0, :n], wide[1, :n], wide[2, :n], wide[3, :n]
    for j in range(n):
        scaled = np.float64(lam[j] * _INV_STEP)
        row = np.uint64(scaled)
        h[j] = (scaled - np.float64(row)) * TABLE_LAMBDA_STEP
        at[j] = row * np.uint64(columns) + np.uint64(column[j])
        weight[j] = exp_minus(h[j])  # P(0; h), then P(i; h) = P(i - 1; h) h / i
        cdf_k[j] = weight[j] * cdf[at[j]]
        cdf_below[j] = weight[j] * cdf[at[j] - np.uint64(1)]
    for i in range(1, SHIFT_TERMS):
        for j in range(n):
            weight[j] = weight[j] * h[j] * _INV_INTEGER[i]
            cdf_k[j] += weight[j] * cdf[at[j] - np.uint64(i)]
            cdf_below[j] += weight[j] * cdf[at[j] - np.uint64(i + 1)]
    for j in range(n):
        pmf = cdf_k[j] - cdf_below[j]
        mean = np.floor(np.float64(lam[j] * _INV_STEP)) * TABLE_LAMBDA_STEP + h[j]
        u64 = np.float64(u[j])
        k = np.int64(column[j]) - SHIFT_TERMS
        total = cdf_k[j]
        while total <= u64:
            k += 1
            pmf = pmf * (mean / k)
            total += pmf
        out[j] = np.float32(k)


@jit(error_model="numpy")  # lets the division by k vectorise
def shot_noise_(value, u, k, exact_below, code, bins, cdf, columns, work, index, wide, at):
    """``value = k Poisson(value / k)`` in place from the uniforms ``u``: ``noise.poisson``'s
    two regimes, the value of ``noise._poisson_from_uniform`` for each element.

    ``code`` and ``cdf`` are :func:`~daynight_aug.functional.cpu.poisson_tables` flattened
    (``bins`` u bins per code row, ``columns`` entries per CDF row); ``work`` (4, width)
    float32, ``index`` (4, width) int32, ``wide`` (4, width) float64 and ``at`` (width,) uint64
    are work buffers. After the code table's pass, a flag per element marks the ambiguous dark
    ones and the bright ones, and :func:`.compress.append_where` lists each kind, 16 lanes at a
    time.

    * Below ``exact_below`` (the dark elements), exact inversion ``X = min{k : F(k; lam) > u}``:
      the code table's cell of ``(lam, u)``, read for the whole row (the bright elements' rows
      clamped to the last), gives ``X`` where it is unambiguous. In an ambiguous cell (``lam`` in
      ``[lam_j, lam_{j+1})``), ``X`` lies between ``k_j = min{k : F(k; lam_j) > u}`` and
      ``k_{j+1}``: a branch-free step finds ``k_j`` within two steps of the cell's lower bracket,
      then ``F(k_j; lam)`` and ``F(k_j + 1; lam)`` from three terms of
      ``F(k; lam_j + h) = sum_i P(i; h) F(k - i; lam_j)`` with the rest bounded by ``h**3 / 6``
      settle ``X = k_j`` or ``k_j + 1`` where ``u`` lies outside that bound; the rest (under 0.2 %
      of a night frame's elements) are finished exactly by :func:`poisson_finish_`.
    * At and above it (the bright elements), the Gaussian ``lam + sqrt(lam) Phi^-1(u)``,
      vectorised over their gathered uniforms, or over the whole row and blended in where 2/5 of
      it or more is bright.
    """
    lam, z, scratch, gathered = work[0], work[1], work[2], work[3]
    cell, pending, bright, flags = index[0], index[1], index[2], index[3, :value.size]
    last_row = np.float32(code.size // bins - 1)
    u_bins = np.float32(bins)
    # each loop does one thing (vectorised; the gather apart from the arithmetic)
    for x in range(value.size):
        lam[x] = max(value[x] / k, np.float32(0.0))
        cell[x] = np.int32(min(lam[x] * _INV_STEP, last_row)) * np.int32(bins) + np.int32(u[x] * u_bins)
    for x in range(value.size):
        cell[x] = code[cell[x]]
    for x in range(value.size):
        value[x] = np.float32(cell[x]) * k
    for x in range(value.size):  # vectorised: which elements each later step takes
        is_dark = np.int32(lam[x] < exact_below)
        flags[x] = (is_dark & np.int32(cell[x] < 0)) * _AMBIGUOUS + (np.int32(1) - is_dark) * _BRIGHT
    n_pending = append_where(flags, _AMBIGUOUS, pending)
    n_bright = append_where(flags, _BRIGHT, bright)
    n_finish = 0
    for j in range(n_pending):  # the ambiguous cells: a step up the row, then a bounded series
        x = pending[j]
        scaled = np.float64(lam[x] * _INV_STEP)
        row = np.uint64(scaled)
        h = (scaled - np.float64(row)) * TABLE_LAMBDA_STEP
        u64 = np.float64(u[x])
        row_at = row * np.uint64(columns)
        start = row_at + np.uint64(-1 - cell[x] + SHIFT_TERMS)  # the cell's lower bracket, padded
        # k_j = min{k : F(k; lam_j) > u} within two steps up the (non-decreasing) row
        below_0, below_1, below_2 = cdf[start] <= u64, cdf[start + 1] <= u64, cdf[start + 2] <= u64
        here = start + np.uint64(below_0) + np.uint64(below_1)
        # F(k; lam) = exp(-h) (F(k) + h F(k-1) + h^2/2 F(k-2)) + R with 0 <= R <= h^3/6 (F here lam_j)
        weight = exp_minus(h)
        half_h2 = np.float64(0.5) * h * h
        f_k = weight * (cdf[here] + h * cdf[here - np.uint64(1)] + half_h2 * cdf[here - np.uint64(2)])
        f_next = weight * (cdf[here + np.uint64(1)] + h * cdf[here] + half_h2 * cdf[here - np.uint64(1)])
        tail = half_h2 * h * (np.float64(1.0) / 3.0) + _ROUNDING
        is_k = f_k - _ROUNDING > u64  # F(k_j; lam) > u: X = k_j (X >= k_j as F(k_j - 1; lam) <= u)
        is_next = (f_k + tail <= u64) & (f_next - _ROUNDING > u64)  # X = k_j + 1
        column = here - row_at + np.uint64(is_next)
        value[x] = np.float32(np.int64(column) - SHIFT_TERMS) * k
        pending[n_finish] = x  # overwrites only entries already read
        cell[x] = np.int32(here - row_at)
        settled = np.int32(is_k | is_next) - np.int32(below_1 & below_2)  # 1, or 0 (-1) if open
        n_finish += np.int32(settled < 1)
    if n_finish:
        for j in range(n_finish):  # gathered: lam, u, the column reached, then the counts
            x = pending[j]
            gathered[j] = lam[x]
            scratch[j] = u[x]
            cell[j] = cell[x]  # j <= x: overwrites only entries already read
        poisson_finish_(gathered[:n_finish], scratch[:n_finish], cell[:n_finish], cdf, columns, z, wide, at)
        for j in range(n_finish):
            value[pending[j]] = z[j] * k
    # Gaussian regime: over the whole row, blended in, where 2/5 of it or more is bright (the
    # gather and scatter of the others then cost more than the quantiles they save)
    if 5 * n_bright >= 2 * value.size:
        normal_quantile_(u, z)
        for x in range(value.size):
            gaussian = (z[x] * math.sqrt(lam[x]) + lam[x]) * k
            value[x] = value[x] if lam[x] < exact_below else gaussian
    else:
        for i in range(n_bright):
            gathered[i] = u[bright[i]]
        normal_quantile_(gathered[:n_bright], z[:n_bright])
        for i in range(n_bright):
            x = bright[i]
            value[x] = (z[i] * math.sqrt(lam[x]) + lam[x]) * k


@jit
def uniforms_(key, start, out):
    """``out[i]`` = counter uniform ``start + i`` of the stream with uint64 ``key``."""
    for i in range(out.size):
        out[i] = uniform(key, start + i)


@jit
def noise_chain(
    data, out, gamma_isp, ratio, gain, read_scale, tukey_lambda, row_scale, bias_dn, seeds,
    shot, read, row, quantize, white_level, g_n, inv_g_n, exact_below, code, cdf_table,
):
    """The noise chain on ``data`` (B, C, H, W) float32 into ``out`` (same shape), row by row.

    ``gamma_isp``: ``data`` is a gamma-encoded image in [0, 1] and ``out`` the noisy image,
    else both are raw frames in DN. Per-sample float32 ``(B,)``: ``ratio`` (s_n), ``gain`` (K,
    DN/e-), ``read_scale`` (DN), ``tukey_lambda``, ``row_scale`` (DN); ``bias_dn`` (B, C) DN
    added before rounding; ``seeds`` (B,) uint64 noise seeds (their int64 bits). ``read`` is
    one of ``noise.READ_NONE``, ``READ_GAUSSIAN``, ``READ_TUKEY``; ``g_n`` and ``inv_g_n``
    (``float32(1 / g_n)``) the ISP gamma; ``white_level`` (DN) and ``exact_below`` float32.
    Each row goes through a few passes over row buffers (the transcendental ones vectorised).
    """
    batch, channels, height, width = data.shape
    value = np.empty(width, np.float32)
    u = np.empty(width, np.float32)
    z = np.empty(width, np.float32)
    scratch = np.empty(width, np.float32)
    scratch_2 = np.empty(width, np.float32)
    work = np.empty((4, width), np.float32)
    index = np.empty((4, width), np.int32)
    wide = np.empty((4, width), np.float64)
    at = np.empty(width, np.uint64)
    bins, columns = code.shape[1], cdf_table.shape[1]
    code_flat, cdf_flat = code.reshape(-1), cdf_table.reshape(-1)
    packed = channels == PACKED_CHANNELS  # R, Gr on the even sensor rows, Gb, B on the odd ones
    offsets = np.empty(2 * height if packed else height, np.float32)  # one per sensor row
    for b in range(batch):
        to_raw = white_level / ratio[b]
        to_linear = ratio[b] / white_level
        k, scale = gain[b], read_scale[b]
        shot_key, read_key = stream_key(seeds[b], STREAM_SHOT), stream_key(seeds[b], STREAM_READ)
        offsets[:] = 0.0
        if row:
            uniforms_(stream_key(seeds[b], STREAM_ROW), 0, offsets)
            normal_quantile_(offsets.copy(), offsets)
            offsets *= row_scale[b]
        for c in range(channels):
            for y in range(height):
                base = (c * height + y) * width
                if gamma_isp:
                    power_(data[b, c, y], inv_g_n, _POW_FLOOR, scratch, value)
                    value *= to_raw
                else:
                    value[:] = data[b, c, y]
                if shot:
                    uniforms_(shot_key, base, u)
                    shot_noise_(value, u, k, exact_below, code_flat, bins, cdf_flat, columns, work, index, wide, at)
                if read != READ_NONE:
                    uniforms_(read_key, base, u)
                    if read == READ_GAUSSIAN:
                        normal_quantile_(u, z)
                    else:
                        tukey_quantile_(u, tukey_lambda[b], scratch, scratch_2, z)
                else:
                    z[:] = 0.0
                offset = bias_dn[b, c] + offsets[2 * y + c // 2 if packed else y]
                for x in range(width):  # read noise, offset, rounding and the way back to linear, one pass
                    v = value[x] + z[x] * scale
                    v += offset
                    if quantize:
                        v = np.rint(v)
                    value[x] = min(max(v * to_linear, np.float32(0.0)), np.float32(1.0)) if gamma_isp else v
                row_out = out[b, c, y]
                if gamma_isp:
                    power_(value, g_n, _POW_FLOOR, scratch, row_out)
                    for x in range(width):
                        row_out[x] = min(row_out[x], np.float32(1.0))
                else:
                    row_out[:] = value
