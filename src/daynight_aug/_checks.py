"""Input validation shared by every public op.

Errors name the argument, what was expected and what was received, so a user can fix the call
without reading the source.
"""

from __future__ import annotations

import torch

FLOAT_DTYPES = (torch.float32, torch.float64, torch.float16, torch.bfloat16)


def check_tensor(value, name: str) -> torch.Tensor:
    """Raise ``TypeError`` unless ``value`` is a floating-point ``torch.Tensor``."""
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(value).__name__}")
    if value.dtype not in FLOAT_DTYPES:
        raise TypeError(
            f"{name}: expected a floating-point tensor (float32, float64, float16 or bfloat16), "
            f"got {value.dtype}"
        )
    return value


def check_image(image, name: str = "image") -> tuple[torch.Tensor, bool]:
    """Validate an sRGB-encoded image and return it batched.

    Parameters
    ----------
    image : torch.Tensor
        Shape ``(3, H, W)`` or ``(B, 3, H, W)``, floating point, values in [0, 1], finite.
    name : str
        Argument name used in error messages.

    Returns
    -------
    batched : torch.Tensor
        Shape ``(B, 3, H, W)`` (a view; no copy).
    was_unbatched : bool
        True when the input had no batch dimension.
    """
    check_tensor(image, name)
    if image.ndim not in (3, 4):
        raise ValueError(
            f"{name}: expected shape (3, H, W) or (B, 3, H, W), got {tuple(image.shape)}"
        )
    was_unbatched = image.ndim == 3
    batched = image.unsqueeze(0) if was_unbatched else image
    if batched.shape[1] != 3:
        raise ValueError(
            f"{name}: expected 3 colour channels in dimension {image.ndim - 3}, "
            f"got shape {tuple(image.shape)}"
        )
    if batched.shape[-1] == 0 or batched.shape[-2] == 0:
        raise ValueError(f"{name}: expected a non-empty image, got shape {tuple(image.shape)}")
    check_unit_range(batched, name)
    return batched, was_unbatched


def check_unit_range(value: torch.Tensor, name: str) -> None:
    """Raise ``ValueError`` unless every element is finite and in [0, 1].

    One ``aminmax`` pass: NaN and Inf fail the range comparison too.
    """
    if value.numel() == 0:
        return
    lo, hi = torch.aminmax(value.detach())
    lo, hi = float(lo), float(hi)
    if not (lo >= 0.0 and hi <= 1.0):
        if not torch.isfinite(value).all():
            raise ValueError(f"{name}: expected finite values in [0, 1], got NaN or Inf")
        raise ValueError(f"{name}: expected values in [0, 1], got range [{lo:.4g}, {hi:.4g}]")


def check_finite(value: torch.Tensor, name: str) -> None:
    """Raise ``ValueError`` if ``value`` holds NaN or Inf."""
    if not torch.isfinite(value).all():
        raise ValueError(f"{name}: expected finite values, got NaN or Inf")


def as_batch_param(value, batch: int, name: str, device, dtype=torch.float32) -> torch.Tensor:
    """Turn a scalar or a ``(B,)`` sequence/tensor into a ``(B,)`` tensor on ``device``."""
    t = torch.as_tensor(value, dtype=dtype, device=device)
    if t.ndim == 0:
        return t.expand(batch)
    if t.shape != (batch,):
        raise ValueError(f"{name}: expected a scalar or shape ({batch},), got {tuple(t.shape)}")
    return t
