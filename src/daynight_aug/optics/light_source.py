"""Procedural light-source images (core, glare, streaks, shimmer) from wave optics.

One call draws a dirty pupil (:func:`~daynight_aug.optics.random_pupil`) and a light colour
temperature, renders the polychromatic PSF (:func:`~daynight_aug.optics.spectral_psf`) of a small
extended source, and maps it to a Flare7K-like light-source image (:func:`tone_map_psf`). Where
the look comes from: the saturated core is the PSF's centre; streaks are the diffraction spikes of
the iris edges (N for even N blades, 2N for odd N); the radial shimmer is the speckle of dust,
scratches and haze smeared radially by the wavelength scaling; the glare halo is the light
scattered by the haze phase screen, the dust discs and the pupil edge.
"""

from __future__ import annotations

import numpy as np
from scipy import fft as _fft

from .aperture import Pupil, check_rng, random_pupil
from .psf import spectral_psf
from .spectrum import LUMA_709, cct_spectral_weights, wavelength_grid

__all__ = ["render_light_source", "sample_cct", "tone_map_psf"]

#: Street and vehicle light types: (probability, CCT range in K). From the reference notes:
#: high-pressure sodium ~1900-2200 K, halogen headlights 2700-3200 K, LED street lights and metal
#: halide 3000-4300 K, LED headlights 5500-6500 K.
LIGHT_TYPES = (
    (0.30, (1900.0, 2200.0)),
    (0.15, (2700.0, 3200.0)),
    (0.35, (3000.0, 4300.0)),
    (0.20, (5500.0, 6500.0)),
)


def sample_cct(rng: np.random.Generator) -> float:
    """Draw a street/vehicle light colour temperature in K from :data:`LIGHT_TYPES`."""
    rng = check_rng(rng)
    probs = np.array([p for p, _ in LIGHT_TYPES])
    k = int(rng.choice(len(LIGHT_TYPES), p=probs / probs.sum()))
    lo, hi = LIGHT_TYPES[k][1]
    return float(rng.uniform(lo, hi))


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _disc_blur(img: np.ndarray, radius: float) -> np.ndarray:
    """Circular convolution of ``(C, n, n)`` ``img`` with a unit-sum disc of ``radius`` px."""
    n = img.shape[-1]
    k = np.fft.ifftshift(np.arange(n) - n // 2)
    y, x = k[:, None].astype(np.float64), k[None, :].astype(np.float64)
    disc = np.clip(radius - np.hypot(y, x) + 0.5, 0.0, 1.0)
    disc /= disc.sum()
    kf = np.fft.rfft2(disc)
    return np.fft.irfft2(np.fft.rfft2(img, axes=(-2, -1)) * kf, s=(n, n), axes=(-2, -1))


def tone_map_psf(
    psf_rgb: np.ndarray,
    *,
    compression: float = 0.4,
    core_fraction: float = 4e-4,
    lit_fraction: float = 0.25,
    black_level: float | None = None,
) -> np.ndarray:
    """Map a linear RGB PSF to a light-source image: saturated core, visible glare and streaks.

    1. Power compression of luminance: each pixel's RGB is scaled so that its Rec. 709 luminance
       ``Y`` (relative to the peak) becomes ``Y ** compression``; hue and saturation are kept. A
       PSF's glare and streaks sit at 1e-3 to 1e-7 of its peak, where a plain exposure would lose
       them; the compression (a gamma-like curve, 0.4 by default) lifts them the way Flare7K's
       light-source images show them.
    2. Exposure: divide by the compressed-luminance quantile ``1 - core_fraction``, so that a
       fraction ``core_fraction`` of the pixels, the core, reaches 1 or more.
    3. Soft black level ``b``: the compressed luminance ``x`` becomes ``(x - b)^2 / x`` above ``b``
       and 0 below (zero slope at ``b``, so the tails fade out without an edge; about
       ``x - 2 b`` well above it), rescaled so that 1 stays 1. By default ``b`` is the quantile
       ``1 - lit_fraction`` (capped at 0.5): about that fraction of the pixels is non-zero,
       which bounds the
       flare's extent whatever the pupil; then the periodic PSF's wrapped-around far tails are
       dark too.
    4. Saturation: each channel is clipped at 1 and the core is blended toward white in
       proportion to the luminance overshoot (a clipped sensor records a lamp's core as white,
       whatever its colour), reaching white at twice the saturation level.

    Parameters
    ----------
    psf_rgb : numpy.ndarray
        ``(3, S, S)`` non-negative linear RGB (e.g. from :func:`spectral_psf`).
    compression : float, default 0.4
        Exponent in (0, 1]; 1 is linear, smaller values lift the tails more.
    core_fraction : float, default 4e-4
        Fraction of pixels at or above saturation (4e-4 is ~105 pixels at 512 x 512, a core of
        ~6 px radius).
    lit_fraction : float, default 0.25
        Fraction of pixels above the black level when ``black_level`` is None; must exceed
        ``core_fraction``.
    black_level : float, optional
        Explicit black level in [0, 1) on the exposed, compressed luminance (overrides
        ``lit_fraction``; 0 turns it off).

    Returns
    -------
    numpy.ndarray
        ``(3, S, S)`` float64 linear values in [0, 1].
    """
    rgb = np.clip(np.asarray(psf_rgb, dtype=np.float64), 0.0, None)
    if rgb.ndim != 3 or rgb.shape[0] != 3:
        raise ValueError(f"psf_rgb: expected shape (3, S, S), got {rgb.shape}")
    if not np.isfinite(rgb).all():
        raise ValueError("psf_rgb: expected finite values, got NaN or Inf")
    if not 0.0 < compression <= 1.0:
        raise ValueError(f"compression: expected a value in (0, 1], got {compression}")
    if not 0.0 < core_fraction < 1.0:
        raise ValueError(f"core_fraction: expected a value in (0, 1), got {core_fraction}")
    if black_level is None and not core_fraction < lit_fraction <= 1.0:
        raise ValueError(
            f"lit_fraction: expected a value in (core_fraction={core_fraction}, 1], "
            f"got {lit_fraction}"
        )
    if black_level is not None and not 0.0 <= black_level < 1.0:
        raise ValueError(f"black_level: expected a value in [0, 1), got {black_level}")
    lum_abs = np.tensordot(LUMA_709, rgb, axes=1)
    peak = lum_abs.max()
    if not peak > 0:
        raise ValueError("psf_rgb: expected some positive intensity, got all zeros")
    lum_c = np.power(lum_abs / peak, compression)
    exposure = np.quantile(lum_c, 1.0 - core_fraction)
    lum_c /= exposure if exposure > 0 else lum_c.max()
    if black_level is None:
        black_level = float(np.quantile(lum_c, 1.0 - lit_fraction)) if lit_fraction < 1 else 0.0
        black_level = min(black_level, 0.5)
    if black_level > 0:
        over = np.maximum(lum_c - black_level, 0.0)
        mapped = np.divide(over * over, lum_c, out=np.zeros_like(lum_c), where=lum_c > 0)
        mapped /= (1.0 - black_level) ** 2
    else:
        mapped = lum_c
    # RGB gain per pixel: new luminance / old luminance (keeps chromaticity).
    gain = np.divide(mapped, lum_abs, out=np.zeros_like(mapped), where=lum_abs > 0)
    out = rgb * gain[None]
    white = np.clip(mapped - 1.0, 0.0, 1.0)
    np.minimum(out, 1.0, out=out)
    out += (1.0 - out) * white[None]
    return out


def render_light_source(
    rng: np.random.Generator,
    size: int = 512,
    *,
    grid: int | None = None,
    wavelengths: int | np.ndarray = 37,
    cct_kelvin: float | None = None,
    pupil: Pupil | None = None,
    source_radius: float | None = None,
    compression: float = 0.4,
    core_fraction: float | None = None,
    lit_fraction: float | None = None,
    pupil_kwargs: dict | None = None,
    return_params: bool = False,
):
    """Render one procedural light source (Flare7K scattering-flare style); deterministic in rng.

    Pipeline:

    1. Pupil: :func:`random_pupil` on a ``grid`` x ``grid`` FFT grid (iris polygon or circle,
       30 dust discs, 30 scratches, defocus ~ N(0, 1) waves, haze), unless ``pupil`` is given.
    2. Colour: a colour temperature from :func:`sample_cct` (street and vehicle lights), turned
       into per-wavelength RGB weights by :func:`cct_spectral_weights` (Gaussian responses x
       Planck spectrum, calibrated to colour-science's linear sRGB of that CCT).
    3. Optics: :func:`spectral_psf` over ``wavelengths`` (each PSF magnified by
       ``lambda / 550 nm``, centred on pixel ``grid // 2``), cropped to the centre ``size``
       pixels, convolved with a disc of ``source_radius`` pixels (the lamp's own angular size,
       which also averages the finest speckle, as real extended sources do).
    4. :func:`tone_map_psf`: luminance compression ``Y ** compression``, exposure so that a
       fraction ``core_fraction`` of the pixels saturates, soft black level so that about
       ``lit_fraction`` of them are lit, white clipped core.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness. The same generator state gives the same image; all draws happen
        in a fixed order whether or not a parameter is overridden, so overriding one (say
        ``cct_kelvin``) leaves the others as they were for that seed.
    size : int, default 512
        Output side in pixels.
    grid : int, optional
        FFT grid side, ``>= size``; default ``next_fast_len(1.5 * size)`` (768 for 512). The PSF
        is periodic on the grid, so a grid larger than the output keeps the far tails of long
        spikes from wrapping into view. The pupil radius is ``0.3 * grid``, so the PSF's angular
        scale in pixels (Airy first zero ~2 px) does not depend on ``grid``.
    wavelengths : int or array_like, default 37
        Number of wavelengths evenly spaced over 380-740 nm (37 is every 10 nm), or the
        wavelengths in nm.
    cct_kelvin : float, optional
        Light colour temperature in K; default drawn by :func:`sample_cct`.
    pupil : Pupil, optional
        Use this pupil (its grid sets ``grid``) instead of drawing one.
    source_radius : float, optional
        Angular radius of the lamp in output pixels; default drawn log-uniformly in [0.7, 3].
    compression : float, default 0.4
        See :func:`tone_map_psf`.
    core_fraction : float, optional
        Saturated fraction of the pixels; default drawn log-uniformly in [3e-4, 3e-3] (core
        radius ~5-16 px at 512).
    lit_fraction : float, optional
        Lit fraction of the pixels; default drawn log-uniformly in [0.15, 0.6] (flare extent).
    pupil_kwargs : dict, optional
        Extra keyword arguments for :func:`random_pupil` (e.g. ``haze_rms_range=(0, 0)`` for
        the pure Wu et al. pupil, ``defocus_std=5``).
    return_params : bool, default False
        Also return a dict of the drawn parameters (plain numbers, for logging / cache keys).

    Returns
    -------
    image : numpy.ndarray
        ``(3, size, size)`` float32 linear light in [0, 1], finite, light centred at
        ``(size // 2, size // 2)``: core saturated to white (1), glare and streaks in the lamp's
        colour, black (0) beyond the flare.
    params : dict
        Only with ``return_params=True``.

    Notes
    -----
    About 0.7 s on one CPU core at ``size=512`` with the defaults (37 wavelengths on a 768
    grid); time grows as ``grid^2 log grid`` times the number of wavelengths.
    """
    rng = check_rng(rng)
    size = int(size)
    if size < 8:
        raise ValueError(f"size: expected an int >= 8, got {size}")
    if pupil is None:
        n = _fft.next_fast_len(int(np.ceil(1.5 * size))) if grid is None else int(grid)
        if n < size:
            raise ValueError(f"grid: expected an int >= size ({size}), got {grid}")
        pupil = random_pupil(n, rng, **(pupil_kwargs or {}))
    elif not isinstance(pupil, Pupil):
        raise TypeError(f"pupil: expected a Pupil (from random_pupil), got {type(pupil).__name__}")
    n = pupil.amplitude.shape[0]
    if n < size:
        raise ValueError(f"pupil: expected a grid >= size ({size}), got {n}")
    wls = (
        wavelength_grid(int(wavelengths))
        if np.ndim(wavelengths) == 0
        else np.asarray(wavelengths, dtype=np.float64)
    )
    # Every draw happens whether or not it is overridden (see rng above).
    drawn = (
        sample_cct(rng),
        _log_uniform(rng, 0.7, 3.0),
        _log_uniform(rng, 3e-4, 3e-3),
        _log_uniform(rng, 0.15, 0.6),
    )
    cct = drawn[0] if cct_kelvin is None else float(cct_kelvin)
    radius = drawn[1] if source_radius is None else float(source_radius)
    core = drawn[2] if core_fraction is None else float(core_fraction)
    lit = drawn[3] if lit_fraction is None else float(lit_fraction)
    if radius < 0:
        raise ValueError(f"source_radius: expected a value >= 0 px, got {radius}")
    weights = cct_spectral_weights(wls, cct)
    rgb = spectral_psf(pupil.amplitude, pupil.phase_waves, wls, weights, precision="single")
    if n > size:
        lo = n // 2 - size // 2
        rgb = rgb[:, lo : lo + size, lo : lo + size]
    if radius > 0:
        rgb = np.clip(_disc_blur(rgb, radius), 0.0, None)
    img = tone_map_psf(rgb, compression=compression, core_fraction=core, lit_fraction=lit)
    img = np.clip(img, 0.0, 1.0).astype(np.float32)
    if return_params:
        params = dict(
            pupil.params, cct_kelvin=cct, source_radius=radius, wavelengths=int(wls.size),
            compression=float(compression), core_fraction=core, lit_fraction=lit,
        )
        return img, params
    return img
