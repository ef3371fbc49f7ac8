"""Re-rendered reflections of the placed lights: coarse material and Phong shading.

Paper (Yang et al., IJCAI 2024), appendix "Details of Re-rendering":

* coarse material from the day image ``I`` (sRGB-encoded, [0, 1])::

      I_p = avgpool_3x3(I),  K_d = k_d I_p / (max_c I_p + 1e-8),  K_s = (k_s / 3) sum_c I_p

  with ``k_d = 2`` and ``k_s = 5``;
* Phong (Phong 1975) per light ``i`` at ``P_i`` (metres, camera frame), for a surface point ``P``
  with unit normal ``N``, ``r = |P_i - P|``, ``L = (P_i - P) / r``,
  ``R = norm(2 (L . N) N - L)`` and ``V = norm(-P)`` (toward the camera at the origin)::

      C1 = max(0, N . L) / r^2,   C2 = max(0, R . V)^g_r / r^2   (g_r = 8)
      I_R = s_F I_F (K_d C1 + K_s C2)

The paper's ``C2`` is not masked by ``N . L > 0``, so a light behind a surface would still add a
highlight (``R`` is then the reflection of a vector coming through the surface); as in standard
Phong shading, this library sets ``C2 = 0`` where ``N . L <= 0``.

``I_R`` is added to the image in the compositing's linear space (see ``BrightnessPeak``).
"""

from __future__ import annotations

import torch

from .color import per_sample, safe_pow

K_D, K_S, SHININESS = 2.0, 5.0, 8.0


def box_mean3(x: torch.Tensor) -> torch.Tensor:
    """3x3 mean over the neighbours inside the image (``avg_pool2d(x, 3, 1, 1,
    count_include_pad=False)``), as two separable passes of shifted sums: fast on CPU, and each
    output's rounding does not depend on the batch size."""
    def mean3(t: torch.Tensor, dim: int) -> torch.Tensor:
        n = t.shape[dim]
        out = t.clone()
        if n > 1:
            out.narrow(dim, 1, n - 1).add_(t.narrow(dim, 0, n - 1))
            out.narrow(dim, 0, n - 1).add_(t.narrow(dim, 1, n - 1))
        count = torch.full((n,), 3.0, dtype=t.dtype, device=t.device)
        count[0] = count[-1] = min(2.0, float(n))  # the ends have one neighbour (none if n == 1)
        shape = [1] * t.ndim
        shape[dim] = n
        return out / count.reshape(shape)

    return mean3(mean3(x, -1), -2)


def coarse_material(image: torch.Tensor, k_d: float = K_D, k_s: float = K_S) -> tuple[torch.Tensor, torch.Tensor]:
    """Diffuse ``K_d`` (B, 3, H, W) and specular ``K_s`` (B, 1, H, W) factors from the day image.

    ``avgpool`` is a 3x3 mean that ignores the padding at the border (so the border keeps the
    image's colour instead of darkening).
    """
    pooled = box_mean3(image)
    r, g, b = pooled[:, 0:1], pooled[:, 1:2], pooled[:, 2:3]
    diffuse = k_d * pooled / (torch.maximum(torch.maximum(r, g), b) + 1e-8)
    specular = (k_s / 3) * (r + g + b)
    return diffuse, specular


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Dot product over dim 1 of (B, 3, ...) tensors, written out (no strided reduction)."""
    return a[:, 0:1] * b[:, 0:1] + a[:, 1:2] * b[:, 1:2] + a[:, 2:3] * b[:, 2:3]


def _normalise(v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    norm = torch.sqrt(_dot(v, v))
    return v / norm.clamp(min=1e-12), norm


def phong_reflections(
    points: torch.Tensor,
    normals: torch.Tensor,
    diffuse: torch.Tensor,
    specular: torch.Tensor,
    light_position: torch.Tensor,
    light_rgb: torch.Tensor,
    light_mask: torch.Tensor,
    light_scale,
    shininess: float = SHININESS,
) -> torch.Tensor:
    """Sum over lights of ``I_R = s_F I_F (K_d C1 + K_s C2)`` (paper appendix), ``(B, 3, H, W)``.

    Parameters
    ----------
    points : (B, 3, H, W) metric 3-D points ``P`` (camera frame, metres); NaN where invalid.
    normals : (B, 3, H, W) unit normals facing the camera; NaN or zero where invalid.
    diffuse, specular : ``K_d`` (B, 3, H, W) and ``K_s`` (B, 1, H, W) from :func:`coarse_material`.
    light_position : (B, N, 3) light positions ``P_i`` in metres.
    light_rgb : (B, N, 3) light colours ``I_F`` (linear, max 1).
    light_mask : (B, N) bool, which slots hold a light.
    light_scale : ``s_F`` per sample, (B,) or scalar.

    Pixels with invalid points or normals get no reflection (0); the output is finite.
    """
    valid = torch.isfinite(points).all(1, keepdim=True) & torch.isfinite(normals).all(1, keepdim=True)
    p = torch.where(valid, points, torch.zeros((), dtype=points.dtype, device=points.device))
    n = torch.where(valid, normals, torch.zeros((), dtype=normals.dtype, device=normals.device))
    view, _ = _normalise(-p)
    total = torch.zeros_like(p)
    for i in range(light_position.shape[1]):  # a few lights (<= 4 by default); batched over images
        to_light, r = _normalise(light_position[:, i, :, None, None] - p)
        n_dot_l = _dot(n, to_light)
        mirror, _ = _normalise(2 * n_dot_l * n - to_light)
        inv_r2 = 1.0 / r.square().clamp(min=1e-6)
        lit = n_dot_l > 0  # a light behind the surface neither diffuses nor glints
        c1 = n_dot_l.clamp(min=0) * inv_r2
        c2 = safe_pow(_dot(mirror, view).clamp(min=0), shininess, floor=1e-30) * inv_r2 * lit
        weight = (light_mask[:, i] * per_sample(light_scale, light_mask[:, i].float())).reshape(-1, 1, 1, 1)
        total = total + weight * light_rgb[:, i, :, None, None] * (diffuse * c1 + specular * c2)
    return total * valid
