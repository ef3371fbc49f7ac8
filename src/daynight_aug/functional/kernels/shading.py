"""Re-rendered reflections of the physical lighting model fused per sample (numba).

:func:`reflections_kernel` computes, for each sample and in the order of the torch path
(``BrightnessPeak.reflections`` with ``lighting="physical"``, ``normals="exact"``), at the
shading resolution ``(h, w)``:

1. the day image area-averaged to ``(h, w)`` (``F.interpolate(mode="area")``) and made linear
   (``safe_pow(image, g_f)``), then the albedo :func:`~daynight_aug.functional.shading.albedo`
   (3x3 mean inside the image, clamped to [0, 1]);
2. the metric depth at the nearest pixels (``F.interpolate(mode="nearest")``; the row and column
   indices come from torch), back-projected with the rescaled intrinsics, and its exact normals
   (:func:`~daynight_aug.functional.geometry.depth_to_normals_and_mask`: central differences,
   one-sided next to invalid pixels and at borders, oriented toward the camera);
3. every light's reflected radiance (:func:`~daynight_aug.functional.shading.physical_reflections`);

then the sum is upsampled bilinearly to the image (``align_corners=False``) and zeroed where the
full-resolution depth is invalid. Powers go through the vectorised ``log``/``exp`` of
:mod:`.fastmath` row by row; the Fresnel power ``(1 - V.H)^5`` is multiplied out. All float32.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from ...constants import POW_FLOOR
from ..cpu import pinhole_entries, run
from . import jit
from .fastmath import power_

_TINY = np.float32(1e-12)  # shading._normalise's smallest norm
_ALBEDO_FLOOR = np.float32(POW_FLOOR)  # the torch path's safe_pow of the image
_LOBE_FLOOR = np.float32(1e-30)  # the floor of the torch path's safe_pow of the lobe


@jit(error_model="numpy")
def albedo_(image, gamma, albedo, plane, sums, row, scratch, starts, ends):
    """``albedo`` (3, h, w) of one sample's ``image`` (3, H, W): the mean over each shading
    pixel's window (adaptive average pooling's windows) to the power ``gamma``, then the 3x3
    mean inside the image (rows, then columns), clamped to [0, 1]. ``plane`` (3, h, w),
    ``sums`` (W,), ``row``, ``scratch`` (w,) and ``starts``, ``ends`` (w,) int64 are scratch."""
    channels, height, width = image.shape
    h, w = albedo.shape[1:]
    for x in range(w):
        starts[x], ends[x] = (x * width) // w, ((x + 1) * width + w - 1) // w
    for c in range(channels):
        for y in range(h):
            y0, y1 = (y * height) // h, ((y + 1) * height + h - 1) // h
            first = image[c, y0]
            for x in range(width):
                sums[x] = first[x]
            for yy in range(y0 + 1, y1):
                line = image[c, yy]
                for x in range(width):
                    sums[x] += line[x]
            for x in range(w):
                total = sums[starts[x]]
                for xx in range(starts[x] + 1, ends[x]):
                    total += sums[xx]
                row[x] = total / np.float32((y1 - y0) * (ends[x] - starts[x]))
            power_(row, gamma, _ALBEDO_FLOOR, scratch, albedo[c, y])
    three, zero, one = np.float32(3.0), np.float32(0.0), np.float32(1.0)
    for c in range(channels):
        for y in range(h):
            line, out = albedo[c, y], plane[c, y]
            for x in range(1, w - 1):
                out[x] = (line[x] + line[x - 1] + line[x + 1]) / three
            if w == 1:
                out[0] = line[0]
            else:  # the ends have one neighbour
                out[0] = (line[0] + line[1]) / np.float32(2.0)
                out[w - 1] = (line[w - 1] + line[w - 2]) / np.float32(2.0)
        for y in range(h):
            out, centre = albedo[c, y], plane[c, y]
            if h == 1:
                for x in range(w):
                    out[x] = min(max(centre[x], zero), one)
                continue
            above, below = plane[c, max(y - 1, 0)], plane[c, min(y + 1, h - 1)]
            if y == 0:
                for x in range(w):
                    out[x] = min(max((centre[x] + below[x]) / np.float32(2.0), zero), one)
            elif y == h - 1:
                for x in range(w):
                    out[x] = min(max((centre[x] + above[x]) / np.float32(2.0), zero), one)
            else:
                for x in range(w):
                    out[x] = min(max((centre[x] + above[x] + below[x]) / three, zero), one)


@jit(error_model="numpy")
def points_and_normals_(depth, rows, cols, k, points, has, normals, valid):
    """Points of ``depth`` (H, W) at the ``rows`` x ``cols`` pixels (0 where invalid), exact
    normals facing the camera (0 where undefined) and where defined (1.0 / 0.0).

    ``points`` (3, h + 2, w + 2) and ``has`` (h + 2, w + 2) (the valid depth, 1.0 / 0.0) carry a
    border of invalid pixels, so that every pixel has all four neighbours and one-sided
    differences need no branch; ``normals`` (3, h, w), ``valid`` (h, w). ``k`` = (fx, skew, cx,
    fy, cy) float32, in pixels of the (h, w) grid."""
    fx, skew, cx, fy, cy = k[0], k[1], k[2], k[3], k[4]
    h, w = valid.shape
    zero, one = np.float32(0.0), np.float32(1.0)
    points[:] = 0.0
    has[:] = 0.0
    for y in range(h):
        ray_y = (np.float32(y) - cy) / fy
        source = depth[rows[y]]
        for x in range(w):
            d = source[cols[x]]
            ok = d > 0 and d < np.inf  # finite and positive (False for NaN)
            has[y + 1, x + 1] = one if ok else zero
            d = d if ok else zero
            points[0, y + 1, x + 1] = d * ((np.float32(x) - cx - skew * ray_y) / fx)
            points[1, y + 1, x + 1] = d * ray_y
            points[2, y + 1, x + 1] = d
    for y in range(1, h + 1):  # row slices (C layout) and no division checks: LLVM vectorises
        hc, hu, hd = has[y], has[y - 1], has[y + 1]
        xc, xu, xd = points[0, y], points[0, y - 1], points[0, y + 1]
        yc, yu, yd = points[1, y], points[1, y - 1], points[1, y + 1]
        zc, zu, zd = points[2, y], points[2, y - 1], points[2, y + 1]
        out_x, out_y, out_z, out_valid = normals[0, y - 1], normals[1, y - 1], normals[2, y - 1], valid[y - 1]
        for x in range(1, w + 1):
            centre = hc[x]
            left, right = centre * hc[x - 1], centre * hc[x + 1]
            up, down = centre * hu[x], centre * hd[x]
            across, along = max(left + right, one), max(up + down, one)
            ux = ((xc[x] - xc[x - 1]) * left + (xc[x + 1] - xc[x]) * right) / across
            uy = ((yc[x] - yc[x - 1]) * left + (yc[x + 1] - yc[x]) * right) / across
            uz = ((zc[x] - zc[x - 1]) * left + (zc[x + 1] - zc[x]) * right) / across
            vx = ((xc[x] - xu[x]) * up + (xd[x] - xc[x]) * down) / along
            vy = ((yc[x] - yu[x]) * up + (yd[x] - yc[x]) * down) / along
            vz = ((zc[x] - zu[x]) * up + (zd[x] - zc[x]) * down) / along
            n0 = uy * vz - uz * vy
            n1 = uz * vx - ux * vz
            n2 = ux * vy - uy * vx
            # du x dv points away from the camera on a fronto-parallel wall: orient by sign
            sign = -one if n0 * xc[x] + n1 * yc[x] + n2 * zc[x] > 0 else one
            squared = n0 * n0 + n1 * n1 + n2 * n2
            ok = (left + right > 0) & (up + down > 0) & (squared > 0) & (squared < np.inf)
            norm = math.sqrt(squared if ok else one)
            out_x[x - 1] = sign * n0 / norm if ok else zero
            out_y[x - 1] = sign * n1 / norm if ok else zero
            out_z[x - 1] = sign * n2 / norm if ok else zero
            out_valid[x - 1] = one if ok else zero


@jit(error_model="numpy")
def shade_(points, normals, valid, albedo, position, rgb, intensity, shininess, f0, min_distance, shaded, buffers):
    """``shaded`` (3, h, w) = sum over lights of the physical model's radiance, times ``valid``;
    ``position``, ``rgb`` (N, 3), ``intensity`` (N,) of one sample, ``points`` with the border of
    :func:`points_and_normals_`, ``buffers`` (8, w) scratch."""
    h, w = valid.shape
    lobe_norm = (shininess + np.float32(8.0)) / np.float32(8.0)
    zero, one = np.float32(0.0), np.float32(1.0)
    view_x, view_y, view_z, irradiance = buffers[0], buffers[1], buffers[2], buffers[3]  # rows: C layout
    fresnel, base, lobe, scratch = buffers[4], buffers[5], buffers[6], buffers[7]
    shaded[:] = 0.0
    for y in range(h):
        px, py, pz = points[0, y + 1, 1 : w + 1], points[1, y + 1, 1 : w + 1], points[2, y + 1, 1 : w + 1]
        nx, ny, nz = normals[0, y], normals[1, y], normals[2, y]
        for x in range(w):
            norm = max(math.sqrt(px[x] * px[x] + py[x] * py[x] + pz[x] * pz[x]), _TINY)
            view_x[x], view_y[x], view_z[x] = -px[x] / norm, -py[x] / norm, -pz[x] / norm
        for i in range(position.shape[0]):
            if intensity[i] == 0:  # an empty slot or a sample without reflections adds 0
                continue
            for x in range(w):
                lx, ly, lz = position[i, 0] - px[x], position[i, 1] - py[x], position[i, 2] - pz[x]
                r = math.sqrt(lx * lx + ly * ly + lz * lz)
                lx, ly, lz = lx / max(r, _TINY), ly / max(r, _TINY), lz / max(r, _TINY)
                distance = max(r, min_distance)
                n_dot_l = nx[x] * lx + ny[x] * ly + nz[x] * lz
                irradiance[x] = max(n_dot_l, zero) * intensity[i] / (distance * distance) * valid[y, x]
                hx, hy, hz = lx + view_x[x], ly + view_y[x], lz + view_z[x]
                half = max(math.sqrt(hx * hx + hy * hy + hz * hz), _TINY)
                hx, hy, hz = hx / half, hy / half, hz / half
                v_dot_h = min(max(view_x[x] * hx + view_y[x] * hy + view_z[x] * hz, zero), one)
                grazing = max(one - v_dot_h, _LOBE_FLOOR)
                squared = grazing * grazing
                fresnel[x] = f0 + (one - f0) * (squared * squared * grazing)
                base[x] = max(nx[x] * hx + ny[x] * hy + nz[x] * hz, _LOBE_FLOOR)
            power_(base, shininess, _LOBE_FLOOR, scratch, lobe)
            for c in range(3):
                out, rho, colour = shaded[c, y], albedo[c, y], rgb[i, c]
                for x in range(w):
                    out[x] += colour * irradiance[x] * ((one - f0) * rho[x] + fresnel[x] * (lobe_norm * lobe[x]))


@jit(error_model="numpy")
def _interpolate_rows(shaded, source, x0, x1, wx, target):
    """``target`` (3, W) = row ``source`` of ``shaded`` (3, h, w) interpolated along x."""
    one = np.float32(1.0)
    for c in range(target.shape[0]):
        line, out = shaded[c, source], target[c]
        for x in range(target.shape[1]):
            out[x] = (one - wx[x]) * line[x0[x]] + wx[x] * line[x1[x]]


@jit(error_model="numpy")
def _copy_rows(source, target):
    """``target[:] = source`` for (3, W) rows (a loop: numba compiles it faster than a slice)."""
    for c in range(target.shape[0]):
        for x in range(target.shape[1]):
            target[c, x] = source[c, x]


@jit(error_model="numpy")
def upsample_masked_(shaded, depth, out, columns):
    """``out`` (H, W, 3), channels last, plus ``shaded`` (3, h, w) upsampled bilinearly
    (``align_corners=False``), 0 where ``depth`` (H, W) is invalid; ``columns`` (2, 3, W)
    scratch: the two source rows interpolated along x."""
    _, h, w = shaded.shape
    height, width, channels = out.shape
    scale_y, scale_x = np.float32(h / height), np.float32(w / width)
    zero, one, half = np.float32(0.0), np.float32(1.0), np.float32(0.5)
    x0 = np.empty(width, np.int64)
    x1 = np.empty(width, np.int64)
    wx = np.empty(width, np.float32)
    for x in range(width):
        sx = max((np.float32(x) + half) * scale_x - half, zero)
        x0[x] = min(int(sx), w - 1)
        x1[x] = min(x0[x] + 1, w - 1)
        wx[x] = sx - np.float32(x0[x])
    held_top, held_bottom = -1, -1  # the source rows in columns[0] and columns[1]
    for y in range(height):
        sy = max((np.float32(y) + half) * scale_y - half, zero)
        y0 = min(int(sy), h - 1)
        y1 = min(y0 + 1, h - 1)
        wy = sy - np.float32(y0)
        if held_top != y0:
            if held_bottom == y0:  # moving down one source row: reuse it
                _copy_rows(columns[1], columns[0])
            else:
                _interpolate_rows(shaded, y0, x0, x1, wx, columns[0])
            held_top = y0
        if held_bottom != y1:
            _interpolate_rows(shaded, y1, x0, x1, wx, columns[1])
            held_bottom = y1
        mask, target = depth[y], out[y].reshape(-1)
        top_r, top_g, top_b = columns[0, 0], columns[0, 1], columns[0, 2]
        bottom_r, bottom_g, bottom_b = columns[1, 0], columns[1, 1], columns[1, 2]
        for x in range(width):  # the three channels of a pixel side by side
            keep = mask[x] > 0 and mask[x] < np.inf
            red = (one - wy) * top_r[x] + wy * bottom_r[x]
            green = (one - wy) * top_g[x] + wy * bottom_g[x]
            blue = (one - wy) * top_b[x] + wy * bottom_b[x]
            target[3 * x] += red if keep else zero
            target[3 * x + 1] += green if keep else zero
            target[3 * x + 2] += blue if keep else zero


@jit(error_model="numpy")
def reflections_kernel(image, depth, rows, cols, k, gamma, position, rgb, intensity, shininess, f0, min_distance, out):
    """The module's chain for a batch: ``image`` (B, 3, H, W), ``depth`` (B, H, W) metric,
    ``rows`` (h,) and ``cols`` (w,) int64 nearest-pixel indices, ``k`` (B, 5) shading-grid
    intrinsics (fx, skew, cx, fy, cy), ``gamma`` (B,), ``position`` and ``rgb`` (B, N, 3),
    ``intensity`` (B, N); adds the reflections to ``out`` (B, H, W, 3), channels last (the
    layout of the placed lights they are added to)."""
    batch, channels, height, width = image.shape
    h, w = rows.size, cols.size
    plane = np.empty((3, h, w), np.float32)
    albedo = np.empty((3, h, w), np.float32)
    points = np.empty((3, h + 2, w + 2), np.float32)
    has = np.empty((h + 2, w + 2), np.float32)
    normals = np.empty((3, h, w), np.float32)
    valid = np.empty((h, w), np.float32)
    shaded = np.empty((3, h, w), np.float32)
    sums = np.empty(width, np.float32)
    buffers = np.empty((8, w), np.float32)
    starts, ends = np.empty(w, np.int64), np.empty(w, np.int64)
    columns = np.empty((2, channels, width), np.float32)
    for b in range(batch):
        albedo_(image[b], gamma[b], albedo, plane, sums, buffers[0], buffers[1], starts, ends)
        points_and_normals_(depth[b], rows, cols, k[b], points, has, normals, valid)
        shade_(points, normals, valid, albedo, position[b], rgb[b], intensity[b], shininess, f0, min_distance, shaded, buffers)
        upsample_masked_(shaded, depth[b], out[b], columns)


def nearest_index(size: int, new_size: int) -> torch.Tensor:
    """The source index of each of ``new_size`` outputs in ``F.interpolate(mode="nearest")``."""
    grid = torch.arange(size, dtype=torch.float32).view(1, 1, size)
    return F.interpolate(grid, size=new_size, mode="nearest").view(new_size).long()


def fused_reflections(
    image: torch.Tensor, metric_depth: torch.Tensor, intrinsics: torch.Tensor, size, gamma: torch.Tensor,
    light_position: torch.Tensor, light_rgb: torch.Tensor, light_intensity: torch.Tensor,
    shininess: float, specular_f0: float, min_distance: float, add_to: torch.Tensor | None = None,
) -> torch.Tensor | None:
    """:func:`reflections_kernel` on CPU float32 tensors; None if the kernel failed.

    ``image`` (B, 3, H, W) sRGB, ``metric_depth`` (B, 1, H, W) metres, ``intrinsics`` (B, 3, 3)
    in pixels of the ``size`` = (h, w) shading grid, ``gamma`` (B,) the compositing gamma,
    ``light_position`` (B, N, 3) metres, ``light_rgb`` (B, N, 3), ``light_intensity`` (B, N)
    white level x m^2 (0: no light). Returns (B, 3, H, W) linear radiance in
    ``torch.channels_last`` memory format (the placed lights' format). ``add_to``: a float32
    (B, 3, H, W) ``torch.channels_last`` tensor the reflections are added to in place (the
    placed lights: no separate sum) and which is returned. A kernel fails (None) as it compiles
    or allocates its buffers, before any write: ``add_to`` is then unchanged.
    """
    height, width = image.shape[-2:]
    out = torch.zeros_like(image, memory_format=torch.channels_last) if add_to is None else add_to
    if not out.is_contiguous(memory_format=torch.channels_last) or out.shape != image.shape:
        raise ValueError(f"add_to: expected a channels_last tensor of shape {tuple(image.shape)}")

    def array(t):
        return t.float().contiguous().numpy()

    done = run(
        reflections_kernel, array(image), array(metric_depth[:, 0]), nearest_index(height, size[0]).numpy(),
        nearest_index(width, size[1]).numpy(), pinhole_entries(intrinsics), array(gamma), array(light_position), array(light_rgb),
        array(light_intensity), np.float32(shininess), np.float32(specular_f0), np.float32(min_distance),
        out.permute(0, 2, 3, 1).numpy(),
    )
    return out if done else None
