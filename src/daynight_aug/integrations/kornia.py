"""kornia adapter: :class:`DayToNight`, a ``kornia.augmentation`` module for GPU batches.

>>> import kornia.augmentation as K
>>> from daynight_aug.integrations.kornia import DayToNight
>>> aug = K.AugmentationSequential(
...     K.RandomHorizontalFlip(), DayToNight(seed=0), data_keys=["input", "mask", "bbox_xyxy"],
... )
>>> night, mask, boxes = aug(images, masks, boxes)             # masks and boxes: only flipped
>>> same = aug(images, masks, boxes, params=aug._params)       # bit-identical replay
>>> night = DayToNight(seed=0)(images, depth=depth, intrinsics=K)   # + reflections

It is an ``IntensityAugmentationBase2D``: masks, boxes and keypoints pass through unchanged, and
``AugmentationSequential`` records its parameters for replay. Images: ``(B, 3, H, W)`` (or
``(3, H, W)``) sRGB-encoded floats in [0, 1] on any device, float16/bfloat16/float32/float64
(the output has the input's dtype). Each sample gets its own night.

Randomness (kornia's convention): ``generate_parameters`` draws one 62-bit number per sample
from the global CPU torch generator, so ``torch.manual_seed`` repeats a run and DataLoader
workers (which seed torch per worker) differ. Sample ``b``'s record is the core pipeline's keyed
record for the key ``(2**63 - 1, draw_b)`` (:func:`daynight_aug.pipeline.sample_seed`), so the
pipeline seed ``seed`` changes the nights too. For nights independent of the global RNG, of the
DataLoader and of the batch, pass keys: ``aug(images, key=keys)`` with a ``(B, 2)`` tensor of
``(epoch, index)`` gives exactly the core ``daynight_aug.DayToNight(seed=S)(images, key=keys)``
(with ``p=1``).

Parameters (``aug._params``): ``{"daynight": DayToNightParams, "batch_prob": (B,),
"forward_input_shape": ...}``. The record stays on the CPU where it was drawn (no host sync on
CUDA); ``daynight.to_dict()`` is its JSON form. kornia's per-sample gate ``p`` is folded into the
record's fired flags, so samples it skips are not rendered at all. Keep the module on the CPU
(it holds no weights): after ``.to("cuda")`` kornia draws that gate on the GPU, and with
``p < 1`` it is then read back once per call.

Depth and intrinsics: call arguments, ``aug(images, depth=depth, intrinsics=K)``, depth
``(B, 1, H, W)`` in metres (or up to scale with ``camera_height``), ``K`` ``(3, 3)`` or
``(B, 3, 3)`` in pixels of ``images``; replay with ``params=`` needs the same depth and ``K``
again. ``AugmentationSequential`` cannot carry them to this module as a data key: it hands each
data key to a module on its own, the image first (kornia 0.9.2,
``container/ops.py`` ``AugmentationSequentialOps.transform``), so the image is rendered before
the module could see a depth map passed as a mask. Route depth through the geometric
augmentations as a ``"mask"`` key of a first sequential (nearest-neighbour resampling keeps it
aligned), update ``K`` for what they did, then call this module with both (``docs/recipes.md``).
"""

from __future__ import annotations

from . import camera_height_option, matrix_option, missing

try:
    from kornia.augmentation import IntensityAugmentationBase2D
except ImportError as error:  # kornia is a core dependency; this guards a broken install
    raise missing("kornia", "kornia>=0.7", "kornia") from error

import dataclasses

import torch

from ..functional.camera import DEFAULT_CAMERA_HEIGHT
from .. import pipeline as _pipeline
from .._checks import check_bool
from .._rng import draw_seeds

__all__ = ["DayToNight"]


class DayToNight(IntensityAugmentationBase2D):
    """kornia module around :class:`daynight_aug.DayToNight` (BPG then ING).

    Parameters
    ----------
    pipeline : daynight_aug.DayToNight or dict, optional
        The pipeline, or its ``to_dict()``. None: ``daynight_aug.DayToNight(**pipeline_kwargs)``
        (no kwargs: the library defaults, each stage with probability 0.5).
    p : float
        kornia's per-sample probability of applying the module at all (default 1: the stages
        have their own probabilities).
    p_batch, same_on_batch, keepdim
        kornia's. ``same_on_batch=True`` gives every sample of a call the same record.
    camera_height : float or None
        Metres, to make up-to-scale depth metric (KITTI 1.65); None for metric depth.
    flat_ground : bool
        Without depth, assume a level ground plane ``camera_height`` below the camera (road
        reflections for batches without depth; needs ``intrinsics``, else KITTI-like ones).
    **pipeline_kwargs
        ``bpg``, ``ing``, ``bpg_probability``, ``ing_probability``, ``seed`` when ``pipeline`` is
        None.
    """

    def __init__(
        self, pipeline=None, p: float = 1.0, p_batch: float = 1.0, same_on_batch: bool = False, keepdim: bool = False,
        *, camera_height: float | None = DEFAULT_CAMERA_HEIGHT, flat_ground: bool = False, **pipeline_kwargs,
    ):
        super().__init__(p=p, p_batch=p_batch, same_on_batch=same_on_batch, keepdim=keepdim)
        self.pipeline = _pipeline.DayToNight.from_any(pipeline, **pipeline_kwargs)
        self.camera_height = camera_height_option(camera_height)
        self.flat_ground = check_bool(flat_ground, "flat_ground")
        self._call = {"key": None, "depth": None, "intrinsics": None}

    def forward(self, input: torch.Tensor, params: dict | None = None, *, key=None, depth=None, intrinsics=None, **kwargs) -> torch.Tensor:
        """kornia's forward, plus ``key`` ((B, 2) ``(epoch, index)``: keyed records, see the
        module docstring), ``depth`` ((B, 1, H, W)) and ``intrinsics`` ((3, 3) or (B, 3, 3))."""
        if depth is not None and not isinstance(depth, torch.Tensor):
            raise TypeError(f"depth: expected a (B, 1, H, W) torch tensor in metres, got {type(depth).__name__}")
        if intrinsics is not None:
            intrinsics = matrix_option(intrinsics, "intrinsics")
        self._call = {"key": key, "depth": depth, "intrinsics": intrinsics}
        try:
            return super().forward(input, params=params, **kwargs)
        finally:
            self._call = {"key": None, "depth": None, "intrinsics": None}

    def generate_parameters(self, batch_shape) -> dict:
        """``{"daynight": record}``: the pipeline's keyed records for this call's keys, or for
        ``(2**63 - 1, draw)`` with one draw per sample from the global torch generator."""
        b = batch_shape[0]
        key = self._call["key"]
        if key is None:
            draws = draw_seeds(1 if self.same_on_batch else b).expand(b)
            key = torch.stack([torch.full_like(draws, _pipeline.KEY_MAX), draws], dim=1)
        record = self.pipeline.sample_params_for_keys(key)
        if record.batch_size != b:
            raise ValueError(f"key: expected {b} keys for {b} images, got {record.batch_size}")
        return {"daynight": record}

    def forward_parameters(self, batch_shape) -> dict:
        """kornia's parameters, with its per-sample gate folded into the record's fired flags."""
        params = super().forward_parameters(batch_shape)
        if self.p == 1.0 and self.p_batch == 1.0:
            return params  # kornia's gate passes every sample; nothing to read back
        gate = params["batch_prob"].detach().cpu() > 0.5
        record = params["daynight"]
        params["daynight"] = dataclasses.replace(record, bpg_fired=record.bpg_fired & gate, ing_fired=record.ing_fired & gate)
        return params

    def apply_transform(self, input: torch.Tensor, params: dict, flags: dict, transform=None) -> torch.Tensor:
        record = params.get("daynight")
        if not isinstance(record, _pipeline.DayToNightParams):
            raise ValueError(f"params: expected a 'daynight' DayToNightParams record (from aug._params), got {type(record).__name__}")
        depth, intrinsics = self._call["depth"], self._call["intrinsics"]
        aux = {
            "depth": None if depth is None else depth.to(input.device, torch.float32),
            "intrinsics": None if intrinsics is None else intrinsics.to(input.device),
            "camera_height": self.camera_height,
            "flat_ground": self.flat_ground,
        }
        return self.pipeline.apply(input, record, **aux)

    def __repr__(self) -> str:
        return (
            f"DayToNight(p={self.p}, p_batch={self.p_batch}, same_on_batch={self.same_on_batch}, pipeline={self.pipeline!r}, "
            f"camera_height={self.camera_height}, flat_ground={self.flat_ground})"
        )
