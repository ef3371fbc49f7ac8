"""Re-rendered reflections of the physical lighting model fused per sample (numba).

:func:`reflections_kernel` computes, for each sample and in the order of the torch path
(:func:`~daynight_aug.functional.shading.reflections` with ``lighting="physical"``,
``normals="exact"``):

1. at the shading resolution ``(h, w)``: the metric depth at the nearest pixels
   (``F.interpolate(mode="nearest")``; the row and column indices are given), back-projected
   with the rescaled intrinsics, and its exact normals
   (:func:`~daynight_aug.functional.geometry.depth_to_normals_and_mask`: central differences,
   one-sided next to invalid pixels and at borders, oriented toward the camera);
2. every light's diffuse irradiance and specular radiance, summed over lights
   (:func:`~daynight_aug.functional.shading.physical_irradiance`);
3. both upsampled bilinearly to the image (``align_corners=False``), the diffuse part times the
   full-resolution linear albedo (``clamp(max(image, POW_FLOOR) ** g_f, 0, 1)`` per pixel), plus the
   specular part, zeroed where the full-resolution depth is invalid.

Powers go through the vectorised ``log``/``exp`` of :mod:`.fastmath` row by row; the Fresnel
power ``(1 - V.H)^5`` is multiplied out. All float32. Only numpy, numba and
:mod:`daynight_aug.constants`: :func:`daynight_aug.functional.cpu.reflections` hands it tensors.
"""

from __future__ import annotations

import math

import numpy as np

from ...constants import POW_FLOOR
from . import jit
from .fastmath import power_

_TINY = np.float32(1e-12)  # shading._normalise's smallest norm
_ALBEDO_FLOOR = np.float32(POW_FLOOR)  # the torch path's safe_pow of the image
_LOBE_FLOOR = np.float32(1e-30)  # the floor of the torch path's safe_pow of the lobe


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
def shade_(points, normals, valid, position, rgb, intensity, shininess, f0, min_distance, shaded, buffers):
    """``shaded`` (6, h, w): the diffuse irradiance times ``1 - f0`` (0-2) and the specular
    radiance (3-5) summed over lights, times ``valid``; ``position``, ``rgb`` (N, 3),
    ``intensity`` (N,) of one sample, ``points`` with the border of :func:`points_and_normals_`,
    ``buffers`` (8, w) scratch."""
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
                diffuse, specular, colour = shaded[c, y], shaded[3 + c, y], rgb[i, c]
                for x in range(w):
                    received = colour * irradiance[x]
                    diffuse[x] += received * (one - f0)
                    specular[x] += received * (fresnel[x] * (lobe_norm * lobe[x]))


@jit(error_model="numpy")
def _interpolate_rows(shaded, source, x0, x1, wx, target):
    """``target`` (C, W) = row ``source`` of ``shaded`` (C, h, w) interpolated along x."""
    one = np.float32(1.0)
    for c in range(target.shape[0]):
        line, out = shaded[c, source], target[c]
        for x in range(target.shape[1]):
            out[x] = (one - wx[x]) * line[x0[x]] + wx[x] * line[x1[x]]


@jit(error_model="numpy")
def _copy_rows(source, target):
    """``target[:] = source`` for (C, W) rows (a loop: numba compiles it faster than a slice)."""
    for c in range(target.shape[0]):
        for x in range(target.shape[1]):
            target[c, x] = source[c, x]


@jit(error_model="numpy")
def upsample_masked_(shaded, image, gamma, depth, out, columns, albedo, scratch):
    """``out`` (H, W, 3), channels last, plus the reflections of one sample: ``shaded`` (6, h, w)
    of :func:`shade_` upsampled bilinearly (``align_corners=False``), its diffuse part times the
    albedo ``clamp(max(image, POW_FLOOR) ** gamma, 0, 1)`` of ``image`` (3, H, W) sRGB, plus its
    specular part; 0 where ``depth`` (H, W) is invalid. Scratch: ``columns`` (2, 6, W), the two
    source rows interpolated along x; ``albedo`` (3, W) and ``scratch`` (W,)."""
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
        for c in range(channels):
            power_(image[c, y], gamma, _ALBEDO_FLOOR, scratch, albedo[c])
        mask, target = depth[y], out[y].reshape(-1)
        top, bottom = columns[0], columns[1]
        for x in range(width):  # the three channels of a pixel side by side
            keep = mask[x] > 0 and mask[x] < np.inf
            for c in range(3):
                rho = min(max(albedo[c, x], zero), one)
                diffuse = (one - wy) * top[c, x] + wy * bottom[c, x]
                specular = (one - wy) * top[3 + c, x] + wy * bottom[3 + c, x]
                target[3 * x + c] += diffuse * rho + specular if keep else zero


@jit(error_model="numpy")
def reflections_kernel(image, depth, rows, cols, k, gamma, position, rgb, intensity, shininess, f0, min_distance, out):
    """The module's chain for a batch: ``image`` (B, 3, H, W) sRGB, ``depth`` (B, H, W) metric,
    ``rows`` (h,) and ``cols`` (w,) int64 nearest-pixel indices, ``k`` (B, 5) shading-grid
    intrinsics (fx, skew, cx, fy, cy), ``gamma`` (B,) the albedo's power, ``position`` and ``rgb`` (B, N, 3), ``intensity`` (B, N); adds the reflections to
    ``out`` (B, H, W, 3), channels last (the layout of the placed lights they are added to)."""
    batch, channels, height, width = image.shape
    h, w = rows.size, cols.size
    points = np.empty((3, h + 2, w + 2), np.float32)
    has = np.empty((h + 2, w + 2), np.float32)
    normals = np.empty((3, h, w), np.float32)
    valid = np.empty((h, w), np.float32)
    shaded = np.empty((6, h, w), np.float32)
    buffers = np.empty((8, w), np.float32)
    columns = np.empty((2, 6, width), np.float32)
    albedo = np.empty((channels, width), np.float32)
    scratch = np.empty(width, np.float32)
    for b in range(batch):
        if not (intensity[b] != 0).any():  # no light reflects here: adds 0 everywhere
            continue
        points_and_normals_(depth[b], rows, cols, k[b], points, has, normals, valid)
        shade_(points, normals, valid, position[b], rgb[b], intensity[b], shininess, f0, min_distance, shaded, buffers)
        upsample_masked_(shaded, image[b], gamma[b], depth[b], out[b], columns, albedo, scratch)
