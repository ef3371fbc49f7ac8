"""Where BrightnessPeak's lights are in the scene: the metric scale of the depth and each light's
3-D position (paper Sec. 3.3 "Re-rendering"), from a checked :class:`~daynight_aug.scene.Scene`.

A light ``i`` drawn at pixel ``p_i`` sits on its ray at ``P_i = z_i K^-1 [p_i, 1]``. Its depth
``z_i`` is at most the scene depth at ``p_i`` and at most ``max_light_depth`` (paper: 25 m),
less ``min_light_distance``. The paper draws ``z_i`` uniform in that range (``placement="paper"``);
``placement="height"`` puts street lamps 4-10 m above the ground on rays above the horizon and
headlights 0.5-1.2 m above it below the horizon (EN 13201 mounting heights; car lamps).
"""

from __future__ import annotations

import dataclasses
import math

import torch

from ..functional import geometry, ground
from ..functional.camera import ray_points
from ..scene import Scene


@dataclasses.dataclass(frozen=True)
class LightPlacement:
    """BrightnessPeak's placement settings (metres; see its docstring)."""

    placement: str
    depth_fraction_range: tuple[float, float]
    street_lamp_height: tuple[float, float]
    headlight_height: tuple[float, float]
    max_light_depth: float
    min_light_depth: float
    min_light_distance: float
    on_scale_failure: str

    @classmethod
    def of(cls, transform) -> LightPlacement:
        """The settings of a BrightnessPeak (any object with these attributes)."""
        return cls(**{field.name: getattr(transform, field.name) for field in dataclasses.fields(cls)})


def resolve_lights(params, scene: Scene, rule: LightPlacement):
    """``params`` (a BrightnessPeakParams record) with ``metric_scale``, ``scale_fallback`` and
    ``light_position`` resolved from ``scene``; each sample from its own depth only.

    The metric scale comes from the ground fit where the depth is up to scale
    (``scene.scale_height``), else 1. The resolved fields are on the depth's device, the others
    where they were (their reads need no device sync).
    """
    depth, intrinsics, height = scene.depth, scene.intrinsics, scene.scale_height
    given, params = params, params.to(depth.device)
    b = depth.shape[0]
    plane = None  # the ground (normal, metres, found) when the scale fit gives it
    if height is None:
        scale = torch.ones(b, dtype=depth.dtype, device=depth.device)
        fallback = torch.zeros(b, dtype=torch.bool, device=depth.device)
    else:  # ground.ground_scale, keeping the plane for the height placement (one fit)
        normal, estimate, found = ground.ground_plane(depth, intrinsics, check_input=False)
        scale64, _ = ground.scale_from_ground(estimate, found, height)
        scale, fallback = scale64.to(depth.dtype), ~found
        plane = (normal, estimate * scale64, found)
        if rule.on_scale_failure == "raise" and bool(fallback.any()):
            raise ValueError(
                f"depth: no ground plane found in sample(s) {torch.nonzero(fallback).flatten().tolist()} to make "
                "the up-to-scale depth metric from camera_height; pass camera_height=None if the depth is "
                "in metres, or on_scale_failure='skip'"
            )
    metric = depth if height is None else depth * scale.reshape(-1, 1, 1, 1)  # metric depth: as it is
    h, w = depth.shape[-2:]
    # light centres are in continuous pixel coordinates (pixel i spans [i, i + 1)); the
    # geometry puts pixel centres at integers
    pixel_xy = params.light_xy.to(depth) * torch.tensor([w, h], dtype=depth.dtype, device=depth.device) - 0.5
    limit = geometry.light_depth_limit(pixel_xy, metric, rule.max_light_depth)
    z_max = limit - torch.minimum(torch.full_like(limit, rule.min_light_distance), limit / 2)
    u = params.light_depth_fraction.to(depth)
    if rule.placement == "paper":
        lo, hi = rule.depth_fraction_range
        z = (lo + (hi - lo) * u) * z_max  # paper: z_i in (0, limit]
    else:  # at the sampled height; where that is impossible, uniform in [z_min, z_max]
        z_min = torch.minimum(torch.full_like(z_max, rule.min_light_depth), z_max)
        if plane is None:
            plane = ground_of(metric, intrinsics, scene.flat_height)
        at_height = height_depth(pixel_xy, u, intrinsics, *plane, rule)
        z = torch.where(torch.isfinite(at_height), at_height, z_min + u * (z_max - z_min))
        z = torch.maximum(z, z_min)
    z = torch.where(params.light_mask, torch.minimum(z, z_max), z_max)  # padded slots: any valid depth
    position = ray_points(pixel_xy, z, intrinsics)
    return dataclasses.replace(given, metric_scale=scale, scale_fallback=fallback, light_position=position)


def ground_of(metric_depth, intrinsics, flat_height=None):
    """Ground plane ``(normal (B, 3), camera height (B,) m, found (B,))`` of metric depth:
    fitted to it, or the level plane ``flat_height`` metres below the camera."""
    b = metric_depth.shape[0]
    if flat_height is not None:
        normal = torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64, device=metric_depth.device).expand(b, 3)
        height = torch.as_tensor(flat_height, dtype=torch.float64, device=metric_depth.device).reshape(-1).expand(b)
        return normal, height, torch.ones(b, dtype=torch.bool, device=metric_depth.device)
    return ground.ground_plane(metric_depth, intrinsics, check_input=False)


def height_depth(pixel_xy, u, intrinsics, normal, camera_height, found, rule: LightPlacement) -> torch.Tensor:
    """Depth (B, N) putting each light at its sampled height above the ground: street lamps
    on rays above the horizon, headlights below it; NaN where there is no ground or the
    height cannot be reached on that ray (the caller falls back to the paper's rule).

    On the ray ``P = z d`` (``d = K^-1 [p, 1]``), the height above the plane is
    ``H_c + z (n . d)``, so height ``h`` is at ``z = (h - H_c) / (n . d)``.
    """
    ray = ray_points(pixel_xy, torch.ones_like(u), intrinsics).to(torch.float64)
    rise = (ray * normal[:, None, :]).sum(-1)  # n . d: > 0 above the horizon
    lamp = rule.street_lamp_height[0] + (rule.street_lamp_height[1] - rule.street_lamp_height[0]) * u.double()
    head = rule.headlight_height[0] + (rule.headlight_height[1] - rule.headlight_height[0]) * u.double()
    target = torch.where(rise > 0, lamp, head)
    z = (target - camera_height[:, None]) / rise
    ok = found[:, None] & (rise.abs() > 1e-6) & torch.isfinite(z) & (z > 0)
    return torch.where(ok, z, torch.full_like(z, math.nan)).to(u.dtype)
