"""A light-source bank held in memory: user-supplied tensors."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from .base import LightSourceBank

__all__ = ["TensorBank", "check_light_source"]


def check_light_source(value, name: str) -> torch.Tensor:
    """Validate one ``(3, S, S)`` linear light-source image and return it as float32."""
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(value).__name__}")
    if not value.is_floating_point():
        raise TypeError(
            f"{name}: expected a floating-point tensor of linear light, got {value.dtype} "
            "(8-bit light sources: convert with x.float().div(255).pow(2.2))"
        )
    if value.ndim != 3 or value.shape[0] != 3:
        raise ValueError(f"{name}: expected shape (3, S, S), got {tuple(value.shape)}")
    if value.shape[1] != value.shape[2] or value.shape[1] == 0:
        raise ValueError(
            f"{name}: expected a non-empty square image (3, S, S), got {tuple(value.shape)}"
        )
    value = value.detach().to(torch.float32)
    if not torch.isfinite(value).all():
        raise ValueError(f"{name}: expected finite values, got NaN or Inf")
    low = float(value.min())
    if low < 0:
        raise ValueError(f"{name}: expected linear light >= 0, got a minimum of {low:.4g}")
    return value


class TensorBank(LightSourceBank):
    """Light sources given as tensors: a ``(N, 3, S, S)`` tensor or a list of ``(3, S, S)`` ones.

    Values are linear light (``>= 0``, finite, core near 1); any floating dtype is accepted and
    stored as float32 (a copy only when the dtype changes; ``bank[i]`` always returns a copy).
    List items may differ in size; each must be square. Such a bank cannot be described:
    :meth:`describe` raises ``TypeError``.

    Raises
    ------
    TypeError
        ``images`` is not a tensor or a list/tuple of tensors, or not floating point.
    ValueError
        No images, a wrong shape (the message names ``images[i]``), NaN/Inf or negative values.
    """

    def __init__(self, images):
        if isinstance(images, torch.Tensor):
            if images.ndim != 4:
                raise ValueError(
                    f"images: expected a (N, 3, S, S) tensor or a list of (3, S, S) tensors, "
                    f"got a tensor of shape {tuple(images.shape)}"
                )
            self._check_not_empty(images.shape[0], "TensorBank", "images has N = 0")
            check_light_source(images[0], "images[0]")  # shape / dtype errors name an index
            items = _check_item_batch(images)
            self._images: list[torch.Tensor] | torch.Tensor = items
        elif isinstance(images, Sequence) and not isinstance(images, (str, bytes)):
            self._check_not_empty(len(images), "TensorBank", "images is an empty list")
            self._images = [check_light_source(x, f"images[{i}]") for i, x in enumerate(images)]
        else:
            raise TypeError(
                "images: expected a (N, 3, S, S) tensor or a list of (3, S, S) tensors, "
                f"got {type(images).__name__}"
            )

    def __len__(self) -> int:
        return len(self._images)

    def _get(self, index: int) -> torch.Tensor:
        return self._images[index].clone()


def _check_item_batch(images: torch.Tensor) -> torch.Tensor:
    """Validate a ``(N, 3, S, S)`` tensor in one pass, naming the first bad index."""
    images = images.detach().to(torch.float32)
    if images.shape[1] != 3 or images.shape[2] != images.shape[3]:
        raise ValueError(f"images: expected shape (N, 3, S, S), got {tuple(images.shape)}")
    flat = images.reshape(images.shape[0], -1)
    bad = ~torch.isfinite(flat).all(dim=1)
    if bad.any():
        i = int(bad.nonzero()[0])
        raise ValueError(f"images[{i}]: expected finite values, got NaN or Inf")
    low = flat.amin(dim=1)
    if (low < 0).any():
        i = int((low < 0).nonzero()[0])
        raise ValueError(
            f"images[{i}]: expected linear light >= 0, got a minimum of {float(low[i]):.4g}"
        )
    return images
