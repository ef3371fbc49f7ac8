"""The transform protocol: ``sample_params`` (random) + ``apply`` (deterministic)."""

from __future__ import annotations

import torch

from .._checks import check_image
from ..params import Params


def batch_size_of(batch_shape) -> int:
    """``B`` from an int or a shape tuple whose first entry is ``B``."""
    size = batch_shape if isinstance(batch_shape, int) else (tuple(batch_shape) or (None,))[0]
    if not isinstance(size, int) or size < 1:
        raise ValueError(f"batch_shape: expected a positive int or a shape (B, ...), got {batch_shape!r}")
    return size


class RandomTransform:
    """Base class of the batched transforms.

    Subclasses implement ``sample_params(batch_shape, generator) -> Params`` and
    ``_apply(image, params, **aux)`` on a validated float32 ``(B, 3, H, W)`` image. ``apply`` and
    ``__call__`` handle validation, ``(3, H, W)`` inputs and float16/bfloat16 dtypes.
    """

    def sample_params(self, batch_shape, generator: torch.Generator | None = None) -> Params:
        raise NotImplementedError

    def _apply(self, image: torch.Tensor, params: Params, **aux) -> torch.Tensor:
        raise NotImplementedError

    def apply(self, image: torch.Tensor, params: Params, **aux) -> torch.Tensor:
        """Deterministic given ``params``: the same record gives bit-identical output on CPU.

        ``image``: sRGB-encoded ``(3, H, W)`` or ``(B, 3, H, W)`` in [0, 1]. Returns the same shape
        and dtype, values in [0, 1].
        """
        batched, was_unbatched = check_image(image)
        if params.batch_size != batched.shape[0]:
            raise ValueError(
                f"params: expected a record of {batched.shape[0]} samples for this image batch, "
                f"got {params.batch_size}"
            )
        work = batched if batched.dtype == torch.float32 else batched.float()
        out = self._apply(work, params.to(work.device), **aux).to(image.dtype)
        return out[0] if was_unbatched else out

    def __call__(self, image: torch.Tensor, generator: torch.Generator | None = None, return_params: bool = False, **aux):
        """Sample parameters for every image of the batch and apply them.

        Returns the transformed image, or ``(image, params)`` with ``return_params=True``.
        """
        if not isinstance(image, torch.Tensor) or image.ndim not in (3, 4):
            check_image(image)  # raises the descriptive error
        batch = 1 if image.ndim == 3 else image.shape[0]
        params = self.resolve(self.sample_params(batch, generator), image, **aux)
        out = self.apply(image, params, **aux)
        return (out, params) if return_params else out

    def resolve(self, params: Params, image: torch.Tensor, **aux) -> Params:
        """Fill in the parts of a record that depend on the data (e.g. depth); default: none."""
        return params
