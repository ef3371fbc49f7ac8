"""Re-rendered reflections of the placed lights: two lighting models.

:func:`reflections` is the public op the transforms call: it shades a scene's depth at a
coarser grid with either model and picks the fused CPU kernel (:mod:`.kernels.shading`) or the
torch path. ``"paper"`` lighting: the paper's coarse material and Phong shading
(:func:`coarse_material`, :func:`phong_reflections`). ``"physical"`` lighting: albedo from the
linear day image, per pixel, and a point light of stated intensity on a Lambertian +
dielectric-specular surface (:func:`albedo`, :func:`physical_irradiance`,
:func:`physical_reflections`).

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

The paper adds ``I_R`` to the composited image after Eq. 4 (its Eq. 6, in the encoded output);
``BrightnessPeak(lighting="paper")`` does so.

Physical model (``lighting="physical"``), all in linear light of the compositing space, for a
point light of radiant intensity ``J`` in *white level x m^2* (a white Lambertian surface facing
the light 1 m away renders at ``J`` times the white level of the output; see ``docs/rerender.md``
for street lamps and headlights in these units), ``E = J max(0, N . L) / max(r, r_min)^2``::

    I_R = I_F E ((1 - F0) rho + F(V . H) (n + 8) / 8 (N . H)^n)

with ``rho`` <= 1 the linear albedo, ``H = norm(L + V)``, Schlick's Fresnel
``F = F0 + (1 - F0)(1 - V . H)^5`` (``F0 = 0.04``: glass, paint, asphalt and other dielectrics)
and the normalised Blinn-Phong lobe (Akenine-Moller et al., *Real-Time Rendering*, 4th ed.,
Sec. 9.8: ``(n + 8) / (8 pi)``; the ``pi`` is folded into the unit of ``J``). Energy is
conserved: the diffuse and specular parts together reflect at most what a surface receives.
``r_min`` (0.5 m by default) keeps a surface from ever being closer to a light's centre than a
lamp's own size.

Only the diffuse term is albedo-weighted: a dielectric's specular reflection happens at its
surface (Fresnel), so a black tyre and a white wall of the same gloss glint alike, while the
tyre's body reflects ``rho`` ~ 0.001 of the light it receives. :func:`reflections` therefore
shades the two terms without the albedo at the shading resolution (``E (1 - F0)`` and
``E F lobe``), upsamples them, and multiplies the diffuse one by the full-resolution albedo of
each pixel: reflections keep the texture of the day image at full resolution, where a filtered
albedo would give a fine dark pattern the light of its bright neighbours.
"""

from __future__ import annotations

import math
import numbers

import cv2
import torch
import torch.nn.functional as F

from . import camera, cpu, geometry
from .color import per_sample, safe_pow

K_D, K_S, SHININESS = 2.0, 5.0, 8.0
# Normal-incidence Fresnel reflectance of dielectrics (refractive index ~1.5): glass, paint, asphalt.
SPECULAR_F0 = 0.04
# Metres: the closest a surface may come to a light's centre (about a lamp head's size).
MIN_LIGHT_DISTANCE = 0.5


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


def albedo(linear_image: torch.Tensor) -> torch.Tensor:
    """Diffuse albedo ``rho`` (B, 3, H, W) in [0, 1] from a *linear* day image (B, 3, H, W), per
    pixel (no filter: a dark tyre beside a bright wall keeps its own albedo).

    Assumes the day image is well exposed under even light: a pixel's linear value is its
    albedo times an illumination <= 1, so no surface reflects more than it receives (the paper's
    ``K_d`` instead divides the colour by its maximum channel, which makes a black tyre a 200 %
    white reflector).
    """
    return linear_image.clamp(0.0, 1.0)


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Dot product over dim 1 of (B, 3, ...) tensors, written out (no strided reduction)."""
    return a[:, 0:1] * b[:, 0:1] + a[:, 1:2] * b[:, 1:2] + a[:, 2:3] * b[:, 2:3]


def _normalise(v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    norm = torch.sqrt(_dot(v, v))
    return v / norm.clamp(min=1e-12), norm


def _per_light(points: torch.Tensor, normals: torch.Tensor, light_position: torch.Tensor):
    """Shared Phong geometry: yields ``(i, L, r, N . L, V, valid)`` for each light slot ``i``.

    Invalid points or normals (non-finite) become zero vectors, so every term is finite there;
    ``valid`` (B, 1, H, W) says where they were valid.
    """
    valid = torch.isfinite(points).all(1, keepdim=True) & torch.isfinite(normals).all(1, keepdim=True)
    p = torch.where(valid, points, torch.zeros((), dtype=points.dtype, device=points.device))
    n = torch.where(valid, normals, torch.zeros((), dtype=normals.dtype, device=normals.device))
    view, _ = _normalise(-p)
    for i in range(light_position.shape[1]):  # a few lights (<= 4 by default); batched over images
        to_light, r = _normalise(light_position[:, i, :, None, None] - p)
        yield i, n, to_light, r, _dot(n, to_light), view, valid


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
    light_scale : ``s_F`` per sample (B,) or scalar, or per light (B, N).

    Pixels with invalid points or normals get no reflection (0); the output is finite.
    """
    total = torch.zeros_like(diffuse)
    valid = None
    per_light = isinstance(light_scale, torch.Tensor) and light_scale.ndim == 2
    for i, n, to_light, r, n_dot_l, view, valid in _per_light(points, normals, light_position):
        mirror, _ = _normalise(2 * n_dot_l * n - to_light)
        inv_r2 = 1.0 / r.square().clamp(min=1e-6)
        lit = n_dot_l > 0  # a light behind the surface neither diffuses nor glints
        c1 = n_dot_l.clamp(min=0) * inv_r2
        c2 = safe_pow(_dot(mirror, view).clamp(min=0), shininess, floor=1e-30) * inv_r2 * lit
        scale = light_scale[:, i] if per_light else per_sample(light_scale, light_mask[:, i].float())
        weight = (light_mask[:, i] * scale).reshape(-1, 1, 1, 1)
        total = total + weight * light_rgb[:, i, :, None, None] * (diffuse * c1 + specular * c2)
    return total if valid is None else total * valid


def physical_irradiance(
    points: torch.Tensor,
    normals: torch.Tensor,
    light_position: torch.Tensor,
    light_rgb: torch.Tensor,
    light_intensity: torch.Tensor,
    shininess: float = 16.0,
    specular_f0: float = SPECULAR_F0,
    min_distance: float = MIN_LIGHT_DISTANCE,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The physical model's two terms summed over lights, each (B, 3, H, W), linear, in white
    levels of the output: ``(sum_i I_F E (1 - F0), sum_i I_F E F(V . H) (n + 8) / 8 (N . H)^n)``.

    The first is the diffuse part before the albedo: ``rho`` times it is the Lambertian
    radiance. The second is the dielectric specular radiance, which no albedo weights: the
    light a dielectric reflects at its surface keeps the light's colour and strength whatever
    its body colour (Fresnel reflectance of the interface, ``F0 ~ 0.04``; Akenine-Moller et
    al., *Real-Time Rendering*, 4th ed., Sec. 9.5). Arguments as :func:`physical_reflections`;
    invalid pixels get 0 in both.
    """
    diffuse = torch.zeros_like(points)
    specular = torch.zeros_like(points)
    valid = None
    norm = (shininess + 8.0) / 8.0
    for i, n, to_light, r, n_dot_l, view, valid in _per_light(points, normals, light_position):
        irradiance = n_dot_l.clamp(min=0) * light_intensity[:, i].reshape(-1, 1, 1, 1) / r.clamp(min=min_distance).square()
        half, _ = _normalise(to_light + view)
        v_dot_h = _dot(view, half).clamp(0.0, 1.0)
        fresnel = specular_f0 + (1.0 - specular_f0) * safe_pow(1.0 - v_dot_h, 5.0, floor=1e-30)
        lobe = norm * safe_pow(_dot(n, half).clamp(min=0), shininess, floor=1e-30)
        received = light_rgb[:, i, :, None, None] * irradiance
        diffuse = diffuse + received * (1.0 - specular_f0)
        specular = specular + received * (fresnel * lobe)
    if valid is None:
        return diffuse, specular
    return diffuse * valid, specular * valid


def physical_reflections(
    points: torch.Tensor,
    normals: torch.Tensor,
    albedo: torch.Tensor,
    light_position: torch.Tensor,
    light_rgb: torch.Tensor,
    light_intensity: torch.Tensor,
    shininess: float = 16.0,
    specular_f0: float = SPECULAR_F0,
    min_distance: float = MIN_LIGHT_DISTANCE,
) -> torch.Tensor:
    """Sum over lights of the physical model's reflected radiance (module docstring), (B, 3, H, W):
    ``rho`` times the diffuse term of :func:`physical_irradiance` plus its specular term.

    Parameters
    ----------
    points : (B, 3, H, W) metric 3-D points (camera frame, metres); NaN where invalid.
    normals : (B, 3, H, W) unit normals facing the camera; NaN or zero where invalid.
    albedo : (B, 3, H, W) linear diffuse albedo in [0, 1] (:func:`albedo`).
    light_position : (B, N, 3) light positions in metres.
    light_rgb : (B, N, 3) light colours ``I_F`` (linear, max 1).
    light_intensity : (B, N) radiant intensity ``J`` in white level x m^2; 0 for empty slots.
    shininess : Blinn-Phong exponent ``n`` (>= 0).
    specular_f0 : Fresnel reflectance at normal incidence, in [0, 1].
    min_distance : metres, > 0: distances below it count as it (``r_min``).

    Returns linear radiance in white levels of the output (>= 0, finite); invalid pixels get 0.
    """
    diffuse, specular = physical_irradiance(points, normals, light_position, light_rgb, light_intensity, shininess, specular_f0, min_distance)
    return diffuse * albedo + specular


def upsample(shaded: torch.Tensor, size) -> torch.Tensor:
    """Bilinear upsampling of ``(B, C, h, w)`` to ``size`` = ``(H, W)`` pixels, pixel centres
    aligned (``F.interpolate(mode="bilinear", align_corners=False)``, which is what OpenCV's
    ``INTER_LINEAR`` computes too). On CPU, for float32 without autograd, OpenCV resizes each
    plane: 3 planes 384x128 -> 768x256 take 0.4 ms against 3.9 ms (one thread); elsewhere torch.
    """
    if shaded.device.type != "cpu" or shaded.dtype != torch.float32 or (torch.is_grad_enabled() and shaded.requires_grad):
        return F.interpolate(shaded, size=tuple(size), mode="bilinear", align_corners=False)
    b, c, h, w = shaded.shape
    out = torch.empty(b * c, *size)
    planes, target = shaded.reshape(b * c, h, w).contiguous().numpy(), out.numpy()
    for i in range(b * c):  # OpenCV resizes one image at a time: a few calls per batch
        cv2.resize(planes[i], (size[1], size[0]), dst=target[i], interpolation=cv2.INTER_LINEAR)
    return out.reshape(b, c, *size)


LIGHTING_MODELS = ("physical", "paper")
NORMAL_METHODS = ("exact", "paper")


def shading_size(size, shading_scale: float) -> tuple[int, int]:
    """The shading grid ``(h, w)`` of an image of ``size`` = ``(H, W)`` pixels: each side times
    ``shading_scale``, rounded, at least 1."""
    return max(1, round(size[0] * shading_scale)), max(1, round(size[1] * shading_scale))


def reflections(
    image: torch.Tensor,
    metric_depth: torch.Tensor,
    intrinsics: torch.Tensor,
    light_position: torch.Tensor,
    light_rgb: torch.Tensor,
    light_weight: torch.Tensor,
    gamma: torch.Tensor,
    *,
    lighting: str = "physical",
    normals: str = "exact",
    shading_scale: float = 0.5,
    shininess: float = 16.0,
    specular_f0: float = SPECULAR_F0,
    min_distance: float = MIN_LIGHT_DISTANCE,
    k_d: float = K_D,
    k_s: float = K_S,
    add_to: torch.Tensor | None = None,
) -> torch.Tensor:
    """The reflections of every light on the scene, (B, 3, H, W), shaded at ``shading_scale``.

    The depth is taken at the nearest pixels of the shading grid (:func:`shading_size`), the
    intrinsics rescaled to it, its points and normals (``normals``: ``"exact"`` or the paper's
    formula, :func:`~daynight_aug.functional.geometry.depth_to_normals_and_mask`) shaded there
    and the result upsampled bilinearly and zeroed where the full-resolution depth is invalid.

    * ``lighting="physical"``: the terms of :func:`physical_irradiance` (light intensities
      ``light_weight`` = ``J``) are shaded and upsampled; then the diffuse term is multiplied by
      the full-resolution, per-pixel linear albedo ``rho = clamp(image ** gamma, 0, 1)``
      (:func:`albedo`, no box filter), and the specular term, which a dielectric reflects
      whatever its albedo, is added as it is. Linear radiance of Eq. 4's space.
    * ``lighting="paper"``: the paper's coarse material (3x3 avgpool, :func:`coarse_material`)
      of the image area-averaged to the shading grid and Phong (:func:`phong_reflections`,
      ``light_weight`` = ``s_F`` per light); in the encoded output, as the paper adds it.

    On CPU, physical lighting with exact normals on float32 tensors without autograd runs as one
    fused kernel (:mod:`.kernels.shading`, through :func:`.cpu.reflections`) of the same math;
    the torch ops are the reference, the CUDA path and the fallback (tested equal to relative
    5e-5).

    Parameters
    ----------
    image : (B, 3, H, W) day image, sRGB-encoded in [0, 1].
    metric_depth : (B, 1, H, W) z-depth in metres; <= 0, NaN or inf where invalid.
    intrinsics : (B, 3, 3) camera matrices in pixels of the image.
    light_position : (B, N, 3) light positions in metres (camera frame).
    light_rgb : (B, N, 3) light colours ``I_F`` (linear, max 1).
    light_weight : (B, N) per light, >= 0, 0 where no light (or no reflection): the radiant
        intensity ``J`` in white level x m^2 (physical) or the paper's ``s_F`` (paper).
    gamma : (B,) the compositing gamma ``g_f`` that makes the image linear (physical albedo).
    shading_scale : in (0, 1], the shading grid's size relative to the image.
    shininess : Phong (paper) or Blinn-Phong (physical) exponent, >= 0.
    specular_f0, min_distance, k_d, k_s : as :func:`physical_irradiance` and :func:`coarse_material`.
    add_to : optional (B, 3, H, W) tensor the reflections are added to; where the CPU kernel
        runs and it is in ``torch.channels_last`` format, in place (and returned).
    """
    _check_reflection_inputs(image, metric_depth, intrinsics, light_position, light_rgb, light_weight, gamma, add_to)
    if lighting not in LIGHTING_MODELS:
        raise ValueError(f"lighting: expected one of {LIGHTING_MODELS}, got {lighting!r}")
    if normals not in NORMAL_METHODS:
        raise ValueError(f"normals: expected one of {NORMAL_METHODS}, got {normals!r}")
    if isinstance(shading_scale, bool) or not isinstance(shading_scale, numbers.Real) or not 0.0 < shading_scale <= 1.0:
        raise ValueError(f"shading_scale: expected a number in (0, 1], got {shading_scale!r}")
    h, w = image.shape[-2:]
    small = shading_size((h, w), shading_scale)
    k_small = intrinsics if small == (h, w) else camera.resize_intrinsics(intrinsics, (h, w), small)
    in_place = add_to is None or add_to.is_contiguous(memory_format=torch.channels_last)
    if lighting == "physical" and normals == "exact" and in_place and cpu.accepts(image, metric_depth):
        fused = cpu.reflections(
            image, metric_depth, k_small, small, gamma, light_position, light_rgb, light_weight,
            shininess, specular_f0, min_distance, add_to,
        )
        if fused is not None:
            return fused
    depth_s, image_s = metric_depth, image
    if small != (h, w):
        depth_s = F.interpolate(metric_depth, size=small, mode="nearest")
        if lighting == "paper":
            image_s = F.interpolate(image, size=small, mode="area")
    points = geometry.backproject(depth_s, k_small)
    # the paper formula's derivatives are per full-resolution pixel: a shading pixel spans
    # 1 / shading_scale of them (the two axes agree to the rounding of the shading size)
    per_pixel = (small[0] / h + small[1] / w) / 2
    normal, valid = geometry.depth_to_normals_and_mask(depth_s, k_small, method=normals, scale=per_pixel)
    points = torch.where(valid, points, torch.full((), math.nan, dtype=points.dtype, device=points.device))
    if lighting == "paper":
        diffuse, specular = coarse_material(image_s, k_d, k_s)
        shaded = phong_reflections(points, normal, diffuse, specular, light_position, light_rgb, light_weight > 0, light_weight, shininess)
        if small != (h, w):
            shaded = upsample(shaded, (h, w)) * (torch.isfinite(metric_depth) & (metric_depth > 0))
    else:
        terms = torch.cat(physical_irradiance(points, normal, light_position, light_rgb, light_weight, shininess, specular_f0, min_distance), 1)
        if small != (h, w):
            terms = upsample(terms, (h, w)) * (torch.isfinite(metric_depth) & (metric_depth > 0))
        rho = albedo(safe_pow(image, gamma.reshape(-1, 1, 1, 1)))
        shaded = terms[:, :3] * rho + terms[:, 3:]
    return shaded if add_to is None else add_to + shaded


def _check_reflection_inputs(image, metric_depth, intrinsics, light_position, light_rgb, light_weight, gamma, add_to) -> None:
    """Shapes of :func:`reflections`' tensors (cheap: no pass over the pixels)."""
    for name, value in (("image", image), ("metric_depth", metric_depth), ("intrinsics", intrinsics),
                        ("light_position", light_position), ("light_rgb", light_rgb), ("light_weight", light_weight), ("gamma", gamma)):
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"{name}: expected a torch.Tensor, got {type(value).__name__}")
    if image.ndim != 4 or image.shape[1] != 3:
        raise ValueError(f"image: expected shape (B, 3, H, W), got {tuple(image.shape)}")
    b, _, h, w = image.shape
    n = light_weight.shape[1] if light_weight.ndim == 2 else -1
    expected = {
        "metric_depth": (metric_depth, (b, 1, h, w)), "intrinsics": (intrinsics, (b, 3, 3)),
        "light_position": (light_position, (b, n, 3)), "light_rgb": (light_rgb, (b, n, 3)),
        "light_weight": (light_weight, (b, n)), "gamma": (gamma, (b,)),
    }
    if add_to is not None:
        expected["add_to"] = (add_to, (b, 3, h, w))
    for name, (value, shape) in expected.items():
        if tuple(value.shape) != shape:
            raise ValueError(f"{name}: expected shape {shape} (B = {b} images of {h}x{w}, N light slots), got {tuple(value.shape)}")

