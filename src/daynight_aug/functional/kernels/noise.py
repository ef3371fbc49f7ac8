"""The ImagingNoise chain fused in one loop nest per sample (numba).

Per element, in float32 unless stated (the order of :meth:`ImagingNoise._apply`'s torch path),
with ``log`` and ``exp`` from :mod:`.fastmath` (vectorised; within 4e-7 of libm):
gamma ISP in (``R = s_bit I**(1/g_n) / s_n``, as ``exp(log)``), shot noise (exact Poisson by
table inversion below ``exact_below`` electrons, float64 where the table is ambiguous; Gaussian
above), read noise (Gaussian or Tukey lambda), row noise, an additive per-channel bias, rounding,
gamma ISP out. Uniforms are the counter-based ones of :mod:`daynight_aug._rng`: element ``i`` of
stream ``s`` of sample ``b`` (``i`` the flat index within the sample; rows ``c * H + y``).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .. import noise as fn
from ..noise import (
    _SHIFT_TERMS, _TABLE_LAMBDA_STEP, _TABLE_U_BINS, NORMAL_CENTRAL, NORMAL_TAIL, NORMAL_TAIL_FROM,
    READ_GAUSSIAN, READ_NONE, READ_TUKEY, STREAM_READ, STREAM_ROW, STREAM_SHOT,
)
from . import jit, run
from .fastmath import exp_, log_
from .rng import uniform

_C = tuple(np.float32(c) for c in NORMAL_CENTRAL)
_T = tuple(np.float32(c) for c in NORMAL_TAIL)
_LOG4 = np.float32(math.log(4.0))
_TAIL_FROM = np.float32(NORMAL_TAIL_FROM)
_INV_STEP = np.float32(1.0 / _TABLE_LAMBDA_STEP)
_BINS = np.float32(_TABLE_U_BINS)
_POW_FLOOR = np.float32(1e-12)  # functional.isp._FLOOR


@jit
def normal_quantile_(u, w, out):
    """``out = sqrt(2) erfinv(2u - 1)`` (``noise._normal_quantile``) over float32 arrays; ``w`` scratch."""
    for i in range(u.size):
        w[i] = u[i] * (np.float32(1.0) - u[i])
    log_(w, out)
    for i in range(u.size):
        v = -out[i] - _LOG4
        t = v - np.float32(2.5)
        p = _C[0]
        p = p * t + _C[1]
        p = p * t + _C[2]
        p = p * t + _C[3]
        p = p * t + _C[4]
        p = p * t + _C[5]
        p = p * t + _C[6]
        p = p * t + _C[7]
        p = p * t + _C[8]
        t = math.sqrt(v) - np.float32(3.0)
        q = _T[0]
        q = q * t + _T[1]
        q = q * t + _T[2]
        q = q * t + _T[3]
        q = q * t + _T[4]
        q = q * t + _T[5]
        q = q * t + _T[6]
        q = q * t + _T[7]
        q = q * t + _T[8]
        out[i] = (p if v < _TAIL_FROM else q) * (u[i] * np.float32(2.0) - np.float32(1.0))


@jit
def tukey_quantile_(u, lam, a, b, out):
    """``out = (u**lam - (1 - u)**lam) / lam`` (``noise._tukey_lambda_quantile``; the logistic
    for ``|lam| < 1e-6``) over float32 arrays; ``a``, ``b`` scratch. ``1 - u`` is exact on the
    grid of u, so ``log(1 - u)`` is as accurate as ``log1p(-u)``."""
    for i in range(u.size):
        b[i] = np.float32(1.0) - u[i]
    log_(u, a)
    log_(b, out)
    if abs(lam) < np.float32(1e-6):
        for i in range(u.size):
            out[i] = a[i] - out[i]
        return
    for i in range(u.size):
        b[i] = a[i] * lam
        a[i] = out[i] * lam
    exp_(b, out)
    exp_(a, b)
    for i in range(u.size):
        out[i] = (out[i] - b[i]) / lam


@jit
def power_(x, exponent, scratch, out):
    """``out = max(x, 1e-12) ** exponent`` as ``exp(exponent log x)`` (``color.safe_pow``);
    ``out`` may be ``x``, ``scratch`` is a third buffer."""
    for i in range(x.size):
        scratch[i] = max(x[i], _POW_FLOOR)
    log_(scratch, out)
    for i in range(x.size):
        scratch[i] = out[i] * exponent
    exp_(scratch, out)


@jit
def poisson(lam, u, gaussian, exact_below, code_table, cdf_table):
    """One Poisson sample of the float32 mean ``lam`` from ``u`` (``noise._poisson_from_uniform``);
    ``gaussian`` is the standard normal quantile of ``u``, used above ``exact_below``."""
    if lam >= exact_below:
        return gaussian * math.sqrt(lam) + lam
    scaled = min(max(lam * _INV_STEP, np.float32(0.0)), exact_below * _INV_STEP)
    row = int(scaled)
    code = code_table[row, int(u * _BINS)]
    if code >= 0:
        return np.float32(code)
    # ambiguous cell: F(k; lam) = sum_i P(i; h) F(k - i; lam_row), then step up (float64)
    start = -1 - int(code)
    h = (np.float64(scaled) - row) * _TABLE_LAMBDA_STEP
    weight = math.exp(-h)
    column = start + _SHIFT_TERMS
    cdf = weight * cdf_table[row, column]
    cdf_below = weight * cdf_table[row, column - 1]
    for i in range(1, _SHIFT_TERMS):
        weight = weight * h / i
        cdf += weight * cdf_table[row, column - i]
        cdf_below += weight * cdf_table[row, column - i - 1]
    pmf = cdf - cdf_below
    mean = row * _TABLE_LAMBDA_STEP + h
    u64 = np.float64(u)
    k = start
    while cdf <= u64:
        k += 1
        pmf = pmf * (mean / k)
        cdf += pmf
    return np.float32(k)


@jit
def uniforms_(key, start, out):
    """``out[i]`` = counter uniform ``start + i`` of the stream with uint64 ``key``."""
    for i in range(out.size):
        out[i] = uniform(key, start + i)


@jit
def noise_chain(
    data, out, gamma_isp, ratio, gain, read_scale, tukey_lambda, row_scale, bias_dn, keys,
    shot, read, row, quantize, white_level, g_n, inv_g_n, exact_below, code_table, cdf_table,
):
    """The noise chain on ``data`` (B, C, H, W) float32 into ``out`` (same shape), row by row.

    ``gamma_isp``: ``data`` is a gamma-encoded image in [0, 1] and ``out`` the noisy image,
    else both are raw frames in DN. Per-sample float32 ``(B,)``: ``ratio`` (s_n), ``gain`` (K,
    DN/e-), ``read_scale`` (DN), ``tukey_lambda``, ``row_scale`` (DN); ``bias_dn`` (B, C) DN
    added before rounding; ``keys`` (B, 3) uint64 stream keys (shot, read, row). ``read`` is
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
    offsets = np.empty(channels * height, np.float32)
    row_scratch = np.empty(channels * height, np.float32)
    for b in range(batch):
        to_raw = white_level / ratio[b]
        to_linear = ratio[b] / white_level
        k, scale = gain[b], read_scale[b]
        offsets[:] = 0.0
        if row:
            uniforms_(keys[b, STREAM_ROW], 0, offsets)
            normal_quantile_(offsets.copy(), row_scratch, offsets)
            offsets *= row_scale[b]
        for c in range(channels):
            for y in range(height):
                base = (c * height + y) * width
                if gamma_isp:
                    power_(data[b, c, y], inv_g_n, scratch, value)
                    value *= to_raw
                else:
                    value[:] = data[b, c, y]
                if shot:
                    uniforms_(keys[b, STREAM_SHOT], base, u)
                    if value.max() / k >= exact_below:  # max(v) / k == max(v / k): rounding is monotone
                        normal_quantile_(u, scratch, z)
                    for x in range(width):
                        value[x] = poisson(value[x] / k, u[x], z[x], exact_below, code_table, cdf_table) * k
                if read != READ_NONE:
                    uniforms_(keys[b, STREAM_READ], base, u)
                    if read == READ_GAUSSIAN:
                        normal_quantile_(u, scratch, z)
                    else:
                        tukey_quantile_(u, tukey_lambda[b], scratch, scratch_2, z)
                    for x in range(width):
                        value[x] += z[x] * scale
                offset = bias_dn[b, c] + offsets[c * height + y]
                for x in range(width):
                    value[x] += offset
                if quantize:
                    for x in range(width):
                        value[x] = np.rint(value[x])
                if gamma_isp:
                    for x in range(width):
                        value[x] = min(max(value[x] * to_linear, np.float32(0.0)), np.float32(1.0))
                    power_(value, g_n, scratch, value)
                    for x in range(width):
                        value[x] = min(value[x], np.float32(1.0))
                out[b, c, y] = value


def fused_noise(
    data: torch.Tensor, seeds: torch.Tensor, ratio: torch.Tensor, gamma_isp: bool, white_level: float, g_n: float,
    *, gain, read, read_scale, tukey_lambda, row_scale, bias_dn, quantize, exact_below,
) -> torch.Tensor | None:
    """:func:`noise_chain` on a CPU float32 ``(B, C, H, W)`` tensor; None if the kernel failed.

    The keyword arguments are those of :func:`daynight_aug.functional.noise.counter_noise`
    (None: that term is off); ``gamma_isp`` also runs the gamma ISP in and out (``data`` is then
    an image, else raw DN), with white level ``white_level`` (DN) and gamma ``g_n``.
    """
    batch, channels = data.shape[:2]

    def per_sample(value):
        return (torch.zeros(batch) if value is None else value).float().contiguous().numpy()

    bias = torch.zeros(batch, channels) if bias_dn is None else bias_dn
    keys = torch.stack([fn.stream_keys(seeds, s) for s in (STREAM_SHOT, STREAM_READ, STREAM_ROW)], 1)
    code_table, cdf_table = fn._poisson_tables(float(exact_below), data.device)
    out = torch.empty_like(data)
    done = run(
        noise_chain, data.contiguous().numpy(), out.numpy(), gamma_isp, per_sample(ratio), per_sample(gain),
        per_sample(read_scale), per_sample(tukey_lambda), per_sample(row_scale), bias.float().contiguous().numpy(),
        keys.numpy().view(np.uint64), gain is not None, int(read), row_scale is not None, bool(quantize),
        np.float32(white_level), np.float32(g_n), np.float32(1.0 / g_n), np.float32(exact_below),
        code_table.numpy(), cdf_table.numpy(),
    )
    return out if done else None
