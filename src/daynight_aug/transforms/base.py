"""The transform protocol: ``sample_params`` (random) + ``apply`` (deterministic)."""

from __future__ import annotations

import torch

import dataclasses

from .._checks import FINITE, check_image, check_values
from ..params import Params


def batch_size_of(batch_shape) -> int:
    """``B`` from an int or a shape tuple whose first entry is ``B``."""
    size = batch_shape if isinstance(batch_shape, int) else (tuple(batch_shape) or (None,))[0]
    if not isinstance(size, int) or size < 1:
        raise ValueError(f"batch_shape: expected a positive int or a shape (B, ...), got {batch_shape!r}")
    return size


class RandomTransform:
    """Base class of the batched transforms.

    Subclasses implement ``sample_params(batch_shape, generator) -> Params``,
    ``check_params(params, name)`` and ``_apply(image, params, **aux)`` on a validated float32
    ``(B, 3, H, W)`` image and a validated record. ``apply`` and ``__call__`` handle validation,
    ``(3, H, W)`` inputs and float16/bfloat16 dtypes.
    """

    # Auxiliary inputs of ``__call__`` that only ``resolve`` reads: the record then holds what
    # they decided, so ``apply`` replays it without them.
    resolve_only: tuple[str, ...] = ()

    def sample_params(self, batch_shape, generator: torch.Generator | None = None) -> Params:
        raise NotImplementedError

    def _apply(self, image: torch.Tensor, params: Params, **aux) -> torch.Tensor:
        raise NotImplementedError

    def check_params(self, params: Params, name: str = "params") -> None:
        """Raise ``ValueError`` naming ``name.field`` for a record value ``apply`` cannot use.

        Runs before every ``apply`` on the (small, ``(B,)``-sized) record, so a hand-edited or
        corrupted record fails clearly instead of giving NaN images or index errors. The default
        requires every floating-point field to be finite; transforms add their ranges.
        """
        check_values({f"{name}.{f}": (t, FINITE) for f, t in _float_fields(params).items()})

    def apply(self, image: torch.Tensor, params: Params, **aux) -> torch.Tensor:
        """Deterministic given ``params``: the same record gives bit-identical output on CPU.

        ``image``: sRGB-encoded ``(3, H, W)`` or ``(B, 3, H, W)`` in [0, 1] (resampling overshoot
        slightly outside is clamped, see :func:`daynight_aug._checks.check_image`); ``params`` is
        checked by :meth:`check_params`. Returns the same shape and dtype, values in [0, 1].
        """
        batched, was_unbatched = check_image(image)
        self.check_params(params)
        self.check_apply_aux(aux)
        if params.batch_size != batched.shape[0]:
            raise ValueError(
                f"params: expected a record of {batched.shape[0]} samples for this image batch, "
                f"got {params.batch_size}"
            )
        out = self._apply_validated(batched, params, **aux)
        return out[0] if was_unbatched else out

    def _apply_validated(self, batched: torch.Tensor, params: Params, **aux) -> torch.Tensor:
        """``apply`` on a ``(B, 3, H, W)`` image from ``check_image`` and a checked record."""
        work = batched if batched.dtype == torch.float32 else batched.float()
        return self._apply(work, params.to(work.device), **aux).to(batched.dtype)

    def __call__(self, image: torch.Tensor, generator: torch.Generator | None = None, return_params: bool = False, **aux):
        """Sample parameters for every image of the batch and apply them.

        Returns the transformed image, or ``(image, params)`` with ``return_params=True``.
        """
        batched, was_unbatched = check_image(image)
        params = self.resolve(self.sample_params(batched.shape[0], generator), batched, **aux)
        self.check_params(params)
        out = self._apply_validated(batched, params, **self.apply_aux(aux))
        out = out[0] if was_unbatched else out
        return (out, params) if return_params else out

    def resolve(self, params: Params, image: torch.Tensor, **aux) -> Params:
        """Fill in the parts of a record that depend on the data (e.g. depth); default: none."""
        return params

    def apply_aux(self, aux: dict) -> dict:
        """The auxiliary inputs of a call that ``apply`` takes: all but :attr:`resolve_only`."""
        return {k: v for k, v in aux.items() if k not in self.resolve_only}

    def check_apply_aux(self, aux: dict) -> None:
        """``TypeError`` naming an input of :attr:`resolve_only` given to ``apply``."""
        for name in self.resolve_only:
            if name in aux:
                raise TypeError(f"{name}: apply replays a record, which holds what {name} decided; pass {name} to __call__ or resolve")


def _float_fields(params: Params) -> dict[str, torch.Tensor]:
    """The floating-point tensor fields of a record (nested records not included)."""
    fields = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}
    return {k: v for k, v in fields.items() if isinstance(v, torch.Tensor) and v.is_floating_point()}
