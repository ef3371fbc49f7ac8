"""The ground fit's subsampled exact normals, masked medians and plane refinement (numba).

:func:`stencil_normals` is ``ground._sampled_normals`` for float32 depth: at every ``step``-th
row and column (from ``(step - 1) // 2``) the exact normal of the full-resolution map, from the
pixel and its four immediate neighbours (central differences, one-sided next to invalid pixels
and at the borders, oriented toward the camera), with the torch path's operations in its order.
:func:`masked_median_` is ``ground._masked_median`` (``torch.nanmedian``'s lower median) by
selection over the masked values of each row: the same element, 2-3x faster.
:func:`fit_ground` is the rest of ``ground.ground_plane``'s fit in one call: the sampled
points, the candidates, the robust start by those medians, and :func:`refine_plane_`
(``ground._refine_plane``: inliers, least-squares plane, three times, then the median height)
in one pass per refinement; float64, agreeing with the torch path to rounding (its sums, norms
and the 3x3 solve round differently).
"""

from __future__ import annotations

import math

import numpy as np

from . import jit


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


@jit(error_model="numpy")
def _solve3(a, b):
    """Solve the 3x3 system ``a x = b`` in place by Gaussian elimination with partial pivoting;
    returns False (``x`` meaningless) where a pivot is 0 or not finite. ``b`` becomes ``x``."""
    for col in range(3):
        pivot = col
        for row in range(col + 1, 3):
            if abs(a[row, col]) > abs(a[pivot, col]):
                pivot = row
        if not (abs(a[pivot, col]) > 0 and abs(a[pivot, col]) < np.inf):
            return False
        for j in range(3):
            a[col, j], a[pivot, j] = a[pivot, j], a[col, j]
        b[col], b[pivot] = b[pivot], b[col]
        for row in range(col + 1, 3):
            factor = a[row, col] / a[col, col]
            for j in range(col, 3):
                a[row, j] -= factor * a[col, j]
            b[row] -= factor * b[col]
    for row in range(2, -1, -1):
        total = b[row]
        for j in range(row + 1, 3):
            total -= a[row, j] * b[j]
        b[row] = total / a[row, row]
    return True


@jit(error_model="numpy")
def refine_plane_(points, normals, usable, start_n, start_h, cos_max, tolerances, final, out_n, out_h, out_estimate, out_count):
    """Per sample: for each relative tolerance in ``tolerances``, the inliers (``usable``, normal
    within the cone ``cos_max`` of ``n``, height ``-n.P`` within ``tol * h`` of ``h``) and the plane
    ``a . P = 1`` fitted to them by least squares (``n = -a / |a|``, ``h = 1 / |a|``, NaN where
    degenerate); then the inliers at ``final`` and the lower median of their heights.
    ``points``, ``normals`` (B, 3, M) float64, ``usable`` (B, M) bool, ``start_n`` (B, 3) and
    ``start_h`` (B,) the robust start; writes ``out_n`` (B, 3), ``out_h``, ``out_estimate`` (B,)
    and ``out_count`` (B,) int64 (the final inliers)."""
    batch, _, m = points.shape
    gram = np.empty((3, 3))
    rhs = np.empty(3)
    heights = np.empty(m)
    for b in range(batch):
        n0, n1, n2, h = start_n[b, 0], start_n[b, 1], start_n[b, 2], start_h[b]
        for t in range(tolerances.size + 1):
            tolerance = tolerances[t] if t < tolerances.size else final
            gram[:] = 0.0
            rhs[:] = 0.0
            count = 0
            for i in range(m):
                px, py, pz = points[b, 0, i], points[b, 1, i], points[b, 2, i]
                height = -(n0 * px + n1 * py + n2 * pz)
                facing = n0 * normals[b, 0, i] + n1 * normals[b, 1, i] + n2 * normals[b, 2, i] >= cos_max
                if usable[b, i] and facing and abs(height - h) <= tolerance * h:
                    if t == tolerances.size:  # the final inliers: keep their heights
                        heights[count] = height
                    else:
                        gram[0, 0] += px * px
                        gram[0, 1] += px * py
                        gram[0, 2] += px * pz
                        gram[1, 1] += py * py
                        gram[1, 2] += py * pz
                        gram[2, 2] += pz * pz
                        rhs[0] += px
                        rhs[1] += py
                        rhs[2] += pz
                    count += 1
            if t == tolerances.size:
                out_count[b] = count
                out_estimate[b] = np.nan if count == 0 else _select(heights, count, (count - 1) // 2)
                break
            gram[1, 0], gram[2, 0], gram[2, 1] = gram[0, 1], gram[0, 2], gram[1, 2]
            solved = _solve3(gram, rhs)
            length = math.sqrt(rhs[0] * rhs[0] + rhs[1] * rhs[1] + rhs[2] * rhs[2])
            if solved and length > 0 and length < np.inf:
                h = 1.0 / length
                n0, n1, n2 = -rhs[0] * h, -rhs[1] * h, -rhs[2] * h
            else:
                n0 = n1 = n2 = h = np.nan
        out_n[b, 0], out_n[b, 1], out_n[b, 2], out_h[b] = n0, n1, n2, h


@jit(error_model="numpy")
def fit_ground_(
    depth, k, step, allowed, normals, has_normal, cos_max, tolerances, final, out_n, out_estimate, out_count, out_candidates,
):
    """``ground.ground_plane``'s fit from its sampled normals on: per sample, the points and
    masks of the sampled pixels, the candidates, the robust start (component-wise median normal,
    median height) and :func:`refine_plane_`.

    ``depth`` (B, H, W) float32 or float64; ``k`` (B, 5) float64 ``(fx, skew, cx, fy, cy)``; ``allowed``
    and ``has_normal`` (B, R, C) bool, ``normals`` (B, 3, R, C) at the pixels ``(o + i step,
    o + j step)``, ``o = (step - 1) // 2``. Points ``d K^-1 [u, v, 1]`` in float64 with
    ``ground._grid_points``' arithmetic. Writes ``out_n`` (B, 3), ``out_estimate`` (B,),
    ``out_count`` and ``out_candidates`` (B,) int64."""
    batch, rows, cols = allowed.shape
    m = rows * cols
    offset = (step - 1) // 2
    points = np.empty((batch, 3, m))
    nrm = np.empty((batch, 3, m))
    usable = np.empty((batch, m), np.bool_)
    candidates = np.empty((batch, m), np.bool_)
    for b in range(batch):
        fx, skew, cx, fy, cy = k[b, 0], k[b, 1], k[b, 2], k[b, 3], k[b, 4]
        count = 0
        for i in range(rows):
            row = offset + i * step
            y = (np.float64(row) - cy) / fy
            for j in range(cols):
                col = offset + j * step
                at = i * cols + j
                d = np.float64(depth[b, row, col])
                ok = d > 0 and d < np.inf  # finite and positive (False for NaN)
                d = d if ok else 0.0
                points[b, 0, at] = d * ((np.float64(col) - cx - skew * y) / fx)
                points[b, 1, at] = d * y
                points[b, 2, at] = d
                for c in range(3):
                    nrm[b, c, at] = np.float64(normals[b, c, i, j])
                usable[b, at] = ok and allowed[b, i, j] and has_normal[b, i, j]
                candidates[b, at] = usable[b, at] and -nrm[b, 1, at] >= cos_max and points[b, 1, at] > 0
                count += candidates[b, at]
        out_candidates[b] = count
    start_n = np.empty((batch, 3))
    start_h = np.empty(batch)
    component = np.empty(batch)
    for c in range(3):
        masked_median_(nrm[:, c], candidates, component)
        start_n[:, c] = component
    heights = np.empty((batch, m))
    for b in range(batch):
        length = math.sqrt(start_n[b, 0] ** 2 + start_n[b, 1] ** 2 + start_n[b, 2] ** 2)
        n0, n1, n2 = start_n[b, 0] / length, start_n[b, 1] / length, start_n[b, 2] / length
        start_n[b, 0], start_n[b, 1], start_n[b, 2] = n0, n1, n2
        for i in range(m):
            heights[b, i] = -(n0 * points[b, 0, i] + n1 * points[b, 1, i] + n2 * points[b, 2, i])
    masked_median_(heights, candidates, start_h)
    out_h = np.empty(batch)  # the refined plane's height: not needed by the caller
    refine_plane_(points, nrm, usable, start_n, start_h, cos_max, tolerances, final, out_n, out_h, out_estimate, out_count)
