"""Spectral sampling: wavelength grids, RGB responses, blackbody spectra and CCT colours.

Wavelengths are in nm, temperatures in kelvin. RGB here is linear-light (no transfer function).
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = [
    "cct_spectral_weights",
    "cct_to_linear_srgb",
    "gaussian_responses",
    "planck",
    "wavelength_grid",
]

# CODATA 2018 exact values.
_H = 6.62607015e-34  # Planck constant, J s
_C = 299792458.0  # speed of light, m / s
_KB = 1.380649e-23  # Boltzmann constant, J / K

#: Linear sRGB (Rec. 709) luminance weights.
LUMA_709 = np.array([0.2126, 0.7152, 0.0722])


def wavelength_grid(count: int = 31, start_nm: float = 380.0, stop_nm: float = 740.0) -> np.ndarray:
    """``count`` evenly spaced wavelengths in nm, ends included.

    Wu et al. (2021) sample 380-740 nm with 73 wavelengths (5 nm steps); 15-31 are enough for a
    cached light-source bank (see :func:`daynight_aug.optics.spectral_psf`, Notes).

    Returns
    -------
    numpy.ndarray
        ``(count,)`` float64 wavelengths in nm.
    """
    count = int(count)
    if count < 1:
        raise ValueError(f"count: expected an int >= 1, got {count}")
    start_nm, stop_nm = float(start_nm), float(stop_nm)
    if not 0 < start_nm <= stop_nm:
        raise ValueError(
            f"start_nm, stop_nm: expected 0 < start <= stop, got {start_nm}, {stop_nm}"
        )
    if count == 1:
        return np.array([(start_nm + stop_nm) / 2.0])
    return np.linspace(start_nm, stop_nm, count)


def gaussian_responses(
    wavelengths_nm,
    centers_nm: tuple[float, float, float] = (620.0, 540.0, 460.0),
    sigma_nm: float = 50.0,
) -> np.ndarray:
    """Gaussian R, G, B spectral sensitivities sampled at ``wavelengths_nm``.

    A simple camera model after Wu et al. (2021): one Gaussian per channel centred at about
    620 / 540 / 460 nm with a 50 nm standard deviation.

    Parameters
    ----------
    wavelengths_nm : array_like
        ``(W,)`` wavelengths in nm.
    centers_nm : (float, float, float), default (620, 540, 460)
        Peak wavelengths of R, G, B in nm.
    sigma_nm : float, default 50
        Standard deviation in nm (shared by the three channels).

    Returns
    -------
    numpy.ndarray
        ``(3, W)`` float64 responses with peak value 1 (not normalised over the samples).
    """
    wls = np.atleast_1d(np.asarray(wavelengths_nm, dtype=np.float64))
    centers = np.asarray(centers_nm, dtype=np.float64).reshape(3, 1)
    sigma = float(sigma_nm)
    if not sigma > 0:
        raise ValueError(f"sigma_nm: expected a positive width in nm, got {sigma_nm}")
    return np.exp(-0.5 * ((wls[None, :] - centers) / sigma) ** 2)


def planck(wavelengths_nm, temperature_k: float, *, normalize: bool = True) -> np.ndarray:
    """Blackbody spectral radiance by Planck's law.

    ``B(lambda, T) = 2 h c^2 / lambda^5 / (exp(h c / (lambda k_B T)) - 1)``

    Parameters
    ----------
    wavelengths_nm : array_like
        Wavelengths in nm.
    temperature_k : float
        Temperature in kelvin (> 0).
    normalize : bool, default True
        True: divide by the maximum over the given samples (relative spectral power, peak 1).
        False: radiance in W sr^-1 m^-3 (per metre of wavelength).

    Returns
    -------
    numpy.ndarray
        float64 array shaped like ``wavelengths_nm``.
    """
    wls = np.asarray(wavelengths_nm, dtype=np.float64)
    t = float(temperature_k)
    if not np.isfinite(t) or t <= 0:
        raise ValueError(
            f"temperature_k: expected a positive temperature in K, got {temperature_k}"
        )
    if np.any(~np.isfinite(wls)) or np.any(wls <= 0):
        raise ValueError("wavelengths_nm: expected positive wavelengths in nm")
    lam = wls * 1e-9
    radiance = 2.0 * _H * _C**2 / lam**5 / np.expm1(_H * _C / (lam * _KB * t))
    if normalize:
        radiance = radiance / radiance.max()
    return radiance


def cct_to_linear_srgb(cct_kelvin: float) -> np.ndarray:
    """Linear sRGB colour of a light of correlated colour temperature ``cct_kelvin``.

    Uses colour-science: Kang et al. (2002) CCT -> CIE xy (Planckian locus approximation, valid
    1667-25000 K), xy -> XYZ (Y = 1), XYZ -> linear sRGB (D65, no transfer function).

    Parameters
    ----------
    cct_kelvin : float
        Correlated colour temperature in kelvin, in [1667, 25000]. Sodium street lights are
        ~1900-2200 K, LED street lights 3000-4000 K, LED headlights 5500-6000 K.

    Returns
    -------
    numpy.ndarray
        ``(3,)`` float64 linear RGB, negatives (out of the sRGB gamut) clipped to 0, scaled so
        the largest component is 1. About (1, 0.25, 0) for 2000 K, about white near 6500 K.
    """
    t = float(cct_kelvin)
    if not 1667.0 <= t <= 25000.0:
        raise ValueError(
            f"cct_kelvin: expected a colour temperature in [1667, 25000] K "
            f"(range of the Kang 2002 approximation), got {cct_kelvin}"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # colour-science warns about optional matplotlib
        import colour

        xy = colour.temperature.CCT_to_xy_Kang2002(t)
        rgb = colour.XYZ_to_sRGB(colour.xy_to_XYZ(xy), apply_cctf_encoding=False)
    rgb = np.clip(np.asarray(rgb, dtype=np.float64), 0.0, None)
    return rgb / rgb.max()


def cct_spectral_weights(wavelengths_nm, cct_kelvin: float, responses=None) -> np.ndarray:
    """Per-wavelength RGB weights for a blackbody light of temperature ``cct_kelvin``.

    ``weights[c, w] = responses[c, w] * planck(wavelengths[w], T)``, each channel then rescaled
    so that it sums to the light's linear sRGB colour :func:`cct_to_linear_srgb` (T). The Planck
    factor sets *where in the spectrum* each channel's energy sits (a sodium lamp's red channel
    leans to long wavelengths, so its colour fringes spread further out); the rescaling makes the
    overall colour match colour-science's calibrated one, which the toy Gaussian responses
    alone do not.

    Parameters
    ----------
    wavelengths_nm : array_like
        ``(W,)`` wavelengths in nm.
    cct_kelvin : float
        Colour temperature in kelvin, [1667, 25000].
    responses : array_like, optional
        ``(3, W)`` responses; default :func:`gaussian_responses` (wavelengths_nm).

    Returns
    -------
    numpy.ndarray
        ``(3, W)`` float64 non-negative weights, row sums = the RGB triple (max 1), for
        :func:`daynight_aug.optics.spectral_psf`.
    """
    wls = np.atleast_1d(np.asarray(wavelengths_nm, dtype=np.float64))
    resp = gaussian_responses(wls) if responses is None else np.asarray(responses, np.float64)
    if resp.shape != (3, wls.size):
        raise ValueError(f"responses: expected shape (3, {wls.size}), got {resp.shape}")
    w = resp * planck(wls, cct_kelvin)[None, :]
    sums = w.sum(axis=1, keepdims=True)
    if np.any(sums <= 0):
        raise ValueError("responses: every channel needs a positive response somewhere")
    return w / sums * cct_to_linear_srgb(cct_kelvin)[:, None]
