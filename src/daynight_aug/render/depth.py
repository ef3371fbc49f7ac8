"""Depth of an image in a render: a map from the depth folder, or the user's depth model.

A depth folder holds, for image ``a/b/x.jpg``, ``a/b/x.npy`` (a float ``(H, W)``, ``(1, H, W)`` or
``(H, W, 1)`` array, metres or up to scale) or, if there is none, ``a/b/x.png`` (16-bit
single-channel PNG in **millimetres**, ``metres = value / 1000``). A depth model is a callable
named ``"module:function"``: ``(3, H, W)`` float32 sRGB tensor in [0, 1] -> ``(1, H, W)`` or
``(H, W)`` depth (metres or up to scale), e.g. the user's monocular network.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import cv2
import numpy as np
import torch

__all__ = ["DEPTH_SUFFIXES", "estimate_depth", "find_depth", "load_depth", "load_depth_model", "model_name"]

DEPTH_SUFFIXES = (".npy", ".png")


def find_depth(depth_dir, relative_path: str) -> str | None:
    """Relative path (in ``depth_dir``) of the depth map of image ``relative_path``, or None."""
    stem = Path(relative_path).with_suffix("").as_posix()
    for suffix in DEPTH_SUFFIXES:
        candidate = Path(stem + suffix)
        if (Path(depth_dir) / candidate).is_file():
            return candidate.as_posix()
    return None


def load_depth(path) -> np.ndarray:
    """``(H, W)`` float32 depth from ``.npy`` (as stored) or a 16-bit PNG in millimetres (/ 1000)."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise ValueError(f"depth: cannot read {str(path)!r} ({error})") from None
        if depth.ndim == 3 and 1 in (depth.shape[0], depth.shape[-1]):
            depth = depth.reshape(depth.shape[1:] if depth.shape[0] == 1 else depth.shape[:-1])
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.number):
            raise ValueError(f"depth: expected an (H, W) numeric array in {str(path)!r}, got {depth.dtype} {depth.shape}")
        return depth.astype(np.float32)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"depth: cannot read {str(path)!r}")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise ValueError(f"depth: expected a 16-bit single-channel PNG (millimetres) in {str(path)!r}, got {raw.dtype} {raw.shape}")
    return raw.astype(np.float32) / 1000.0


def load_depth_model(name: str, label: str = "depth_model"):
    """The callable ``"module:function"`` names (``function`` may be dotted: ``module:Class.method``).

    Raises ``ValueError`` naming ``label`` if ``name`` is not of that form, the module cannot
    be imported, or the attribute is missing or not callable.
    """
    if not isinstance(name, str) or name.count(":") != 1 or not all(name.split(":")):
        raise ValueError(f"{label}: expected 'module:function', got {name!r}")
    module_name, attribute = name.split(":")
    try:
        target = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"{label}: cannot import {module_name!r} ({error})") from None
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise ValueError(f"{label}: {module_name!r} has no {attribute!r}")
        target = getattr(target, part)
    if not callable(target):
        raise ValueError(f"{label}: {name!r} is a {type(target).__name__}, not a callable")
    return target


def model_name(depth_model) -> str:
    """``"module:function"`` of ``depth_model`` (that text, or a callable importable by that name),
    so that every worker (a spawned process, a Ray actor) can load the same callable."""
    if isinstance(depth_model, str):
        load_depth_model(depth_model)
        return depth_model
    name = f"{getattr(depth_model, '__module__', None)}:{getattr(depth_model, '__qualname__', None)}"
    if not callable(depth_model) or "<" in name or _loads_as(name) is not depth_model:
        raise ValueError(
            f"depth_model: expected 'module:function' or a callable importable by that name (a module-level "
            f"function), got {depth_model!r}"
        )
    return name


def _loads_as(name: str):
    try:
        return load_depth_model(name)
    except ValueError:
        return None


def estimate_depth(model, image: torch.Tensor, name: str) -> np.ndarray:
    """``(H, W)`` float32 depth of ``image`` (``(3, H, W)`` sRGB) by ``model`` (:func:`load_depth_model`),
    run without gradients on a copy of the image. Its output must be ``(1, H, W)`` or ``(H, W)``
    numbers (tensor or array) of the image's size; ``name`` labels the errors."""
    with torch.no_grad():
        out = model(image.clone())
    try:
        depth = torch.as_tensor(out).detach().to("cpu", torch.float32)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"depth_model: {name} returned {type(out).__name__}, expected a (1, H, W) or (H, W) tensor") from None
    h, w = image.shape[-2:]
    if depth.shape not in ((1, h, w), (h, w)):
        raise ValueError(f"depth_model: {name} returned shape {tuple(depth.shape)} for a {w}x{h} px image, expected (1, {h}, {w}) or ({h}, {w})")
    return depth.reshape(h, w).numpy()
