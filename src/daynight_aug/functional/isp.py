"""The paper's gamma-only ISP (Yang et al., IJCAI 2024, Section 3.4).

Between an sRGB-like image and a *dark raw* frame in digital numbers (DN). Raw values are
black-level subtracted DN of a ``bit_depth`` sensor (white level ``s_bit = 2**bit_depth - 1``).

Forward model of the simulated dark raw (paper, "From RGB to simulated dark raw image")::

    R = s_bit * I ** (1 / g_n) / s_n            g_n = 1/2.2, s_n ~ U(100, 300)

and the way back (paper's output equation with ELD's placement of the digital gain, see
``docs/noise.md``)::

    I' = clip(s_n * R' / s_bit, 0, 1) ** g_n

The fuller inverse ISP of Brooks et al. (2019) lives in :mod:`daynight_aug.functional.unprocess`.

The functions validate their inputs (NaN/Inf, ranges) unless told ``check_input=False`` by a
caller that has (:class:`~daynight_aug.ImagingNoise`, which validated its image and record).
:func:`noisy_capture` is the whole chain ImagingNoise runs: dark raw, sensor noise, back.
"""

from __future__ import annotations

import torch

from .._checks import POSITIVE, check_finite, check_int, check_parameter, check_tensor, clamp_unit_range
from ..constants import G_N, ISP_POW_FLOOR
from . import cpu
from .color import per_sample, safe_pow
from .noise import counter_noise



def white_level(bit_depth: int) -> float:
    """``s_bit = 2**bit_depth - 1`` (DN), the quantisation factor of the paper.

    ``bit_depth`` is an int in [1, 24] (``TypeError`` for floats and strings).
    """
    return float(2 ** check_int(bit_depth, "bit_depth", 1, 24) - 1)


def _check_isp_args(ratio, g_n) -> None:
    check_parameter(ratio, "ratio", POSITIVE)
    check_parameter(g_n, "g_n", POSITIVE)


def rgb_to_dark_raw(image: torch.Tensor, ratio, bit_depth: int = 14, g_n: float = G_N, check_input: bool = True) -> torch.Tensor:
    """Simulated dark raw frame ``R = s_bit * I**(1/g_n) / s_n`` (paper Sec. 3.4).

    Parameters
    ----------
    image : torch.Tensor
        Gamma-encoded image in [0, 1], shape ``(B, C, H, W)``; finite (resampling overshoot
        slightly outside [0, 1] is clamped, see :func:`daynight_aug._checks.clamp_unit_range`).
    ratio : float or torch.Tensor
        Light scale factor ``s_n`` (dimensionless, finite, > 0; >= 1 darkens), scalar or
        per-sample ``(B,)``.
    bit_depth : int
        Sensor bit depth; white level ``2**bit_depth - 1`` DN.
    g_n : float
        Encoding gamma of the ISP; ``1/g_n`` linearises (paper and ELD: ``g_n = 1/2.2``).
    check_input : bool
        False: the caller has checked ``image`` (finite, in [0, 1]) and the parameters.

    Returns
    -------
    torch.Tensor
        Raw values in DN, ``[0, s_bit / s_n]``, same shape and dtype as ``image``.
    """
    if check_input:
        check_tensor(image, "image")
        _check_isp_args(ratio, g_n)
        image = clamp_unit_range(image, "image")
    s_bit = white_level(bit_depth)
    return safe_pow(image, 1.0 / g_n, ISP_POW_FLOOR) * (s_bit / per_sample(ratio, image))


def dark_raw_to_rgb(raw_dn: torch.Tensor, ratio, bit_depth: int = 14, g_n: float = G_N, check_input: bool = True) -> torch.Tensor:
    """Back to a gamma-encoded image: ``I' = clip(s_n * R / s_bit, 0, 1) ** g_n``.

    The digital gain ``s_n`` multiplies the whole (noisy) raw frame, as in ELD; see
    ``docs/noise.md`` for why the paper's printed ``(s_n R + K N_p + N_read) / s_bit`` is not used.
    Values below 0 DN (read noise) clip to black; the power has a floor of 1e-12 so its log stays finite.
    ``raw_dn`` must be finite; ``ratio`` and ``g_n`` finite and > 0 (``check_input=False``: the
    caller has checked them).
    """
    if check_input:
        check_tensor(raw_dn, "raw_dn")
        check_finite(raw_dn, "raw_dn")
        _check_isp_args(ratio, g_n)
    s_bit = white_level(bit_depth)
    linear = torch.clamp(raw_dn * (per_sample(ratio, raw_dn) / s_bit), 0.0, 1.0)
    return torch.clamp(safe_pow(linear, g_n, ISP_POW_FLOOR), 0.0, 1.0)


def noisy_capture(image: torch.Tensor, ratio, seeds: torch.Tensor, bit_depth: int = 14, **noise) -> torch.Tensor:
    """The paper's ING on the gamma ISP: :func:`rgb_to_dark_raw`, the sensor noise of
    :func:`~daynight_aug.functional.noise.counter_noise` (keyword arguments ``noise``: ``gain``,
    ``read``, ``read_scale``, ``tukey_lambda``, ``row_scale``, ``bias_dn``, ``quantize``,
    ``exact_below``), then :func:`dark_raw_to_rgb`, with ``g_n = 1/2.2``.

    ``image`` (B, C, H, W) sRGB-encoded in [0, 1], ``ratio`` (B,) ``s_n``, ``seeds`` (B,) int64
    noise seeds; all checked by the caller (a validated record). On the CPU path (float32, no
    autograd, a per-channel ``bias_dn``) the three steps run as one fused pass
    (:func:`daynight_aug.functional.cpu.noise_chain`), equal to the torch ops to float rounding.
    """
    if cpu.accepts(image) and (noise.get("bias_dn") is None or noise["bias_dn"].ndim == 2):
        fused = cpu.noise_chain(image, seeds, ratio, True, white_level(bit_depth), G_N, **noise)
        if fused is not None:
            return fused
    raw = rgb_to_dark_raw(image, ratio, bit_depth, check_input=False)
    return dark_raw_to_rgb(counter_noise(raw, seeds, **noise, fused=False), ratio, bit_depth, check_input=False)
