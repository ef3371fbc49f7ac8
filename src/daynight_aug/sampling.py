"""Samplers shared by the transforms: range validation and (log-)uniform draws.

Every draw comes from the explicit ``generator`` (``None``: torch's global generator), on CPU.
"""

from __future__ import annotations

import math

import torch


def check_range(value, name: str, positive: bool = True) -> tuple[float, float]:
    """Validate a ``(min, max)`` pair: finite, ``min <= max`` and, if ``positive``, ``min > 0``."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a (min, max) pair of numbers, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (lo > 0 or not positive)):
        raise ValueError(f"{name}: expected finite min <= max{' with min > 0' if positive else ''}, got {value!r}")
    return lo, hi


def uniform(bounds, shape, generator=None, dtype=torch.float32) -> torch.Tensor:
    """``U(min, max)`` samples of ``shape``."""
    return torch.empty(shape, dtype=dtype).uniform_(*bounds, generator=generator)


def log_uniform(bounds, shape, generator=None, dtype=torch.float32) -> torch.Tensor:
    """Samples whose log is ``U(log min, log max)`` (the paper's intensity distributions)."""
    return torch.exp(uniform((math.log(bounds[0]), math.log(bounds[1])), shape, generator, dtype))
