"""Wave-optics light sources: pupils, PSFs, spectra and procedural light-source images.

The physics follows Wu et al. (ICCV 2021, "How to Train Neural Networks for Flare Removal"):
a light source seen through a dirty lens is the lens's point-spread function,
``PSF = |FFT(A exp(i 2 pi phi))|^2`` for a pupil transmission ``A`` (iris, dust, scratches) and
phase ``phi`` (defocus), summed over wavelengths weighted by the camera's RGB responses, with the
PSF scaled in proportion to the wavelength. One addition to their pupil model: an optional
low-amplitude random phase screen (:func:`haze_phase`, a hazy / micro-rough surface) that gives
the smooth glare halo Flare7K light sources show; ``random_pupil(..., haze_rms_range=(0, 0))``
turns it off.

Everything here is numpy (float64; the renderer uses a single-precision FFT) on the CPU: it
builds the procedural light-source bank once, not per training sample. Randomness comes only from a
``numpy.random.Generator`` passed as ``rng``.

Modules: :mod:`.aperture` (pupils), :mod:`.psf` (diffraction), :mod:`.spectrum` (wavelengths,
RGB responses, Planck, CCT colours), :mod:`.light_source` (the renderer).

Units: pupil lengths in pupil pixels; PSF positions in PSF pixels (angles, fixed at the reference
wavelength); wavelengths in nm; phases in waves; temperatures in kelvin.
"""

from .aperture import (
    Pupil,
    add_dust,
    add_scratches,
    circular_aperture,
    defocus_phase,
    haze_phase,
    polygon_aperture,
    random_pupil,
)
from .light_source import render_light_source, sample_cct, tone_map_psf
from .psf import psf, pupil_field, spectral_psf
from .spectrum import (
    cct_spectral_weights,
    cct_to_linear_srgb,
    gaussian_responses,
    planck,
    wavelength_grid,
)

__all__ = [
    "Pupil",
    "add_dust",
    "add_scratches",
    "cct_spectral_weights",
    "cct_to_linear_srgb",
    "circular_aperture",
    "defocus_phase",
    "gaussian_responses",
    "haze_phase",
    "planck",
    "polygon_aperture",
    "psf",
    "pupil_field",
    "random_pupil",
    "render_light_source",
    "sample_cct",
    "spectral_psf",
    "tone_map_psf",
    "wavelength_grid",
]
