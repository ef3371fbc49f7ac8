"""Colour transfer functions and safe powers.

Domains: ``srgb`` values are sRGB-encoded in [0, 1]; ``linear`` values are linear light in [0, 1]
(relative to the white level).
"""

from __future__ import annotations

import torch

from ..constants import POW_FLOOR


def per_sample(value, like: torch.Tensor) -> torch.Tensor:
    """Broadcast a scalar or per-sample ``(B,)`` value against ``like`` of shape ``(B, ...)``.

    Returns a tensor on ``like``'s device and dtype: 0-dim for a scalar, else ``(B, 1, ..., 1)``.
    Any other shape must already broadcast against ``like`` and is returned as it is.
    """
    t = torch.as_tensor(value, device=like.device, dtype=like.dtype)
    if t.ndim == 1 and like.ndim > 1 and t.shape[0] == like.shape[0]:
        return t.reshape(-1, *([1] * (like.ndim - 1)))
    return t


def safe_pow(x: torch.Tensor, exponent, floor: float = POW_FLOOR) -> torch.Tensor:
    """``max(x, floor) ** exponent`` computed as ``exp(exponent * log(max(x, floor)))``.

    The floor keeps the base positive (no NaN from a negative base, no infinite slope at 0);
    ``exp(g * log x)`` is 2-3x faster than ``x ** g`` for float exponents on CPU.

    Parameters
    ----------
    x : torch.Tensor
        Non-negative values, shape ``(B, ...)``.
    exponent : float or torch.Tensor
        Scalar, per-sample ``(B,)`` or broadcastable tensor.
    """
    return torch.exp(per_sample(exponent, x) * torch.log(torch.clamp(x, min=floor)))


def srgb_to_linear(srgb: torch.Tensor) -> torch.Tensor:
    """IEC 61966-2-1 sRGB decoding (EOTF): sRGB-encoded [0, 1] -> linear light [0, 1]."""
    return torch.where(
        srgb <= 0.04045, srgb / 12.92, safe_pow((srgb + 0.055) / 1.055, 2.4)
    )


def linear_to_srgb(linear: torch.Tensor) -> torch.Tensor:
    """IEC 61966-2-1 sRGB encoding (inverse EOTF): linear light [0, 1] -> sRGB-encoded [0, 1]."""
    return torch.where(
        linear <= 0.0031308, linear * 12.92, 1.055 * safe_pow(linear, 1 / 2.4) - 0.055
    )
