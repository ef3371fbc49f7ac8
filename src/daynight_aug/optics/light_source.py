"""Procedural light-source images (core, glare, streaks, shimmer) from wave optics.

One call draws a dirty pupil (:func:`~daynight_aug.optics.random_pupil`), a light colour
temperature, renders the polychromatic PSF (:func:`~daynight_aug.optics.spectral_psf`) of a small
extended source, and maps it to a Flare7K-like light-source image.
"""

from __future__ import annotations

import numpy as np
from scipy import fft as _fft

from .aperture import Pupil, _check_rng, random_pupil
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
    rng = _check_rng(rng)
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
    black_level: float = 0.01,
) -> np.ndarray:
    """Map a linear RGB PSF to a light-source image with a saturated core.

    1. Luminance power compression: every pixel's RGB is scaled so its Rec. 709 luminance ``Y``
       becomes ``Y ** compression`` (hue and saturation kept). A camera photo of a light keeps
       the PSF's 1e-4 - 1e-6 tails below the black level; the compression lifts them so the glare
       and streaks are visible, as in Flare7K's light sources.
    2. Exposure: divide by the luminance quantile ``1 - core_fraction``, so a fixed fraction of
       the pixels (the core) is at or above 1.
    3. Saturation: clip each channel at 1, and blend the core toward white in proportion to the
       luminance overshoot (a clipped sensor records the core as white whatever the lamp colour).

    Parameters
    ----------
    psf_rgb : numpy.ndarray
        ``(3, S, S)`` non-negative linear RGB (e.g. from :func:`spectral_psf`).
    compression : float, default 0.45
        Exponent in (0, 1]; 1 is linear, smaller values lift the tails more.
    core_fraction : float, default 4e-4
        Fraction of pixels that saturate (about 105 pixels, a core of ~6 px radius, at 512).

    Returns
    -------
    numpy.ndarray
        ``(3, S, S)`` float64 in [0, 1].
    """
    rgb = np.clip(np.asarray(psf_rgb, dtype=np.float64), 0.0, None)
    if rgb.ndim != 3 or rgb.shape[0] != 3:
        raise ValueError(f"psf_rgb: expected shape (3, S, S), got {rgb.shape}")
    if not 0.0 < compression <= 1.0:
        raise ValueError(f"compression: expected a value in (0, 1], got {compression}")
    if not 0.0 < core_fraction < 1.0:
        raise ValueError(f"core_fraction: expected a value in (0, 1), got {core_fraction}")
    lum = np.tensordot(LUMA_709, rgb, axes=1)
    peak = lum.max()
    if not peak > 0:
        raise ValueError("psf_rgb: expected some positive intensity, got all zeros")
    lum = lum / peak
    rgb = rgb / peak
    tiny = 1e-30
    scale = np.power(np.maximum(lum, tiny), compression - 1.0)
    rgb = rgb * scale[None]
    lum_c = np.power(lum, compression)
    exposure = np.quantile(lum_c, 1.0 - core_fraction)
    exposure = exposure if exposure > 0 else lum_c.max()
    rgb /= exposure
    lum_c /= exposure
    if black_level > 0:
        # Soft black level: (x - b)^2 / x above b, 0 below: the tails fade out with zero slope
        # instead of ending in a visible edge; ~x - 2b far above b; rescaled so 1 stays 1.
        over = np.maximum(lum_c - black_level, 0.0)
        lifted = over * over / np.maximum(lum_c, tiny) / (1.0 - black_level) ** 2
        rgb *= (lifted / np.maximum(lum_c, tiny))[None]
        lum_c = lifted
    white = np.clip(lum_c - 1.0, 0.0, 1.0)
    out = np.minimum(rgb, 1.0)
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
    black_level: float | None = None,
    pupil_kwargs: dict | None = None,
    return_params: bool = False,
):
    """Render one procedural light source (Flare7K "compound flare" style), deterministic in rng.

    Pipeline: pupil (iris polygon or circle, ~30 dust discs, ~30 scratches, defocus) ->
    polychromatic PSF over ``wavelengths`` (Gaussian RGB responses x Planck spectrum of the drawn
    colour temperature, colour calibrated by colour-science) -> convolution with a small disc
    (the lamp's own angular size) -> :func:`tone_map_psf`.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness: the same generator state gives the same image.
    size : int, default 512
        Output side in pixels.
    grid : int, optional
        Pupil / FFT grid side, ``>= size`` (default ``size``); the centre ``size`` pixels of the
        PSF are kept. A larger grid gives a smaller Airy core relative to ``size`` (when the
        pupil radius scales with the grid) and less wrap-around of the far tails, at FFT cost.
    wavelengths : int or array_like, default 31
        Number of wavelengths in 380-740 nm, or the wavelengths in nm.
    cct_kelvin : float, optional
        Light colour temperature in K; default drawn by :func:`sample_cct`.
    pupil : Pupil, optional
        Use this pupil (its grid sets ``grid``) instead of drawing one.
    source_radius : float, optional
        Angular radius of the lamp in output pixels; default drawn log-uniformly in [0.7, 3].
    compression, core_fraction : float
        See :func:`tone_map_psf`.
    pupil_kwargs : dict, optional
        Extra keyword arguments for :func:`random_pupil`.
    return_params : bool, default False
        Also return a dict of the drawn parameters.

    Returns
    -------
    image : numpy.ndarray
        ``(3, size, size)`` float32 linear light in [0, 1], light centred at ``(size // 2,
        size // 2)``; the core is saturated (1, white) and the halo keeps the lamp's colour.
    params : dict
        Only with ``return_params=True``.
    """
    rng = _check_rng(rng)
    size = int(size)
    if size < 8:
        raise ValueError(f"size: expected an int >= 8, got {size}")
    if pupil is None:
        n = _fft.next_fast_len(int(np.ceil(1.5 * size))) if grid is None else int(grid)
        if n < size:
            raise ValueError(f"grid: expected an int >= size ({size}), got {grid}")
        pupil = random_pupil(n, rng, **(pupil_kwargs or {}))
    n = pupil.amplitude.shape[0]
    if n < size:
        raise ValueError(f"pupil: expected a grid >= size ({size}), got {n}")
    wls = (
        wavelength_grid(int(wavelengths))
        if np.ndim(wavelengths) == 0
        else np.asarray(wavelengths, dtype=np.float64)
    )
    # Every draw happens whether or not it is overridden, so overriding one parameter leaves
    # the others (and the pupil) as they were for this seed.
    drawn = (sample_cct(rng), _log_uniform(rng, 0.7, 3.0), _log_uniform(rng, 2e-4, 2e-3),
             _log_uniform(rng, 0.004, 0.03))
    cct = drawn[0] if cct_kelvin is None else float(cct_kelvin)
    radius = drawn[1] if source_radius is None else float(source_radius)
    core = drawn[2] if core_fraction is None else float(core_fraction)
    black = drawn[3] if black_level is None else float(black_level)
    weights = cct_spectral_weights(wls, cct)
    rgb = spectral_psf(pupil.amplitude, pupil.phase_waves, wls, weights, precision="single")
    if n > size:
        lo = n // 2 - size // 2
        rgb = rgb[:, lo : lo + size, lo : lo + size]
    if radius > 0:
        rgb = np.clip(_disc_blur(rgb, radius), 0.0, None)
    img = tone_map_psf(rgb, compression=compression, core_fraction=core, black_level=black)
    img = img.astype(np.float32)
    if return_params:
        params = dict(pupil.params, cct_kelvin=cct, source_radius=radius,
                      wavelengths=int(wls.size), compression=compression,
                      core_fraction=core, black_level=black)
        return img, params
    return img
