"""The pinhole camera of the re-rendering: the one validator of camera matrices and depth maps,
pixel rays, light positions, and camera matrices of resized, cropped or flipped images.

Conventions: those of :mod:`daynight_aug.functional.geometry` (OpenCV camera frame, pixel
centres at integer coordinates, depth as the z coordinate in metres, ``K`` upper triangular in
pixels). KITTI's camera (Geiger et al., IJRR 2013) gives the defaults: 1.65 m above the road,
``f = 721.5377`` px at 1242x375.
"""

from __future__ import annotations


import math

import torch

from .._checks import as_batch_param, check_tensor, require

#: KITTI's camera height above the road, metres: the default that makes up-to-scale depth metric.
DEFAULT_CAMERA_HEIGHT = 1.65


def compute_dtype(dtype: torch.dtype) -> torch.dtype:
    return torch.float64 if dtype == torch.float64 else torch.float32


def check_depth(depth, name: str = "depth") -> torch.Tensor:
    """``(B, 1, H, W)`` floating tensor, returned in the compute dtype (a view when possible)."""
    check_tensor(depth, name)
    if depth.ndim != 4 or depth.shape[1] != 1:
        raise ValueError(f"{name}: expected shape (B, 1, H, W), got {tuple(depth.shape)}")
    if depth.shape[0] == 0 or depth.shape[2] == 0 or depth.shape[3] == 0:
        raise ValueError(f"{name}: expected a non-empty (B, 1, H, W) map, got {tuple(depth.shape)}")
    return depth.to(compute_dtype(depth.dtype))


def check_intrinsics(intrinsics, batch: int, dtype, device, batch_source: str, name: str = "intrinsics") -> torch.Tensor:
    """The one check of camera matrices: ``intrinsics`` as ``(B, 3, 3)`` in ``dtype`` on ``device``.

    Accepts ``(B, 3, 3)``, or one ``(1, 3, 3)`` / ``(3, 3)`` matrix shared by the batch of
    ``batch_source`` (named in the error), finite, upper triangular with last row ``[0, 0, 1]``
    and focal lengths ``fx, fy > 0`` (pixels). ``ValueError``/``TypeError`` name ``name``.
    """
    check_tensor(intrinsics, name)
    shape = tuple(intrinsics.shape)
    if shape in ((3, 3), (1, 3, 3)):
        intrinsics = intrinsics.reshape(1, 3, 3).expand(batch, 3, 3)
    if intrinsics.shape != (batch, 3, 3):
        raise ValueError(f"{name}: expected shape ({batch}, 3, 3), (1, 3, 3) or (3, 3) for the batch of {batch_source}, got {shape}")
    k = intrinsics.to(device=device, dtype=dtype)
    require(torch.isfinite(k).all(), f"{name}: expected finite values, got NaN or Inf")
    require(
        (k[:, 0, 0] > 0).all() & (k[:, 1, 1] > 0).all(),
        f"{name}: expected focal lengths fx = K[0, 0] > 0 and fy = K[1, 1] > 0 (pixels)",
        lambda: f", got fx = {k[:, 0, 0].tolist()}, fy = {k[:, 1, 1].tolist()}",
    )
    lower = torch.stack([k[:, 1, 0], k[:, 2, 0], k[:, 2, 1], k[:, 2, 2] - 1.0], dim=-1)
    require(
        (lower.abs() <= 1e-6).all(),
        f"{name}: expected an upper-triangular pinhole matrix with last row [0, 0, 1] and K[1, 0] = 0",
        lambda: f", got {k[(lower.abs() > 1e-6).any(-1)][0].tolist()}",
    )
    return k


def check_pixel_xy(pixel_xy, name: str = "pixel_xy") -> torch.Tensor:
    check_tensor(pixel_xy, name)
    if pixel_xy.ndim != 3 or pixel_xy.shape[-1] != 2 or pixel_xy.shape[0] == 0:
        raise ValueError(f"{name}: expected shape (B, N, 2) holding (x, y) pixels, got {tuple(pixel_xy.shape)}")
    require(torch.isfinite(pixel_xy).all(), f"{name}: expected finite pixel coordinates, got NaN or Inf")
    return pixel_xy.to(compute_dtype(pixel_xy.dtype))


def positive_batch_param(value, batch: int, name: str, device, dtype) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        check_tensor(value, name)
    t = as_batch_param(value, batch, name, device, dtype=dtype)
    require(torch.isfinite(t).all() & (t > 0).all(), f"{name}: expected finite values > 0", lambda: f", got {t.tolist()}")
    return t


def ray_xy(u: torch.Tensor, v: torch.Tensor, k: torch.Tensor, view: tuple[int, ...]):
    """Normalised image coordinates ``K^-1 [u, v, 1] = (x, y, 1)`` for upper-triangular K.

    ``k`` is ``(B, 3, 3)``; its entries are reshaped to ``view`` to broadcast against u and v.
    """
    fx, fy = k[:, 0, 0].reshape(view), k[:, 1, 1].reshape(view)
    skew = k[:, 0, 1].reshape(view)
    cx, cy = k[:, 0, 2].reshape(view), k[:, 1, 2].reshape(view)
    y = (v - cy) / fy
    x = (u - cx - skew * y) / fx
    return x, y


def pixel_rays(k: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Rays ``K^-1 [u, v, 1]`` (z = 1) of every pixel centre, shape ``(B, 3, H, W)``."""
    u = torch.arange(width, device=k.device, dtype=k.dtype).view(1, 1, 1, width)
    v = torch.arange(height, device=k.device, dtype=k.dtype).view(1, 1, height, 1)
    x, y = ray_xy(u, v, k, (-1, 1, 1, 1))
    batch = k.shape[0]
    shape = (batch, 1, height, width)
    return torch.cat([x.expand(shape), y.expand(shape), torch.ones(shape, dtype=k.dtype, device=k.device)], 1)


def valid_depth(depth: torch.Tensor) -> torch.Tensor:
    return torch.isfinite(depth) & (depth > 0)


def light_positions(pixel_xy: torch.Tensor, z: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """3-D light positions ``P_i = z_i K^-1 [p_i, 1]`` (paper Eq. for ``P_i``).

    Parameters
    ----------
    pixel_xy : torch.Tensor
        ``(B, N, 2)`` light centres ``p_i = (x, y)`` in pixels (sub-pixel allowed; pixel centres
        at integer coordinates, x = column).
    z : torch.Tensor
        ``(B, N)`` light depths in metres, finite and > 0 (draw them in
        ``(0, light_depth_limit(...)]``).
    intrinsics : torch.Tensor
        ``(B, 3, 3)`` or ``(3, 3)``, pixels.

    Returns
    -------
    torch.Tensor
        ``(B, N, 3)`` camera-frame positions in metres (OpenCV frame, ``[..., 2] == z``).
    """
    xy = check_pixel_xy(pixel_xy)
    check_tensor(z, "z")
    b, count = xy.shape[:2]
    if z.shape != (b, count):
        raise ValueError(f"z: expected shape {(b, count)} like pixel_xy {tuple(pixel_xy.shape)}, got {tuple(z.shape)}")
    require(torch.isfinite(z).all() & (z > 0).all(), "z: expected finite light depths > 0 (metres)")
    k = check_intrinsics(intrinsics, b, position_dtype(xy, z), xy.device, f"pixel_xy {tuple(pixel_xy.shape)}")
    return ray_points(xy, z.to(xy.device), k)


def position_dtype(pixel_xy: torch.Tensor, z: torch.Tensor) -> torch.dtype:
    """The dtype :func:`light_positions` computes in: float64 if either input is, else float32."""
    return torch.float64 if torch.float64 in (pixel_xy.dtype, z.dtype) else torch.float32


def ray_points(pixel_xy: torch.Tensor, z: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """:func:`light_positions` of inputs the caller has checked (``k`` from
    :func:`check_intrinsics`, ``(B, 3, 3)`` on their device): ``(B, N, 3)`` metres, computed in
    :func:`position_dtype`, no checks (inner layers that hold a checked scene)."""
    dtype = position_dtype(pixel_xy, z)
    xy, zz = pixel_xy.to(dtype), z.to(dtype)
    x, y = ray_xy(xy[..., 0], xy[..., 1], k.to(dtype), (-1, 1))
    return torch.stack([x * zz, y * zz, zz], dim=-1)


def map_intrinsics(intrinsics: torch.Tensor, scale, offset) -> torch.Tensor:
    """The camera matrix ``(..., 3, 3)`` of an image whose pixels moved by ``x' = sx x + tx``,
    ``y' = sy y + ty`` (pixel centres at integers; ``scale = (sx, sy)``, ``offset = (tx, ty)``).

    ``K' = A K D`` with ``A = [[sx, 0, tx], [0, sy, ty], [0, 0, 1]]`` and
    ``D = diag(sign sx, sign sy, 1)``: a negative scale (a flip) mirrors the scene, so the focal
    lengths stay positive and the skew changes sign. The flipped depth map back-projects to that
    mirrored scene (``K'^-1 A u = D K^-1 u``).
    """
    (sx, sy), (tx, ty) = scale, offset
    a = torch.tensor([[sx, 0.0, tx], [0.0, sy, ty], [0.0, 0.0, 1.0]], dtype=intrinsics.dtype, device=intrinsics.device)
    mirror = torch.tensor([1.0 if sx > 0 else -1.0, 1.0 if sy > 0 else -1.0, 1.0], dtype=intrinsics.dtype, device=intrinsics.device)
    return (a @ intrinsics) * mirror + 0.0  # + 0.0: no -0.0 entries


def resize_intrinsics(intrinsics: torch.Tensor, old_size, new_size) -> torch.Tensor:
    """After resizing from ``old_size`` to ``new_size`` (both ``(H, W)`` pixels), as bilinear, area
    and bicubic resampling map pixel centres: ``x' = s (x + 0.5) - 0.5``, ``s = new / old``."""
    (h, w), (new_h, new_w) = old_size, new_size
    sx, sy = new_w / w, new_h / h
    return map_intrinsics(intrinsics, (sx, sy), (0.5 * sx - 0.5, 0.5 * sy - 0.5))


def default_intrinsics(height: int, width: int, batch: int = 1, device="cpu") -> torch.Tensor:
    """KITTI-like pinhole matrix for an image of this size, centred: KITTI's 1242x375 camera
    (f = 721.5377 px) resized to ``width x height``, so ``fx = width 721.5 / 1242`` and
    ``fy = height 721.5 / 375`` (768x256: 446 px and 492.6 px)."""
    fx, fy = width * 721.5377 / 1242.0, height * 721.5377 / 375.0
    k = torch.tensor([[fx, 0.0, (width - 1) / 2], [0.0, fy, (height - 1) / 2], [0.0, 0.0, 1.0]], device=device)
    return k.expand(batch, 3, 3)


def flat_ground_depth(intrinsics: torch.Tensor, camera_height, batch: int, size) -> torch.Tensor:
    """Depth (B, 1, H, W) of a level ground plane ``camera_height`` metres below the camera.

    Row ``v`` below the principal point sees the ground at ``Z = f_y h / (v - c_y)``; rows at or
    above the horizon see no ground (depth +inf: no reflection).
    """
    h, w = size
    k = intrinsics.expand(batch, 3, 3) if intrinsics.ndim == 2 else intrinsics
    v = torch.arange(h, dtype=k.dtype, device=k.device)[None, :] - k[:, 1, 2:3]
    height = torch.as_tensor(camera_height, dtype=k.dtype, device=k.device).reshape(-1, 1)
    z = torch.where(v > 0, k[:, 1, 1:2] * height / v.clamp(min=1e-6), torch.full((), math.inf, dtype=k.dtype))
    return z[:, None, :, None].expand(batch, 1, h, w).contiguous()
