"""torchvision ``transforms.v2`` adapter: :class:`DayToNight` and the :class:`Depth` and
:class:`Intrinsics` tv_tensors.

>>> import torch
>>> from torchvision.transforms import v2
>>> from daynight_aug.integrations.torchvision import DayToNight, Depth, Intrinsics
>>> transform = v2.Compose([
...     v2.ToImage(), v2.RandomResizedCrop((256, 768)), v2.RandomHorizontalFlip(),
...     v2.ToDtype(torch.float32, scale=True), DayToNight(seed=0),
... ])
>>> night, depth, k = transform(uint8_chw, Depth(depth_1hw), Intrinsics(K, canvas_size=(H, W)))

Inputs: ``tv_tensors.Image``, a plain tensor (by v2's rule, the first plain tensor of a sample
without an Image) or an RGB PIL image (other modes are refused: converting them would clip 16-bit
and float modes); ``(3, H, W)`` or ``(B, 3, H, W)``; floating point in [0, 1] or
any integer dtype (0 black, the dtype's maximum white, as ``v2.ToDtype(..., scale=True)`` scales;
negative values are refused). The output has the input's type, shape and dtype (integers
rounded). Every image of one call gets the same record, so sample with one image per call, or a
batch ``(B, 3, H, W)`` (one night per sample).

Depth: wrap it as :class:`Depth` (a ``tv_tensors.Mask`` subclass, so every geometric v2
transform resizes, crops and flips it with the image, nearest-neighbour), shape ``(H, W)``,
``(1, H, W)``, ``(B, H, W)`` or ``(B, 1, H, W)``; metres, or up to scale with ``camera_height``.
It is returned unchanged. ``v2.ToDtype(torch.float32, scale=True)`` leaves it alone (a plain dtype converts images
and videos only); a dict ``dtype`` must not convert it to an integer type. A plain tensor with the
image's height and width beside the image is refused (``TypeError``): v2 transforms pass plain
tensors through unmoved, so it would be a stale depth map.

Intrinsics: wrap the camera matrix as :class:`Intrinsics` with the size of the image it belongs
to, and v2's ``crop``, ``resized_crop``, ``center_crop``, ``pad``, ``resize``, ``horizontal_flip``
and ``vertical_flip`` (``RandomCrop``, ``RandomResizedCrop``, ``CenterCrop``, ``Pad``,
``RandomZoomOut``, ``Resize``, ``RandomHorizontalFlip``, ...) update it. Transforms that a camera
matrix cannot follow (``affine``, ``rotate``, ``perspective``, ``elastic``: ``RandomAffine``,
``RandomRotation``, ...) raise ``ValueError`` on it rather than leave it stale. An
:class:`Intrinsics` in the sample wins over the constructor's ``intrinsics=``, which is in pixels of
the image this transform receives.

Seeding: each call draws one seed from ``generator`` (default: a generator seeded with the
pipeline seed, so ``seed=S`` fixes the run), mixes it with the pipeline seed and, in a DataLoader
worker, with ``get_worker_info().seed``, then samples the record from a ``torch.Generator``
seeded with the result (:func:`daynight_aug.integrations.call_seed`). In the main process a fixed
``seed`` repeats the same nights; workers never repeat each other and repeat across runs when the
DataLoader's base seed is fixed (``torch.manual_seed`` or ``DataLoader(generator=...)``). The
nights differ from those of ``num_workers=0``: for nights independent of the workers, call the core
``daynight_aug.DayToNight`` with ``key=(epoch, index)``. The last record is kept in
``last_params`` (a :class:`~daynight_aug.DayToNightParams`) for logging;
``pipeline.apply(image, record, ...)`` replays it.

Labels: with ``avoid_labels=True`` the lights spare the sample's labelled objects
(:func:`daynight_aug.functional.clearance.spare_lights`): every ``tv_tensors.BoundingBoxes``
(any format; rotated boxes by their axis-aligned hull) and the non-zero pixels of every
``tv_tensors.Mask`` (not a :class:`Depth`). For a batch ``(B, 3, H, W)`` a mask is per image,
``(B, H, W)`` or ``(B, 1, H, W)``, and boxes are refused (they name no image). The record in
``last_params`` holds the moved lights, so ``pipeline.apply`` replays them without the labels.
The boxes and masks themselves pass through unchanged.
"""

from __future__ import annotations

import dataclasses

from . import call_seed, camera_height_option, crop_intrinsics, flip_intrinsics, matrix_option, missing, older_than, resize_intrinsics

try:
    import PIL.Image
    import torchvision
    from torchvision import tv_tensors
    from torchvision.transforms import v2
    from torchvision.transforms.v2 import functional as F
except ImportError as error:
    raise missing("torchvision", "torchvision>=0.21 (transforms.v2)", "torchvision") from error

# 0.21: the first release whose v2.Transform has the public make_params / transform hooks used here
if older_than(torchvision.__version__, (0, 21)) or not hasattr(v2.Transform, "make_params"):  # pre-releases
    raise missing("torchvision", f"torchvision>=0.21 (found {torchvision.__version__})", "-U torchvision")

import torch

from ..functional.camera import DEFAULT_CAMERA_HEIGHT
from .. import pipeline as _pipeline
from .._checks import check_bool
from .._rng import draw_seeds, generator_from_state, generator_state
from ..functional import clearance

__all__ = ["DayToNight", "Depth", "Intrinsics"]


class Depth(tv_tensors.Mask):
    """A depth map that v2 transforms treat as a mask (kept aligned with the image).

    Shape ``(H, W)``, ``(1, H, W)``, ``(B, H, W)`` or ``(B, 1, H, W)``, floating point; metres or
    up to scale.
    """


class Intrinsics(tv_tensors.TVTensor):
    """A pinhole camera matrix that v2 geometric transforms keep in pixels of the image.

    Parameters
    ----------
    data : tensor-like (3, 3) or (B, 3, 3)
        ``K`` in pixels of an image of ``canvas_size``, pixel centres at integers (stored as
        float32 unless floating point already).
    canvas_size : (int, int)
        ``(H, W)`` of that image; transforms update it with ``K``.

    Crops and pads move the principal point, resizes scale ``K`` (``c' = s (c + 0.5) - 0.5``), and
    flips mirror it (``cx' = W - 1 - cx``, skew negated: the matrix of the mirrored scene). It
    subclasses ``TVTensor`` directly, so no image or mask kernel ever touches it; arithmetic on it
    returns a plain tensor, as for every tv_tensor.
    """

    canvas_size: tuple[int, int]

    @classmethod
    def _wrap(cls, tensor: torch.Tensor, *, canvas_size) -> Intrinsics:
        if tensor.ndim not in (2, 3) or tensor.shape[-2:] != (3, 3):
            raise ValueError(f"intrinsics: expected a (3, 3) or (B, 3, 3) camera matrix in pixels, got shape {tuple(tensor.shape)}")
        size = tuple(canvas_size) if isinstance(canvas_size, (tuple, list)) else ()
        if len(size) != 2 or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in size):
            raise ValueError(f"canvas_size: expected the image size (H, W) as two positive ints, got {canvas_size!r}")
        matrix = tensor.as_subclass(cls)
        matrix.canvas_size = size
        return matrix

    @classmethod
    def wrap(cls, tensor: torch.Tensor, like: Intrinsics, **kwargs) -> Intrinsics:
        return cls._wrap(tensor, canvas_size=kwargs.get("canvas_size", like.canvas_size))

    def __new__(cls, data, *, canvas_size, dtype: torch.dtype | None = None, device=None, requires_grad: bool | None = None) -> Intrinsics:
        tensor = cls._to_tensor(data, dtype=dtype, device=device, requires_grad=requires_grad)
        if not tensor.is_floating_point():
            tensor = tensor.float()
        return cls._wrap(tensor, canvas_size=canvas_size)

    @classmethod
    def _wrap_output(cls, output, args=(), kwargs=None):
        # .to(), .clone(), .detach() ... keep the type (TVTensor's rule); carry canvas_size along.
        like = next(x for x in (*args, *(kwargs or {}).values()) if isinstance(x, Intrinsics))
        if isinstance(output, torch.Tensor):
            output = output.as_subclass(cls)
            output.canvas_size = like.canvas_size
        return output

    def __repr__(self, *, tensor_contents=None) -> str:
        return self._make_repr(canvas_size=self.canvas_size)


def _moved(matrix: torch.Tensor, canvas_size) -> Intrinsics:
    """``matrix`` as the Intrinsics of an image of ``canvas_size`` (what each kernel returns)."""
    return Intrinsics._wrap(matrix, canvas_size=tuple(int(n) for n in canvas_size))


def _plain(k: Intrinsics) -> torch.Tensor:
    return k.as_subclass(torch.Tensor)


@F.register_kernel(F.crop, Intrinsics)
def _crop(k: Intrinsics, top: int, left: int, height: int, width: int, **kwargs) -> Intrinsics:
    return _moved(crop_intrinsics(_plain(k), top, left), (height, width))


@F.register_kernel(F.pad, Intrinsics)
def _pad(k: Intrinsics, padding, *args, **kwargs) -> Intrinsics:
    left, top, right, bottom = _padding_ltrb(padding)
    h, w = k.canvas_size
    return _moved(crop_intrinsics(_plain(k), -top, -left), (h + top + bottom, w + left + right))


@F.register_kernel(F.center_crop, Intrinsics)
def _center_crop(k: Intrinsics, output_size, **kwargs) -> Intrinsics:
    # torchvision's image rule: pad symmetrically (left/top get the smaller half) where the crop is
    # larger than the image, then crop at round((size - crop) / 2) where it is smaller.
    crop_h, crop_w = _pair(output_size, "output_size")
    h, w = k.canvas_size
    top = -((crop_h - h) // 2) if crop_h > h else int(round((h - crop_h) / 2.0))
    left = -((crop_w - w) // 2) if crop_w > w else int(round((w - crop_w) / 2.0))
    return _moved(crop_intrinsics(_plain(k), top, left), (crop_h, crop_w))


@F.register_kernel(F.resize, Intrinsics)
def _resize(k: Intrinsics, size, interpolation=None, max_size=None, antialias=True, **kwargs) -> Intrinsics:
    # The output size by torchvision's own rule (int / [short side] / [H, W] / None with max_size),
    # computed on an empty tensor, so it always matches the image's.
    new_size = F.resize(torch.empty((0, *k.canvas_size)), size=size, max_size=max_size).shape[-2:]
    return _moved(resize_intrinsics(_plain(k), k.canvas_size, new_size), new_size)


@F.register_kernel(F.resized_crop, Intrinsics)
def _resized_crop(k: Intrinsics, top: int, left: int, height: int, width: int, size, **kwargs) -> Intrinsics:
    return _resize(_crop(k, top, left, height, width), size)


@F.register_kernel(F.horizontal_flip, Intrinsics)
def _horizontal_flip(k: Intrinsics, **kwargs) -> Intrinsics:
    return _moved(flip_intrinsics(_plain(k), k.canvas_size[1]), k.canvas_size)


@F.register_kernel(F.vertical_flip, Intrinsics)
def _vertical_flip(k: Intrinsics, **kwargs) -> Intrinsics:
    return _moved(flip_intrinsics(_plain(k), k.canvas_size[0], vertical=True), k.canvas_size)


def _refusal(functional):
    """A kernel that refuses ``functional``: its pixel motion is not a pinhole camera's."""

    def refuse(k: Intrinsics, *args, **kwargs):
        raise ValueError(
            f"intrinsics: F.{functional.__name__} moves pixels in a way a pinhole camera matrix cannot follow; "
            "put DayToNight before it, or leave the Intrinsics out of the sample "
            "(followed: crop, resized_crop, center_crop, pad, resize, horizontal_flip, vertical_flip)"
        )

    return refuse


for _functional in (F.affine, F.rotate, F.perspective, F.elastic):
    F.register_kernel(_functional, Intrinsics)(_refusal(_functional))


def _pair(value, name: str) -> tuple[int, int]:
    """``(H, W)`` from an int, a 1-sequence or a 2-sequence of ints (v2's size arguments)."""
    values = [value] if isinstance(value, int) else list(value)
    if len(values) == 1:
        values *= 2
    if len(values) != 2:
        raise ValueError(f"{name}: expected an int or a sequence of 1 or 2 ints, got {value!r}")
    return int(values[0]), int(values[1])


def _padding_ltrb(padding) -> tuple[int, int, int, int]:
    """``(left, top, right, bottom)`` from v2's ``padding`` (int, or 1, 2 or 4 ints)."""
    values = [padding] if isinstance(padding, int) else list(padding)
    if len(values) == 1:
        values *= 4
    elif len(values) == 2:
        values = [values[0], values[1], values[0], values[1]]
    if len(values) != 4:
        raise ValueError(f"padding: expected an int or a sequence of 1, 2 or 4 ints, got {padding!r}")
    return tuple(int(v) for v in values)


class DayToNight(v2.Transform):
    """torchvision v2 wrapper of :class:`daynight_aug.DayToNight` (BPG then ING).

    Parameters
    ----------
    pipeline : daynight_aug.DayToNight or dict, optional
        The pipeline, or its ``to_dict()``. None: ``daynight_aug.DayToNight(**pipeline_kwargs)``
        (no kwargs: the paper's defaults and the procedural light-source bank).
    intrinsics : tensor-like (3, 3) or (B, 3, 3), optional
        Camera matrix in pixels of the image this transform receives; needed with depth
        (``ValueError`` otherwise). An :class:`Intrinsics` in the sample wins over it.
    camera_height : float or None
        Metres, to make up-to-scale depth metric (KITTI 1.65); None for metric depth.
    flat_ground : bool
        Without depth, assume a level ground plane (road reflections for images without depth).
    generator : torch.Generator, optional
        Stream of the per-call seeds; default one seeded with the pipeline seed (see the module
        docstring).
    avoid_labels : bool
        Keep the lights off the sample's ``BoundingBoxes`` and ``Mask`` objects (module
        docstring); default off.
    **pipeline_kwargs
        ``bpg``, ``ing``, ``bpg_probability``, ``ing_probability``, ``seed`` when ``pipeline``
        is None.
    """

    _transformed_types = (torch.Tensor, PIL.Image.Image)

    def __init__(
        self, pipeline=None, *, intrinsics=None, camera_height: float | None = DEFAULT_CAMERA_HEIGHT, flat_ground: bool = False,
        generator: torch.Generator | None = None, avoid_labels: bool = False, **pipeline_kwargs,
    ):
        super().__init__()
        self.pipeline = _pipeline.DayToNight.from_any(pipeline, **pipeline_kwargs)
        self.intrinsics = None if intrinsics is None else matrix_option(intrinsics, "intrinsics")
        if self.intrinsics is not None and self.intrinsics.shape[-2:] != (3, 3):
            raise ValueError(f"intrinsics: expected a (3, 3) or (B, 3, 3) camera matrix in pixels, got shape {tuple(self.intrinsics.shape)}")
        self.camera_height = camera_height_option(camera_height)
        self.flat_ground = check_bool(flat_ground, "flat_ground")
        self.avoid_labels = check_bool(avoid_labels, "avoid_labels")
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(f"generator: expected a torch.Generator or None, got {type(generator).__name__}")
        self.generator = torch.Generator().manual_seed(self.pipeline.seed) if generator is None else generator
        self.last_params: _pipeline.DayToNightParams | None = None

    def check_inputs(self, flat_inputs) -> None:
        if any(isinstance(x, tv_tensors.Video) for x in flat_inputs):
            raise TypeError("DayToNight: tv_tensors.Video is not supported; pass frames as a (B, 3, H, W) Image batch")
        for kind in (Depth, Intrinsics):
            if sum(isinstance(x, kind) for x in flat_inputs) > 1:
                raise ValueError(f"DayToNight: expected at most one {kind.__name__} among the inputs, got several")
        image = _sample_image(flat_inputs)
        if image is None:
            return
        size = tuple(F.get_size(image))
        for x in flat_inputs:
            if _is_plain(x) and x is not image and x.ndim >= 2 and tuple(x.shape[-2:]) == size:
                raise TypeError(
                    f"depth: got a plain tensor of shape {tuple(x.shape)} beside the {size[0]}x{size[1]} image; "
                    "v2 transforms pass plain tensors through unmoved and DayToNight would ignore it: wrap a depth "
                    "map as daynight_aug.integrations.torchvision.Depth (a mask as tv_tensors.Mask, a second image "
                    "as tv_tensors.Image)"
                )
            if isinstance(x, Intrinsics) and tuple(x.canvas_size) != size:
                raise ValueError(
                    f"intrinsics: Intrinsics.canvas_size {tuple(x.canvas_size)} does not match the image size {size}; "
                    "give the size of the image the matrix belongs to"
                )

    def make_params(self, flat_inputs) -> dict:
        images = [x for x in flat_inputs if _is_image(x)]
        if not images:
            return {}
        first = images[0]
        batch = 1 if isinstance(first, PIL.Image.Image) or first.ndim == 3 else first.shape[0]
        if batch == 0:
            raise ValueError(f"image: expected a batch of at least one image, got shape {tuple(first.shape)}")
        seed = call_seed(self.pipeline.seed, int(draw_seeds(1, self.generator)[0]))
        record = self.pipeline.sample_params(batch, torch.Generator().manual_seed(seed))
        objects = _label_objects(flat_inputs, batch, tuple(F.get_size(first))) if self.avoid_labels else None
        if objects is not None:
            record = dataclasses.replace(record, bpg=clearance.spare_lights(record.bpg, objects, objects.shape[-2:]))
        self.last_params = record
        depth = next((x for x in flat_inputs if isinstance(x, Depth)), None)
        intrinsics = next((x for x in flat_inputs if isinstance(x, Intrinsics)), None)
        return {"record": record, "depth": depth, "intrinsics": intrinsics}

    def transform(self, inpt, params: dict):
        if not _is_image(inpt):
            return inpt  # Depth, Intrinsics, masks, boxes ... pass through
        if isinstance(inpt, PIL.Image.Image):
            if inpt.mode != "RGB":  # a conversion would clip 16-bit and float modes, drop alpha
                raise ValueError(
                    f"image: expected an RGB PIL image (mode 'RGB'), got mode {inpt.mode!r}; convert it "
                    "first (image.convert('RGB') for 8-bit modes) or pass a float tensor in [0, 1]"
                )
            return F.to_pil_image(self.transform(F.pil_to_tensor(inpt), params))
        image = inpt.as_subclass(torch.Tensor)
        if image.ndim not in (3, 4) or image.shape[-3] != 3:
            raise ValueError(f"image: expected shape (3, H, W) or (B, 3, H, W), got {tuple(image.shape)}")
        work = _to_unit_float(image)
        batch = 1 if image.ndim == 3 else image.shape[0]
        depth = params["depth"]
        if depth is not None:
            depth = _depth_batch(depth.as_subclass(torch.Tensor), batch, image.shape[-2:]).to(work.device, torch.float32)
        intrinsics = self.intrinsics if params["intrinsics"] is None else params["intrinsics"].as_subclass(torch.Tensor)
        out = self.pipeline.apply(
            work, params["record"], depth=depth, intrinsics=None if intrinsics is None else intrinsics.to(work.device, torch.float32),
            camera_height=self.camera_height, flat_ground=self.flat_ground,
        )
        out = _from_unit_float(out, image.dtype)
        return tv_tensors.wrap(out, like=inpt) if isinstance(inpt, tv_tensors.TVTensor) else out

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state["generator"] = generator_state(self.generator)  # picklable for spawn workers
        return state

    def __setstate__(self, state: dict) -> None:
        super().__setstate__({**state, "generator": generator_from_state(state["generator"])})

    def extra_repr(self) -> str:
        return f"pipeline={self.pipeline!r}, camera_height={self.camera_height}, flat_ground={self.flat_ground}, avoid_labels={self.avoid_labels}"


def _label_objects(flat_inputs, batch: int, size) -> torch.Tensor | None:
    """The sample's labelled objects as a bool mask ``(B, 1, H, W)`` (the union of its boxes and
    masks), or None where it has no ``BoundingBoxes`` or ``Mask``."""
    boxes = [x for x in flat_inputs if isinstance(x, tv_tensors.BoundingBoxes)]
    masks = [x for x in flat_inputs if isinstance(x, tv_tensors.Mask) and not isinstance(x, Depth)]
    if not boxes and not masks:
        return None
    objects = torch.zeros(batch, *size, dtype=torch.bool)
    for box in boxes:
        if tuple(box.canvas_size) != size:
            raise ValueError(f"avoid_labels: BoundingBoxes.canvas_size {tuple(box.canvas_size)} does not match the image size {size}")
        if batch != 1:
            raise ValueError(
                f"avoid_labels: BoundingBoxes name no image of the batch of {batch}; pass one image per call, "
                f"or the objects as a Mask of shape ({batch}, H, W)"
            )
        objects |= clearance.object_mask(_xyxy(box), 1, size)
    for mask in masks:
        objects |= _mask_objects(mask.as_subclass(torch.Tensor), batch, size)
    return objects[:, None]


def _xyxy(boxes) -> torch.Tensor:
    """Float ``(N, 4)`` xyxy pixel boxes of ``tv_tensors.BoundingBoxes`` in any format (rotated
    ones by the axis-aligned hull of their corners)."""
    if boxes.format.value in ("XYXY", "XYWH", "CXCYWH"):
        return F.convert_bounding_box_format(boxes, new_format=tv_tensors.BoundingBoxFormat.XYXY).as_subclass(torch.Tensor).float()
    corners = F.convert_bounding_box_format(boxes, new_format=tv_tensors.BoundingBoxFormat.XYXYXYXY).as_subclass(torch.Tensor).float()
    corners = corners.reshape(-1, 4, 2)
    return torch.cat([corners.amin(1), corners.amax(1)], 1)


def _mask_objects(mask: torch.Tensor, batch: int, size) -> torch.Tensor:
    """``(B, H, W)`` bool: the non-zero pixels of a mask ``(..., H, W)`` (one image: the union of
    its leading dimensions) or ``(B, H, W)`` / ``(B, 1, H, W)`` (a batch: one per image)."""
    given = tuple(mask.shape)
    if given[-2:] != size or (batch > 1 and given not in ((batch, *size), (batch, 1, *size))):
        expected = f"(..., {size[0]}, {size[1]})" if batch == 1 else f"({batch}, {size[0]}, {size[1]}) or ({batch}, 1, {size[0]}, {size[1]})"
        raise ValueError(f"avoid_labels: expected a Mask of shape {expected} matching the image, got {given}")
    return (mask != 0).reshape(batch, -1, *size).any(1).cpu()


def _is_plain(x) -> bool:
    return isinstance(x, torch.Tensor) and not isinstance(x, tv_tensors.TVTensor)


def _is_image(x) -> bool:
    return isinstance(x, (PIL.Image.Image, tv_tensors.Image)) or _is_plain(x)


def _sample_image(flat_inputs):
    """The input v2 treats as the image: the first Image or PIL image, else the first plain tensor."""
    explicit = [x for x in flat_inputs if isinstance(x, (tv_tensors.Image, PIL.Image.Image))]
    return next(iter(explicit or [x for x in flat_inputs if _is_plain(x)]), None)


def _to_unit_float(image: torch.Tensor) -> torch.Tensor:
    """float32 in [0, 1]: floats as they are; integers divided by the dtype's maximum (in float64,
    exact for every integer dtype), like ``v2.ToDtype(torch.float32, scale=True)``."""
    if image.is_floating_point():
        return image.float()
    if image.dtype == torch.bool or image.is_complex():
        raise TypeError(f"image: expected a floating-point or integer tensor, got {image.dtype}")
    top = torch.iinfo(image.dtype).max
    counts = image.double()
    if image.dtype.is_signed and bool((counts < 0).any()):
        raise ValueError(
            f"image: expected {image.dtype} values in [0, {top}] (0 black, {top} white, as v2.ToDtype scales), "
            f"got a minimum of {int(counts.min())}"
        )
    return counts.div_(top).float()


def _from_unit_float(image: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """Back to ``dtype``: floats cast; integers scaled by the dtype's maximum, rounded, clamped."""
    if dtype.is_floating_point:
        return image.to(dtype)
    top = torch.iinfo(dtype).max
    counts = image.double().mul_(top).round_().clamp_(min=0)
    white = counts >= top  # float(top) rounds up for 64-bit dtypes: set those apart before casting
    return torch.where(white, torch.tensor(top, dtype=dtype, device=image.device), counts.masked_fill_(white, 0).to(dtype))


def _depth_batch(depth: torch.Tensor, batch: int, size) -> torch.Tensor:
    """(H, W), (1, H, W), (B, H, W) or (B, 1, H, W) -> (B, 1, H, W)."""
    h, w = size
    given = tuple(depth.shape)
    if depth.ndim == 2:
        depth = depth[None, None]
    elif depth.ndim == 3:
        depth = depth[None] if given[0] == 1 else depth[:, None]  # (1, H, W) or (B, H, W)
    if depth.shape != (batch, 1, h, w):
        raise ValueError(
            f"depth: expected a Depth of shape ({h}, {w}), (1, {h}, {w}), ({batch}, {h}, {w}) or ({batch}, 1, {h}, {w}) "
            f"matching the image, got {given}"
        )
    return depth
