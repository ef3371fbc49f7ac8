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
def _point(depth, fx, skew, cx, fy, cy, row, col):
    """``(X, Y, Z, 1.0)`` of pixel (row, col) of ``depth`` (H, W) where its depth is valid, else
    ``(0, 0, 0, 0.0)`` (also outside the map)."""
    h, w = depth.shape
    d = depth[row, col] if 0 <= row < h and 0 <= col < w else np.float32(0.0)
    ok = d > 0 and d < np.inf  # finite and positive (False for NaN)
    d = d if ok else np.float32(0.0)
    y = (np.float32(row) - cy) / fy
    return d * ((np.float32(col) - cx - skew * y) / fx), d * y, d, np.float32(1.0) if ok else np.float32(0.0)


@jit(error_model="numpy")
def _derivative(centre, before, after, weight_before, weight_after):
    """``geometry._difference`` at one pixel from its neighbours' coordinates and weights."""
    return ((centre - before) * weight_before + (after - centre) * weight_after) / max(weight_before + weight_after, np.float32(1.0))


@jit(error_model="numpy")
def stencil_normals_(depth, k, step, normals, valid):
    """``normals`` (B, 3, R, C) and ``valid`` (B, R, C) of ``depth`` (B, H, W) float32 at the
    sampled pixels; ``k`` (B, 5) = (fx, skew, cx, fy, cy) in pixels of the map."""
    batch, rows, cols = valid.shape
    offset = (step - 1) // 2
    zero, one = np.float32(0.0), np.float32(1.0)
    for b in range(batch):
        plane = depth[b]
        fx, skew, cx, fy, cy = k[b, 0], k[b, 1], k[b, 2], k[b, 3], k[b, 4]
        for i in range(rows):
            row = offset + i * step
            for j in range(cols):
                col = offset + j * step
                x, y, z, centre = _point(plane, fx, skew, cx, fy, cy, row, col)
                xl, yl, zl, left = _point(plane, fx, skew, cx, fy, cy, row, col - 1)
                xr, yr, zr, right = _point(plane, fx, skew, cx, fy, cy, row, col + 1)
                xu, yu, zu, up = _point(plane, fx, skew, cx, fy, cy, row - 1, col)
                xd, yd, zd, down = _point(plane, fx, skew, cx, fy, cy, row + 1, col)
                left, right, up, down = centre * left, centre * right, centre * up, centre * down
                ux, uy, uz = _derivative(x, xl, xr, left, right), _derivative(y, yl, yr, left, right), _derivative(z, zl, zr, left, right)
                vx, vy, vz = _derivative(x, xu, xd, up, down), _derivative(y, yu, yd, up, down), _derivative(z, zu, zd, up, down)
                n0 = uy * vz - uz * vy
                n1 = uz * vx - ux * vz
                n2 = ux * vy - uy * vx
                if n0 * x + n1 * y + n2 * z > 0:  # orient toward the camera
                    n0, n1, n2 = -n0, -n1, -n2
                squared = n0 * n0 + n1 * n1 + n2 * n2
                ok = left + right > 0 and up + down > 0 and squared > 0 and squared < np.inf
                norm = math.sqrt(squared) if ok else one
                normals[b, 0, i, j] = n0 / norm if ok else zero
                normals[b, 1, i, j] = n1 / norm if ok else zero
                normals[b, 2, i, j] = n2 / norm if ok else zero
                valid[b, i, j] = ok


def stencil_normals(depth: torch.Tensor, k: torch.Tensor, step: int):
    """:func:`stencil_normals_` on CPU float32 ``depth`` (B, 1, H, W) and ``k`` (B, 3, 3):
    ``(normals (B, 3, R, C), valid (B, 1, R, C))``, or None if the kernel failed."""
    b, _, h, w = depth.shape
    rows, cols = -(-(h - (step - 1) // 2) // step), -(-(w - (step - 1) // 2) // step)
    entries = torch.stack([k[:, 0, 0], k[:, 0, 1], k[:, 0, 2], k[:, 1, 1], k[:, 1, 2]], 1).float().contiguous()
    normals = torch.empty(b, 3, rows, cols)
    valid = torch.empty(b, 1, rows, cols, dtype=torch.bool)
    done = run(stencil_normals_, depth[:, 0].contiguous().numpy(), entries.numpy(), step, normals.numpy(), valid[:, 0].numpy())
    return (normals, valid) if done else None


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
        out[b] = np.nan if n == 0 else np.partition(chosen[:n], (n - 1) // 2)[(n - 1) // 2]


def masked_median(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor | None:
    """:func:`masked_median_` on CPU ``values`` (B, M) and bool ``mask`` (B, M): ``(B,)`` in the
    dtype of ``values``, or None if the kernel failed."""
    out = torch.empty(values.shape[0], dtype=values.dtype)
    done = run(masked_median_, values.contiguous().numpy(), mask.contiguous().numpy(), out.numpy())
    return out if done else None
