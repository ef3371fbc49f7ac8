"""torchvision ``transforms.v2`` adapter: :class:`DayToNight` and the :class:`Depth` tv_tensor.

>>> import torch
>>> from torchvision.transforms import v2
>>> from daynight_aug.integrations.torchvision import DayToNight, Depth
>>> transform = v2.Compose([
...     v2.ToImage(), v2.RandomHorizontalFlip(), v2.ToDtype(torch.float32, scale=True),
...     DayToNight(intrinsics=K),             # K: (3, 3) or (B, 3, 3), pixels of the input
... ])
>>> image, depth = transform(uint8_chw_tensor, Depth(depth_1hw))   # depth flipped with the image

Inputs: ``tv_tensors.Image``, a plain tensor (by v2's rule, the first plain tensor of a sample
without an Image) or a PIL image; ``(3, H, W)`` or ``(B, 3, H, W)``; floating point in [0, 1] or
an integer dtype (``uint8``: 0..255). The output has the input's type, shape and dtype (integers
rounded). Every image of one call gets the same record, so sample with one image per call, or a
batch ``(B, 3, H, W)`` (one night per sample).

Depth: wrap it as :class:`Depth` (a ``tv_tensors.Mask`` subclass, so every geometric v2
transform resizes, crops and flips it with the image, nearest-neighbour), shape ``(H, W)``,
``(1, H, W)`` or ``(B, 1, H, W)``; metres, or up to scale with ``camera_height``. It is returned
unchanged. ``v2.ToDtype(torch.float32, scale=True)`` leaves it alone (a plain dtype converts images
and videos only); a dict ``dtype`` must not convert it to an integer type. Intrinsics are a
constructor argument in pixels of the image this transform receives: v2 transforms do not update
them through crops and resizes.

Seeding: each call draws one seed with ``torch.randint`` from ``generator`` (default: torch's
global RNG, like the other v2 transforms; ``torch.manual_seed(S)`` makes a run reproducible and
DataLoader workers get different global seeds), then samples the pipeline's record from a
``torch.Generator`` seeded with it. An explicit ``generator`` is copied into each DataLoader
worker, where every worker would repeat the same nights: use it in the main process only.
The last record is kept in ``last_params`` (a :class:`~daynight_aug.DayToNightParams`) for
logging; ``pipeline.apply(image, record, ...)`` replays it.
"""

from __future__ import annotations

from . import missing

try:
    import PIL.Image
    from torchvision import tv_tensors
    from torchvision.transforms import v2
    from torchvision.transforms.v2 import functional as F
except ImportError as error:
    raise missing("torchvision", "torchvision>=0.16 (transforms.v2)", "torchvision") from error

import torch

from .. import pipeline as _pipeline

__all__ = ["DayToNight", "Depth"]

_SEED_BOUND = 2**62


class Depth(tv_tensors.Mask):
    """A depth map that v2 transforms treat as a mask (kept aligned with the image).

    Shape ``(H, W)``, ``(1, H, W)`` or ``(B, 1, H, W)``, floating point; metres or up to scale.
    """


class DayToNight(v2.Transform):
    """torchvision v2 wrapper of :class:`daynight_aug.DayToNight` (BPG then ING).

    Parameters
    ----------
    pipeline : daynight_aug.DayToNight or dict, optional
        The pipeline, or its ``to_dict()``. None: ``daynight_aug.DayToNight(**pipeline_kwargs)``
        (no kwargs: the paper's defaults and the procedural light-source bank).
    intrinsics : tensor-like (3, 3) or (B, 3, 3), optional
        Camera matrix in pixels; needed with depth (``ValueError`` otherwise).
    camera_height : float or None
        Metres, to make up-to-scale depth metric (KITTI 1.65); None for metric depth.
    flat_ground : bool
        Without depth, assume a level ground plane (road reflections for images without depth).
    generator : torch.Generator, optional
        Source of the per-call seed; default torch's global RNG (see the module docstring).
    **pipeline_kwargs
        ``bpg``, ``ing``, ``bpg_probability``, ``ing_probability``, ``seed`` when ``pipeline``
        is None.
    """

    _transformed_types = (torch.Tensor, PIL.Image.Image)

    def __init__(self, pipeline=None, *, intrinsics=None, camera_height: float | None = 1.65, flat_ground: bool = False, generator: torch.Generator | None = None, **pipeline_kwargs):
        super().__init__()
        self.pipeline = _pipeline.DayToNight.from_any(pipeline, **pipeline_kwargs)
        self.intrinsics = None if intrinsics is None else torch.as_tensor(intrinsics, dtype=torch.float32)
        if self.intrinsics is not None and self.intrinsics.shape[-2:] != (3, 3):
            raise ValueError(f"intrinsics: expected a (3, 3) or (B, 3, 3) camera matrix in pixels, got shape {tuple(self.intrinsics.shape)}")
        self.camera_height = None if camera_height is None else float(camera_height)
        self.flat_ground = bool(flat_ground)
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(f"generator: expected a torch.Generator or None, got {type(generator).__name__}")
        self.generator = generator
        self.last_params: _pipeline.DayToNightParams | None = None

    def check_inputs(self, flat_inputs) -> None:
        if any(isinstance(x, tv_tensors.Video) for x in flat_inputs):
            raise TypeError("DayToNight: tv_tensors.Video is not supported; pass frames as a (B, 3, H, W) Image batch")
        if sum(isinstance(x, Depth) for x in flat_inputs) > 1:
            raise ValueError("DayToNight: expected at most one Depth among the inputs, got several")

    def make_params(self, flat_inputs) -> dict:
        images = [x for x in flat_inputs if _is_image(x)]
        depths = [x for x in flat_inputs if isinstance(x, Depth)]
        if not images:
            return {}
        first = images[0]
        batch = 1 if isinstance(first, PIL.Image.Image) or first.ndim == 3 else first.shape[0]
        seed = int(torch.randint(0, _SEED_BOUND, (), generator=self.generator))
        record = self.pipeline.sample_params(batch, torch.Generator().manual_seed(seed))
        self.last_params = record
        return {"record": record, "depth": depths[0] if depths else None}

    def transform(self, inpt, params: dict):
        if not _is_image(inpt):
            return inpt  # Depth, masks, boxes ... pass through
        if isinstance(inpt, PIL.Image.Image):
            return F.to_pil_image(self.transform(F.pil_to_tensor(inpt.convert("RGB")), params))
        image = inpt.as_subclass(torch.Tensor)
        if image.ndim not in (3, 4) or image.shape[-3] != 3:
            raise ValueError(f"image: expected shape (3, H, W) or (B, 3, H, W), got {tuple(image.shape)}")
        work = _to_unit_float(image)
        batch = 1 if image.ndim == 3 else image.shape[0]
        depth = params["depth"]
        if depth is not None:
            depth = _depth_batch(depth.as_subclass(torch.Tensor), batch, image.shape[-2:]).to(work.device, torch.float32)
        intrinsics = None if self.intrinsics is None else self.intrinsics.to(work.device)
        out = self.pipeline.apply(
            work, params["record"], depth=depth, intrinsics=intrinsics,
            camera_height=self.camera_height, flat_ground=self.flat_ground,
        )
        out = _from_unit_float(out, image.dtype)
        return tv_tensors.wrap(out, like=inpt) if isinstance(inpt, tv_tensors.TVTensor) else out

    def extra_repr(self) -> str:
        return f"pipeline={self.pipeline!r}, camera_height={self.camera_height}, flat_ground={self.flat_ground}"


def _is_image(x) -> bool:
    if isinstance(x, PIL.Image.Image) or isinstance(x, tv_tensors.Image):
        return True
    return isinstance(x, torch.Tensor) and not isinstance(x, tv_tensors.TVTensor)


def _to_unit_float(image: torch.Tensor) -> torch.Tensor:
    if image.is_floating_point():
        return image.float()
    if image.dtype == torch.bool or image.is_complex():
        raise TypeError(f"image: expected a floating-point or integer tensor, got {image.dtype}")
    return image.float() / torch.iinfo(image.dtype).max


def _from_unit_float(image: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    if dtype.is_floating_point:
        return image.to(dtype)
    top = torch.iinfo(dtype).max
    return image.mul(top).round_().clamp_(0, top).to(dtype)


def _depth_batch(depth: torch.Tensor, batch: int, size) -> torch.Tensor:
    """(H, W), (1, H, W) or (B, 1, H, W) -> (B, 1, H, W)."""
    h, w = size
    if depth.ndim == 2:
        depth = depth[None, None]
    elif depth.ndim == 3:
        depth = depth[None]
    if depth.shape != (batch, 1, h, w):
        raise ValueError(f"depth: expected a Depth of shape ({h}, {w}), (1, {h}, {w}) or ({batch}, 1, {h}, {w}) matching the image, got {tuple(depth.shape)}")
    return depth
