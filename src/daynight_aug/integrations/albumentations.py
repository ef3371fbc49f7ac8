"""Albumentations 2.x adapter: :class:`DayToNight`, an ``ImageOnlyTransform``, and
:func:`follow_intrinsics`, which keeps a camera matrix in the data dict up to date.

>>> import albumentations as A
>>> from daynight_aug.integrations.albumentations import DayToNight, follow_intrinsics
>>> transform = follow_intrinsics(A.Compose(
...     [A.RandomCrop(224, 640), A.HorizontalFlip(), DayToNight(seed=0)],
...     additional_targets={"depth": "mask"},                # depth follows geometric transforms
...     seed=137,                                            # reproducible nights
... ))
>>> out = transform(image=image, depth=depth, intrinsics=K)  # K: 3x3, pixels of `image`
>>> night, k = out["image"], out["intrinsics"]               # k: K of the cropped, flipped image

What it does per call: draws one 62-bit number from Albumentations' random generator
(``self.random_generator``, which ``A.Compose(..., seed=S)`` seeds, as for Albumentations' own
``ISONoise``), mixes it with the pipeline seed (0 when ``seed`` is None, so the nights then
follow ``Compose(seed=)`` alone: two fresh ``A.Compose([DayToNight()], seed=7)`` give the same
nights) and, inside a DataLoader worker, with ``get_worker_info().seed``
(:func:`daynight_aug.integrations.call_seed`), samples a :class:`~daynight_aug.DayToNightParams`
record from a ``torch.Generator`` seeded with the result, and applies the wrapped
:class:`daynight_aug.DayToNight` with that record. The record (as ``DayToNightParams.to_dict()``)
is the transform's params, so ``ReplayCompose`` logs it and replays the identical image.

Seeding across DataLoader workers
---------------------------------
Albumentations 2.0.8 copies its generator into every worker, so its own transforms draw the same
numbers in each worker. This adapter's nights do not repeat across workers (the worker seed is
mixed in) and differ every epoch; with fixed ``Compose(seed=)``, pipeline ``seed`` and DataLoader
base seed (``torch.manual_seed`` before iterating, or ``DataLoader(generator=...)``) a run
repeats exactly. With ``num_workers=0`` only the first two matter. The nights do depend on the
number of workers: for nights that do not, use the core ``daynight_aug.DayToNight`` with
``key=(epoch, index)`` in the dataset.

Depth and intrinsics
--------------------
The depth map is read from the data dict under ``depth_key`` (default ``"depth"``), shape
``(H, W)`` or ``(H, W, 1)`` (``(N, H, W)`` with ``images=``), metres, or up to scale when
``camera_height`` is given (paper: the scale comes from the ground plane). Declare it as a mask
(``additional_targets={"depth": "mask"}``) so geometric transforms move it with the image (masks
are resampled with nearest-neighbour interpolation, right for depth). Intrinsics: a ``(3, 3)``
matrix under ``intrinsics_key`` (default ``"intrinsics"``) in the data dict wins over the
constructor's ``intrinsics``. Albumentations itself passes such a matrix through unchanged:
wrap the pipeline in :func:`follow_intrinsics` so crops, pads, resizes and flips update it (and
transforms it cannot follow raise), or give the matrix of the image as it reaches this transform.
Depth without intrinsics is an error (``ValueError`` from BrightnessPeak). Depth and intrinsics
are read at apply time, not stored in the params, so replay records stay small and
``ReplayCompose.replay`` uses the depth and matrix passed to it (the transforms it rebuilds are
not followed: pass the matrix of the image as it reaches this transform).

Labelled objects
----------------
With ``avoid_labels=True`` the lights spare the labelled objects of the data dict
(:func:`daynight_aug.functional.clearance.spare_lights`): the ``bboxes`` (which
``A.Compose(..., bbox_params=A.BboxParams(...))`` hands to every transform as normalised xyxy,
whatever their format; boxes without ``bbox_params`` are refused, their format being unknown),
and the non-zero pixels of ``mask`` and ``masks``. With ``images`` they apply to every image
(Albumentations moves one set of labels with all of them). The placement is part of the
recorded params, so ``ReplayCompose`` replays it. Boxes and masks pass through unchanged.

Serialization
-------------
``A.to_dict`` / ``A.from_dict`` (and ``A.save`` / ``A.load``) store the wrapped pipeline as its
``DayToNight.to_dict()`` (light-source bank by its description). A pipeline whose bank cannot be
described (an in-memory :class:`~daynight_aug.flares.TensorBank`) is stored as the pipeline object
itself: ``from_dict`` and ``ReplayCompose`` still work in the same process, but the dict is not
JSON (``A.save`` fails); use a ``ProceduralBank`` or ``Flare7KBank`` to save to files.
:func:`follow_intrinsics` is not serialized: call it again on a loaded pipeline. Everything here
pickles, for DataLoader workers started with ``spawn`` or ``forkserver``.
"""

from __future__ import annotations

import dataclasses
import os
import warnings

from . import call_seed, camera_height_option, crop_intrinsics, flip_intrinsics, matrix_option, missing, older_than, resize_intrinsics

# Albumentations checks online for a newer release when imported; this library never uses the
# network at run time, so skip the check unless the user asked for it.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")

try:
    import albumentations
    from albumentations.augmentations.crops.transforms import BaseCrop
    from albumentations.core.composition import BaseCompose
    from albumentations.core.transforms_interface import DualTransform, ImageOnlyTransform
except ImportError as error:
    raise missing("albumentations", "albumentations>=2.0.8", "albumentations") from error

import cv2
import numpy as np
import torch

from ..functional.camera import DEFAULT_CAMERA_HEIGHT
from .. import pipeline as _pipeline
from .._checks import check_bool
from .._config import check_key
from ..functional import clearance
from ..io import luma

# 2.0.8: the release this adapter is tested with (pyproject's lower bound)
if not hasattr(ImageOnlyTransform, "get_params_dependent_on_data") or older_than(albumentations.__version__, (2, 0, 8)):
    raise missing("albumentations", f"albumentations>=2.0.8 (found {albumentations.__version__})", "-U albumentations")

__all__ = ["DayToNight", "follow_intrinsics"]

_SEED_BOUND = 2**62
_PIPELINE_ARGS = ("bpg", "ing", "bpg_probability", "ing_probability", "seed", "night", "depth_estimator")


class DayToNight(ImageOnlyTransform):
    """Albumentations wrapper of :class:`daynight_aug.DayToNight` (BPG then ING, the library defaults).

    Parameters
    ----------
    pipeline : daynight_aug.DayToNight or dict, optional
        The pipeline to run, or its ``to_dict()``. None: ``daynight_aug.DayToNight(**pipeline_kwargs)``
        (with no kwargs, the paper's: each stage with probability 0.5, the procedural
        light-source bank, rendered and cached on first use).
    p : float
        Albumentations' probability of applying the transform at all (default 1: the stages
        have their own probabilities).
    intrinsics : array-like (3, 3), optional
        Camera matrix in pixels of the image this transform receives (see the module docstring).
    camera_height : float or None
        Camera height in metres used to make up-to-scale depth metric (KITTI: 1.65); None for
        depth already in metres.
    flat_ground : bool
        Without depth, assume a level ground plane ``camera_height`` below the camera (KITTI-like
        intrinsics unless given) so images without depth still get road reflections.
    depth_key, intrinsics_key : str
        Data-dict keys read for the depth map and a per-sample camera matrix.
    avoid_labels : bool
        Keep the lights off the data's ``bboxes``, ``mask`` and ``masks`` objects (module
        docstring); default off.
    **pipeline_kwargs
        ``bpg``, ``ing``, ``bpg_probability``, ``ing_probability``, ``seed`` of
        :class:`daynight_aug.DayToNight`, when ``pipeline`` is None. The pipeline seed (``seed``
        None or left out: 0) is mixed into every call's seed with the number drawn from
        Albumentations' generator.

    Targets: ``image`` ``(H, W, 3)`` and ``images`` ``(N, H, W, 3)``, ``uint8`` or ``float32``
    (float in [0, 1]); the output has the input's dtype and shape (``uint8`` rounded). Each image
    of ``images`` gets its own night. Grey images, ``(H, W)`` or ``(H, W, 1)`` (``(N, H, W)`` or
    ``(N, H, W, 1)``), are rendered as the CLI renders grey files: the grey repeated to RGB, the
    night returned as its BT.601 luma (:func:`daynight_aug.io.luma`) in the input's shape.
    """

    def __init__(
        self,
        pipeline=None,
        p: float = 1.0,
        intrinsics=None,
        camera_height: float | None = DEFAULT_CAMERA_HEIGHT,
        flat_ground: bool = False,
        depth_key: str = "depth",
        intrinsics_key: str = "intrinsics",
        avoid_labels: bool = False,
        **pipeline_kwargs,
    ):
        # ReplayCompose rebuilds a recorded transform from its dict, which carries the instance id.
        pipeline_kwargs.pop("id", None)
        super().__init__(p=p)
        unknown = sorted(set(pipeline_kwargs) - set(_PIPELINE_ARGS))
        if unknown:
            raise TypeError(f"DayToNight: unexpected keyword argument(s) {unknown}; pipeline kwargs are {list(_PIPELINE_ARGS)}")
        if pipeline is None and pipeline_kwargs.get("seed") is None:
            pipeline_kwargs["seed"] = 0  # no fresh entropy: the nights follow Compose(seed=)
        self.pipeline = _pipeline.DayToNight.from_any(pipeline, **pipeline_kwargs)
        self.intrinsics = None if intrinsics is None else _matrix(intrinsics, "intrinsics")
        self.camera_height = camera_height_option(camera_height)
        self.flat_ground = check_bool(flat_ground, "flat_ground")
        self.depth_key = check_key(depth_key, "depth_key")
        self.intrinsics_key = check_key(intrinsics_key, "intrinsics_key")
        self.avoid_labels = check_bool(avoid_labels, "avoid_labels")

    @property
    def targets(self):
        # masks and boxes pass through; listing them lets A.Compose register a depth key declared
        # as a mask, and boxes that avoid_labels reads
        return {"image": self.apply, "images": self.apply_to_images, "mask": _unchanged, "bboxes": _unchanged}

    # -- parameters ------------------------------------------------------------------------------

    def get_params(self) -> dict:
        """A torch seed from Albumentations' generator (seeded by ``A.Compose(..., seed=S)``), the
        pipeline seed and the DataLoader worker (see the module docstring)."""
        draw = int(self.random_generator.integers(0, _SEED_BOUND))
        return {"daynight_seed": call_seed(self.pipeline.seed, draw)}

    def get_params_dependent_on_data(self, params: dict, data: dict) -> dict:
        """The pipeline's record for this call's images, as ``DayToNightParams.to_dict()``."""
        batch = 1 if "image" in data else len(data["images"])
        generator = torch.Generator().manual_seed(params["daynight_seed"])
        record = self.pipeline.sample_params(batch, generator)
        objects = self._label_objects(data, batch) if self.avoid_labels else None
        if objects is not None:
            record = dataclasses.replace(record, bpg=clearance.spare_lights(record.bpg, objects, objects.shape[-2:]))
        return {"daynight_params": record.to_dict()}

    def _label_objects(self, data: dict, batch: int) -> torch.Tensor | None:
        """The data's labelled objects as a bool mask ``(B, 1, H, W)`` (the union of its boxes
        and masks, the same for every image), or None where it has none."""
        h, w = _image_size(data)
        objects = np.zeros((h, w), dtype=bool)
        bboxes = data.get("bboxes")
        if bboxes is not None and len(bboxes):
            if "bboxes" not in self.processors:
                raise ValueError(
                    "bboxes: avoid_labels reads the boxes as A.Compose converts them, which needs their format: "
                    "declare it, A.Compose([...], bbox_params=A.BboxParams(format=...))"
                )
            boxes = torch.from_numpy(np.asarray(bboxes, dtype=np.float64)[:, :4] * [w, h, w, h])  # normalised xyxy
            objects |= clearance.object_mask(boxes, 1, (h, w))[0].numpy()
        for key in ("mask", "masks"):
            if data.get(key) is not None and len(data[key]):
                objects |= _mask_objects(data[key], key, (h, w))
        return torch.from_numpy(objects).expand(batch, 1, h, w) if objects.any() else None

    def apply_with_params(self, params: dict, *args, **kwargs) -> dict:
        # Depth and intrinsics are routed from the data at apply time (also when replaying),
        # never stored in the params record.
        aux = {"daynight_depth": kwargs.get(self.depth_key), "daynight_intrinsics": kwargs.get(self.intrinsics_key)}
        if aux["daynight_depth"] is not None and "mask" not in (self.depth_key, self._additional_targets.get(self.depth_key)):
            warnings.warn(
                f"{self.depth_key}: the depth map is not a mask target, so geometric transforms do not "
                f"move it with the image; declare it: A.Compose([...], additional_targets={{{self.depth_key!r}: 'mask'}})",
                UserWarning,
                stacklevel=2,
            )
        return super().apply_with_params({**params, **aux}, *args, **kwargs)

    # -- application -----------------------------------------------------------------------------

    def apply(self, img: np.ndarray, daynight_params=None, daynight_depth=None, daynight_intrinsics=None, **params) -> np.ndarray:
        return self._run(img, daynight_params, daynight_depth, daynight_intrinsics, batched=False)

    def apply_to_images(self, images: np.ndarray, daynight_params=None, daynight_depth=None, daynight_intrinsics=None, **params) -> np.ndarray:
        return self._run(images, daynight_params, daynight_depth, daynight_intrinsics, batched=True)

    def _run(self, img, record, depth, intrinsics, batched: bool) -> np.ndarray:
        if record is None:
            raise ValueError("DayToNight: no 'daynight_params' in the params (was the transform called through get_params?)")
        rgb, grey = _as_rgb(img, batched)
        image = _image_to_tensor(rgb, "images" if batched else "image", batched)
        h, w = image.shape[-2:]
        batch = image.shape[0] if batched else 1
        aux = {
            "depth": None if depth is None else _depth_to_tensor(depth, batch, (h, w), self.depth_key),
            "intrinsics": self.intrinsics if intrinsics is None else _matrix(intrinsics, self.intrinsics_key),
            "camera_height": self.camera_height,
            "flat_ground": self.flat_ground,
        }
        out = self.pipeline.apply(image, _pipeline.DayToNightParams.from_dict(record), **aux)
        return _tensor_to_image(out, img.dtype, grey).reshape(img.shape)

    # -- serialization ---------------------------------------------------------------------------

    def get_transform_init_args_names(self) -> tuple[str, ...]:
        return ("pipeline", "intrinsics", "camera_height", "flat_ground", "depth_key", "intrinsics_key", "avoid_labels")

    def get_transform_init_args(self) -> dict:
        try:
            pipeline = self.pipeline.to_dict()
        except TypeError:  # an in-memory bank has no description: keep the object (same process only)
            pipeline = self.pipeline
        return {
            "pipeline": pipeline,
            "intrinsics": None if self.intrinsics is None else self.intrinsics.tolist(),
            "camera_height": self.camera_height,
            "flat_ground": self.flat_ground,
            "depth_key": self.depth_key,
            "intrinsics_key": self.intrinsics_key,
            "avoid_labels": self.avoid_labels,
        }

    def __repr__(self) -> str:
        return (
            f"DayToNight(p={self.p}, pipeline={self.pipeline!r}, camera_height={self.camera_height}, "
            f"flat_ground={self.flat_ground}, depth_key={self.depth_key!r}, intrinsics_key={self.intrinsics_key!r}, "
            f"avoid_labels={self.avoid_labels})"
        )


# -- intrinsics that follow the geometric transforms --------------------------------------------------

# What a camera matrix can follow: pads, crops (``crop_coords``, after ``pad_params``), flips and
# resizes (any change of size left after the pad and the crop), in that order within one transform.
_FOLLOWED = (
    albumentations.HorizontalFlip, albumentations.VerticalFlip, albumentations.Pad, BaseCrop,
    albumentations.RandomSizedCrop, albumentations.RandomResizedCrop, albumentations.Resize,
    albumentations.RandomScale, albumentations.LongestMaxSize, albumentations.SmallestMaxSize,
)
_GEOMETRIC_MODULES = ("albumentations.augmentations.geometric", "albumentations.augmentations.crops")


def follow_intrinsics(transform, key: str = "intrinsics"):
    """Make the ``(3, 3)`` camera matrix under ``key`` in the data dict follow the geometric
    transforms of ``transform`` (an ``A.Compose``, any nested composition, or one transform).

    Every geometric transform inside (nested ``OneOf``, ``Sequential`` ... included) updates the
    matrix when it is applied: pads and crops move the principal point, resizes scale it
    (``c' = s (c + 0.5) - 0.5``), flips mirror it (``cx' = W - 1 - cx``, skew negated: the matrix
    of the mirrored scene). Followed: ``HorizontalFlip``, ``VerticalFlip``, ``Pad``,
    ``PadIfNeeded``, every crop (``RandomCrop``, ``CenterCrop``, ``Crop``, ``RandomResizedCrop``,
    ``RandomSizedCrop``, ``CropNonEmptyMaskIfExists``, ...; with ``pad_if_needed`` too), ``Resize``,
    ``RandomScale``, ``LongestMaxSize``, ``SmallestMaxSize``. Other geometric transforms
    (``Affine``, ``Rotate``, ``RandomRotate90``, ``Transpose``, ``Perspective``, distortions,
    ``CropAndPad`` ...) raise ``ValueError`` when applied to a call that carries the matrix.
    Transforms outside Albumentations' geometric and crop modules are taken to keep the geometry.

    The matrix is returned under ``key`` as a float64 array in pixels of the output image, and
    :class:`DayToNight` (``intrinsics_key`` equal to ``key``) uses it. Works in place (transforms
    added later are not followed; calling it again is harmless) and returns ``transform``. The
    hook pickles with the transform; ``A.to_dict`` / ``A.load`` and ``ReplayCompose.replay`` rebuild
    transforms without it.
    """
    if isinstance(transform, BaseCompose):
        for child in transform.transforms:
            follow_intrinsics(child, key)
    elif isinstance(transform, DualTransform) and _moves_pixels(transform):
        transform.apply_with_params = _FollowIntrinsics(transform, str(key))
    return transform


def _moves_pixels(transform) -> bool:
    module = type(transform).__module__
    return module.startswith(_GEOMETRIC_MODULES) and not isinstance(transform, albumentations.Morphological)


class _FollowIntrinsics:
    """A geometric transform's ``apply_with_params``, then the update of the matrix under ``key``."""

    def __init__(self, transform, key: str):
        self.transform, self.key = transform, key

    def __call__(self, params: dict, *args, **data) -> dict:
        out = type(self.transform).apply_with_params(self.transform, params, *args, **data)
        if data.get(self.key) is not None:
            out[self.key] = self.moved(params, data[self.key], _image_size(data), _image_size(out))
        return out

    def moved(self, params: dict, matrix, size, new_size) -> np.ndarray:
        """The matrix of the output image: after this transform's pad, crop, flip and resize."""
        transform = self.transform
        if not isinstance(transform, _FOLLOWED):
            raise ValueError(
                f"{self.key}: {type(transform).__name__} moves pixels in a way a pinhole camera matrix cannot follow; "
                "put DayToNight before it, or leave the matrix out of the data "
                "(followed: flips, pads, crops and resizes; see follow_intrinsics)"
            )
        k = torch.as_tensor(_matrix(matrix, self.key), dtype=torch.float64)
        (h, w) = size
        pad = params.get("pad_params") or (params if isinstance(transform, albumentations.Pad) else None)
        if pad:
            k = crop_intrinsics(k, -pad["pad_top"], -pad["pad_left"])
            h, w = h + pad["pad_top"] + pad["pad_bottom"], w + pad["pad_left"] + pad["pad_right"]
        if "crop_coords" in params:
            x_min, y_min, x_max, y_max = params["crop_coords"]
            k = crop_intrinsics(k, y_min, x_min)
            h, w = y_max - y_min, x_max - x_min
        if isinstance(transform, (albumentations.HorizontalFlip, albumentations.VerticalFlip)):
            vertical = isinstance(transform, albumentations.VerticalFlip)
            k = flip_intrinsics(k, h if vertical else w, vertical=vertical)
        if (h, w) != tuple(new_size):
            k = resize_intrinsics(k, (h, w), new_size)
        return k.numpy()


def _image_size(data: dict) -> tuple[int, int]:
    """``(H, W)`` of the data's ``image`` (or ``images``)."""
    if "image" in data:
        return tuple(data["image"].shape[:2])
    if "images" in data:
        return tuple(data["images"].shape[1:3])
    raise ValueError("intrinsics: follow_intrinsics needs an 'image' or 'images' in the data to know the image size")


# -- conversions (numpy HWC at this boundary only) ---------------------------------------------------


def _unchanged(data, **params):
    """A target this transform does not change (masks, a depth map declared as one)."""
    return data


def _as_rgb(img, batched: bool) -> tuple[np.ndarray, bool]:
    """A grey image (``(H, W)`` or ``(H, W, 1)``; ``(N, H, W)`` or ``(N, H, W, 1)`` batched)
    with its channel repeated to RGB, and True; any other input as it is, and False."""
    if not isinstance(img, np.ndarray):
        return img, False
    grey_ndim = 3 if batched else 2
    if img.ndim == grey_ndim + 1 and img.shape[-1] == 1:
        img = img[..., 0]
    elif img.ndim != grey_ndim:
        return img, False
    return np.repeat(img[..., None], 3, axis=-1), True


def _image_to_tensor(img, name: str, batched: bool) -> torch.Tensor:
    """HWC (NHWC) uint8 or float numpy -> float32 (3, H, W) ((N, 3, H, W)) tensor in [0, 1]."""
    if not isinstance(img, np.ndarray):
        raise TypeError(f"{name}: expected a numpy array, got {type(img).__name__}")
    ndim = 4 if batched else 3
    if img.ndim != ndim or img.shape[-1] != 3:
        expected = "(N, H, W, 3), (N, H, W) or (N, H, W, 1)" if batched else "(H, W, 3), (H, W) or (H, W, 1)"
        raise ValueError(f"{name}: expected an RGB or grey array of shape {expected}, got {img.shape}")
    if 0 in img.shape:
        raise ValueError(f"{name}: expected a non-empty image, got shape {img.shape}")
    if img.dtype not in (np.uint8, np.float32, np.float64):
        raise TypeError(f"{name}: expected dtype uint8 or float32 (values in [0, 1]), got {img.dtype}")
    planar = _channels_first(img if img.dtype != np.float64 else img.astype(np.float32))
    tensor = torch.from_numpy(planar)
    return tensor.float().div_(255.0) if img.dtype == np.uint8 else tensor


def _tensor_to_image(tensor: torch.Tensor, dtype, grey: bool = False) -> np.ndarray:
    """(N, 3, H, W) or (3, H, W) in [0, 1] -> HWC (NHWC) ``dtype``, converted channels first;
    ``grey``: its BT.601 luma, (N, H, W) or (H, W)."""
    if grey:
        tensor = luma(tensor)
    if dtype == np.uint8:
        tensor = tensor.mul(255.0).round_().clamp_(0, 255).to(torch.uint8)
    array = tensor.numpy()
    return (array if grey else _channels_last(array)).astype(dtype, copy=False)


def _channels_first(img: np.ndarray) -> np.ndarray:
    """HWC (NHWC) -> a new contiguous CHW (NCHW) array: OpenCV's split, 10-20x faster than a
    strided numpy or torch copy; the kernels and ops after it then read contiguous planes."""
    planar = np.empty((*img.shape[:-3], 3, *img.shape[-3:-1]), dtype=img.dtype)
    for src, dst in zip(img.reshape(-1, *img.shape[-3:]), planar.reshape(-1, 3, *img.shape[-3:-1])):
        cv2.split(np.ascontiguousarray(src), list(dst))
    return planar


def _channels_last(planar: np.ndarray) -> np.ndarray:
    """CHW (NCHW) -> a new contiguous HWC (NHWC) array (OpenCV's merge, as :func:`_channels_first`)."""
    img = np.empty((*planar.shape[:-3], *planar.shape[-2:], 3), dtype=planar.dtype)
    for src, dst in zip(planar.reshape(-1, *planar.shape[-3:]), img.reshape(-1, *img.shape[-3:])):
        cv2.merge([np.ascontiguousarray(c) for c in src], dst)
    return img


def _mask_objects(mask, key: str, size) -> np.ndarray:
    """``(H, W)`` bool: the non-zero pixels of ``mask`` ``(H, W)`` or ``(H, W, C)`` (any channel),
    or of ``masks`` ``(N, H, W)`` (an array or a list of ``(H, W)`` arrays; any of them)."""
    h, w = size
    array = np.asarray(mask)
    if key == "mask" and array.ndim == 3 and array.shape[:2] == (h, w):
        array = np.moveaxis(array, -1, 0)  # channels
    elif key == "mask" and array.ndim == 2:
        array = array[None]
    if array.ndim != 3 or array.shape[1:] != (h, w):
        expected = f"({h}, {w}) or ({h}, {w}, C)" if key == "mask" else f"(N, {h}, {w})"
        raise ValueError(f"{key}: expected a shape of {expected} matching the image, got {array.shape}")
    return (array != 0).any(0)


def _depth_to_tensor(depth, batch: int, size, name: str) -> torch.Tensor:
    """(H, W), (H, W, 1) or (N, H, W[, 1]) depth -> float32 (B, 1, H, W)."""
    array = np.asarray(depth, dtype=np.float32)
    if array.ndim == 3 and array.shape[-1] == 1 and array.shape[:2] == tuple(size):
        array = array[..., 0]
    elif array.ndim == 4 and array.shape[-1] == 1:
        array = array[..., 0]
    if array.ndim == 2:
        array = array[None]
    if array.shape != (batch, *size):
        expected = f"({size[0]}, {size[1]}) or ({size[0]}, {size[1]}, 1)" if batch == 1 else f"({batch}, {size[0]}, {size[1]})"
        raise ValueError(f"{name}: expected a depth map of shape {expected} matching the image, got {np.shape(depth)}")
    return torch.from_numpy(np.ascontiguousarray(array))[:, None]


def _matrix(value, name: str) -> torch.Tensor:
    matrix = matrix_option(value, name)
    if matrix.shape != (3, 3):
        raise ValueError(f"{name}: expected a (3, 3) camera matrix in pixels, got shape {tuple(matrix.shape)}")
    return matrix
