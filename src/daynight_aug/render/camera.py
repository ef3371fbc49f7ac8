"""The camera of a render: the pinhole matrix of each image and the camera height.

``intrinsics`` (a JSON file, or the same as Python objects) takes one of these forms, pixels:

* a 3x3 matrix, or ``{"fx", "fy", "cx", "cy"}``: the matrix of images of the **first image's
  size** (the first of the sorted input list); an image of another size is reported and not
  rendered (its K would be wrong);
* either, with ``"width"`` and ``"height"`` (``{"matrix": 3x3, "width", "height"}`` or
  ``{"fx", "fy", "cx", "cy", "width", "height"}``): the matrix of images of that size, scaled to
  each image's size by the resize rule (:func:`daynight_aug.functional.geometry.resize_intrinsics`:
  ``fx' = fx sx``, ``cx' = (cx + 0.5) sx - 0.5``, ``sx = W' / W``; the same along y);
* ``{"images": {"a/b.png": K, ...}}``: each relative image path to its own matrix (either form
  above); an image missing from it is reported and not rendered.
"""

from __future__ import annotations

import json
import numbers
from pathlib import Path

import numpy as np
import torch

from .._checks import check_int
from ..functional import camera
from ..functional.camera import DEFAULT_CAMERA_HEIGHT

__all__ = ["DEFAULT_CAMERA_HEIGHT", "check_intrinsics", "load_intrinsics", "matrix_for", "needs_first_size"]

_FIELDS = ("fx", "fy", "cx", "cy")
_SIZE = ("width", "height")


def load_intrinsics(path, name: str = "intrinsics"):
    """The intrinsics in the JSON file at ``path`` (module docstring), checked and normalised
    (:func:`check_intrinsics`); ``name`` labels the errors (the CLI passes ``--intrinsics``)."""
    try:
        data = json.loads(Path(path).read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{name}: {str(path)!r} is not valid JSON ({error})") from None
    return check_intrinsics(data, f"{name} ({path})")


def check_intrinsics(value, name: str = "intrinsics"):
    """Any form of the module docstring -> its JSON-safe normal form: a 3x3 list (no size),
    ``{"matrix": 3x3, "width": W, "height": H}``, or ``{"images": {path: either}}``.

    Raises ``ValueError`` (``TypeError`` for sizes that are not ints) naming ``name``: entries
    that are not numbers (strings such as ``"500"`` included), a matrix that is not a finite 3x3
    with ``fx, fy > 0``, or only one of ``width`` / ``height``.
    """
    if isinstance(value, dict) and "images" in value:
        images = value["images"]
        if set(value) != {"images"} or not isinstance(images, dict) or not images:
            raise ValueError(f'{name}: expected {{"images": {{relative path: camera matrix, ...}}}} (no other keys), got {value!r}')
        return {"images": {str(path): _check_one(k, f"{name}, image {path!r}") for path, k in images.items()}}
    return _check_one(value, name)


def _check_one(value, name: str):
    size = None
    if isinstance(value, dict):
        given = [key for key in _SIZE if key in value]
        if given:
            if len(given) == 1:
                raise ValueError(f"{name}: expected both 'width' and 'height' (pixels), got only {given[0]!r}")
            size = [check_int(value[key], f"{name}: {key}", low=1) for key in _SIZE]
        rest = {key: v for key, v in value.items() if key not in _SIZE}
        if set(rest) == {"matrix"}:
            value = rest["matrix"]
        elif set(rest) == set(_FIELDS):
            fx, fy, cx, cy = (rest[key] for key in _FIELDS)
            value = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
        else:
            raise ValueError(f'{name}: expected {{"fx", "fy", "cx", "cy"}} or {{"matrix"}} (and optionally "width", "height"), got the keys {sorted(value)}')
    matrix = _check_matrix(value, name)
    return matrix if size is None else {"matrix": matrix, "width": size[0], "height": size[1]}


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _check_matrix(value, name: str) -> list[list[float]]:
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    if isinstance(value, np.ndarray):
        numeric = value.dtype.kind in "iuf"
        rows = value.astype(np.float64) if numeric else None
    else:
        numeric = isinstance(value, (list, tuple)) and all(
            isinstance(row, (list, tuple)) and len(row) == 3 and all(map(_is_number, row)) for row in value
        )
        rows = np.array(value, dtype=np.float64) if numeric else None
    if not numeric or rows.shape != (3, 3):
        raise ValueError(f"{name}: expected a 3x3 matrix of numbers (pixels) or {{fx, fy, cx, cy}}, got {value!r}")
    camera.check_intrinsics(torch.from_numpy(rows), 1, torch.float64, "cpu", "one image", name)  # finite, fx, fy > 0
    return rows.tolist()


def needs_first_size(intrinsics) -> bool:
    """Whether ``intrinsics`` (normal form) is a matrix without a size: it then holds for images
    of the first image's size only."""
    return isinstance(intrinsics, list)


def matrix_for(intrinsics, first_size, relative_path: str, size) -> list[list[float]]:
    """The 3x3 matrix of image ``relative_path`` of ``size`` ``(H, W)`` px, from ``intrinsics``
    (normal form); ``first_size`` ``(H, W)`` is the size a matrix without a size is for.

    Raises ``ValueError`` for an image of another size than a size-less matrix's, or one missing
    from an ``{"images": ...}`` map: rendering it with that K would place its lights wrongly.
    """
    from ..functional.geometry import resize_intrinsics

    h, w = size
    if isinstance(intrinsics, dict) and "images" in intrinsics:
        if relative_path not in intrinsics["images"]:
            raise ValueError(f"intrinsics: no camera matrix for {relative_path!r} in the intrinsics' \"images\" map")
        intrinsics, first_size = intrinsics["images"][relative_path], None  # the image's own matrix
    if isinstance(intrinsics, dict):
        k = torch.tensor(intrinsics["matrix"], dtype=torch.float64)
        return resize_intrinsics(k, (intrinsics["height"], intrinsics["width"]), (h, w)).tolist()
    if first_size is not None and (h, w) != tuple(first_size):
        raise ValueError(
            f"intrinsics: {relative_path} is {w}x{h} px, but the camera matrix is for {first_size[1]}x{first_size[0]} px "
            "images (the first image's size); give \"width\" and \"height\" with it to scale it to each image, "
            'or map each image to its own matrix ({"images": {...}})'
        )
    return intrinsics
