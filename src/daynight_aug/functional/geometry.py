"""Scene geometry for re-rendering: back-projection, surface normals, metric scale, light positions.

Paper: Yang et al., IJCAI 2024, Sec. 3.3 "Re-rendering" and appendix "Surface Normal".

Conventions (shared by every function here)
-------------------------------------------
* Camera frame: OpenCV, x right, y down, z forward; the camera sits at the origin.
* Pixel coordinates: ``u`` is the column index, ``v`` the row index, and the *centre* of pixel
  ``(row v, column u)`` is at the integer coordinate ``(u, v)`` (top-left pixel centre = (0, 0)),
  as in OpenCV and kornia. ``pixel_xy`` tensors hold ``(u, v) = (x, y)`` in that order.
* Depth: ``(B, 1, H, W)``, the z coordinate (not the ray length) in metres, or up to an unknown
  scale where said. A depth pixel is *valid* when it is finite and > 0; 0, negative, +-inf and NaN
  mark "no depth" (sky, missing disparity) and never raise.
* Intrinsics ``K``: ``(B, 3, 3)`` (or one ``(3, 3)`` / ``(1, 3, 3)`` shared by the batch) in pixels of the depth
  map, upper triangular ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`` with ``fx, fy > 0``.
* Normals are unit vectors that face the camera: ``dot(N, -P) >= 0`` for the exact ones (the
  paper's approximation only has a negative z component).
* Dtypes: float32 and float64 are computed in their own precision; float16 / bfloat16 inputs are
  computed and returned in float32 (finite differences of half-precision points are too coarse).
* Everything is batched elementwise work plus per-sample reductions: no Python loop over pixels
  or samples, CPU and CUDA alike; inputs are never modified.
"""

from __future__ import annotations

import math

import torch

from .._checks import check_tensor
from .camera import (
    check_depth, check_intrinsics, check_pixel_xy, light_positions, map_intrinsics, pixel_rays,
    positive_batch_param, resize_intrinsics, valid_depth,
)

__all__ = [
    "backproject",
    "depth_to_normals",
    "depth_to_normals_and_mask",
    "light_depth_limit",
    "light_positions",
    "map_intrinsics",
    "normalise",
    "resize_intrinsics",
]


_METHODS = ("exact", "paper")


def _points_and_valid(depth, intrinsics, batch_source="depth"):
    """Checked inputs -> (points with 0 at invalid pixels, valid mask, rays, K)."""
    depth = check_depth(depth)
    b, _, h, w = depth.shape
    k = check_intrinsics(intrinsics, b, depth.dtype, depth.device, f"{batch_source} {tuple(depth.shape)}")
    valid = valid_depth(depth)
    rays = pixel_rays(k, h, w)
    points = torch.where(valid, depth, torch.zeros((), dtype=depth.dtype, device=depth.device)) * rays
    return points, valid, depth, k


def backproject(depth: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """Back-project a depth map to camera-frame points: ``P(u) = D(u) K^-1 [u, v, 1]``.

    Parameters
    ----------
    depth : torch.Tensor
        ``(B, 1, H, W)`` z-depth in metres (or up to scale: the points then share that scale).
    intrinsics : torch.Tensor
        ``(B, 3, 3)`` or ``(3, 3)`` pinhole matrix in pixels. Pixel centres are at integer
        coordinates: column ``u`` and row ``v`` of the map map to ``(u, v)``.

    Returns
    -------
    torch.Tensor
        ``(B, 3, H, W)`` points ``(X, Y, Z)`` in the OpenCV camera frame (x right, y down,
        z forward), in the unit of ``depth``. ``Z`` equals ``depth``. Pixels whose depth is
        invalid (0, negative, +-inf, NaN) get NaN in all three channels; they never raise.

    Raises
    ------
    TypeError, ValueError
        Wrong type, dtype or shape; intrinsics not finite, not upper triangular with last row
        ``[0, 0, 1]``, or with non-positive focal lengths.
    """
    points, valid, depth, _ = _points_and_valid(depth, intrinsics)
    return torch.where(valid, points, torch.full((), math.nan, dtype=points.dtype, device=points.device))


def _difference(t: torch.Tensor, valid: torch.Tensor, dim: int):
    """Derivative of ``t`` per pixel along ``dim`` (3: columns u, 2: rows v), and where defined.

    Central difference ``((t[i+1] - t[i]) + (t[i] - t[i-1])) / 2`` where both neighbours are
    valid, else the one-sided ``t[i+1] - t[i]`` or ``t[i] - t[i-1]`` (image borders, invalid
    neighbours). Defined where the pixel is valid and at least one neighbour along ``dim`` is
    valid. ``t`` must be finite everywhere (zeros at invalid pixels) so no NaN enters; the
    derivative is 0 where undefined.
    """
    n = t.shape[dim]
    weight = valid.to(t.dtype)
    if n == 1:
        return torch.zeros_like(t), torch.zeros_like(valid)
    step = t.narrow(dim, 1, n - 1) - t.narrow(dim, 0, n - 1)  # t[j+1] - t[j], j < n - 1
    pair = weight.narrow(dim, 1, n - 1) * weight.narrow(dim, 0, n - 1)  # both ends valid
    step = step * pair
    # F.pad order is (left, right, top, bottom); "before" holds t[i] - t[i-1], "after" t[i+1] - t[i]
    pad_before, pad_after = ((1, 0, 0, 0), (0, 1, 0, 0)) if dim == 3 else ((0, 0, 1, 0), (0, 0, 0, 1))
    before_step, before_ok = torch.nn.functional.pad(step, pad_before), torch.nn.functional.pad(pair, pad_before)
    after_step, after_ok = torch.nn.functional.pad(step, pad_after), torch.nn.functional.pad(pair, pad_after)
    return mean_step(before_step, after_step, before_ok, after_ok)


def mean_step(before_step, after_step, before_ok, after_ok):
    """The mean of the usable one-sided differences (``before_ok``, ``after_ok``: 1.0 or 0.0;
    an unusable step is 0), and where at least one is usable (the scheme of :func:`_difference`)."""
    count = before_ok + after_ok  # 0, 1 or 2 usable one-sided differences
    derivative = (before_step + after_step) / count.clamp(min=1.0)
    return derivative, count > 0


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Cross product along dim 1 of ``(B, 3, H, W)`` tensors (channel slices: faster than
    ``torch.linalg.cross`` on a strided dimension)."""
    a0, a1, a2 = a[:, 0:1], a[:, 1:2], a[:, 2:3]
    b0, b1, b2 = b[:, 0:1], b[:, 1:2], b[:, 2:3]
    return torch.cat([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], dim=1)


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Dot product along dim 1 of ``(B, 3, H, W)`` tensors, ``(B, 1, H, W)``, fixed order."""
    return a[:, 0:1] * b[:, 0:1] + a[:, 1:2] * b[:, 1:2] + a[:, 2:3] * b[:, 2:3]


def normalise(n: torch.Tensor, valid: torch.Tensor):
    """Unit vectors along dim 1 where ``valid`` and the norm is finite and > 0, else exactly 0.

    The square root only sees positive values, so gradients stay finite (no NaN from 0-vectors).
    """
    squared = _dot(n, n)
    valid = valid & torch.isfinite(squared) & (squared > 0)
    one = torch.ones((), dtype=n.dtype, device=n.device)
    norm = torch.sqrt(torch.where(valid, squared, one))
    return torch.where(valid, n / norm, torch.zeros((), dtype=n.dtype, device=n.device)), valid


def facing_normals(du: torch.Tensor, dv: torch.Tensor, points: torch.Tensor, defined: torch.Tensor):
    """``normalise(du x dv)`` oriented toward the camera (``dot(N, -P) >= 0``), and where defined."""
    n = _cross(du, dv)
    # dP/du x dP/dv points away from the camera on a fronto-parallel wall; orient by sign.
    away = _dot(n, points) > 0
    return normalise(torch.where(away, -n, n), defined)


def _paper_scale(scale, depth: torch.Tensor) -> torch.Tensor:
    """``scale`` as a tensor broadcastable to ``(B, 1, H, W)``: scalar, ``(B,)`` or ``(B, 1, H, W)``."""
    b = depth.shape[0]
    if isinstance(scale, torch.Tensor):
        check_tensor(scale, "scale")
        s = scale.to(device=depth.device, dtype=depth.dtype)
        if s.ndim == 0:
            s = s.reshape(1, 1, 1, 1)
        elif s.shape == (b,):
            s = s.reshape(b, 1, 1, 1)
        elif s.shape != depth.shape:
            raise ValueError(
                f"scale: expected a scalar, shape ({b},) or {tuple(depth.shape)} like depth, "
                f"got {tuple(scale.shape)}"
            )
    elif isinstance(scale, (int, float)) and not isinstance(scale, bool):
        s = torch.full((1, 1, 1, 1), float(scale), dtype=depth.dtype, device=depth.device)
    else:
        raise TypeError(f"scale: expected a float or a torch.Tensor, got {type(scale).__name__}")
    if not (torch.isfinite(s).all() and (s > 0).all()):
        raise ValueError("scale: expected finite values > 0 (the metric scale factor s of the paper)")
    return s


def depth_to_normals_and_mask(
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    method: str = "exact",
    scale: float | torch.Tensor = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit surface normals facing the camera, and where they are defined.

    Parameters
    ----------
    depth : torch.Tensor
        ``(B, 1, H, W)`` z-depth in metres or up to scale ("exact" is scale invariant).
        Invalid pixels (0, negative, +-inf, NaN) are allowed and simply get no normal.
    intrinsics : torch.Tensor
        ``(B, 3, 3)`` or ``(3, 3)`` in pixels (pixel centres at integer coordinates).
    method : {"exact", "paper"}
        ``"exact"`` (default): back-project ``P = D K^-1 [u, v, 1]``, take the tangents
        ``dP/du`` and ``dP/dv`` (central differences; one-sided at image borders and next to
        invalid pixels), ``N = normalise(dP/du x dP/dv)``, flipped so that ``dot(N, -P) >= 0``.
        On a plane every difference vector lies in the plane, so the result is the plane's
        normal to rounding error, borders included; pixels whose stencil straddles a depth
        discontinuity (object outlines) mix both surfaces.

        ``"paper"``: the paper's appendix formula ``N_paper = norm([-s dD/du, -s dD/dv, 1])``,
        derivatives per pixel with the same difference scheme. This function returns
        ``-N_paper = norm([s dD/du, s dD/dv, -1])`` so that the normal points toward the camera
        (negative z); otherwise it is the paper's vector exactly. Being an approximation, it
        does not guarantee ``dot(N, -P) >= 0`` at oblique pixels. It is an
        orthographic approximation that also mixes units (pixels across, depth units along z),
        so it does *not* give the true normal. On a level ground plane (camera height ``h``,
        focal ``f``) at depth ``Z`` the true facing normal is ``(0, -1, 0)`` and the formula's
        tilt from it is ``atan(f h / (s Z^2))`` for metric depth and metric scale ``s``: with
        KITTI's ``f = 721 px``, ``h = 1.65 m``, ``s = 1`` it is 85.2 deg at ``Z = 10 m`` (the
        normal is nearly ``(0, 0, -1)``, as if the road were a wall). Passing the per-pixel
        ``scale = f / depth`` (a ``(B, 1, H, W)`` tensor) makes the units consistent and leaves
        the pure orthographic error ``atan(h / Z) = atan((v - cy) / f)``, the ray's angle below
        the optical axis: 9.4 deg at 10 m, 18 deg at 5.1 m; 14.5-15.6 deg on KITTI's bottom
        rows (186-201 px below cy).
    scale : float or torch.Tensor
        ``s`` of the paper formula, > 0: a scalar, ``(B,)`` or ``(B, 1, H, W)``. Ignored by
        ``"exact"``.

    Returns
    -------
    normals : torch.Tensor
        ``(B, 3, H, W)`` unit vectors in the camera frame; exactly 0 where undefined (so they add
        no light in Phong shading and never carry NaN).
    valid : torch.Tensor
        ``(B, 1, H, W)`` bool: the pixel's depth is valid, it has at least one valid neighbour
        along each image axis, and the normal is finite and non-degenerate.
    """
    if not isinstance(method, str) or method not in _METHODS:
        raise ValueError(f"method: expected one of {_METHODS}, got {method!r}")
    points, valid, depth, _ = _points_and_valid(depth, intrinsics)
    if method == "exact":
        du, ok_u = _difference(points, valid, 3)
        dv, ok_v = _difference(points, valid, 2)
        return facing_normals(du, dv, points, ok_u & ok_v)
    else:
        s = _paper_scale(scale, depth)
        d = torch.where(valid, depth, torch.zeros((), dtype=depth.dtype, device=depth.device))
        du, ok_u = _difference(d, valid, 3)
        dv, ok_v = _difference(d, valid, 2)
        n = torch.cat([s * du, s * dv, -torch.ones_like(du)], dim=1)
    return normalise(n, ok_u & ok_v)


def depth_to_normals(
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    method: str = "exact",
    scale: float | torch.Tensor = 1.0,
) -> torch.Tensor:
    """Unit normals facing the camera, ``(B, 3, H, W)``, 0 where undefined.

    Same as :func:`depth_to_normals_and_mask` without the mask; see there for ``method``
    (``"exact"`` point-cloud normals or the paper's ``"paper"`` formula) and ``scale``.
    """
    return depth_to_normals_and_mask(depth, intrinsics, method=method, scale=scale)[0]


def light_depth_limit(
    pixel_xy: torch.Tensor,
    metric_depth: torch.Tensor,
    max_depth: float | torch.Tensor = 25.0,
) -> torch.Tensor:
    """Upper bound on the depth of each light: ``min(scene depth at the light's pixel, max_depth)``.

    Paper Sec. 3.3: a light's depth ``z_i`` is limited by the (metric) scene depth at its pixel
    ``p_i`` (a light is not behind the surface it is seen against) and by 25 m ("farther light
    sources produce almost invisible reflection images"). Callers draw ``z_i`` in ``(0, limit]``.

    Parameters
    ----------
    pixel_xy : torch.Tensor
        ``(B, N, 2)`` light centres ``(x, y)`` in pixels (x = column, pixel centres at integers).
        The depth is read at the nearest pixel (``floor(x + 0.5)``, ``floor(y + 0.5)``), clamped
        into the image, so centres slightly outside it use the border pixel.
    metric_depth : torch.Tensor
        ``(B, 1, H, W)`` depth in metres. Invalid pixels (0, negative, inf, NaN: sky) give
        ``max_depth``.
    max_depth : float or torch.Tensor
        Metres, > 0, scalar or ``(B,)``; default 25 (paper).

    Returns
    -------
    torch.Tensor
        ``(B, N)`` metres, finite, in ``(0, max_depth]``.
    """
    depth = check_depth(metric_depth, "metric_depth")
    xy = check_pixel_xy(pixel_xy)
    b, _, h, w = depth.shape
    if xy.shape[0] != b:
        raise ValueError(
            f"pixel_xy: expected shape ({b}, N, 2) to match metric_depth {tuple(depth.shape)}, "
            f"got {tuple(xy.shape)}"
        )
    xy = xy.to(depth.device)
    limit = positive_batch_param(max_depth, b, "max_depth", depth.device, depth.dtype).unsqueeze(-1)
    col = torch.floor(xy[..., 0] + 0.5).clamp(0, w - 1).long()
    row = torch.floor(xy[..., 1] + 0.5).clamp(0, h - 1).long()
    scene = depth.reshape(b, h * w).gather(1, row * w + col)
    return torch.where(valid_depth(scene), torch.minimum(scene, limit), limit.expand_as(scene))
