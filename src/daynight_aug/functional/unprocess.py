"""Unprocessing: the inverse camera ISP and its forward ISP (Brooks et al. 2019).

Implements, from the equations of Brooks, Mildenhall, Xue, Chen, Sharlet, Barron, "Unprocessing
Images for Learned Raw Denoising" (CVPR 2019), Sec. 3 "Raw Image Pipeline", both directions of a
simple camera pipeline:

``unprocess`` (sRGB-encoded image -> camera-linear raw)::

    inverse tone curve -> inverse gamma -> rgb->cam CCM -> inverse WB and brightness gains
    ("safe", highlight preserving) -> clip [0, 1] -> RGGB Bayer mosaic

``process`` (camera-linear raw -> sRGB-encoded image)::

    WB and brightness gains -> clip [0, 1] -> bilinear demosaic -> cam->rgb CCM -> clip [0, 1]
    -> gamma -> smoothstep tone curve -> crop to the original size

Domains, named in every docstring:

- *sRGB-encoded*: display values in [0, 1] as stored in an ordinary 8-bit photo (tone-mapped and
  gamma-compressed).
- *linear*: linear-light sRGB primaries, after undoing the tone curve and gamma.
- *camera-linear raw*: linear values in the camera's colour space, before white balance, in [0, 1]
  (1 = sensor saturation). Either a full 3-channel image ``(B, 3, H, W)`` or an RGGB mosaic packed
  as ``(B, 4, ceil(H/2), ceil(W/2))`` with channel order **R, Gr, Gb, B**: ``R`` at even rows and
  even columns, ``Gr`` at even rows / odd columns (green on red rows), ``Gb`` at odd rows / even
  columns (green on blue rows), ``B`` at odd rows and odd columns.

All functions are pure: batched over a leading ``B`` dimension with per-sample parameters, no global
RNG, no in-place change of an input, CPU and CUDA. ``dtype`` in == ``dtype`` out; float16 and
bfloat16 are computed in float32 internally, float64 stays float64.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .._checks import check_finite, check_image, check_tensor
from .color import safe_pow

__all__ = [
    "XYZ_TO_CAM_MATRICES",
    "SRGB_TO_XYZ_D65",
    "cam_to_rgb",
    "check_unprocess_params",
    "smoothstep",
    "inverse_smoothstep",
    "gamma_compression",
    "gamma_expansion",
    "apply_ccm",
    "safe_invert_gains",
    "apply_gains",
    "mosaic",
    "demosaic",
    "unprocess",
    "process",
]

#: The four XYZ -> camera matrices of Brooks et al. 2019 (Sec. 3, "Color Correction"), one per
#: camera; a random convex combination of them models an unknown camera. Shape ``(4, 3, 3)``.
XYZ_TO_CAM_MATRICES: tuple[tuple[tuple[float, ...], ...], ...] = (
    ((1.0234, -0.2969, -0.2266), (-0.5625, 1.6328, -0.0469), (-0.0703, 0.2188, 0.6406)),
    ((0.4913, -0.0541, -0.0202), (-0.613, 1.3513, 0.2906), (-0.1564, 0.2151, 0.7183)),
    ((0.838, -0.263, -0.0639), (-0.2887, 1.0725, 0.2496), (-0.0627, 0.1427, 0.5438)),
    ((0.6596, -0.2079, -0.0562), (-0.4782, 1.3016, 0.1933), (-0.097, 0.1581, 0.5181)),
)

#: Linear sRGB (D65 white) -> CIE XYZ, IEC 61966-2-1 primaries. Shape ``(3, 3)``.
SRGB_TO_XYZ_D65: tuple[tuple[float, ...], ...] = (
    (0.4124564, 0.3575761, 0.1804375),
    (0.2126729, 0.7151522, 0.0721750),
    (0.0193339, 0.1191920, 0.9503041),
)


_EPS = 1e-8
_GAMMA = 2.2
_HIGHLIGHT_THRESHOLD = 0.9
_LOW_PRECISION = (torch.float16, torch.bfloat16)


# --------------------------------------------------------------------------------------------------
# helpers


def _compute_dtype(dtype: torch.dtype) -> torch.dtype:
    """float16/bfloat16 -> float32 (compute dtype); float32/float64 unchanged."""
    return torch.float32 if dtype in _LOW_PRECISION else dtype


def _up(x: torch.Tensor) -> torch.Tensor:
    """``x`` in its compute dtype (no copy for float32/float64)."""
    return x.to(_compute_dtype(x.dtype))


def _per_sample(value: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A ``(B,)`` parameter as ``(B, 1, 1, 1)`` on ``like``'s device and dtype."""
    return value.to(device=like.device, dtype=like.dtype).reshape(-1, 1, 1, 1)


def _check_batched(x, name: str, channels: tuple[int, ...]) -> torch.Tensor:
    """Validate a floating ``(B, C, H, W)`` tensor with ``C`` in ``channels``."""
    check_tensor(x, name)
    expected = " or ".join(str(c) for c in channels)
    if x.ndim != 4 or x.shape[1] not in channels:
        raise ValueError(
            f"{name}: expected shape (B, C, H, W) with C = {expected}, got {tuple(x.shape)}"
        )
    if x.shape[-1] == 0 or x.shape[-2] == 0:
        raise ValueError(f"{name}: expected non-empty spatial dimensions, got {tuple(x.shape)}")
    return x


def check_gain(value, name: str, batch: int) -> torch.Tensor:
    check_tensor(value, name)
    if value.shape != (batch,):
        raise ValueError(f"{name}: expected shape ({batch},), got {tuple(value.shape)}")
    return value


# --------------------------------------------------------------------------------------------------
# parameters


# --------------------------------------------------------------------------------------------------
# building blocks (each pure, any shape unless stated)


def smoothstep(x: torch.Tensor) -> torch.Tensor:
    """Global tone curve ``3x^2 - 2x^3`` on ``x`` clipped to [0, 1].

    Brooks et al. 2019, Sec. 3 "Tone Mapping" (smoothstep). Input: gamma-compressed linear values;
    output: sRGB-encoded values in [0, 1]. Any shape.
    """
    y = _up(x).clamp(0.0, 1.0)
    return (y * y * (3.0 - 2.0 * y)).to(x.dtype)


def inverse_smoothstep(x: torch.Tensor) -> torch.Tensor:
    """Inverse tone curve ``0.5 - sin(asin(1 - 2x) / 3)`` on ``x`` clipped to [0, 1].

    Brooks et al. 2019, Sec. 3 "Tone Mapping" (inverse smoothstep; exact inverse on [0, 1] by the
    triple-angle identity ``sin(3t) = 3 sin t - 4 sin^3 t``). Input: sRGB-encoded values; output:
    gamma-compressed linear values in [0, 1]. Any shape.
    """
    y = _up(x).clamp(0.0, 1.0)
    return (0.5 - torch.sin(torch.asin(1.0 - 2.0 * y) / 3.0)).to(x.dtype)


def gamma_compression(x: torch.Tensor, gamma: float = _GAMMA) -> torch.Tensor:
    """Gamma ``max(x, 1e-8)^(1/gamma)`` (default 2.2), linear -> gamma-compressed.

    Brooks et al. 2019, Sec. 3 "Gamma Compression". Any shape; values >= 0 expected.
    """
    return safe_pow(_up(x), 1.0 / gamma, _EPS).to(x.dtype)


def gamma_expansion(x: torch.Tensor, gamma: float = _GAMMA) -> torch.Tensor:
    """Inverse gamma ``max(x, 1e-8)^gamma`` (default 2.2), gamma-compressed -> linear.

    Brooks et al. 2019, Sec. 3 "Gamma Compression" (inverted). Any shape; values >= 0 expected.
    """
    return safe_pow(_up(x), gamma, _EPS).to(x.dtype)


def apply_ccm(image: torch.Tensor, ccm: torch.Tensor) -> torch.Tensor:
    """Per-pixel colour matrix: ``out[b, :, y, x] = ccm[b] @ image[b, :, y, x]``.

    Brooks et al. 2019, Sec. 3 "Color Correction". ``image``: linear values ``(B, 3, H, W)`` (linear
    sRGB or camera-linear, whichever space ``ccm`` maps from); ``ccm``: ``(B, 3, 3)`` (or
    ``(3, 3)``, shared). Returns ``(B, 3, H, W)`` in ``image``'s dtype.
    """
    _check_batched(image, "image", (3,))
    check_tensor(ccm, "ccm")
    if ccm.shape not in ((3, 3), (image.shape[0], 3, 3)):
        raise ValueError(
            f"ccm: expected shape (3, 3) or ({image.shape[0]}, 3, 3), got {tuple(ccm.shape)}"
        )
    x = _up(image)
    m = ccm.to(device=x.device, dtype=x.dtype).expand(x.shape[0], 3, 3)[..., None, None]
    # explicit multiply-adds, not a batched matmul: bit-identical whatever the batch size
    out = m[:, :, 0] * x[:, 0:1] + m[:, :, 1] * x[:, 1:2] + m[:, :, 2] * x[:, 2:3]
    return out.to(image.dtype)


def _inverse_gains(red_gain, blue_gain, brightness_gain, like: torch.Tensor) -> torch.Tensor:
    """``(B, 3, 1, 1)`` per-channel inverse gains ``[1/r, 1, 1/b] / brightness``."""
    r, bl, k = (_per_sample(g, like) for g in (red_gain, blue_gain, brightness_gain))
    return torch.cat([1.0 / r, torch.ones_like(r), 1.0 / bl], dim=1) / k


def safe_invert_gains(
    image: torch.Tensor,
    red_gain: torch.Tensor,
    blue_gain: torch.Tensor,
    brightness_gain: torch.Tensor,
    threshold: float = _HIGHLIGHT_THRESHOLD,
) -> torch.Tensor:
    """Highlight-preserving inverse of white balance and brightness gain (not clipped).

    Brooks et al. 2019, Sec. 3 "White Balance" / "Digital Gain". With per-channel inverse gains
    ``g = [1/red, 1, 1/blue] / brightness`` and the per-pixel mean ``gray = mean_c image``::

        mask = (max(gray - t, 0) / (1 - t))^2          # t = threshold = 0.9
        safe = max(mask + (1 - mask) * g, g)
        out  = image * safe

    ``mask`` is 0 up to ``gray = t`` (plain inversion: ``out = g * image``, exactly undone by
    ``apply_gains``), rises with zero slope at ``t`` and reaches 1 at ``gray = 1``, where
    ``safe = 1``: saturated pixels stay saturated instead of being darkened to ``g < 1`` with a
    colour cast. For ``g >= 1`` the blend ``mask + (1 - mask) g <= g``, so the ``max`` keeps ``g``:
    the blend only ever lifts darkening gains towards 1.

    ``image``: camera-linear ``(B, 3, H, W)`` before white balance is undone; gains ``(B,)``.
    """
    _check_batched(image, "image", (3,))
    b = image.shape[0]
    for name, g in (("red_gain", red_gain), ("blue_gain", blue_gain),
                    ("brightness_gain", brightness_gain)):
        check_gain(g, name, b)
    x = _up(image)
    g = _inverse_gains(red_gain, blue_gain, brightness_gain, x)
    gray = (x[:, 0:1] + x[:, 1:2] + x[:, 2:3]) / 3  # explicit: batch-size independent bits
    mask = ((gray - threshold).clamp(min=0.0) / (1.0 - threshold)).square()
    safe = torch.maximum(mask + (1.0 - mask) * g, g)
    return (x * safe).to(image.dtype)


def apply_gains(
    raw: torch.Tensor,
    red_gain: torch.Tensor,
    blue_gain: torch.Tensor,
    brightness_gain: torch.Tensor,
) -> torch.Tensor:
    """Forward white balance and brightness: multiply by ``[red, 1, (1,) blue] * brightness``.

    Brooks et al. 2019, Sec. 3 "White Balance" / "Digital Gain". ``raw``: camera-linear, either
    3-channel ``(B, 3, H, W)`` (R, G, B) or packed RGGB ``(B, 4, h, w)`` (R, Gr, Gb, B);
    gains ``(B,)``.
    Not clipped. Returns the same shape and dtype.
    """
    _check_batched(raw, "raw", (3, 4))
    b = raw.shape[0]
    for name, g in (("red_gain", red_gain), ("blue_gain", blue_gain),
                    ("brightness_gain", brightness_gain)):
        check_gain(g, name, b)
    x = _up(raw)
    r, bl, k = (_per_sample(g, x) for g in (red_gain, blue_gain, brightness_gain))
    one = torch.ones_like(r)
    gains = [r, one, bl] if x.shape[1] == 3 else [r, one, one, bl]
    return (x * (torch.cat(gains, dim=1) * k)).to(raw.dtype)


def _pad_to_even(x: torch.Tensor) -> torch.Tensor:
    """Reflect-pad the bottom row / right column of an odd-sized ``(B, C, H, W)``.

    A dimension of size 1 cannot be reflected and is replicated instead.
    """
    h, w = x.shape[-2:]
    if h % 2:
        x = F.pad(x, (0, 0, 0, 1), mode="reflect" if h > 1 else "replicate")
    if w % 2:
        x = F.pad(x, (0, 1, 0, 0), mode="reflect" if w > 1 else "replicate")
    return x


def mosaic(image: torch.Tensor) -> torch.Tensor:
    """RGGB Bayer mosaic, packed: ``(B, 3, H, W)`` -> ``(B, 4, ceil(H/2), ceil(W/2))``.

    Brooks et al. 2019, Sec. 3 "Demosaicing" (inverted: keep one colour per pixel). Channels are
    **R** (even row, even col), **Gr** (even row, odd col), **Gb** (odd row, even col), **B** (odd
    row, odd col). Odd ``H`` / ``W`` are reflect-padded by one row / column first (replicated for a
    size of 1); ``demosaic`` + crop restores the size. Values are copied, not changed (camera-linear
    in, camera-linear out); dtype preserved.
    """
    _check_batched(image, "image", (3,))
    return _mosaic(image)


def _mosaic(image: torch.Tensor) -> torch.Tensor:
    x = _pad_to_even(image)
    return torch.stack(
        [x[:, 0, 0::2, 0::2], x[:, 1, 0::2, 1::2], x[:, 1, 1::2, 0::2], x[:, 2, 1::2, 1::2]],
        dim=1,
    )


def demosaic(raw: torch.Tensor) -> torch.Tensor:
    """Bilinear demosaicing of a packed RGGB mosaic: ``(B, 4, h, w)`` -> ``(B, 3, 2h, 2w)``.

    Brooks et al. 2019, Sec. 3 "Demosaicing" (bilinear interpolation). Equivalent to re-assembling
    the ``(B, 1, 2h, 2w)`` mosaic, reflect-padding it by one pixel and filtering its sparse R, G, B
    planes with ``[[1,2,1],[2,4,2],[1,2,1]]/4`` (R, B) and ``[[0,1,0],[1,4,1],[0,1,0]]/4`` (G), but
    computed on the packed half-resolution planes (each missing value is the mean of its 2 or 4
    same-colour neighbours), with no multiplications by the kernels' zeros. A one-pixel
    reflection of the mosaic keeps the Bayer phase and equals replicating each packed plane by one
    sample, which is how the border is handled. Known samples are kept exactly;
    constant fields are reproduced everywhere, fields linear in the pixel coordinates everywhere
    except the one-pixel border. Camera-linear in and out; dtype preserved. Crop the result to the
    original size of an odd-sized image (``process`` does).
    """
    _check_batched(raw, "raw", (4,))
    x = _up(raw)
    b, _, h, w = x.shape
    p = F.pad(x, (1, 1, 1, 1), mode="replicate")

    def at(c: int, di: int, dj: int) -> torch.Tensor:  # packed plane c at (i + di, j + dj)
        return p[:, c, 1 + di : 1 + di + h, 1 + dj : 1 + dj + w]

    r, gr, gb, bl = x.unbind(1)
    # phase (0, 0), red sites (2i, 2j)
    g_at_r = 0.25 * (at(1, 0, 0) + at(1, 0, -1) + at(2, 0, 0) + at(2, -1, 0))
    b_at_r = 0.25 * (at(3, 0, 0) + at(3, -1, 0) + at(3, 0, -1) + at(3, -1, -1))
    # phase (0, 1), green sites on red rows (2i, 2j + 1)
    r_at_gr = 0.5 * (at(0, 0, 0) + at(0, 0, 1))
    b_at_gr = 0.5 * (at(3, 0, 0) + at(3, -1, 0))
    # phase (1, 0), green sites on blue rows (2i + 1, 2j)
    r_at_gb = 0.5 * (at(0, 0, 0) + at(0, 1, 0))
    b_at_gb = 0.5 * (at(3, 0, 0) + at(3, 0, -1))
    # phase (1, 1), blue sites (2i + 1, 2j + 1)
    r_at_b = 0.25 * (at(0, 0, 0) + at(0, 1, 0) + at(0, 0, 1) + at(0, 1, 1))
    g_at_b = 0.25 * (at(1, 0, 0) + at(1, 1, 0) + at(2, 0, 0) + at(2, 0, 1))
    # (B, 12, h, w) with channel = 4 * colour + phase, phase = 2 * row parity + column parity,
    # which is the layout pixel_shuffle turns into (B, 3, 2h, 2w).
    out = torch.stack(
        [
            r, r_at_gr, r_at_gb, r_at_b,
            g_at_r, gr, gb, g_at_b,
            b_at_r, b_at_gr, b_at_gb, bl,
        ],
        dim=1,
    )
    return F.pixel_shuffle(out, 2).to(raw.dtype)


# --------------------------------------------------------------------------------------------------
# pipelines


def cam_to_rgb(rgb_to_cam: torch.Tensor) -> torch.Tensor:
    """``(B, 3, 3)`` camera-linear -> linear sRGB matrices, ``inverse(rgb_to_cam)``.

    Inverted in float64 (where the device supports it) and returned in ``rgb_to_cam``'s dtype.
    Rows sum to 1, like ``rgb_to_cam``'s, since ``M 1 = 1`` implies ``M^-1 1 = 1``.
    """
    work = torch.float32 if rgb_to_cam.device.type == "mps" else torch.float64
    return torch.linalg.inv(rgb_to_cam.to(work)).to(rgb_to_cam.dtype)


def check_unprocess_params(params, batch: int, name: str = "params") -> None:
    """Raise ``TypeError``/``ValueError`` naming ``name`` unless ``params`` is an unprocessing
    record of ``batch`` samples (e.g. :class:`daynight_aug.transforms.unprocessing.UnprocessParams`:
    ``rgb_to_cam`` (B, 3, 3) and ``red_gain``, ``blue_gain``, ``brightness_gain`` (B,)) with a
    finite ``rgb_to_cam`` and finite positive gains (reads the values: a host sync on CUDA)."""
    fields = ("rgb_to_cam", "red_gain", "blue_gain", "brightness_gain")
    if not all(isinstance(getattr(params, f, None), torch.Tensor) for f in fields):
        raise TypeError(f"{name}: expected an unprocessing record ({', '.join(fields)}), got {type(params).__name__}")
    if params.rgb_to_cam.ndim != 3 or tuple(params.rgb_to_cam.shape) != (batch, 3, 3):
        raise ValueError(
            f"{name}: expected batch size {batch} (the image's), got {params.rgb_to_cam.shape[0]} (rgb_to_cam of shape {tuple(params.rgb_to_cam.shape)})"
        )
    gains = (params.red_gain, params.blue_gain, params.brightness_gain)
    ok = bool(torch.isfinite(params.rgb_to_cam).all()) and all(
        bool((torch.isfinite(g) & (g > 0)).all()) for g in gains
    )
    if not ok:
        raise ValueError(f"{name}: expected a finite rgb_to_cam and finite positive gains")


def unprocess(
    image: torch.Tensor, params, mosaic: bool = True, check_input: bool = True
) -> torch.Tensor:
    """Inverse ISP: sRGB-encoded image -> camera-linear raw (Brooks et al. 2019, Sec. 3).

    Steps: ``inverse_smoothstep`` (inverse tone curve ``0.5 - sin(asin(1 - 2x)/3)``),
    ``gamma_expansion`` (``max(x, 1e-8)^2.2``, -> linear sRGB), ``apply_ccm`` with
    ``params.rgb_to_cam`` (-> camera-linear), ``safe_invert_gains`` (divide by the white-balance
    and brightness gains, highlight preserving), clip to [0, 1] (sensor saturation), then the RGGB
    ``mosaic``.

    Parameters
    ----------
    image : torch.Tensor
        sRGB-encoded, ``(B, 3, H, W)`` or ``(3, H, W)``, values in [0, 1], finite; float32, float64,
        float16 or bfloat16.
    params : UnprocessParams (:mod:`daynight_aug.transforms.unprocessing`)
        Batch size ``B`` (1 for an unbatched image).
    mosaic : bool
        True (default): return the packed RGGB mosaic ``(B, 4, ceil(H/2), ceil(W/2))``, channels
        R, Gr, Gb, B (odd sizes are reflect-padded internally; pass ``(H, W)`` to ``process``).
        False: return the full camera-linear image ``(B, 3, H, W)``.
    check_input : bool
        False: the caller has checked ``image`` (finite, ``(B, 3, H, W)``, resampling overshoot
        clamped) and ``params`` (:func:`check_unprocess_params`); no checks, no host sync.

    Returns
    -------
    torch.Tensor
        Camera-linear raw in [0, 1], same dtype as ``image`` (unbatched if ``image`` was).
    """
    if check_input:
        batched, unbatched = check_image(image, "image")
        check_unprocess_params(params, batched.shape[0])
    else:
        unbatched = image.ndim == 3
        batched = image[None] if unbatched else image
    raw = _unprocess(batched, params, mosaic)
    return raw[0] if unbatched else raw


def _unprocess(batched: torch.Tensor, params, mosaic: bool) -> torch.Tensor:
    """:func:`unprocess` of a checked ``(B, 3, H, W)`` image and record (no host sync)."""
    x = _up(batched)
    linear = gamma_expansion(inverse_smoothstep(x))
    cam = apply_ccm(linear, params.rgb_to_cam)
    cam = safe_invert_gains(cam, params.red_gain, params.blue_gain, params.brightness_gain)
    raw = cam.clamp(0.0, 1.0)
    if mosaic:
        raw = _mosaic(raw)
    return raw.to(batched.dtype)


def _check_size(size, raw: torch.Tensor) -> tuple[int, int]:
    h, w = raw.shape[-2:]
    packed = raw.shape[1] == 4
    if size is None:
        return (2 * h, 2 * w) if packed else (h, w)
    if (not isinstance(size, (tuple, list)) or len(size) != 2
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in size)):
        raise TypeError(f"size: expected a pair of ints (H, W), got {size!r}")
    H, W = size
    ok = (H in (2 * h - 1, 2 * h) and W in (2 * w - 1, 2 * w)) if packed else (H, W) == (h, w)
    if not ok:
        if packed:
            want = f"H in ({2 * h - 1}, {2 * h}), W in ({2 * w - 1}, {2 * w})"
        else:
            want = f"({h}, {w})"
        raise ValueError(
            f"size: expected {want} for raw of shape {tuple(raw.shape)}, got {tuple(size)}"
        )
    return H, W


def process(
    raw: torch.Tensor, params, size: tuple[int, int] | None = None, check_input: bool = True
) -> torch.Tensor:
    """Forward ISP: camera-linear raw -> sRGB-encoded image (Brooks et al. 2019, Sec. 3).

    Steps: ``apply_gains`` (times red/blue white-balance gains and the brightness gain), clip to
    [0, 1] (as Brooks et al. do before demosaicing), ``demosaic`` (bilinear, skipped for a 3-channel
    raw), ``apply_ccm`` with ``cam_to_rgb = inverse(rgb_to_cam)`` (-> linear sRGB), clip to [0, 1],
    ``gamma_compression`` (``max(x, 1e-8)^(1/2.2)``), ``smoothstep`` (``3x^2 - 2x^3``), crop to
    ``size``. Exactly inverts ``unprocess`` where nothing was clipped and the highlight blend was
    inactive (per-pixel camera-linear mean <= 0.9), for 3-channel raw; with the mosaic, up to the
    bilinear demosaicing error (zero on constant fields, and on fields linear in space away from
    the border).

    Parameters
    ----------
    raw : torch.Tensor
        Camera-linear, finite (values outside [0, 1], e.g. from noise, are allowed; they are
        clipped after the gains). Packed RGGB ``(B, 4, h, w)`` (R, Gr, Gb, B) or full 3-channel
        ``(B, 3, H, W)``; also unbatched ``(4, h, w)`` / ``(3, H, W)``.
    params : UnprocessParams (:mod:`daynight_aug.transforms.unprocessing`)
        The parameters ``unprocess`` used, batch size ``B``.
    size : (int, int) or None
        Original image size ``(H, W)``; for a mosaic ``H`` is ``2h`` or ``2h - 1`` (``W`` likewise).
        None: ``(2h, 2w)`` for a mosaic, ``(H, W)`` for 3-channel raw.
    check_input : bool
        False: the caller has checked ``raw`` (finite, of a shape above) and ``params``; only
        ``size`` is checked (no host sync).

    Returns
    -------
    torch.Tensor
        sRGB-encoded ``(B, 3, H, W)`` in [0, 1], same dtype as ``raw`` (unbatched if ``raw`` was).
    """
    if check_input:
        _check_raw(raw)
    unbatched = raw.ndim == 3
    batched = raw.unsqueeze(0) if unbatched else raw
    H, W = _check_size(size, batched)
    if check_input:
        check_unprocess_params(params, batched.shape[0])
    out = _process(batched, params, (H, W))
    return out[0] if unbatched else out


def _check_raw(raw) -> None:
    """``raw`` a finite tensor of shape ``(B, 4, h, w)``, ``(B, 3, H, W)``, ``(4, h, w)`` or ``(3, H, W)``."""
    check_tensor(raw, "raw")
    if raw.ndim not in (3, 4) or raw.shape[-3] not in (3, 4):
        raise ValueError(
            "raw: expected shape (B, 4, h, w), (B, 3, H, W), (4, h, w) or (3, H, W), "
            f"got {tuple(raw.shape)}"
        )
    batched = raw.unsqueeze(0) if raw.ndim == 3 else raw
    _check_batched(batched, "raw", (3, 4))
    check_finite(batched, "raw")


def _process(batched: torch.Tensor, params, size: tuple[int, int]) -> torch.Tensor:
    """:func:`process` of a checked, finite ``(B, 4 or 3, h, w)`` raw, record and ``size``
    (no host sync)."""
    x = _up(batched)
    x = apply_gains(x, params.red_gain, params.blue_gain, params.brightness_gain).clamp(0.0, 1.0)
    if x.shape[1] == 4:
        x = demosaic(x)[..., : size[0], : size[1]]
    linear = apply_ccm(x, cam_to_rgb(params.rgb_to_cam)).clamp(0.0, 1.0)
    return smoothstep(gamma_compression(linear)).clamp(0.0, 1.0).to(batched.dtype)
