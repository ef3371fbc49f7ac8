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

from .._checks import as_batch_param, check_tensor, require
from . import cpu

__all__ = [
    "backproject",
    "depth_to_normals",
    "depth_to_normals_and_mask",
    "ground_plane",
    "ground_scale",
    "scale_from_ground",
    "light_depth_limit",
    "light_positions",
    "map_intrinsics",
    "resize_intrinsics",
]

_METHODS = ("exact", "paper")
# Default of ground_plane's max_pixels: fitting every 4th row and column of a 768x256 map
# (12,288 pixels) takes 2-3 ms on one thread (CPU kernels on) instead of ~57 ms, and agrees with
# the full fit (tests/test_geometry.py).
GROUND_FIT_PIXELS = 2**14


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------


def _compute_dtype(dtype: torch.dtype) -> torch.dtype:
    return torch.float64 if dtype == torch.float64 else torch.float32


def _check_depth(depth, name: str = "depth") -> torch.Tensor:
    """``(B, 1, H, W)`` floating tensor, returned in the compute dtype (a view when possible)."""
    check_tensor(depth, name)
    if depth.ndim != 4 or depth.shape[1] != 1:
        raise ValueError(f"{name}: expected shape (B, 1, H, W), got {tuple(depth.shape)}")
    if depth.shape[0] == 0 or depth.shape[2] == 0 or depth.shape[3] == 0:
        raise ValueError(f"{name}: expected a non-empty (B, 1, H, W) map, got {tuple(depth.shape)}")
    return depth.to(_compute_dtype(depth.dtype))


def _check_intrinsics(intrinsics, batch: int, dtype, device, batch_source: str) -> torch.Tensor:
    """Return ``(B, 3, 3)`` intrinsics in ``dtype`` on ``device``, after checking their form."""
    name = "intrinsics"
    check_tensor(intrinsics, name)
    if intrinsics.shape == (3, 3):
        intrinsics = intrinsics.unsqueeze(0)
    if intrinsics.ndim != 3 or intrinsics.shape[1:] != (3, 3):
        raise ValueError(
            f"{name}: expected shape (3, 3) or (B, 3, 3), got {tuple(intrinsics.shape)}"
        )
    if intrinsics.shape[0] == 1:
        intrinsics = intrinsics.expand(batch, 3, 3)
    elif intrinsics.shape[0] != batch:
        raise ValueError(
            f"{name}: expected shape (3, 3), (1, 3, 3) or ({batch}, 3, 3) to match the batch of "
            f"{batch_source}, got {tuple(intrinsics.shape)}"
        )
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


def _check_pixel_xy(pixel_xy, name: str = "pixel_xy") -> torch.Tensor:
    check_tensor(pixel_xy, name)
    if pixel_xy.ndim != 3 or pixel_xy.shape[-1] != 2 or pixel_xy.shape[0] == 0:
        raise ValueError(f"{name}: expected shape (B, N, 2) holding (x, y) pixels, got {tuple(pixel_xy.shape)}")
    require(torch.isfinite(pixel_xy).all(), f"{name}: expected finite pixel coordinates, got NaN or Inf")
    return pixel_xy.to(_compute_dtype(pixel_xy.dtype))


def _positive_batch_param(value, batch: int, name: str, device, dtype) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        check_tensor(value, name)
    t = as_batch_param(value, batch, name, device, dtype=dtype)
    require(torch.isfinite(t).all() & (t > 0).all(), f"{name}: expected finite values > 0", lambda: f", got {t.tolist()}")
    return t


# --------------------------------------------------------------------------------------------
# back-projection
# --------------------------------------------------------------------------------------------


def _ray_xy(u: torch.Tensor, v: torch.Tensor, k: torch.Tensor, view: tuple[int, ...]):
    """Normalised image coordinates ``K^-1 [u, v, 1] = (x, y, 1)`` for upper-triangular K.

    ``k`` is ``(B, 3, 3)``; its entries are reshaped to ``view`` to broadcast against u and v.
    """
    fx, fy = k[:, 0, 0].reshape(view), k[:, 1, 1].reshape(view)
    skew = k[:, 0, 1].reshape(view)
    cx, cy = k[:, 0, 2].reshape(view), k[:, 1, 2].reshape(view)
    y = (v - cy) / fy
    x = (u - cx - skew * y) / fx
    return x, y


def _pixel_rays(k: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Rays ``K^-1 [u, v, 1]`` (z = 1) of every pixel centre, shape ``(B, 3, H, W)``."""
    u = torch.arange(width, device=k.device, dtype=k.dtype).view(1, 1, 1, width)
    v = torch.arange(height, device=k.device, dtype=k.dtype).view(1, 1, height, 1)
    x, y = _ray_xy(u, v, k, (-1, 1, 1, 1))
    batch = k.shape[0]
    shape = (batch, 1, height, width)
    return torch.cat([x.expand(shape), y.expand(shape), torch.ones(shape, dtype=k.dtype, device=k.device)], 1)


def _valid_depth(depth: torch.Tensor) -> torch.Tensor:
    return torch.isfinite(depth) & (depth > 0)


def _points_and_valid(depth, intrinsics, batch_source="depth"):
    """Checked inputs -> (points with 0 at invalid pixels, valid mask, rays, K)."""
    depth = _check_depth(depth)
    b, _, h, w = depth.shape
    k = _check_intrinsics(intrinsics, b, depth.dtype, depth.device, f"{batch_source} {tuple(depth.shape)}")
    valid = _valid_depth(depth)
    rays = _pixel_rays(k, h, w)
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


# --------------------------------------------------------------------------------------------
# normals
# --------------------------------------------------------------------------------------------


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
    return _mean_step(before_step, after_step, before_ok, after_ok)


def _mean_step(before_step, after_step, before_ok, after_ok):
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


def _normalise(n: torch.Tensor, valid: torch.Tensor):
    """Unit vectors along dim 1 where ``valid`` and the norm is finite and > 0, else exactly 0.

    The square root only sees positive values, so gradients stay finite (no NaN from 0-vectors).
    """
    squared = _dot(n, n)
    valid = valid & torch.isfinite(squared) & (squared > 0)
    one = torch.ones((), dtype=n.dtype, device=n.device)
    norm = torch.sqrt(torch.where(valid, squared, one))
    return torch.where(valid, n / norm, torch.zeros((), dtype=n.dtype, device=n.device)), valid


def _facing_normals(du: torch.Tensor, dv: torch.Tensor, points: torch.Tensor, defined: torch.Tensor):
    """``normalise(du x dv)`` oriented toward the camera (``dot(N, -P) >= 0``), and where defined."""
    n = _cross(du, dv)
    # dP/du x dP/dv points away from the camera on a fronto-parallel wall; orient by sign.
    away = _dot(n, points) > 0
    return _normalise(torch.where(away, -n, n), defined)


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
        return _facing_normals(du, dv, points, ok_u & ok_v)
    else:
        s = _paper_scale(scale, depth)
        d = torch.where(valid, depth, torch.zeros((), dtype=depth.dtype, device=depth.device))
        du, ok_u = _difference(d, valid, 3)
        dv, ok_v = _difference(d, valid, 2)
        n = torch.cat([s * du, s * dv, -torch.ones_like(du)], dim=1)
    return _normalise(n, ok_u & ok_v)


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


# --------------------------------------------------------------------------------------------
# metric scale from the camera height
# --------------------------------------------------------------------------------------------


def _masked_median(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-sample median of ``values[mask]``: ``(B, M)`` -> ``(B,)``, NaN where mask is empty.

    ``torch.nanmedian`` selects an element (the lower of the two middle ones for an even count),
    so the result of a sample does not depend on the rest of the batch. The CPU fit kernel
    selects the same element (``kernels.geometry.masked_median_``).
    """
    nan = torch.full((), math.nan, dtype=values.dtype, device=values.device)
    return torch.nanmedian(torch.where(mask, values, nan), dim=-1).values


def _fit_step(height: int, width: int, max_pixels: int | None) -> int:
    """The smallest stride ``s >= 1`` with ``ceil(H / s) ceil(W / s) <= max_pixels`` (1 for None)."""
    if max_pixels is None:
        return 1
    step = max(1, math.isqrt(height * width // max_pixels))  # a lower bound
    while -(-height // step) * -(-width // step) > max_pixels:
        step += 1
    return step


def _subsample(t: torch.Tensor, step: int) -> torch.Tensor:
    """Rows and columns ``o, o + s, o + 2 s, ...`` of ``(B, C, H, W)``, ``o = (s - 1) // 2``."""
    offset = (step - 1) // 2
    return t[:, :, offset::step, offset::step]


def _grid_points(depth: torch.Tensor, k: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor, border: int = 0):
    """Points ``(B, 3, *S)`` (0 where invalid) and valid mask ``(B, 1, *S)`` of the pixels
    ``(rows, cols)``: int64 indices broadcasting to the shape ``S``, into ``depth`` padded by
    ``border`` pixels on each side (so ``-border`` is a valid index), in ``k``'s dtype, with the
    arithmetic of :func:`_points_and_valid` (the same bits at the same pixels)."""
    b, _, h, w = depth.shape
    index = ((rows + border) * w + (cols + border)).expand(torch.broadcast_shapes(rows.shape, cols.shape))
    d = depth.reshape(b, 1, h * w).index_select(2, index.reshape(-1)).reshape(b, 1, *index.shape).to(k.dtype)
    valid = _valid_depth(d)
    d = torch.where(valid, d, torch.zeros((), dtype=d.dtype, device=d.device))
    x, y = _ray_xy(cols.to(k.dtype), rows.to(k.dtype), k, (-1,) + (1,) * (d.ndim - 1))
    return torch.cat([d * x, d * y, d], 1), valid


def _sampled_pixels(height: int, width: int, step: int, device):
    """Row ``(R, 1)`` and column ``(1, C)`` indices of the pixels :func:`_subsample` keeps."""
    offset = (step - 1) // 2
    rows = torch.arange(offset, height, step, device=device)
    return rows[:, None], torch.arange(offset, width, step, device=device)[None, :]


# the stencil of the exact normals: the pixel, then its neighbours left, right, above, below
_STENCIL = ((0, 0), (0, -1), (0, 1), (-1, 0), (1, 0))


def _sampled_normals(depth: torch.Tensor, k: torch.Tensor, step: int):
    """Exact normals and their mask (:func:`depth_to_normals_and_mask`) at the pixels
    :func:`_subsample` keeps, from each one's full-resolution neighbours: the same values as the
    full-resolution normals there, without computing the others (bit for bit on the torch path).
    On CPU, float32 runs as one numba loop (``kernels.geometry``) of the same operations, within
    1 ulp of them (tested)."""
    if step == 1:
        return depth_to_normals_and_mask(depth, k)
    if cpu.accepts(depth):
        fused = cpu.stencil_normals(depth, k, step)
        if fused is not None:
            return fused
    rows, cols = _sampled_pixels(depth.shape[2], depth.shape[3], step, depth.device)
    shift = torch.tensor(_STENCIL, device=depth.device)[:, :, None, None]  # (5, 2, 1, 1)
    outside = torch.nn.functional.pad(depth, (1, 1, 1, 1))  # 0: invalid, like the map's borders
    points, valid = _grid_points(outside, k, rows + shift[:, 0], cols + shift[:, 1], border=1)  # (B, *, 5, R, C)
    centre, ok = points[:, :, 0], valid[:, :, 0]

    def derivative(before: int, after: int):
        """:func:`_difference` at the centres, from the stencil's neighbours ``before``, ``after``."""
        ok_before, ok_after = (ok & valid[:, :, before]).to(k.dtype), (ok & valid[:, :, after]).to(k.dtype)
        steps = (centre - points[:, :, before]) * ok_before, (points[:, :, after] - centre) * ok_after
        return _mean_step(*steps, ok_before, ok_after)

    du, ok_u = derivative(1, 2)
    dv, ok_v = derivative(3, 4)
    return _facing_normals(du, dv, centre, ok_u & ok_v)


def _fit_plane(points: torch.Tensor, mask: torch.Tensor):
    """Least-squares plane ``n . P = -h`` through the masked points of each sample.

    ``points`` ``(B, 3, M)`` float64, ``mask`` ``(B, M)``. Minimises ``sum (a . P - 1)^2`` over
    ``a = -n / h``, i.e. the *relative* height residual ``(h_i - h) / h`` with
    ``h_i = -n . P_i``: the natural weighting for depth errors proportional to depth. Returns
    ``(n (B, 3), h (B,))`` with ``n`` pointing from the plane toward the camera; NaN for
    degenerate samples (fewer than 3 points in general position).
    """
    p = torch.where(mask.unsqueeze(1), points, torch.zeros((), dtype=points.dtype, device=points.device))
    gram = p @ p.transpose(1, 2)  # (B, 3, 3)
    rhs = p.sum(dim=-1, keepdim=True)  # (B, 3, 1)
    usable = torch.isfinite(gram).all(dim=(1, 2)) & torch.isfinite(rhs).all(dim=(1, 2))
    eye = torch.eye(3, dtype=gram.dtype, device=gram.device).expand_as(gram)
    gram = torch.where(usable[:, None, None], gram, eye)
    rhs = torch.where(usable[:, None, None], rhs, torch.zeros_like(rhs))
    a, info = torch.linalg.solve_ex(gram, rhs)
    a = a.squeeze(-1)
    length = torch.linalg.vector_norm(a, dim=-1)
    ok = usable & (info == 0) & torch.isfinite(length) & (length > 0)
    h = torch.where(ok, 1.0 / torch.where(ok, length, torch.ones_like(length)), torch.full_like(length, math.nan))
    n = torch.where(ok[:, None], -a * h[:, None], torch.full_like(a, math.nan))
    return n, h


_REFINE_FACTORS = (4.0, 2.0, 1.0)  # the refinements' tolerances, times inlier_tolerance


def _refine_plane(points, normals, usable, n, h, cos_max: float, tolerance: float):
    """Steps 3-4 of :func:`ground_scale`'s estimator from the robust start ``n`` (B, 3), ``h``
    (B,): three inlier selections and least-squares fits (tolerances ``4t, 2t, t``), then the
    median height of the final inliers. ``points``, ``normals`` (B, 3, M) float64, ``usable``
    (B, M) bool. Returns ``(n (B, 3), estimate (B,), inlier count (B,))``."""

    def on_plane(n, h, tolerance):
        """Pixels with a normal within the cone around ``n`` and a height within tolerance."""
        heights = -(n.unsqueeze(-1) * points).sum(dim=1)  # (B, M), depth units
        facing = (n.unsqueeze(-1) * normals).sum(dim=1) >= cos_max
        close = (heights - h[:, None]).abs() <= tolerance * h[:, None]  # False for NaN h
        return usable & facing & close, heights

    for factor in _REFINE_FACTORS:
        inliers, _ = on_plane(n, h, factor * tolerance)
        n, h = _fit_plane(points, inliers)
    inliers, heights = on_plane(n, h, tolerance)
    return n, _masked_median(heights, inliers), inliers.sum(dim=-1)


def _fit_ground(depth, k, step: int, allowed, normals, has_normal, cos_max: float, tolerance: float):
    """:func:`ground_plane`'s fit from the sampled normals on (torch ops; on CPU one kernel,
    ``cpu.fit_ground``): ``(n (B, 3), estimate (B,), inlier count (B,), candidate
    count (B,))``."""
    b, _, hh, ww = depth.shape
    # float64 from here: the plane fits sum over all fitted pixels
    points, valid = _grid_points(depth, k, *_sampled_pixels(hh, ww, step, depth.device))
    m = points.shape[2] * points.shape[3]
    points = points.reshape(b, 3, m)
    nrm = normals.to(torch.float64).reshape(b, 3, m)
    usable = (valid & allowed).reshape(b, m) & has_normal.reshape(b, m)
    candidates = usable & (-nrm[:, 1] >= cos_max) & (points[:, 1] > 0)

    n = torch.stack([_masked_median(nrm[:, c], candidates) for c in range(3)], dim=-1)
    n = n / torch.linalg.vector_norm(n, dim=-1, keepdim=True)
    h = _masked_median(-(n.unsqueeze(-1) * points).sum(dim=1), candidates)
    n, estimate, inlier_count = _refine_plane(points, nrm, usable, n, h, cos_max, tolerance)
    return n, estimate, inlier_count, candidates.sum(dim=-1)


def ground_plane(
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    normals: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
    max_angle_deg: float = 10.0,
    min_pixels: int = 100,
    *,
    inlier_tolerance: float = 0.1,
    max_pixels: int | None = GROUND_FIT_PIXELS,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The ground plane seen in a depth map: its normal, the camera's height above it, and
    whether it was found (the estimator of :func:`ground_scale`, which documents it).

    Parameters are those of :func:`ground_scale`, without the camera height.

    Returns
    -------
    normal : torch.Tensor
        ``(B, 3)`` unit normal of the ground facing the camera (``~(0, -1, 0)``: up in the OpenCV
        frame), float64; NaN or meaningless where ``found`` is False.
    height : torch.Tensor
        ``(B,)`` camera height ``H'_c`` above the plane in the units of ``depth``, float64: a
        point ``P`` lies ``height + normal . P`` above the ground.
    found : torch.Tensor
        ``(B,)`` bool, False where there are too few ground pixels, the plane is not within
        ``max_angle_deg`` of level, or the height is not finite and positive.
    """
    depth_c = _check_depth(depth)
    b, _, hh, ww = depth_c.shape
    out_dtype, device = depth_c.dtype, depth_c.device
    k = _check_intrinsics(intrinsics, b, torch.float64, device, f"depth {tuple(depth_c.shape)}")
    if isinstance(max_angle_deg, bool) or not isinstance(max_angle_deg, (int, float)) or not 0 < max_angle_deg < 90:
        raise ValueError(f"max_angle_deg: expected a number in (0, 90) degrees, got {max_angle_deg!r}")
    if isinstance(min_pixels, bool) or not isinstance(min_pixels, int) or min_pixels < 3:
        raise ValueError(f"min_pixels: expected an int >= 3, got {min_pixels!r}")
    if not isinstance(inlier_tolerance, (int, float)) or not 0 < inlier_tolerance < 1:
        raise ValueError(f"inlier_tolerance: expected a number in (0, 1), got {inlier_tolerance!r}")
    if max_pixels is not None and (isinstance(max_pixels, bool) or not isinstance(max_pixels, int) or max_pixels < 1):
        raise ValueError(f"max_pixels: expected an int >= 1 or None, got {max_pixels!r}")
    step = _fit_step(hh, ww, max_pixels)

    if mask is None:
        allowed = torch.ones((), dtype=torch.bool, device=device)
    else:
        if not isinstance(mask, torch.Tensor):
            raise TypeError(f"mask: expected a torch.Tensor, got {type(mask).__name__}")
        if mask.dtype != torch.bool:
            raise TypeError(f"mask: expected a bool tensor, got {mask.dtype}")
        if mask.shape != (b, 1, hh, ww):
            raise ValueError(f"mask: expected shape {(b, 1, hh, ww)} like depth, got {tuple(mask.shape)}")
        allowed = mask.to(device)

    allowed = _subsample(allowed, step) if allowed.ndim else allowed
    if normals is None:
        normals_c, has_normal = _sampled_normals(depth_c, k.to(out_dtype), step)
    else:
        check_tensor(normals, "normals")
        if normals.shape != (b, 3, hh, ww):
            raise ValueError(f"normals: expected shape {(b, 3, hh, ww)}, got {tuple(normals.shape)}")
        normals_c, has_normal = _normalise(_subsample(normals, step).to(device=device, dtype=out_dtype), torch.ones_like(allowed))

    cos_max = math.cos(math.radians(max_angle_deg))
    fused = None
    if cpu.accepts(depth_c, dtypes=(torch.float32, torch.float64)):  # the rest of the fit in one kernel
        tolerances = [f * inlier_tolerance for f in _REFINE_FACTORS]
        fused = cpu.fit_ground(depth_c, k, step, allowed, normals_c, has_normal, cos_max, tolerances, inlier_tolerance)
    if fused is not None:
        n, estimate, inlier_count, n_candidates = fused
    else:
        n, estimate, inlier_count, n_candidates = _fit_ground(depth_c, k, step, allowed, normals_c, has_normal, cos_max, inlier_tolerance)

    upright = -n[:, 1] >= cos_max  # NaN compares False
    represented = step * step  # depth-map pixels per fitted pixel
    ok = (
        (n_candidates * represented >= min_pixels)
        & (inlier_count * represented >= min_pixels)
        & (inlier_count >= 3)
        & upright
        & torch.isfinite(estimate)
        & (estimate > 0)
    )
    return n, estimate, ok


def ground_scale(
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    camera_height: float | torch.Tensor = 1.65,
    normals: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
    max_angle_deg: float = 10.0,
    min_pixels: int = 100,
    *,
    inlier_tolerance: float = 0.1,
    default_scale: float = 1.0,
    max_pixels: int | None = GROUND_FIT_PIXELS,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Metric scale of an up-to-scale depth map from the known camera height above the ground.

    Paper Sec. 3.3 ("Re-rendering", scale recovery after depth_scale_recovery):
    ``metric_depth = depth * scale`` with ``scale = camera_height / H'_c`` (the paper prints
    ``s = H'_c / H_c`` and multiplies by it, which is inverted), ``H'_c`` the height of the
    camera above the ground in the units of ``depth``.

    Estimator, per sample (``P = depth K^-1 [u, v, 1]``, ``up = (0, -1, 0)`` in the camera frame),
    on the fitted pixels: every ``s``-th row and column (from row and column ``(s - 1) // 2``),
    ``s`` the smallest stride that keeps at most ``max_pixels`` of them (``s = 1``, every pixel,
    for a map that small or ``max_pixels=None``). Their normals are those of the full-resolution
    map (central differences with their immediate neighbours), so the fit is the full one on a
    regular subset of its pixels:

    1. Candidates: valid depth, inside ``mask``, below the camera (``Y > 0``), normal within
       ``max_angle_deg`` of ``up``. *Assumption*: the camera's pitch and roll relative to the
       ground are below ``max_angle_deg``; within that, the actual ground normal is estimated,
       not assumed to be ``-y``.
    2. Robust start: ``n0`` = normalised component-wise median of the candidates' normals,
       ``h0`` = median of ``-n0 . P`` (the distance from the camera to the plane through P
       with normal ``n0``; positive below the camera).
    3. Three refinements with tolerance ``4t, 2t, t`` (``t = inlier_tolerance``): inliers are
       valid, in-mask pixels whose normal is within ``max_angle_deg`` of the current ground
       normal ``n`` and whose height ``h_i = -n . P_i`` is within ``tol * h`` of ``h``; then
       ``n, h`` from a least-squares plane fit to the inliers (relative residuals, see
       ``_fit_plane``). The normal test keeps walls, kerbs and car sides out of the fit, the
       height test keeps out car roofs and other horizontal surfaces off the road.
    4. ``H'_c`` = median of ``h_i`` over the final inliers. It is the median height the paper
       asks for, measured along the fitted ground normal, so camera pitch and roll do not bias
       it and multiplicative depth noise averages out.

    The sample falls back (``scale = default_scale``, ``fallback = True``) when there are fewer
    than ``min_pixels`` candidates or final inliers, when the fitted ground normal is more than
    ``max_angle_deg`` from ``up`` (a wall or a slope, not a road), or when ``H'_c`` is not
    finite and positive. ``default_scale = 1.0`` means "assume the depth is already metric".

    Parameters
    ----------
    depth : torch.Tensor
        ``(B, 1, H, W)`` depth up to scale (any positive unit); invalid pixels are ignored.
    intrinsics : torch.Tensor
        ``(B, 3, 3)`` or ``(3, 3)``, pixels.
    camera_height : float or torch.Tensor
        Height of the camera above the ground in metres, scalar or ``(B,)``, > 0 (KITTI: 1.65).
    normals : torch.Tensor, optional
        ``(B, 3, H, W)`` normals facing the camera (e.g. precomputed ``depth_to_normals``);
        zero or non-finite vectors count as undefined. Default: exact normals of ``depth``.
    mask : torch.Tensor, optional
        ``(B, 1, H, W)`` bool, pixels allowed to be ground (e.g. a road segmentation).
    max_angle_deg : float
        Cone half-angle around ``up`` for ground normals, in (0, 90) degrees.
    min_pixels : int
        Minimum number of ground pixels (>= 3) for an estimate, in pixels of the depth map: each
        fitted pixel counts for the ``s * s`` it stands for (and at least 3 must be fitted).
    inlier_tolerance : float
        Relative height tolerance ``t`` of the final inliers, in (0, 1).
    default_scale : float
        Scale returned on fallback, > 0.
    max_pixels : int or None
        Most pixels fitted (>= 1), default ``GROUND_FIT_PIXELS`` = 16,384: a 768x256 map is fitted
        on every 4th row and column (12,288 pixels), ~20x faster than all 196,608. On a tilted
        plane with 1 % depth noise the two fits agree to 0.002 deg in normal and 0.1 % in
        height, far inside the estimator's own error (tested). ``None`` fits every pixel.

    Returns
    -------
    scale : torch.Tensor
        ``(B,)``, dimensionless (metres per depth unit): ``metric_depth = depth * scale``.
        Always finite and > 0.
    fallback : torch.Tensor
        ``(B,)`` bool, True where no ground estimate was made.
    estimated_height : torch.Tensor
        ``(B,)`` camera height ``H'_c`` in depth units; on fallback ``camera_height /
        default_scale``, so that ``scale == camera_height / estimated_height`` always holds
        (up to float rounding).

    Notes
    -----
    The medians select elements, and the plane fits accumulate in float64 before the float32
    result is formed, so a float32 batch gives the same bits as its samples one at a time.
    """
    depth_c = _check_depth(depth)
    height = _positive_batch_param(camera_height, depth_c.shape[0], "camera_height", depth_c.device, torch.float64)
    if not isinstance(default_scale, (int, float)) or not (math.isfinite(default_scale) and default_scale > 0):
        raise ValueError(f"default_scale: expected a finite number > 0, got {default_scale!r}")
    _, estimate, ok = ground_plane(
        depth_c, intrinsics, normals, mask, max_angle_deg, min_pixels, inlier_tolerance=inlier_tolerance,
        max_pixels=max_pixels,
    )
    scale, safe_estimate = scale_from_ground(estimate, ok, height, default_scale)
    return scale.to(depth_c.dtype), ~ok, safe_estimate.to(depth_c.dtype)


def scale_from_ground(estimate, found, camera_height, default_scale: float = 1.0):
    """``(scale, estimate)``, float64 ``(B,)``: ``camera_height / estimate`` where the ground was
    found (:func:`ground_plane`), ``default_scale`` elsewhere, with the estimate there set to
    ``camera_height / default_scale`` so that ``scale == camera_height / estimate`` always holds.
    ``camera_height`` in metres, scalar or ``(B,)``, > 0 (checked by the callers)."""
    height = torch.as_tensor(camera_height, dtype=torch.float64, device=estimate.device).expand_as(estimate)
    safe_estimate = torch.where(found, estimate, height / default_scale)
    scale = torch.where(found, height / safe_estimate, torch.full_like(height, float(default_scale)))
    return scale, safe_estimate


# --------------------------------------------------------------------------------------------
# light sources
# --------------------------------------------------------------------------------------------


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
    depth = _check_depth(metric_depth, "metric_depth")
    xy = _check_pixel_xy(pixel_xy)
    b, _, h, w = depth.shape
    if xy.shape[0] != b:
        raise ValueError(
            f"pixel_xy: expected shape ({b}, N, 2) to match metric_depth {tuple(depth.shape)}, "
            f"got {tuple(xy.shape)}"
        )
    xy = xy.to(depth.device)
    limit = _positive_batch_param(max_depth, b, "max_depth", depth.device, depth.dtype).unsqueeze(-1)
    col = torch.floor(xy[..., 0] + 0.5).clamp(0, w - 1).long()
    row = torch.floor(xy[..., 1] + 0.5).clamp(0, h - 1).long()
    scene = depth.reshape(b, h * w).gather(1, row * w + col)
    return torch.where(_valid_depth(scene), torch.minimum(scene, limit), limit.expand_as(scene))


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
    xy = _check_pixel_xy(pixel_xy)
    check_tensor(z, "z")
    b, count = xy.shape[:2]
    if z.shape != (b, count):
        raise ValueError(f"z: expected shape {(b, count)} like pixel_xy {tuple(pixel_xy.shape)}, got {tuple(z.shape)}")
    require(torch.isfinite(z).all() & (z > 0).all(), "z: expected finite light depths > 0 (metres)")
    dtype = torch.float64 if torch.float64 in (xy.dtype, z.dtype) else torch.float32
    xy, zz = xy.to(dtype), z.to(device=xy.device, dtype=dtype)
    k = _check_intrinsics(intrinsics, b, dtype, xy.device, f"pixel_xy {tuple(pixel_xy.shape)}")
    x, y = _ray_xy(xy[..., 0], xy[..., 1], k, (-1, 1))
    return torch.stack([x * zz, y * zz, zz], dim=-1)


# --------------------------------------------------------------------------------------------
# intrinsics of transformed images
# --------------------------------------------------------------------------------------------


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
