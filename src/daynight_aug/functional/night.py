"""A night exposure in linear units: the ambient light, its colour, and the camera's exposure.

A night frame (``DayToNight.preset("night")``) is modelled as a camera sees it:

1. **Ambient light.** The day photo's linear values are the scene's albedo under daylight
   ``E_day`` (lx) at the day's exposure. At night the same surfaces receive an ambient
   illuminance ``E_night``, tinted by its source, so the scene's linear radiance, relative to
   the day photo's, is ``a rgb(T) I_day`` with the ratio ``a = E_night / E_day``
   (:data:`NIGHT_ILLUMINANCE_LUX`, :data:`DAYLIGHT_LUX`) and ``rgb(T)`` the linear sRGB colour
   of the ambient's correlated colour temperature ``T`` (colour-science, as the light colours).
2. **The camera's exposure.** An auto-exposure raises the exposure by ``X`` relative to the
   day shot's so that the frame's mean linear luminance reaches a target ``t``:
   ``X = t / (a m_day)``, ``m_day`` the day photo's mean linear luminance. A camera gets up to
   :data:`OPTICAL_GAIN_MAX` of it from a longer exposure and a wider aperture; the rest is
   gain, a capture ``s_n = X / OPTICAL_GAIN_MAX`` times darker than the output and amplified
   back (``ImagingNoise``'s ``ratio``), at most :data:`NOISE_RATIO_MAX`. Where even that is not
   enough (moonlight), the frame stays darker than the target.

Units: illuminance in lux, ratios dimensionless, luminance linear (white level 1), colour
temperature in kelvin. Every function is pure and batched, per-sample values ``(B,)``.
"""

from __future__ import annotations

import torch

from .color import per_sample, safe_pow
from .flare import LUMA, cct_to_rgb

# Ambient illuminance at night, lx. Lamp-lit streets: EN 13201-2:2015's lighting classes ask
# 2 lx (P6, residential paths) to 50 lx (C0, conflict areas) average horizontal illuminance.
# Moonlight: the full moon gives at most ~0.3 lx (Kyba, Mohar, Posch 2017, "How bright is
# moonlight?", Astronomy & Geophysics 58(1)); a half moon about a tenth of that.
NIGHT_ILLUMINANCE_LUX = {"street": (2.0, 50.0), "moon": (0.03, 0.3)}
# Daylight, lx: an overcast sky ~1,000 lx to direct sun ~100,000 lx (CIE; standard values).
DAYLIGHT_LUX = (1_000.0, 100_000.0)
# The ambient's colour temperature, K, by source, with its probability: high-pressure sodium
# street light ~2000 K, LED street light 3000-5000 K (EN 13201 installations mostly 3000-4000 K).
# (Moonlight, ~4100 K, is sunlight reddened by the lunar regolith; a moonlit scene without lamps
# is not sampled: the preset's lights are the street's, and they make its ambient.)
AMBIENT_SOURCES = (
    # (probability, illuminance key, (CCT min, CCT max))
    (0.4, "street", (1900.0, 2200.0)),
    (0.6, "street", (3000.0, 5000.0)),
)
# Longest exposure and widest aperture against a day shot: 1/250 s -> 1/30 s (x8) and
# f/5.6 -> f/2 (x8): x64 of light before any gain (a hand-held or video camera; a tripod does more).
OPTICAL_GAIN_MAX = 64.0
# Highest gain over the base ISO: ISO 100 -> 6400, x64 (consumer sensors' usual ceiling).
NOISE_RATIO_MAX = 64.0


def mean_linear_luminance(image: torch.Tensor, gamma) -> torch.Tensor:
    """Mean linear luminance ``(B,)`` (float64) of sRGB-like ``image`` ``(B, 3, H, W)`` linearised
    by ``I ** gamma`` (paper Eq. 4's ``g_f``, per sample ``(B,)``), Rec. 709 weights."""
    linear = safe_pow(image, per_sample(gamma, image))
    luma = sum(w * linear[:, c] for c, w in enumerate(LUMA))
    return torch.stack([luma[i].double().mean() for i in range(luma.shape[0])])


def exposure(day_luminance, ambient_ratio, target, optical_gain_max=OPTICAL_GAIN_MAX, noise_ratio_max=NOISE_RATIO_MAX):
    """The auto-exposure of a night capture: ``(ambient level, noise ratio)``, each ``(B,)`` float64.

    ``day_luminance`` ``m_day`` (mean linear luminance of the day photo), ``ambient_ratio``
    ``a = E_night / E_day`` and ``target`` ``t`` (mean linear luminance the camera exposes to)
    are ``(B,)``. The exposure against the day shot is ``X = t / (a m_day)``, made of light up
    to ``optical_gain_max`` and then gain ``s_n = clamp(X / optical_gain_max, 1, noise_ratio_max)``.
    Returns the ambient's linear level in the output, ``a min(X, optical_gain_max s_n)`` (at
    most 1: never brighter than the day), and ``s_n``, the darkness of the capture against the
    output (``ImagingNoise``'s ``ratio``).
    """
    m = torch.as_tensor(day_luminance, dtype=torch.float64).clamp(min=1e-6)
    a = torch.as_tensor(ambient_ratio, dtype=torch.float64)
    x = torch.as_tensor(target, dtype=torch.float64) / (a * m)
    ratio = (x / optical_gain_max).clamp(1.0, noise_ratio_max)
    level = (a * torch.minimum(x, optical_gain_max * ratio)).clamp(max=1.0)
    return level, ratio


def ambient_colour(cct: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Linear sRGB colour ``(B, 3)`` (max 1) of the ambient's colour temperature ``cct`` (K,
    ``(B,)``), and its luminance ``(B,)``: light of luminance ``L`` is ``L / luminance * colour``."""
    rgb = cct_to_rgb(cct)
    return rgb, (rgb * torch.tensor(LUMA, dtype=rgb.dtype)).sum(-1)


def ambient_multiplier(cct, gamma) -> torch.Tensor:
    """Per-channel factor ``(B, 3, 1, 1)`` on the sRGB-like day image whose Eq. 4 linearisation
    is the ambient's colour: ``rgb(T) ** (1 / g_f)`` for ``cct`` and ``gamma`` ``(B,)``. Every
    value is in (0, 1], so the product with an image in [0, 1] stays in [0, 1]."""
    rgb, _ = ambient_colour(cct)
    return safe_pow(rgb.reshape(-1, 3, 1, 1), 1.0 / gamma.to(rgb).reshape(-1, 1, 1, 1))


def backdrop_depth(ground_depth: torch.Tensor, distance) -> torch.Tensor:
    """The geometric prior of a photo without depth: the nearer of a ground plane's depth
    ``ground_depth`` ``(B, 1, H, W)`` (m; +inf above the horizon) and a fronto-parallel backdrop
    ``distance`` metres away (``(B,)``): a street between facades, a room's far wall."""
    return torch.minimum(ground_depth, torch.as_tensor(distance, dtype=ground_depth.dtype, device=ground_depth.device).reshape(-1, 1, 1, 1))
