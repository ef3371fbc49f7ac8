"""The scene of a call: what the re-rendering knows of the camera and the world, checked once.

:meth:`Scene.from_inputs` is the one place where the scene inputs of :class:`BrightnessPeak`
(and so of :class:`DayToNight` and the adapters, which route theirs here) are validated: depth,
camera matrix, camera height and the flat-ground option. Inner layers take a :class:`Scene` and
trust it.
"""

from __future__ import annotations

import dataclasses
import numbers

import torch

from ._checks import POSITIVE, check_bool, check_parameter, check_tensor
from .functional.camera import DEFAULT_CAMERA_HEIGHT, check_intrinsics, default_intrinsics, flat_ground_depth


@dataclasses.dataclass(frozen=True)
class Scene:
    """Checked scene inputs of a batch of ``B`` images of ``H x W`` pixels.

    Attributes
    ----------
    depth : torch.Tensor
        ``(B, 1, H, W)`` in the image's dtype and device: the depth the user gave (metres, or up
        to scale when ``camera_height`` is set), or the level ground of ``flat_ground=True``
        (metres). Invalid pixels (0, negative, NaN, Inf) as given.
    intrinsics : torch.Tensor
        ``(B, 3, 3)`` camera matrices in pixels of the image, in its dtype and device.
    camera_height : float, sequence or torch.Tensor or None
        Metres above the ground, one or ``B`` values > 0; None: the depth is metric.
    measured : bool
        The depth came from the user (False: the flat-ground prior, which knows nothing of the
        sky).
    """

    depth: torch.Tensor
    intrinsics: torch.Tensor
    camera_height: object
    measured: bool

    @property
    def scale_height(self):
        """The camera height (metres) that makes the depth metric by the ground fit; None where
        the depth is metric already (``camera_height=None``, or the flat ground)."""
        return self.camera_height if self.measured else None

    @property
    def flat_height(self):
        """The flat ground's camera height (metres), None for measured depth."""
        return None if self.measured else self.camera_height

    @classmethod
    def from_inputs(cls, image: torch.Tensor, depth=None, intrinsics=None, camera_height=DEFAULT_CAMERA_HEIGHT, flat_ground=False) -> Scene | None:
        """The checked scene of ``image`` (B, 3, H, W), or None without depth and flat ground.

        ``depth``: ``(B, 1, H, W)`` or ``(B, H, W)`` floating tensor; ``intrinsics``: ``(B, 3, 3)``,
        ``(1, 3, 3)`` or ``(3, 3)`` (required with depth; with ``flat_ground`` and none given, a
        KITTI-like camera for the image size, :func:`~daynight_aug.functional.camera.default_intrinsics`);
        ``camera_height``: metres, a number or ``B`` values > 0, or None (metric depth; not with
        ``flat_ground``). Errors (``TypeError``/``ValueError``) name the argument.
        """
        b, _, h, w = image.shape
        flat_ground = check_bool(flat_ground, "flat_ground")
        if depth is None and not flat_ground:
            return None
        if camera_height is not None:
            check_camera_height(camera_height, b)
        if depth is None:
            if camera_height is None:
                raise ValueError("camera_height: flat_ground=True needs the camera height in metres, got None")
            k = _intrinsics(default_intrinsics(h, w, b, image.device) if intrinsics is None else intrinsics, image)
            return cls(flat_ground_depth(k, camera_height, b, (h, w)).to(image), k, camera_height, measured=False)
        depth = depth_map(depth, image)
        if intrinsics is None:
            raise ValueError("intrinsics: re-rendering from depth needs the (B, 3, 3) camera matrix in pixels, got None")
        return cls(depth, _intrinsics(intrinsics, image), camera_height, measured=True)


def depth_map(depth, image: torch.Tensor) -> torch.Tensor:
    """``depth`` as the ``(B, 1, H, W)`` map of ``image`` (B, C, H, W), in the image's dtype and
    device, from a ``(B, 1, H, W)`` or ``(B, H, W)`` floating tensor on a device with data."""
    b, _, h, w = image.shape
    check_tensor(depth, "depth")
    if depth.device.type == "meta" and image.device.type != "meta":
        raise ValueError(f"depth: expected a tensor with values (on {image.device.type}, as the image), got one on the meta device")
    given = tuple(depth.shape)
    if depth.ndim == 3:
        depth = depth.unsqueeze(1)
    if depth.shape != (b, 1, h, w):
        raise ValueError(f"depth: expected shape {(b, 1, h, w)} or {(b, h, w)} to match the image {tuple(image.shape)}, got {given}")
    return depth.to(image)


def check_camera_height(camera_height, batch: int) -> None:
    """A positive height in metres: one real number, or one per sample (a sequence or ``(B,)``
    tensor); a bool or a string is not a height."""
    if isinstance(camera_height, (bool, str, bytes)) or (
        isinstance(camera_height, (list, tuple)) and any(isinstance(v, bool) or not isinstance(v, numbers.Real) for v in camera_height)
    ):
        raise TypeError(f"camera_height: expected a number of metres or one per sample, got {type(camera_height).__name__} {camera_height!r}")
    if isinstance(camera_height, torch.Tensor) and camera_height.dtype == torch.bool:
        raise TypeError("camera_height: expected metres, got a bool tensor")
    check_parameter(camera_height, "camera_height", POSITIVE)
    shape = tuple(torch.as_tensor(camera_height).shape)  # a tensor as it is, on its device
    if shape not in ((), (1,), (batch,)):
        raise ValueError(f"camera_height: expected a number or {batch} per-sample heights in metres, got shape {shape}")


def _intrinsics(intrinsics, image: torch.Tensor) -> torch.Tensor:
    """``intrinsics`` checked (:func:`~daynight_aug.functional.camera.check_intrinsics`) as the
    ``(B, 3, 3)`` camera matrices of ``image``, in its dtype and device."""
    return check_intrinsics(intrinsics, image.shape[0], image.dtype, image.device, f"image {tuple(image.shape)}")
