"""The ground plane of a depth map, and the metric scale it gives (paper Sec. 3.3 "Re-rendering").

Metric scale from the camera height: fit the ground (normals near "up", below the camera), take
its height ``H'_c`` in the unscaled cloud, and scale the depth by ``H_c / H'_c`` (KITTI
``H_c = 1.65`` m). Conventions: those of :mod:`daynight_aug.functional.geometry`.
"""

from __future__ import annotations

import math

import torch

from .. import portable_math
from .._checks import check_tensor
from . import cpu
from .camera import DEFAULT_CAMERA_HEIGHT, check_depth, check_intrinsics, compute_dtype, positive_batch_param, ray_xy, valid_depth
from .geometry import depth_to_normals_and_mask, facing_normals, mean_step, normalise

__all__ = ["GROUND_FIT_PIXELS", "ground_plane", "ground_scale", "scale_from_ground"]


# Default of ground_plane's max_pixels: fitting every 4th row and column of a 768x256 map
# (12,288 pixels) takes 2-3 ms on one thread (CPU kernels on) instead of ~57 ms, and agrees with
# the full fit (tests/test_geometry.py).
GROUND_FIT_PIXELS = 2**14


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
    valid = valid_depth(d)
    d = torch.where(valid, d, torch.zeros((), dtype=d.dtype, device=d.device))
    x, y = ray_xy(cols.to(k.dtype), rows.to(k.dtype), k, (-1,) + (1,) * (d.ndim - 1))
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
        return mean_step(*steps, ok_before, ok_after)

    du, ok_u = derivative(1, 2)
    dv, ok_v = derivative(3, 4)
    return facing_normals(du, dv, centre, ok_u & ok_v)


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
    check_input: bool = True,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The ground plane seen in a depth map: its normal, the camera's height above it, and
    whether it was found (the estimator of :func:`ground_scale`, which documents it).

    Parameters are those of :func:`ground_scale`, without the camera height; with
    ``check_input=False`` the caller has checked ``depth`` and ``intrinsics`` (a
    :class:`~daynight_aug.scene.Scene`'s, ``(B, 3, 3)`` on the depth's device): their values are
    not checked again.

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
    depth_c = check_depth(depth) if check_input else depth.to(compute_dtype(depth.dtype))
    b, _, hh, ww = depth_c.shape
    out_dtype, device = depth_c.dtype, depth_c.device
    if check_input:
        k = check_intrinsics(intrinsics, b, torch.float64, device, f"depth {tuple(depth_c.shape)}")
    else:
        k = intrinsics.to(device=device, dtype=torch.float64)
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
        normals_c, has_normal = normalise(_subsample(normals, step).to(device=device, dtype=out_dtype), torch.ones_like(allowed))

    cos_max = float(portable_math.cos_sin(math.radians(max_angle_deg))[0])  # libm's cos differs by CPU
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
    camera_height: float | torch.Tensor = DEFAULT_CAMERA_HEIGHT,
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
    depth_c = check_depth(depth)
    height = positive_batch_param(camera_height, depth_c.shape[0], "camera_height", depth_c.device, torch.float64)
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
