"""Light-source compositing of the Brightness Peak Generator (paper Sec. 3.3, appendix).

Domains: ``image`` is sRGB-like gamma-encoded in [0, 1]. Light sources from a bank are *linear
light* (``L = E ** 2.2`` of an 8-bit light-source image ``E``, the library's bank convention).
The paper composites in a gamma space with a random exponent ``g_f`` (paper Eq. 4)::

    I_L = ((s_d I) ** g_f + sum_i ss(L_S, s_F, p_i) ** g_f) ** (1 / g_f)

where ``L_S`` is the 8-bit-encoded light source, so ``L_S ** g_f = L ** (g_f / 2.2)``.
``ss`` scales the light source to a square whose side is the image's long side times ``s_F`` and
centres it at pixel ``p_i`` (paper "Light Source Sample").

Every function is pure and batched: per-sample parameters are ``(B,)`` tensors, per-light ones
``(M,)`` with ``M`` the number of placed lights.
"""

from __future__ import annotations

import functools
import math

import cv2
import kornia
import numpy as np
import torch
import torch.nn.functional as F

from .._checks import POSITIVE, check_parameter
from ..constants import BANK_GAMMA, LUMA
from . import cpu
from .cpu import channels_last
from .color import per_sample, safe_pow

# Gaussian taps below this are dropped by the CPU blur: they change no float32 sum of light
# values, but as denormal products they make the convolution several times slower.
BLUR_TAP_FLOOR = 1e-30


def cpu_kernels(*tensors):
    """:mod:`.cpu` (the fused kernels' wrappers) if every tensor is float32 on the CPU without
    autograd history and the kernels are enabled (:func:`.cpu.accepts`), else None: then the
    torch ops run (CUDA, other dtypes, gradients, ``DAYNIGHT_AUG_KERNELS=0``), the reference of
    the CPU path's tests.

    The CPU path: fused numba kernels for Eq. 4, the exposure meter and the light-source
    preparation, ``cv2.warpAffine`` within each light's box for the placement, and a separable
    blur without denormal taps.
    """
    return cpu if cpu.accepts(*tensors) else None


def _luma(x: torch.Tensor) -> torch.Tensor:
    return LUMA[0] * x[:, 0:1] + LUMA[1] * x[:, 1:2] + LUMA[2] * x[:, 2:3]


def mean_luminance(light: torch.Tensor) -> torch.Tensor:
    """Mean linear luminance of each light source, ``(B,)``."""
    return _luma(light).mean(dim=(1, 2, 3))


def adjust_light_source(light, brightness, contrast, saturation, mean_luma=None) -> torch.Tensor:
    """Photometric light-source augmentation of the paper's appendix, in linear light.

    ``light`` (B, 3, S, S) >= 0; per-sample factors ``(B,)``: brightness multiplies (paper
    U(1, 3)); contrast blends with the mean luminance (U(0.8, 1.2)); saturation blends with the
    per-pixel luminance (U(0.8, 1.2)), as torchvision's adjust_contrast / adjust_saturation do.
    Clipped at 0 (a light never emits negative light).

    ``mean_luma`` (B,), the :func:`mean_luminance` of ``light`` before brightness, may be given
    precomputed: a reduction's rounding depends on how threads split the batch, so a cached
    per-image value keeps a batch bit-identical to its samples.
    """
    if mean_luma is None:
        mean_luma = mean_luminance(light)
    b = per_sample(brightness, light)
    x = light * b
    c = per_sample(contrast, x)
    x = c * x + (1 - c) * b * per_sample(mean_luma, x)
    s = per_sample(saturation, x)
    x = s * x + (1 - s) * _luma(x)
    return torch.clamp(x, min=0.0)


def tint_light_source(light: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
    """Recolour a light source to linear colour ``rgb`` (B, 3), keeping its luminance pattern.

    ``out = Y(light) * rgb / Y(rgb)``: the luminance of the result equals the input's.
    """
    return _luma(light) * tint_scale(rgb.to(light)).reshape(-1, 3, 1, 1)


def tint_scale(rgb: torch.Tensor) -> torch.Tensor:
    """``rgb / Y(rgb)`` (B, 3): what :func:`tint_light_source` multiplies a luminance by."""
    y_rgb = (rgb * torch.tensor(LUMA, dtype=rgb.dtype, device=rgb.device)).sum(-1).clamp(min=1e-6)
    return rgb / y_rgb[:, None]


def adjust_light_sources(sources, mean_luma, brightness, contrast, saturation, tint_rgb=None, tinted=None) -> torch.Tensor:
    """The light-source augmentation of a batch: ``sources[i]`` (3, S, S) bank linear light,
    adjusted by :func:`adjust_light_source` (per-sample ``(B,)`` factors, ``mean_luma`` (B,)
    their mean luminances) and, where ``tinted`` (B,) bool, tinted to ``tint_rgb`` (B, 3) by
    :func:`tint_light_source`. Returns (B, 3, S, S); on the CPU path one fused pass per light
    (:func:`.cpu.prepare_lights`), in ``torch.channels_last`` format."""
    lights = None
    if cpu_kernels(sources[0]) is not None:
        tint = None if tint_rgb is None else torch.where(tinted[:, None], tint_scale(tint_rgb), math.nan)
        lights = cpu.prepare_lights(sources, mean_luma, brightness, contrast, saturation, tint)
    if lights is None:
        lights = adjust_light_source(torch.stack(list(sources)), brightness, contrast, saturation, mean_luma)
        if tint_rgb is not None:
            lights = torch.where(tinted.reshape(-1, 1, 1, 1), tint_light_source(lights, tint_rgb), lights)
    return lights


def blur_light_source(light: torch.Tensor, sigma, max_sigma: float | None = None, check_input: bool = True) -> torch.Tensor:
    """Gaussian blur with per-sample ``sigma`` (B,) in pixels of ``light`` (paper: [0.1, 3]).

    All samples share one kernel size, ``2 * ceil(3 * max_sigma) + 1`` (default: the largest
    ``sigma`` of the batch), and each gets exactly its own normalised Gaussian (kornia, zero
    border: no light outside the square). Pass the largest sigma a caller can draw as
    ``max_sigma`` to make the result independent of the batch. ``sigma`` is finite and > 0
    (``check_input=False``: the caller has checked it, e.g. in a validated record).
    """
    if check_input:
        check_parameter(sigma, "sigma", POSITIVE)
    sigma = torch.as_tensor(sigma, dtype=light.dtype, device=light.device).reshape(-1)
    size = 2 * math.ceil(3 * (float(sigma.max()) if max_sigma is None else float(max_sigma))) + 1
    if size < 3:
        return light
    if cpu_kernels(light) is not None and light.shape[1] <= 4:  # OpenCV filters up to 4 channels
        return _blur_separable_cv2(light, sigma.tolist(), size)
    return kornia.filters.gaussian_blur2d(light, (size, size), torch.stack([sigma, sigma], 1), border_type="constant")


def gaussian_taps(sigma: float, size: int) -> np.ndarray:
    """The normalised 1-D Gaussian of ``sigma`` px over ``size`` taps (kornia's kernel), float32,
    with the taps below :data:`BLUR_TAP_FLOOR` dropped from both ends (never the centre)."""
    taps = np.exp(_negative_squares(size) / (2 * sigma**2))
    taps /= taps.sum()
    keep = int(np.count_nonzero(taps[size // 2 :] >= BLUR_TAP_FLOOR))
    return taps[size // 2 - keep + 1 : size // 2 + keep].astype(np.float32)


@functools.lru_cache(maxsize=8)
def _negative_squares(size: int) -> np.ndarray:
    """``-(x ** 2)`` of the tap offsets ``x`` (float64, ``-(size // 2)`` to ``size // 2``) of
    :func:`gaussian_taps`, computed once per kernel size (read-only)."""
    x = np.arange(size, dtype=np.float64) - size // 2
    squares = -(x**2)
    squares.flags.writeable = False
    return squares


def _blur_separable_cv2(light: torch.Tensor, sigma: list[float], size: int) -> torch.Tensor:
    """:func:`blur_light_source` on CPU: each image filtered by ``cv2.sepFilter2D`` with its
    sample's :func:`gaussian_taps` (zero border), so no denormal tap is ever multiplied; in
    channels-last layout (one call for all channels), which the result keeps."""
    src = channels_last(light)
    out = torch.empty(light.shape, memory_format=torch.channels_last)
    target = channels_last(out)
    for i, s in enumerate(sigma):
        taps = gaussian_taps(s, size)
        cv2.sepFilter2D(src[i], -1, taps, taps, dst=target[i], borderType=cv2.BORDER_CONSTANT)
    return out


def placement_grid(center_xy, side, angle, flip, image_size) -> torch.Tensor:
    """Sampling grid of ``ss(L_S, s_F, p_i)`` for ``grid_sample`` (one per light).

    Parameters
    ----------
    center_xy : (M, 2) light centres ``p_i`` in output pixels (x right, y down).
    side : (M,) side of the placed square light source in output pixels (long side times ``s_F``).
    angle : (M,) rotation in radians (counter-clockwise on screen).
    flip : (M,) bool, mirror the light source horizontally before rotating.
    image_size : (H, W) of the output.

    Returns
    -------
    (M, H, W, 2) grid in the light source's normalised coordinates ([-1, 1] spans the square).
    """
    h, w = image_size
    device, dtype = center_xy.device, center_xy.dtype
    ys = torch.arange(h, device=device, dtype=dtype) + 0.5  # pixel centres
    xs = torch.arange(w, device=device, dtype=dtype) + 0.5
    half = side / 2
    mirror = torch.where(flip, -1.0, 1.0).to(dtype)
    cos = (torch.cos(angle) / half)[:, None, None]
    sin = (torch.sin(angle) / half)[:, None, None]
    dx = xs[None, None, :] - center_xy[:, 0, None, None]  # (M, 1, W)
    dy = ys[None, :, None] - center_xy[:, 1, None, None]  # (M, H, 1)
    # source = Mirror R(-angle) (p - p_i) / half, written straight into the grid's two planes
    grid = torch.empty(center_xy.shape[0], h, w, 2, device=device, dtype=dtype)
    torch.add(cos * mirror[:, None, None] * dx, sin * mirror[:, None, None] * dy, out=grid[..., 0])
    torch.add(-sin * dx, cos * dy, out=grid[..., 1])
    return grid


def place_light_sources(lights, owner, center_xy, side, angle, flip, batch_size, image_size, source=None) -> torch.Tensor:
    """``sum_i ss(L, s_F, p_i)`` per image: (B, 3, H, W) of the placed, summed light sources.

    ``lights`` (M, 3, S, S) is the (already encoded) light-source image of each placed light and
    ``owner`` (M,) long the image it belongs to; or, with ``source`` (M,) long, light ``m`` is
    ``lights[source[m]]`` (one light source shared by several lights, not copied). Bilinear
    resampling; outside the square is 0.

    On the CPU path (:func:`cpu_kernels`) each light is warped by ``cv2.warpAffine`` within its
    :func:`placement_boxes` only (the sampling of ``grid_sample`` on :func:`placement_grid` to
    within 2e-5: OpenCV quantises the sampling position to 1/32 px); elsewhere, one whole-frame
    ``grid_sample`` per light.
    """
    if cpu_kernels(lights) is not None:
        return _place_warp_affine(lights, owner, center_xy, side, angle, flip, batch_size, image_size, source)
    if source is not None:
        lights = lights.index_select(0, source)
    grid = placement_grid(center_xy, side, angle, flip, image_size)
    placed = F.grid_sample(lights, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    out = torch.zeros(batch_size, 3, *image_size, dtype=placed.dtype, device=placed.device)
    return out.index_add_(0, owner, placed)


def placement_boxes(center_xy, side, angle, source_size: int, image_size) -> np.ndarray:
    """Pixel box ``(y0, y1, x0, x1)`` (half-open, clipped to the frame) of each placed light, (M, 4).

    Every output pixel that :func:`place_light_sources` can make non-zero lies inside: the
    rotated square of half-side ``side / 2`` grown by the bilinear support (half a source pixel,
    ``side / (2 source_size)``) and one pixel of margin. A light outside the frame gets an empty box.
    """
    h, w = image_size
    turn = np.asarray(angle.tolist(), dtype=np.float64)
    spread = (np.abs(np.cos(turn)) + np.abs(np.sin(turn))).tolist()  # numpy's cos and sin, as ever
    boxes = []
    for (cx, cy), s, k in zip(center_xy.reshape(-1, 2).tolist(), side.tolist(), spread):
        reach = s / 2 * (1 + 1 / source_size) * k + 1  # float64 arithmetic in Python, as in numpy
        boxes.append((_clip(math.floor(cy - reach), h), _clip(math.ceil(cy + reach), h), _clip(math.floor(cx - reach), w), _clip(math.ceil(cx + reach), w)))
    return np.array(boxes, dtype=np.int64).reshape(-1, 4)


def _clip(value: int, size: int) -> int:
    """``value`` clipped to ``[0, size]``."""
    return min(max(value, 0), size)


def _placement_matrix(cx: float, cy: float, side: float, angle: float, flip: bool, size: int, x0: int, y0: int) -> np.ndarray:
    """The 2x3 map from box pixel ``(x, y)`` to source pixel: :func:`placement_grid`'s
    normalised coordinate ``g`` at the pixel centre ``(x0 + x + 0.5, y0 + y + 0.5)``, taken to
    ``grid_sample``'s pixel coordinate ``((g + 1) size - 1) / 2`` (``align_corners=False``)."""
    k = size / side  # source pixels per output pixel, i.e. (size / 2) / half
    mirror = -1.0 if flip else 1.0
    cos, sin = math.cos(angle), math.sin(angle)
    rows = np.array([[mirror * cos, mirror * sin], [-sin, cos]]) * k
    offset = rows @ np.array([x0 + 0.5 - cx, y0 + 0.5 - cy]) + (size - 1) / 2
    return np.concatenate([rows, offset[:, None]], 1)


def _place_warp_affine(lights, owner, center_xy, side, angle, flip, batch_size, image_size, source=None) -> torch.Tensor:
    """:func:`place_light_sources` on CPU: ``cv2.warpAffine`` of each light (channels last) within
    its box, straight into the output where no earlier light of that image reached, else added.
    The result is in ``torch.channels_last`` format (what the Eq. 4 kernel reads)."""
    size = lights.shape[-1]
    out = torch.empty(batch_size, lights.shape[1], *image_size, memory_format=torch.channels_last)
    target, sources_hwc = channels_last(out), channels_last(lights)  # one warp per light
    boxes = placement_boxes(center_xy, side, angle, size, image_size).tolist()
    owners = owner.tolist()
    sources = range(len(owners)) if source is None else source.tolist()  # light m's source
    drawn: list[list] = [[] for _ in range(batch_size)]  # the boxes filled so far, per image
    for b in range(batch_size):  # zero outside the box of each image's first light (it fills its box)
        first = next(((y0, y1, x0, x1) for i, (y0, y1, x0, x1) in zip(owners, boxes) if i == b and y1 > y0 and x1 > x0), None)
        _zero_outside(target[b], first)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    params = zip(owners, sources, center_xy.tolist(), side.tolist(), angle.tolist(), flip.tolist(), boxes)
    for b, m, (cx, cy), s, a, f, (y0, y1, x0, x1) in params:
        if y1 <= y0 or x1 <= x0:
            continue
        matrix = _placement_matrix(cx, cy, s, a, f, size, x0, y0)
        overlaps = any(y0 < q1 and q0 < y1 and x0 < r1 and r0 < x1 for q0, q1, r0, r1 in drawn[b])
        region = target[b, y0:y1, x0:x1]
        if overlaps:  # cv2.add: the same sum as numpy's +=, 2x faster on a strided region
            cv2.add(region, cv2.warpAffine(sources_hwc[m], matrix, (x1 - x0, y1 - y0), flags=flags, borderMode=cv2.BORDER_CONSTANT), dst=region)
        else:  # nothing drawn there yet: the warp writes every pixel of its box
            cv2.warpAffine(sources_hwc[m], matrix, (x1 - x0, y1 - y0), dst=region, flags=flags, borderMode=cv2.BORDER_CONSTANT)
        drawn[b].append((y0, y1, x0, x1))
    return out


def _zero_outside(frame: np.ndarray, box) -> None:
    """Set ``frame`` (H, W, C) to 0 outside ``box`` ``(y0, y1, x0, x1)`` (everywhere if None)."""
    if box is None:
        frame[...] = 0.0
        return
    y0, y1, x0, x1 = box
    frame[:y0], frame[y1:] = 0.0, 0.0
    frame[y0:y1, :x0], frame[y0:y1, x1:] = 0.0, 0.0


def composite_gamma(image, light_sum, darken, gamma, rolloff: bool = False, exposure=None) -> torch.Tensor:
    """Paper Eq. 4: ``clip(((s_d I) ** g_f + light_sum) ** (1 / g_f), 0, 1)``.

    ``image`` sRGB-like (B, 3, H, W); ``light_sum`` the summed light sources already raised to
    ``g_f`` (B, 3, H, W), i.e. the light added in the compositing's linear space; ``darken``
    ``s_d`` and ``gamma`` ``g_f`` per-sample (B,).

    ``rolloff=True`` replaces the hard clip of the added light by :func:`soft_add`: the excess
    fills the headroom above the darkened image smoothly instead of turning flat white.
    ``exposure`` (B,), optional, multiplies the whole linear frame (the camera's exposure)
    before the roll-off or clip.

    On the CPU path (:func:`cpu_kernels`) one fused pass; the powers only where light is added.
    """
    kernel = cpu_kernels(image, light_sum)
    out = None if kernel is None else kernel.composite(image, light_sum, darken, gamma, rolloff, exposure)
    if out is not None:
        return out
    base = safe_pow(image * per_sample(darken, image), gamma)
    if exposure is not None:
        e = per_sample(exposure, image)
        base, light_sum = base * e, light_sum * e
    linear = soft_add(base, light_sum) if rolloff else base + light_sum
    return torch.clamp(safe_pow(linear, 1.0 / per_sample(gamma, image)), 0.0, 1.0)


def auto_exposure(image, light_sum, darken, gamma, target) -> torch.Tensor:
    """Exposure (B,) that brings the frame's metered mean down to ``target``, never up.

    The meter reads the mean linear luminance of the composited frame clipped at white
    (``(s_d I) ** g_f + light_sum``, as a sensor sees it); the exposure is
    ``min(1, target / mean)``, so a frame already darker than ``target`` keeps its exposure (a
    camera's gain is limited) and one flooded by its lights is darkened as an auto-exposure
    does. Each sample is metered on its own (a batch equals its samples bit for bit).
    """
    kernel = cpu_kernels(image, light_sum)
    mean = None if kernel is None else kernel.meter(image, light_sum, darken, gamma)
    if mean is None:
        linear = (safe_pow(image * per_sample(darken, image), gamma) + light_sum).clamp(max=1.0)
        luma = _luma(linear)
        mean = torch.stack([luma[i].double().mean() for i in range(luma.shape[0])])
    mean = mean.to(image.dtype)
    return torch.clamp(torch.as_tensor(target, dtype=image.dtype, device=image.device) / mean.clamp(min=1e-12), max=1.0)


def soft_add(base: torch.Tensor, excess: torch.Tensor) -> torch.Tensor:
    """``base + h (1 - exp(-excess / h))`` with headroom ``h = 1 - base``: a highlight shoulder.

    Linear values ``base`` in [0, 1] and added light ``excess`` >= 0. Pixels without added light
    are unchanged, small additions pass with slope 1, and the sum approaches the white level
    without reaching it, so a lit surface keeps its gradient where a hard clip makes a flat
    white patch (the added light reaches 99 % of the headroom at ``excess = 4.6 h``).
    """
    headroom = (1.0 - base).clamp(min=1e-6)
    return base + headroom * -torch.expm1(-excess / headroom)


def encode_light_source(light: torch.Tensor, gamma) -> torch.Tensor:
    """Bank linear light (``E ** 2.2``) -> the paper's ``L_S ** g_f``, i.e. ``L ** (g_f / 2.2)``."""
    kernel = cpu_kernels(light)
    encoded = None if kernel is None or light.ndim != 4 else kernel.encode(light, gamma)
    if encoded is not None:
        return encoded
    return safe_pow(light, per_sample(gamma, light) / BANK_GAMMA, floor=1e-12) * (light > 0)


@functools.lru_cache(maxsize=1)
def cct_table(lo: float = 1700.0, hi: float = 7000.0, step: float = 25.0) -> tuple[torch.Tensor, torch.Tensor]:
    """CCT grid (K) and linear sRGB colours (max 1), computed once with colour-science."""
    from ..optics import cct_to_linear_srgb

    kelvin = np.arange(lo, hi + step / 2, step)
    rgb = np.stack([cct_to_linear_srgb(t) for t in kelvin])
    return torch.from_numpy(kelvin).float(), torch.from_numpy(rgb).float()


def cct_to_rgb(kelvin: torch.Tensor) -> torch.Tensor:
    """Linear sRGB (max 1) of colour temperatures ``kelvin`` (any shape), from :func:`cct_table`.

    Linear interpolation between 25 K grid points (colour changes by < 0.3 % per step).
    ``kelvin`` is finite and > 0; values outside the table's 1700-7000 K take its end colours.
    """
    check_parameter(kelvin, "kelvin", POSITIVE)
    grid, rgb = cct_table()
    k = kelvin.float().clamp(float(grid[0]), float(grid[-1]))
    pos = (k - grid[0]) / (grid[1] - grid[0])
    i = pos.floor().long().clamp(max=len(grid) - 2)
    frac = (pos - i)[..., None]
    return rgb[i] * (1 - frac) + rgb[i + 1] * frac
