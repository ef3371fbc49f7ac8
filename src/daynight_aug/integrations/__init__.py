"""Adapters that drop :class:`daynight_aug.DayToNight` into other augmentation libraries.

- :mod:`daynight_aug.integrations.albumentations`: ``DayToNight``, an Albumentations 2.x
  ``ImageOnlyTransform`` on ``HWC`` numpy images (``uint8`` or ``float32``).
- :mod:`daynight_aug.integrations.torchvision`: ``DayToNight``, a ``torchvision.transforms.v2``
  transform on ``tv_tensors.Image`` / plain tensors, and ``Depth``, a mask-like ``tv_tensor`` that
  geometric v2 transforms keep aligned with the image.

Neither library is a dependency of ``daynight-aug``: each submodule imports its library when it is
itself imported, and raises an ``ImportError`` that says what to install when it is missing.
Importing this package imports neither (``integrations.albumentations`` is loaded on first access).

Adapters only convert types and route arguments: the physics is all in :mod:`daynight_aug`.
"""

from __future__ import annotations

import importlib

__all__ = ["albumentations", "torchvision"]


def missing(module: str, requirement: str, package: str) -> ImportError:
    """The error a submodule raises when its optional library is missing or too old."""
    return ImportError(f"daynight_aug.integrations.{module} needs {requirement}: pip install {package}")


def __getattr__(name: str):
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
