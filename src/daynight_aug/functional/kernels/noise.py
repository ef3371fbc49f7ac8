"""The ImagingNoise chain fused in one loop nest per sample (numba).

Per element, in float32 unless stated (the order of :meth:`ImagingNoise._apply`'s torch path):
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
    READ_GAUSSIAN, READ_TUKEY, STREAM_READ, STREAM_ROW, STREAM_SHOT,
)
from . import jit, run
from .rng import uniform

_C = tuple(np.float32(c) for c in NORMAL_CENTRAL)
_T = tuple(np.float32(c) for c in NORMAL_TAIL)
_LOG4 = np.float32(math.log(4.0))
_TAIL_FROM = np.float32(NORMAL_TAIL_FROM)
_INV_STEP = np.float32(1.0 / _TABLE_LAMBDA_STEP)
_BINS = np.float32(_TABLE_U_BINS)
_POW_FLOOR = np.float32(1e-12)  # functional.isp._FLOOR


@jit
def normal_quantile(u):
    """``sqrt(2) erfinv(2u - 1)`` in float32: ``functional.noise._normal_quantile`` per element."""
    w = -math.log(u * (np.float32(1.0) - u)) - _LOG4
    if w < _TAIL_FROM:
        t = w - np.float32(2.5)
        p = _C[0]
        p = p * t + _C[1]
        p = p * t + _C[2]
        p = p * t + _C[3]
        p = p * t + _C[4]
        p = p * t + _C[5]
        p = p * t + _C[6]
        p = p * t + _C[7]
        p = p * t + _C[8]
    else:
        t = math.sqrt(w) - np.float32(3.0)
        p = _T[0]
        p = p * t + _T[1]
        p = p * t + _T[2]
        p = p * t + _T[3]
        p = p * t + _T[4]
        p = p * t + _T[5]
        p = p * t + _T[6]
        p = p * t + _T[7]
        p = p * t + _T[8]
    return p * (u * np.float32(2.0) - np.float32(1.0))


@jit
def poisson(lam, u, exact_below, code_table, cdf_table):
    """One Poisson sample of the float32 mean ``lam`` from ``u``: ``noise._poisson_from_uniform``."""
    if lam >= exact_below:
        return normal_quantile(u) * math.sqrt(lam) + lam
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
def tukey_quantile(u, lam):
    """Standard Tukey-lambda inverse CDF (``noise._tukey_lambda_quantile``), float32."""
    log_u, log_1mu = math.log(u), math.log1p(-u)
    if abs(lam) < np.float32(1e-6):
        return log_u - log_1mu
    return (math.exp(log_u * lam) - math.exp(log_1mu * lam)) / lam


@jit
def noise_chain(
    data, out, gamma_isp, ratio, gain, read_scale, tukey_lambda, row_scale, bias_dn, keys,
    shot, read, row, quantize, white_level, g_n, inv_g_n, exact_below, code_table, cdf_table,
):
    """The noise chain on ``data`` (B, C, H, W) float32 into ``out`` (same shape).

    ``gamma_isp``: ``data`` is a gamma-encoded image in [0, 1] and ``out`` the noisy image,
    else both are raw frames in DN. Per-sample float32 ``(B,)``: ``ratio`` (s_n), ``gain`` (K,
    DN/e-), ``read_scale`` (DN), ``tukey_lambda``, ``row_scale`` (DN); ``bias_dn`` (B, C) DN
    added before rounding; ``keys`` (B, 3) uint64 stream keys (shot, read, row). ``read`` is
    one of ``noise.READ_NONE``, ``READ_GAUSSIAN``, ``READ_TUKEY``; ``g_n`` and ``inv_g_n``
    (``float32(1 / g_n)``) the ISP gamma; ``white_level`` (DN) and ``exact_below`` float32.
    """
    batch, channels, height, width = data.shape
    for b in range(batch):
        to_raw = white_level / ratio[b]
        to_linear = ratio[b] / white_level
        k, scale, lam_t, row_s = gain[b], read_scale[b], tukey_lambda[b], row_scale[b]
        for c in range(channels):
            for y in range(height):
                offset = bias_dn[b, c]
                if row:
                    offset += normal_quantile(uniform(keys[b, STREAM_ROW], c * height + y)) * row_s
                base = (c * height + y) * width
                for x in range(width):
                    value = data[b, c, y, x]
                    if gamma_isp:
                        value = math.exp(inv_g_n * math.log(max(value, _POW_FLOOR))) * to_raw
                    if shot:
                        value = poisson(value / k, uniform(keys[b, STREAM_SHOT], base + x), exact_below,
                                        code_table, cdf_table) * k
                    if read == READ_GAUSSIAN:
                        value += normal_quantile(uniform(keys[b, STREAM_READ], base + x)) * scale
                    elif read == READ_TUKEY:
                        value += tukey_quantile(uniform(keys[b, STREAM_READ], base + x), lam_t) * scale
                    value += offset
                    if quantize:
                        value = np.float32(np.rint(value))
                    if gamma_isp:
                        linear = min(max(value * to_linear, np.float32(0.0)), np.float32(1.0))
                        value = min(math.exp(g_n * math.log(max(linear, _POW_FLOOR))), np.float32(1.0))
                    out[b, c, y, x] = value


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
