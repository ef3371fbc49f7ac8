"""Raw files through rawpy (LibRaw): Bayer DN, white level, CFA, white balance and colour matrix.

:func:`read_raw` opens any raw file LibRaw reads (DNG, CR2, CR3, NEF, ARW, RAF with a Bayer
sensor, ...) into a :class:`RawFrame`; :func:`write_dng` writes one back as a minimal DNG
(uncompressed CFA, ``tifffile``, which ships with scikit-image); :func:`day_to_night_raw` turns a
day frame into a noisy night frame in Bayer DN with an :class:`~daynight_aug.ImagingNoise`'s noise;
:func:`preview` develops a frame into an sRGB image.

Units: ``bayer_dn`` is in DN with the black level subtracted (bias frames keep their negative
values); ``white_level`` is the largest value above black, in DN.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np
import torch

from .functional.unprocess import SRGB_TO_XYZ_D65, demosaic, gamma_compression

__all__ = ["RawFrame", "day_to_night_raw", "preview", "read_raw", "write_dng"]

_CFA_CODES = {"R": 0, "G": 1, "B": 2}  # DNG CFAPattern colour codes
_D65 = 21  # DNG CalibrationIlluminant code
_RATIONAL = 10_000  # denominator of the rationals written to a DNG


@dataclass(frozen=True)
class RawFrame:
    """One raw frame.

    Attributes
    ----------
    bayer_dn : numpy.ndarray
        ``(H, W)`` float32 mosaic in DN, black level subtracted (visible area).
    white_level : float
        Saturation in DN above the black level.
    cfa_pattern : str
        Colours of the 2x2 sites ``(0, 0), (0, 1), (1, 0), (1, 1)``, e.g. ``"RGGB"``.
    white_balance : tuple of float
        As-shot white-balance multipliers ``(R, G, B)``, normalised to ``G = 1``.
    cam_to_srgb : numpy.ndarray
        ``(3, 3)`` matrix from white-balanced camera RGB to linear sRGB (rows sum to 1).
    iso : float or None
        ISO from the file's metadata; None where the file carries none.
    path : str
        The file it was read from ("" for a frame made in memory).
    """

    bayer_dn: np.ndarray
    white_level: float
    cfa_pattern: str = "RGGB"
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    cam_to_srgb: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    iso: float | None = None
    path: str = ""


def read_raw(path) -> RawFrame:
    """Read a raw file with rawpy into a :class:`RawFrame`.

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` naming the file when LibRaw
    cannot read it (unsupported, corrupt or not a raw file) or its sensor is not a 2x2 Bayer
    mosaic (X-Trans, Foveon, linear DNG).
    """
    import rawpy

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such raw file")
    try:
        with rawpy.imread(path) as raw:
            pattern = raw.raw_pattern
            if pattern is None or pattern.shape != (2, 2) or raw.num_colors < 3:
                raise ValueError(
                    f"{path}: expected a 2x2 Bayer CFA sensor, got raw type {raw.raw_type.name} "
                    "(X-Trans, Foveon and linear raws are not supported)"
                )
            colours = raw.color_desc.decode("ascii")
            black = np.asarray(raw.black_level_per_channel, dtype=np.float32)
            bayer_dn = raw.raw_image_visible.astype(np.float32) - black[raw.raw_colors_visible]
            return RawFrame(
                bayer_dn=bayer_dn,
                white_level=float(raw.white_level - black.max()),
                cfa_pattern="".join(colours[i] for i in pattern.reshape(-1)),
                white_balance=_white_balance(raw.camera_whitebalance, raw.daylight_whitebalance),
                cam_to_srgb=_cam_to_srgb(np.asarray(raw.color_matrix), np.asarray(raw.rgb_xyz_matrix)),
                iso=float(raw.other.iso_speed) or None,
                path=path,
            )
    except rawpy.LibRawError as error:
        raise ValueError(f"{path}: not a raw file rawpy can read ({type(error).__name__}: {error})") from None


def _white_balance(as_shot, daylight) -> tuple[float, float, float]:
    """``(R, G, B)`` multipliers with ``G = 1``: as shot, else daylight, else none."""
    for gains in (as_shot, daylight):
        if gains is not None and gains[1] > 0 and gains[0] > 0 and gains[2] > 0:
            return (gains[0] / gains[1], 1.0, gains[2] / gains[1])
    return (1.0, 1.0, 1.0)


def _cam_to_srgb(color_matrix: np.ndarray, xyz_to_cam: np.ndarray) -> np.ndarray:
    """LibRaw's camera -> sRGB matrix, else the inverse of ``xyz_to_cam @ sRGB->XYZ`` with rows
    normalised to 1 (dcraw's construction), else the identity (the file has no colour matrix)."""
    if color_matrix.size and np.any(color_matrix[:, :3]):
        return color_matrix[:, :3].astype(np.float64)
    if xyz_to_cam.size and np.any(xyz_to_cam[:3]):
        return np.linalg.inv(_normalised_rgb_to_cam(xyz_to_cam[:3]))
    return np.eye(3)


def _normalised_rgb_to_cam(xyz_to_cam: np.ndarray) -> np.ndarray:
    rgb_to_cam = xyz_to_cam @ np.asarray(SRGB_TO_XYZ_D65)
    return rgb_to_cam / rgb_to_cam.sum(axis=1, keepdims=True)


def write_dng(path, frame: RawFrame, black_level: int = 0) -> str:
    """Write ``frame`` as an uncompressed 16-bit CFA DNG that LibRaw reads back; returns the path.

    Stored: the mosaic plus ``black_level`` (rounded to integer DN, clipped to
    ``[0, black_level + white_level]``), BlackLevel, WhiteLevel, the CFA pattern, AsShotNeutral
    (``1 / white_balance``) and ColorMatrix1 for D65 (from ``cam_to_srgb``), as rationals over
    10,000. No EXIF block is written, so ``iso`` is not stored.
    """
    import tifffile

    path = os.fspath(path)
    top = black_level + frame.white_level
    if not (isinstance(black_level, int) and black_level >= 0 and top <= 65535):
        raise ValueError(f"black_level: expected an integer >= 0 with black_level + white_level <= 65535, got {black_level!r}")
    if sorted(frame.cfa_pattern) != ["B", "G", "G", "R"]:
        raise ValueError(f"frame.cfa_pattern: expected a Bayer pattern of R, G, G, B, got {frame.cfa_pattern!r}")
    data = np.clip(np.round(np.asarray(frame.bayer_dn, dtype=np.float64) + black_level), 0, top).astype(np.uint16)
    xyz_to_cam = np.linalg.inv(np.asarray(frame.cam_to_srgb, dtype=np.float64)) @ np.linalg.inv(np.asarray(SRGB_TO_XYZ_D65))
    neutral = [1.0 / g for g in frame.white_balance]
    tags = [
        (254, "I", 1, 0, True),  # NewSubFileType: the main image
        (271, "s", 0, "daynight-aug", True),  # Make
        (272, "s", 0, "DNG", True),  # Model
        (33421, "H", 2, (2, 2), True),  # CFARepeatPatternDim
        (33422, "B", 4, tuple(_CFA_CODES[c] for c in frame.cfa_pattern), True),  # CFAPattern
        (50706, "B", 4, (1, 4, 0, 0), True),  # DNGVersion
        (50707, "B", 4, (1, 1, 0, 0), True),  # DNGBackwardVersion
        (50708, "s", 0, "daynight-aug DNG", True),  # UniqueCameraModel
        (50714, "I", 1, int(black_level), True),  # BlackLevel
        (50717, "I", 1, int(round(top)), True),  # WhiteLevel
        (50721, "2i", 9, _rationals(xyz_to_cam), True),  # ColorMatrix1 (XYZ -> camera)
        (50728, "2I", 3, _rationals(neutral), True),  # AsShotNeutral
        (50778, "H", 1, _D65, True),  # CalibrationIlluminant1
    ]
    tifffile.imwrite(path, data, photometric=32803, compression=None, extratags=tags, metadata=None)
    return path


def _rationals(values) -> list[int]:
    """Numerator, denominator pairs over 10,000 of ``values`` (flattened)."""
    return [v for x in np.ravel(values) for v in (int(round(float(x) * _RATIONAL)), _RATIONAL)]


def day_to_night_raw(frame: RawFrame, noise, generator: torch.Generator | None = None):
    """A night raw frame from a day one, in Bayer DN: fewer photons, then a camera's noise.

    ``R = bayer_dn * (s_bit / white_level) / s_n`` puts the day mosaic on the noise profile's
    scale (``s_bit = noise.white_level``, its bit depth's white level) and darkens it by the light
    ratio ``s_n``; the night raw is ``noise.add_noise(R, params)`` (shot, read, row noise,
    colour bias and quantisation as ``noise`` is configured), clipped to at most ``s_bit``. It is not
    brightened back: it is what the camera records, e.g. the input of a raw denoiser.

    Parameters
    ----------
    frame : RawFrame
        Day frame (e.g. from :func:`read_raw`).
    noise : ImagingNoise
        Sets the ratio (``ratio_range``), the system gain (``gain_range``), the camera profiles
        and the noise composition; e.g. ``ImagingNoise(cameras=[profile], ratio_range=(100, 100),
        gain_range=(2, 2), row=True, quantize=True)`` for one ratio and ``K``.
    generator : torch.Generator, optional
        Draws the parameters (reproducible with a seeded generator).

    Returns
    -------
    (RawFrame, ImagingNoiseParams)
        The night frame (``white_level = s_bit``; other fields as ``frame``'s) and the record
        that reproduces it with ``noise.add_noise``.
    """
    day = torch.from_numpy(np.asarray(frame.bayer_dn, dtype=np.float32))[None, None]
    params = noise.sample_params(1, generator)
    dark_dn = day * (noise.white_level / frame.white_level) / params.ratio.reshape(-1, 1, 1, 1)
    night = torch.clamp(noise.add_noise(dark_dn, params), max=noise.white_level)
    return dataclasses.replace(frame, bayer_dn=night[0, 0].numpy(), white_level=float(noise.white_level)), params


def preview(frame: RawFrame, brightness: float = 1.0) -> torch.Tensor:
    """A quick development of ``frame``: ``(3, H', W')`` sRGB-encoded float32 in [0, 1].

    ``bayer_dn / white_level * brightness`` (e.g. the light ratio, to brighten a night frame back),
    white balance, bilinear demosaic (:func:`~daynight_aug.functional.unprocess.demosaic`),
    ``cam_to_srgb``, clip, gamma 2.2. The mosaic is cropped by one row and/or column to start on
    a red site (GBRG, GRBG, BGGR) and to even size, so ``H' <= H`` and ``W' <= W``.
    """
    dy, dx = divmod(frame.cfa_pattern.index("R"), 2)
    bayer = np.asarray(frame.bayer_dn, dtype=np.float32)[dy:, dx:]
    bayer = bayer[: bayer.shape[0] // 2 * 2, : bayer.shape[1] // 2 * 2] * (brightness / frame.white_level)
    red, blue = frame.white_balance[0], frame.white_balance[2]
    packed = np.stack([bayer[0::2, 0::2] * red, bayer[0::2, 1::2], bayer[1::2, 0::2], bayer[1::2, 1::2] * blue])
    camera = demosaic(torch.from_numpy(np.clip(packed, 0.0, 1.0))[None])[0]
    linear = torch.einsum("ij,jhw->ihw", torch.as_tensor(frame.cam_to_srgb, dtype=torch.float32), camera)
    return gamma_compression(torch.clamp(linear, 0.0, 1.0))
