"""Point-spread functions by Fraunhofer diffraction: PSF = |FFT(pupil field)|^2.

Sampling model. The pupil is an ``n x n`` array of pupil pixels (pitch ``dx``); its ``n``-point
FFT samples the far field at angles ``theta_k = lambda * k / (n * dx)``. The output grid is fixed
at the *reference* wavelength ``lambda_ref``: PSF pixel ``k`` is the angle
``lambda_ref * k / (n * dx)`` for every wavelength. At another wavelength the same physical pupil
is therefore resampled with pitch ``dx * lambda / lambda_ref``, i.e. zoomed by
``lambda_ref / lambda`` about its centre, which magnifies the PSF by ``lambda / lambda_ref``
(Wu et al. 2021 resize the PSF instead; the two are the same physics). Resampling the pupil keeps
the PSF's zero frequency exactly on pixel ``(n // 2, n // 2)`` for every wavelength: translating
a pupil only changes the phase of its transform, never the intensity, so there is no output
interpolation, no half-pixel shift and no resampling artefact at the centre.

The optical path difference is the same physical length at every wavelength, so a phase of
``phi`` waves at ``lambda_ref`` is ``phi * lambda_ref / lambda`` waves at ``lambda``.

Zero padding is set by the grid: a pupil of diameter ``D`` pupil pixels on an ``n`` grid puts the
Airy first zero at ``1.2197 * n / D`` PSF pixels (at ``lambda_ref``).

Assumptions and limits:

- Fraunhofer (far-field) diffraction, scalar waves, a thin pupil-plane mask; no lens aberrations
  beyond the phase you pass.
- The PSF is sampled at pixel centres (no pixel-area integration). Fringes finer than 2 pixels,
  from pupil features more than ``n / 2`` pixels apart, alias; keep ``D <= n / 2`` where that
  matters (the light-source renderer averages them with many wavelengths and a source disc).
- The FFT is periodic: PSF tails beyond ``n / 2`` pixels from the centre wrap around.
- The pupil is zoomed bilinearly; where it grows (``lambda < lambda_ref``) it must still fit the
  grid, i.e. its support must stay within ``((n - 1) / 2) * lambda / lambda_ref`` pixels of the
  centre (checked; a ``ValueError`` says so).
"""

from __future__ import annotations

import numpy as np
from scipy import fft as _fft
from scipy import ndimage, sparse

__all__ = ["psf", "pupil_field", "spectral_psf"]


def _check_wavelength(value, name: str) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name}: expected a positive wavelength in nm, got {value}")
    return value


def _check_pupil(amplitude, phase_waves):
    amp = np.asarray(amplitude, dtype=np.float64)
    if amp.ndim != 2 or amp.shape[0] != amp.shape[1]:
        raise ValueError(f"amplitude: expected a square 2-D array (n, n), got shape {amp.shape}")
    if not np.isfinite(amp).all():
        raise ValueError("amplitude: expected finite values, got NaN or Inf")
    if not np.any(amp):
        raise ValueError("amplitude: expected some non-zero transmission, got all zeros")
    if phase_waves is not None:
        phase_waves = np.asarray(phase_waves, dtype=np.float64)
        if phase_waves.shape != amp.shape:
            raise ValueError(
                f"phase_waves: expected shape {amp.shape} (same as amplitude), "
                f"got {phase_waves.shape}"
            )
        if not np.isfinite(phase_waves).all():
            raise ValueError("phase_waves: expected finite values, got NaN or Inf")
    return amp, phase_waves


def _support_extent(amp: np.ndarray) -> float:
    """Largest row/column distance of a non-zero pixel from the grid centre, plus one pixel."""
    c = (amp.shape[0] - 1) / 2.0
    rows = np.flatnonzero(amp.any(axis=1))
    cols = np.flatnonzero(amp.any(axis=0))
    return float(max(c - rows[0], rows[-1] - c, c - cols[0], cols[-1] - c)) + 1.0


def _zoom_matrix(origin: int, size: int, n: int, z: float, box: tuple[int, int], clamp: bool):
    """Sparse ``(len(box), size)`` matrix of 1-D linear interpolation weights for a zoom.

    Output sample ``i`` (global index ``box[0] + i``) reads the input at global coordinate
    ``c + (i_global - c) / z`` with ``c = (n - 1) / 2``; the input holds global samples
    ``origin .. origin + size - 1``. Outside them the input is 0 (``clamp=False``) or its edge
    value (``clamp=True``).
    """
    c = (n - 1) / 2.0
    out = np.arange(box[0], box[1], dtype=np.float64)
    src = c + (out - c) / z - origin
    if clamp:
        src = np.clip(src, 0.0, size - 1.0)
    i0 = np.floor(src).astype(np.int64)
    f = src - i0
    rows = np.arange(out.size)
    cols = np.concatenate([i0, i0 + 1])
    vals = np.concatenate([1.0 - f, f])
    rr = np.concatenate([rows, rows])
    keep = (cols >= 0) & (cols < size) & (vals != 0.0)
    return sparse.csr_matrix((vals[keep], (rr[keep], cols[keep])), shape=(out.size, size))


def _zoom_box(arr: np.ndarray, origin: int, n: int, z: float, box: tuple[int, int], clamp: bool):
    """Bilinear zoom by ``z`` about the centre ``(n-1)/2`` of an ``n`` grid, rows/cols ``box``.

    ``arr`` is the square crop of the grid starting at row/column ``origin``. Separable: two
    sparse products with the 1-D interpolation matrix (much faster than a 2-D resampler).
    """
    w = _zoom_matrix(origin, arr.shape[0], n, z, box, clamp)
    return np.asarray((w @ (w @ arr).T).T)


def pupil_field(
    amplitude,
    phase_waves=None,
    wavelength_nm: float = 550.0,
    ref_wavelength_nm: float = 550.0,
    *,
    antialias: bool = True,
) -> np.ndarray:
    """Complex pupil field ``A exp(i 2 pi phi lambda_ref / lambda)`` on the grid of ``lambda``.

    Parameters
    ----------
    amplitude : array_like
        ``(n, n)`` transmission defined at ``ref_wavelength_nm`` (pupil pixels of that grid).
    phase_waves : array_like, optional
        ``(n, n)`` optical path difference in waves at ``ref_wavelength_nm``; None = no aberration.
    wavelength_nm : float, default 550
        Wavelength in nm.
    ref_wavelength_nm : float, default 550
        Wavelength in nm at which the PSF grid is defined (the pupil is used as is there).
    antialias : bool, default True
        When the pupil shrinks (``wavelength_nm > ref_wavelength_nm``), pre-filter it with a
        Gaussian of ``0.5 sqrt(z^-2 - 1)`` pixels so thin scratches keep their area.

    Returns
    -------
    numpy.ndarray
        ``(n, n)`` complex128 field: amplitude and phase zoomed (bilinear) by
        ``z = ref_wavelength_nm / wavelength_nm`` about the grid centre, phase scaled by ``z``.

    Raises
    ------
    ValueError
        If the magnified pupil (``z > 1``) would not fit the grid.
    """
    amp, phase = _check_pupil(amplitude, phase_waves)
    wl = _check_wavelength(wavelength_nm, "wavelength_nm")
    ref = _check_wavelength(ref_wavelength_nm, "ref_wavelength_nm")
    return _field(amp, phase, wl, ref, _support_extent(amp), antialias)


def _field(amp, phase, wavelength_nm, ref_wavelength_nm, extent, antialias, single=False):
    """:func:`pupil_field` on validated inputs, ``extent`` from :func:`_support_extent`.

    ``single``: build a complex64 field (float32 cos/sin), about twice as fast downstream.
    """
    n = amp.shape[0]
    c = (n - 1) / 2.0
    z = ref_wavelength_nm / wavelength_nm
    if z > 1.0 and extent * z > c:
        raise ValueError(
            f"amplitude: the pupil (support reaching {extent:.1f} px from the grid centre) does "
            f"not fit the {n}-pixel grid when magnified by {z:.3f} (= ref_wavelength_nm / "
            f"wavelength_nm) for wavelength_nm={wavelength_nm:g}; use a larger grid or a pupil "
            f"radius below {c / z:.1f} px"
        )
    # Work inside the square that holds the (zoomed) support: the rest of the field is zero.
    lo = max(int(np.floor(c - extent * max(z, 1.0))) - 1, 0)
    box = (lo, n - lo)
    sl = slice(*box)
    if z == 1.0:
        a_box = amp[sl, sl]
        p_box = None if phase is None else phase[sl, sl]
    else:
        # Input crop: the support plus a margin for the pre-filter and the bilinear footprint.
        o = max(int(np.floor(c - extent)) - 4, 0)
        src = amp[o : n - o, o : n - o]
        if antialias and z < 1.0:
            # Gaussian pre-filter so features thinner than the new pitch keep their area.
            src = ndimage.gaussian_filter(src, 0.5 * np.sqrt(1.0 / (z * z) - 1.0), mode="constant")
        a_box = np.clip(_zoom_box(src, o, n, z, box, clamp=False), 0.0, None)
        if phase is not None:
            p_box = _zoom_box(phase[o : n - o, o : n - o], o, n, z, box, clamp=True)
        else:
            p_box = None
    field = np.zeros((n, n), dtype=np.complex64 if single else np.complex128)
    if p_box is None:
        field[sl, sl] = a_box
    elif single:
        arg = ((2.0 * np.pi * z) * p_box).astype(np.float32)
        a32 = a_box.astype(np.float32)
        view = field[sl, sl]
        view.real = a32 * np.cos(arg)
        view.imag = a32 * np.sin(arg)
    else:
        field[sl, sl] = a_box * np.exp((2j * np.pi * z) * p_box)
    return field


def _intensity_unshifted(field: np.ndarray) -> np.ndarray:
    f = _fft.fft2(field, workers=1)
    return f.real * f.real + f.imag * f.imag


def psf(
    amplitude,
    phase_waves=None,
    wavelength_nm: float = 550.0,
    ref_wavelength_nm: float = 550.0,
    *,
    normalize: bool = True,
    antialias: bool = True,
) -> np.ndarray:
    """Monochromatic PSF ``|FFT(A exp(i 2 pi phi lambda_ref / lambda))|^2``, centred.

    Parameters
    ----------
    amplitude : array_like
        ``(n, n)`` pupil transmission (see :mod:`daynight_aug.optics.aperture`).
    phase_waves : array_like, optional
        ``(n, n)`` phase in waves at ``ref_wavelength_nm``.
    wavelength_nm : float, default 550
        Wavelength in nm. The PSF is magnified by ``wavelength_nm / ref_wavelength_nm`` about the
        centre pixel (by resampling the pupil; see the module notes).
    ref_wavelength_nm : float, default 550
        Wavelength in nm that defines the angular size of a PSF pixel.
    normalize : bool, default True
        True: divide by the sum, so the PSF sums to 1. False: return the raw ``|FFT|^2`` of
        numpy/scipy's unnormalised forward FFT, which obeys Parseval,
        ``psf.sum() == n**2 * (abs(pupil_field(...))**2).sum()``.
    antialias : bool, default True
        See :func:`pupil_field`.

    Returns
    -------
    numpy.ndarray
        ``(n, n)`` float64 intensity, zero frequency (the optical axis) at ``(n // 2, n // 2)``
        (``numpy.fft.fftshift`` convention); PSF pixels are angles
        ``ref_wavelength_nm * k / (n * dx)``.
    """
    field = pupil_field(amplitude, phase_waves, wavelength_nm, ref_wavelength_nm,
                        antialias=antialias)
    out = np.fft.fftshift(_intensity_unshifted(field))
    if normalize:
        out /= out.sum()
    return out


def spectral_psf(
    amplitude,
    phase_waves,
    wavelengths_nm,
    responses,
    *,
    spectrum=None,
    ref_wavelength_nm: float = 550.0,
    antialias: bool = True,
    precision: str = "double",
) -> np.ndarray:
    """Polychromatic RGB PSF: per-wavelength unit-sum PSFs weighted by RGB responses.

    ``out[c] = sum_w responses[c, w] * spectrum[w] * psf(amplitude, phase_waves, wavelengths[w])``

    Parameters
    ----------
    amplitude : array_like
        ``(n, n)`` pupil transmission.
    phase_waves : array_like or None
        ``(n, n)`` phase in waves at ``ref_wavelength_nm``.
    wavelengths_nm : array_like
        ``(W,)`` wavelengths in nm (e.g. :func:`daynight_aug.optics.wavelength_grid`).
    responses : array_like
        ``(3, W)`` non-negative weights of each wavelength in R, G, B (e.g.
        :func:`daynight_aug.optics.gaussian_responses`, or
        :func:`daynight_aug.optics.cct_spectral_weights` for a light of a colour temperature).
    spectrum : array_like, optional
        ``(W,)`` non-negative spectral power of the light per wavelength sample; default flat.
    ref_wavelength_nm : float, default 550
        See :func:`psf`.
    antialias : bool, default True
        See :func:`pupil_field`.
    precision : {"double", "single"}, default "double"
        FFT precision. "single" (complex64 field and FFT, float32 per-wavelength intensity) is
        about 1.5x faster; it agrees with "double" to ~2e-7 of the peak, and its absolute
        round-off floor lies far below the 1e-7 tails a light-source image shows.

    Returns
    -------
    numpy.ndarray
        ``(3, n, n)`` float64 linear-light image, centred at ``(n // 2, n // 2)``. Every
        per-wavelength PSF carries unit energy (the power through a fixed physical pupil does not
        depend on wavelength), so channel ``c`` sums to ``sum_w responses[c, w] * spectrum[w]``.

    Notes
    -----
    Wavelengths are sampled, so fine structure far from the centre shows as ``W`` discrete,
    radially scaled copies; 73 samples (5 nm, as in Wu et al.) make them continuous, 15-31 are a
    good speed/quality trade for a bank.
    """
    amp, phase = _check_pupil(amplitude, phase_waves)
    wls = np.atleast_1d(np.asarray(wavelengths_nm, dtype=np.float64))
    if wls.ndim != 1 or wls.size == 0 or not np.all(np.isfinite(wls)) or np.any(wls <= 0):
        raise ValueError(
            f"wavelengths_nm: expected a non-empty 1-D array of positive nm, got {wavelengths_nm!r}"
        )
    resp = np.asarray(responses, dtype=np.float64)
    if resp.shape != (3, wls.size):
        raise ValueError(f"responses: expected shape (3, {wls.size}), got {resp.shape}")
    if not np.all(np.isfinite(resp)) or np.any(resp < 0):
        raise ValueError("responses: expected finite non-negative weights")
    weights = resp
    if spectrum is not None:
        spec = np.asarray(spectrum, dtype=np.float64)
        if spec.shape != wls.shape or not np.all(np.isfinite(spec)) or np.any(spec < 0):
            raise ValueError(
                f"spectrum: expected {wls.size} finite non-negative values, got shape {spec.shape}"
            )
        weights = resp * spec[None, :]
    ref = _check_wavelength(ref_wavelength_nm, "ref_wavelength_nm")
    if precision not in ("double", "single"):
        raise ValueError(f"precision: expected 'double' or 'single', got {precision!r}")
    single = precision == "single"
    extent = _support_extent(amp)
    n = amp.shape[0]
    acc = np.zeros((3, n, n))
    tmp = np.empty((n, n), dtype=np.float32 if single else np.float64)
    for w, wl in enumerate(wls):
        if not np.any(weights[:, w]):
            continue
        inten = _intensity_unshifted(_field(amp, phase, wl, ref, extent, antialias, single))
        inten = inten * (1.0 / inten.sum(dtype=np.float64))
        for c in range(3):
            if weights[c, w]:
                np.multiply(inten, weights[c, w], out=tmp)
                acc[c] += tmp
    return np.fft.fftshift(acc, axes=(-2, -1))
