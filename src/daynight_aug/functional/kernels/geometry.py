"""The ground fit's subsampled exact normals in one loop, and its masked medians (numba).

:func:`stencil_normals` is ``geometry._sampled_normals`` for float32 depth: at every ``step``-th
row and column (from ``(step - 1) // 2``) the exact normal of the full-resolution map, from the
pixel and its four immediate neighbours (central differences, one-sided next to invalid pixels
and at the borders, oriented toward the camera), with the torch path's operations in its order.
:func:`masked_median` is ``geometry._masked_median`` (``torch.nanmedian``'s lower median) by
selection over the masked values of each row: the same element, 2-3x faster.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from . import jit, run


@jit(error_model="numpy")
def _row_points(depth, fx, skew, cx, fy, cy, row, start, step, out):
    """``out`` (4, C) = (X, Y, Z, 1.0) of the pixels ``(row, start + j step)`` of ``depth``
    (H, W) where the depth is valid, else (0, 0, 0, 0.0) (also outside the map)."""
    h, w = depth.shape
    zero, one = np.float32(0.0), np.float32(1.0)
    y = (np.float32(row) - cy) / fy
    inside = 0 <= row < h
    for j in range(out.shape[1]):
        col = start + j * step
        d = depth[row, col] if inside and 0 <= col < w else zero
        ok = d > 0 and d < np.inf  # finite and positive (False for NaN)
        d = d if ok else zero
        out[0, j] = d * ((np.float32(col) - cx - skew * y) / fx)
        out[1, j] = d * y
        out[2, j] = d
        out[3, j] = one if ok else zero


@jit(error_model="numpy")
def stencil_normals_(depth, k, step, normals, valid):
    """``normals`` (B, 3, R, C) and ``valid`` (B, R, C) of ``depth`` (B, H, W) float32 at the
    sampled pixels; ``k`` (B, 5) = (fx, skew, cx, fy, cy) in pixels of the map."""
    batch, rows, cols = valid.shape
    offset = (step - 1) // 2
    zero, one = np.float32(0.0), np.float32(1.0)
    # the stencil's points along a sampled row: centre, left, right, above, below
    stencil = np.empty((5, 4, cols), np.float32)
    c, l, r, u, d = stencil[0], stencil[1], stencil[2], stencil[3], stencil[4]
    for b in range(batch):
        plane = depth[b]
        fx, skew, cx, fy, cy = k[b, 0], k[b, 1], k[b, 2], k[b, 3], k[b, 4]
        for i in range(rows):
            row = offset + i * step
            _row_points(plane, fx, skew, cx, fy, cy, row, offset, step, c)
            _row_points(plane, fx, skew, cx, fy, cy, row, offset - 1, step, l)
            _row_points(plane, fx, skew, cx, fy, cy, row, offset + 1, step, r)
            _row_points(plane, fx, skew, cx, fy, cy, row - 1, offset, step, u)
            _row_points(plane, fx, skew, cx, fy, cy, row + 1, offset, step, d)
            out_x, out_y, out_z, out_valid = normals[b, 0, i], normals[b, 1, i], normals[b, 2, i], valid[b, i]
            for j in range(cols):
                centre = c[3, j]
                left, right, up, down = centre * l[3, j], centre * r[3, j], centre * u[3, j], centre * d[3, j]
                across, along = max(left + right, one), max(up + down, one)
                ux = ((c[0, j] - l[0, j]) * left + (r[0, j] - c[0, j]) * right) / across
                uy = ((c[1, j] - l[1, j]) * left + (r[1, j] - c[1, j]) * right) / across
                uz = ((c[2, j] - l[2, j]) * left + (r[2, j] - c[2, j]) * right) / across
                vx = ((c[0, j] - u[0, j]) * up + (d[0, j] - c[0, j]) * down) / along
                vy = ((c[1, j] - u[1, j]) * up + (d[1, j] - c[1, j]) * down) / along
                vz = ((c[2, j] - u[2, j]) * up + (d[2, j] - c[2, j]) * down) / along
                n0 = uy * vz - uz * vy
                n1 = uz * vx - ux * vz
                n2 = ux * vy - uy * vx
                # du x dv points away from the camera on a fronto-parallel wall: orient by sign
                sign = -one if n0 * c[0, j] + n1 * c[1, j] + n2 * c[2, j] > 0 else one
                squared = n0 * n0 + n1 * n1 + n2 * n2
                ok = (left + right > 0) & (up + down > 0) & (squared > 0) & (squared < np.inf)
                norm = math.sqrt(squared if ok else one)
                out_x[j] = sign * n0 / norm if ok else zero
                out_y[j] = sign * n1 / norm if ok else zero
                out_z[j] = sign * n2 / norm if ok else zero
                out_valid[j] = ok


def pinhole_entries(intrinsics: torch.Tensor) -> np.ndarray:
    """``(B, 5)`` float32 ``(fx, skew, cx, fy, cy)`` of upper-triangular ``(B, 3, 3)`` matrices."""
    k = intrinsics.float()
    return torch.stack([k[:, 0, 0], k[:, 0, 1], k[:, 0, 2], k[:, 1, 1], k[:, 1, 2]], 1).contiguous().numpy()


def stencil_normals(depth: torch.Tensor, k: torch.Tensor, step: int):
    """:func:`stencil_normals_` on CPU float32 ``depth`` (B, 1, H, W) and ``k`` (B, 3, 3):
    ``(normals (B, 3, R, C), valid (B, 1, R, C))``, or None if the kernel failed."""
    b, _, h, w = depth.shape
    rows, cols = -(-(h - (step - 1) // 2) // step), -(-(w - (step - 1) // 2) // step)
    normals = torch.empty(b, 3, rows, cols)
    valid = torch.empty(b, 1, rows, cols, dtype=torch.bool)
    done = run(stencil_normals_, depth[:, 0].contiguous().numpy(), pinhole_entries(k), step, normals.numpy(), valid[:, 0].numpy())
    return (normals, valid) if done else None


@jit
def _select(values, n, k):
    """The ``k``-th smallest of ``values[:n]`` (0-based), reordering them (Hoare's quickselect)."""
    low, high = 0, n - 1
    while low < high:
        pivot = values[(low + high) // 2]
        i, j = low, high
        while i <= j:
            while values[i] < pivot:
                i += 1
            while values[j] > pivot:
                j -= 1
            if i <= j:
                values[i], values[j] = values[j], values[i]
                i += 1
                j -= 1
        if k <= j:
            high = j
        elif k >= i:
            low = i
        else:
            return values[k]
    return values[k]


@jit
def masked_median_(values, mask, out):
    """``out[b]`` = the lower median of the non-NaN ``values[b]`` where ``mask[b]`` (the element
    ``(n - 1) // 2`` of their sorted list), NaN where there are none; ``values`` (B, M) float."""
    chosen = np.empty(values.shape[1], values.dtype)
    for b in range(values.shape[0]):
        n = 0
        for i in range(values.shape[1]):
            if mask[b, i] and not np.isnan(values[b, i]):
                chosen[n] = values[b, i]
                n += 1
        out[b] = np.nan if n == 0 else _select(chosen, n, (n - 1) // 2)


def masked_median(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor | None:
    """:func:`masked_median_` on CPU ``values`` (B, M) and bool ``mask`` (B, M): ``(B,)`` in the
    dtype of ``values``, or None if the kernel failed."""
    out = torch.empty(values.shape[0], dtype=values.dtype)
    done = run(masked_median_, values.contiguous().numpy(), mask.contiguous().numpy(), out.numpy())
    return out if done else None
