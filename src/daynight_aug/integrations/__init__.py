"""Adapters that drop :class:`daynight_aug.DayToNight` into other augmentation libraries.

- :mod:`daynight_aug.integrations.albumentations`: ``DayToNight``, an Albumentations 2.x
  ``ImageOnlyTransform`` on ``HWC`` numpy images (``uint8`` or ``float32``), and
  ``follow_intrinsics``, which makes a camera matrix in the data dict follow crops, pads, resizes
  and flips.
- :mod:`daynight_aug.integrations.torchvision`: ``DayToNight``, a ``torchvision.transforms.v2``
  transform on ``tv_tensors.Image`` / plain tensors, ``Depth``, a mask-like ``tv_tensor`` that
  geometric v2 transforms keep aligned with the image, and ``Intrinsics``, a camera-matrix
  ``tv_tensor`` they keep in pixels of the image.
- :mod:`daynight_aug.integrations.kornia`: ``DayToNight``, a ``kornia.augmentation`` module
  (``IntensityAugmentationBase2D``) for ``(B, 3, H, W)`` batches on any device, inside
  ``AugmentationSequential`` or on its own with depth and intrinsics.
- :mod:`daynight_aug.integrations.ray`: ``RenderImages``, a Ray Data ``map_batches`` class that
  renders a folder on a Ray cluster (``daynight-aug render --engine ray``).

kornia is a dependency of ``daynight-aug``; the other libraries are not: each submodule imports
its library when it is itself imported, and raises an ``ImportError`` that says what to install
when it is missing. Importing this package imports none (submodules load on first access).

Adapters only convert types and route arguments: the physics is all in :mod:`daynight_aug`.
The helpers below are what both adapters share: the per-call seed and the camera-matrix updates
that let intrinsics follow crops, pads, resizes and flips.
"""

from __future__ import annotations

import importlib
import itertools

import numpy as np
import torch

from ..functional.geometry import map_intrinsics, resize_intrinsics
from .._checks import POSITIVE, check_number
from ..pipeline import KEY_MAX, sample_seed

__all__ = ["albumentations", "kornia", "ray", "torchvision"]


def missing(module: str, requirement: str, package: str) -> ImportError:
    """The error a submodule raises when its optional library is missing or too old."""
    return ImportError(f"daynight_aug.integrations.{module} needs {requirement}: pip install {package}")


def older_than(version: str, minimum: tuple[int, ...]) -> bool:
    """Whether the release ``version`` (``"0.21.0+cu130"``, ``"2.0.8"``) is below ``minimum``;
    its leading dotted integers are compared, a suffix such as ``rc1`` or ``+cpu`` ignored."""
    parts = []
    for part in version.split("+")[0].split("."):
        digits = "".join(itertools.takewhile(str.isdigit, part))
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts) < minimum


def call_seed(seed: int, draw: int) -> int:
    """The 62-bit seed of one adapter call: ``draw`` (from the adapter's own random stream) mixed
    with the pipeline seed ``seed`` and, inside a DataLoader worker, the worker's seed.

    ``torch.utils.data.get_worker_info().seed`` differs per worker and per epoch, so workers that
    copied the same stream (fork, spawn or forkserver) do not repeat each other's nights; it is
    derived from the DataLoader's base seed, so a fixed ``torch.manual_seed`` (or
    ``DataLoader(generator=...)``) repeats a run. Mixed as ``sample_seed(seed, worker, draw)``,
    with ``worker = info.seed mod (2**63 - 1)`` in a worker and ``2**63 - 1`` in the main process.
    """
    info = torch.utils.data.get_worker_info()
    return sample_seed(seed, KEY_MAX if info is None else info.seed % KEY_MAX, draw)


def camera_height_option(value) -> float | None:
    """The adapters' ``camera_height``: None (metric depth) or metres, a finite number > 0."""
    return None if value is None else check_number(value, "camera_height", POSITIVE)


def matrix_option(value, name: str) -> torch.Tensor:
    """A float32 tensor from a tensor, array or nested list of numbers; ``TypeError`` naming
    ``name`` otherwise (the callers check the shape)."""
    if isinstance(value, torch.Tensor):
        return value.to(torch.float32)
    try:
        return torch.as_tensor(np.asarray(value, dtype=np.float32))
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a camera matrix of numbers (tensor, array or nested list), got {type(value).__name__} {value!r}") from None


def crop_intrinsics(intrinsics: torch.Tensor, top: float, left: float) -> torch.Tensor:
    """After cropping at ``(top, left)`` pixels (negative: padding): ``c' = c - (left, top)``."""
    return map_intrinsics(intrinsics, (1.0, 1.0), (-left, -top))


def flip_intrinsics(intrinsics: torch.Tensor, size: int, vertical: bool = False) -> torch.Tensor:
    """After a horizontal flip of an image ``size`` pixels wide (``vertical``: a vertical flip of
    one ``size`` pixels high): ``cx' = size - 1 - cx`` (or ``cy'``), the scene mirrored."""
    scale, offset = ((1.0, -1.0), (0.0, size - 1.0)) if vertical else ((-1.0, 1.0), (size - 1.0, 0.0))
    return map_intrinsics(intrinsics, scale, offset)


def __getattr__(name: str):
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
