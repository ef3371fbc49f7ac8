"""Physics and contract tests for daynight_aug.optics (wave-optics light sources).

Physics references: Fraunhofer diffraction by a circular pupil (Airy first zero at
1.2197 lambda / D), N vs 2N diffraction spikes of a regular N-gon, PSF scale proportional to
wavelength, Parseval's theorem for the unnormalised FFT, Planck's law (Wien, Stefan-Boltzmann).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage, signal

from daynight_aug import optics
from daynight_aug.optics import (
    add_dust,
    add_scratches,
    cct_spectral_weights,
    cct_to_linear_srgb,
    circular_aperture,
    defocus_phase,
    gaussian_responses,
    haze_phase,
    planck,
    polygon_aperture,
    psf,
    pupil_field,
    random_pupil,
    render_light_source,
    spectral_psf,
    tone_map_psf,
    wavelength_grid,
)

AIRY_FIRST_ZERO = 1.2197  # first zero of 2 J1(x) / x is x = 3.8317 = 1.2197 * pi


# --------------------------------------------------------------------------------------------------
# helpers


def first_dark_ring_radius(p: np.ndarray, expected: float, window: float = 0.75) -> float:
    """Sub-pixel radius of the first minimum of a centred PSF's radial profile.

    Coarse minimum of the azimuthal mean in 1/4-pixel bins within +-30 % of ``expected``, then a
    least-squares parabola through every pixel within ``window`` pixels of it (the intensity
    near a zero is quadratic in the radius).
    """
    n = p.shape[0]
    c = n // 2
    y, x = np.indices(p.shape)
    r = np.hypot(y - c, x - c).ravel()
    v = (p / p.max()).ravel()
    keep = (r >= 0.7 * expected) & (r <= 1.3 * expected)
    r, v = r[keep], v[keep]
    bins = np.floor(r * 4).astype(int)
    count = np.bincount(bins)
    total = np.bincount(bins, v)
    prof = np.full(count.size, np.inf)
    prof[count > 0] = total[count > 0] / count[count > 0]
    coarse = (int(np.argmin(prof)) + 0.5) / 4
    sel = np.abs(r - coarse) <= window
    a2, a1, _ = np.polyfit(r[sel], v[sel], 2)
    assert a2 > 0
    return -a1 / (2 * a2)


def count_spikes(p: np.ndarray, r_lo: float, r_hi: float, prominence: float = 1.0) -> int:
    """Number of peaks of the angular profile (log10 of the mean over radii r_lo..r_hi)."""
    n = p.shape[0]
    c = n // 2
    theta = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    radii = np.linspace(r_lo, r_hi, 46)
    yy = c + radii[:, None] * np.sin(theta)[None]
    xx = c + radii[:, None] * np.cos(theta)[None]
    prof = np.log10(ndimage.map_coordinates(p, [yy, xx], order=1).mean(axis=0))
    # Periodic profile: search the middle copy of three so that no peak is cut at 0 / 2 pi.
    peaks, _ = signal.find_peaks(np.concatenate([prof] * 3), prominence=prominence)
    return int(((peaks >= 1440) & (peaks < 2880)).sum())


def centro_symmetric_error(p: np.ndarray) -> float:
    """max |p[c + k] - p[c - k]| / max p about c = n // 2 (even n; Nyquist row wraps)."""
    flipped = np.roll(p[::-1, ::-1], 1, axis=(0, 1))
    return float(np.abs(flipped - p).max() / p.max())


# --------------------------------------------------------------------------------------------------
# physics


def test_airy_first_dark_ring():
    n, a = 1024, 32
    p = psf(circular_aperture(n, a))
    expected = AIRY_FIRST_ZERO * n / (2 * a)  # 19.515 px
    measured = first_dark_ring_radius(p, expected)
    assert abs(measured - expected) < 0.1  # measured 19.538: the pupil is anti-aliased


@pytest.mark.parametrize("n, a", [(512, 16), (1024, 40)])
def test_airy_scales_with_grid_over_diameter(n, a):
    expected = AIRY_FIRST_ZERO * n / (2 * a)
    measured = first_dark_ring_radius(psf(circular_aperture(n, a)), expected)
    assert abs(measured - expected) < 0.5


@pytest.mark.parametrize("blades", [5, 6, 7, 8])
def test_polygon_spike_count(blades):
    p = psf(polygon_aperture(512, 100, blades, rotation=0.1))
    expected = blades if blades % 2 == 0 else 2 * blades
    assert count_spikes(p, 60, 150) == expected


def test_rounded_blades_tend_to_circle():
    circle = circular_aperture(256, 80)
    assert np.allclose(polygon_aperture(256, 80, 7, 0.4, roundness=1.0), circle, atol=1e-9)
    # Straight edges lose area to the circle; rounded ones sit in between.
    areas = [polygon_aperture(256, 80, 7, 0.4, roundness=r).sum() for r in (0.0, 0.5, 1.0)]
    assert areas[0] < areas[1] < areas[2]


def test_psf_scales_linearly_with_wavelength_and_stays_centred():
    n, a = 1024, 32
    amp = circular_aperture(n, a)
    r550 = AIRY_FIRST_ZERO * n / (2 * a)
    radii = {}
    for wl in (400.0, 700.0):
        p = psf(amp, None, wavelength_nm=wl)
        radii[wl] = first_dark_ring_radius(p, r550 * wl / 550.0)
        assert abs(radii[wl] - r550 * wl / 550.0) < 0.25
        assert np.unravel_index(np.argmax(p), p.shape) == (n // 2, n // 2)
        assert centro_symmetric_error(p) < 1e-12
    ratio = radii[700.0] / radii[400.0]
    assert ratio == pytest.approx(7 / 4, rel=0.02)  # measured 1.748


@pytest.mark.parametrize("wl", [380.0, 430.0, 550.0, 666.0, 740.0])
def test_resampling_keeps_the_optical_axis_on_the_centre_pixel(wl):
    # A real (phase-free) pupil has a centro-symmetric PSF about its zero frequency, whatever
    # its shape; so exact symmetry about (n//2, n//2) shows that pixel is the optical axis.
    rng = np.random.default_rng(3)
    amp = add_scratches(add_dust(circular_aperture(256, 60), rng), rng)
    p = psf(amp, None, wavelength_nm=wl)
    assert centro_symmetric_error(p) < 1e-12
    assert p.sum() == pytest.approx(1.0)


def test_parseval_unnormalised_psf():
    rng = np.random.default_rng(7)
    pupil = random_pupil(256, rng, radius=60)
    for wl in (550.0, 470.0, 640.0):
        raw = psf(pupil.amplitude, pupil.phase_waves, wl, normalize=False)
        field = pupil_field(pupil.amplitude, pupil.phase_waves, wl)
        assert raw.sum() == pytest.approx(256**2 * np.sum(np.abs(field) ** 2), rel=1e-10)
    # At the reference wavelength the field is the pupil itself: |field| = amplitude.
    raw = psf(pupil.amplitude, pupil.phase_waves, normalize=False)
    assert raw.sum() == pytest.approx(256**2 * np.sum(pupil.amplitude**2), rel=1e-10)


def test_defocus_spreads_the_psf_by_the_geometric_blur():
    n, a, waves = 512, 64, 3.0
    amp = circular_aperture(n, a)
    p0 = psf(amp)
    p = psf(amp, defocus_phase(n, a, waves))
    assert p.max() < 0.1 * p0.max()
    # Geometric-optics blur radius 4 W n / a = 96 px: ~all the energy lies inside 1.15x it.
    y, x = np.indices(p.shape)
    r = np.hypot(y - n // 2, x - n // 2)
    assert p[r <= 1.15 * 4 * waves * n / a].sum() > 0.95
    assert p[r <= 0.5 * 4 * waves * n / a].sum() < 0.5


def test_single_precision_spectral_psf_matches_double():
    rng = np.random.default_rng(11)
    pupil = random_pupil(192, rng)
    wls = wavelength_grid(7)
    w = cct_spectral_weights(wls, 3000.0)
    d = spectral_psf(pupil.amplitude, pupil.phase_waves, wls, w)
    s = spectral_psf(pupil.amplitude, pupil.phase_waves, wls, w, precision="single")
    assert np.abs(s - d).max() < 1e-6 * d.max()


# --------------------------------------------------------------------------------------------------
# apertures


def test_circular_aperture_area_and_symmetry():
    a = circular_aperture(257, 50.3)
    assert a.dtype == np.float64 and a.min() >= 0 and a.max() <= 1
    assert a.sum() == pytest.approx(np.pi * 50.3**2, rel=1e-3)
    assert np.array_equal(a, a[::-1, ::-1])
    assert 0 < np.count_nonzero((a > 0) & (a < 1))  # anti-aliased edge


@pytest.mark.parametrize("blades", [3, 5, 6, 9])
def test_polygon_area(blades):
    r = 70.0
    a = polygon_aperture(256, r, blades, rotation=0.3)
    assert a.sum() == pytest.approx(0.5 * blades * r**2 * np.sin(2 * np.pi / blades), rel=2e-3)


def test_defocus_phase_values():
    ph = defocus_phase(101, 40.0, 2.5)
    assert ph[50, 50] == pytest.approx(-2.5)
    assert ph[50, 90] == pytest.approx(2.5)  # r = radius
    assert ph[50, 50 + 20] == pytest.approx(2.5 * (2 * 0.25 - 1))


def test_dust_and_scratches_block_light_and_do_not_mutate():
    base = circular_aperture(256, 80)
    keep = base.copy()
    dusty = add_dust(base, np.random.default_rng(0), count=30)
    scratched = add_scratches(base, np.random.default_rng(0), count=30)
    assert np.array_equal(base, keep)
    for out in (dusty, scratched):
        assert out.shape == base.shape and out.dtype == np.float64
        assert np.all(out <= base + 1e-15) and out.min() >= 0
        assert out.sum() < base.sum()
    # Opaque dust of known radii removes about their area (discs may overlap or fall on edges).
    opaque = add_dust(base, np.random.default_rng(1), count=5, radius_range=(4, 4),
                      opacity_range=(1, 1))
    assert base.sum() - opaque.sum() == pytest.approx(5 * np.pi * 16, rel=0.25)
    assert np.array_equal(add_dust(base, np.random.default_rng(0), count=0), base)
    assert np.array_equal(add_scratches(base, np.random.default_rng(0), count=0), base)


def test_haze_phase_statistics():
    h = haze_phase(256, np.random.default_rng(0), rms_waves=0.03, correlation_px=3.0)
    assert h.shape == (256, 256)
    assert abs(h.mean()) < 1e-12
    assert h.std() == pytest.approx(0.03)


def test_random_pupil_deterministic_and_varied():
    p1 = random_pupil(128, np.random.default_rng(5))
    p2 = random_pupil(128, np.random.default_rng(5))
    p3 = random_pupil(128, np.random.default_rng(6))
    assert np.array_equal(p1.amplitude, p2.amplitude)
    assert np.array_equal(p1.phase_waves, p2.phase_waves)
    assert p1.params == p2.params
    assert not np.array_equal(p1.amplitude, p3.amplitude)
    amp, phase, params = p1
    assert amp.shape == phase.shape == (128, 128)
    assert 0 <= amp.min() and amp.max() <= 1
    assert set(params) >= {"blades", "defocus_waves", "radius"}


def test_random_pupil_without_haze_is_pure_defocus():
    p = random_pupil(128, np.random.default_rng(2), haze_rms_range=(0.0, 0.0))
    expected = defocus_phase(128, p.params["radius"], p.params["defocus_waves"])
    assert np.array_equal(p.phase_waves, expected)


# --------------------------------------------------------------------------------------------------
# spectra


def test_gaussian_responses_peaks():
    wls = np.arange(380.0, 741.0)
    resp = gaussian_responses(wls)
    assert resp.shape == (3, wls.size)
    assert list(wls[resp.argmax(axis=1)]) == [620.0, 540.0, 460.0]
    assert resp.max() == pytest.approx(1.0)
    assert wavelength_grid(37)[1] - wavelength_grid(37)[0] == pytest.approx(10.0)


def test_planck_wien_and_stefan_boltzmann():
    wls = np.arange(300.0, 1500.0, 0.1)
    for t in (3000.0, 5000.0):
        assert wls[np.argmax(planck(wls, t))] == pytest.approx(2.897771955e6 / t, abs=0.2)
    # Integral of the radiance over all wavelengths = sigma T^4 / pi.
    lam = np.geomspace(50.0, 1e6, 200_000)
    radiance = planck(lam, 5000.0, normalize=False)  # W sr^-1 m^-3
    total = np.trapezoid(radiance, lam * 1e-9)
    assert total == pytest.approx(5.670374419e-8 * 5000.0**4 / np.pi, rel=1e-4)


def test_cct_colours():
    sodium = cct_to_linear_srgb(2000.0)
    assert sodium.max() == pytest.approx(1.0) and sodium[0] == pytest.approx(1.0)
    assert sodium[0] > sodium[1] > sodium[2] >= 0
    assert 0.15 < sodium[1] < 0.45 and sodium[2] < 0.1  # reference: about (1, 0.25, 0)
    d65ish = cct_to_linear_srgb(6500.0)
    assert d65ish.min() > 0.85
    with pytest.raises(ValueError, match="cct_kelvin"):
        cct_to_linear_srgb(1000.0)


def test_cct_spectral_weights_sum_to_colour():
    wls = wavelength_grid(19)
    w = cct_spectral_weights(wls, 2100.0)
    assert w.shape == (3, 19) and w.min() >= 0
    assert np.allclose(w.sum(axis=1), cct_to_linear_srgb(2100.0))


def test_spectral_psf_energy_shape_and_centre():
    n = 256
    amp = circular_aperture(n, 40)
    wls = wavelength_grid(9)
    resp = gaussian_responses(wls)
    out = spectral_psf(amp, None, wls, resp)
    assert out.shape == (3, n, n) and out.dtype == np.float64
    assert out.min() >= 0 and np.isfinite(out).all()
    assert np.allclose(out.sum(axis=(1, 2)), resp.sum(axis=1))
    for ch in out:
        assert np.unravel_index(np.argmax(ch), ch.shape) == (n // 2, n // 2)
    # Red (long wavelengths) spreads wider than blue.
    y, x = np.indices((n, n))
    r2 = (y - n // 2) ** 2 + (x - n // 2) ** 2
    core = r2 <= 9
    frac = [ch[core].sum() / ch.sum() for ch in out]
    assert frac[0] < frac[1] < frac[2]


# --------------------------------------------------------------------------------------------------
# light sources


def test_render_light_source_contract():
    img, params = render_light_source(np.random.default_rng(0), 512, return_params=True)
    assert img.shape == (3, 512, 512) and img.dtype == np.float32
    assert np.isfinite(img).all() and img.min() >= 0 and img.max() <= 1
    assert np.all(img[:, 256, 256] == 1.0)  # saturated core, centred
    assert img[:, :8, :8].max() < 0.05  # dark corners: a light, not a wash
    assert params["wavelengths"] == 37 and params["n"] == 768


def test_tone_map_core_and_lit_fractions():
    rng = np.random.default_rng(4)
    pupil = random_pupil(256, rng)
    wls = wavelength_grid(9)
    rgb = spectral_psf(pupil.amplitude, pupil.phase_waves, wls, gaussian_responses(wls))
    out = tone_map_psf(rgb, core_fraction=1e-3, lit_fraction=0.2)
    assert out.min() >= 0 and out.max() <= 1
    # Luminance >= 1 before clipping (core_fraction of the pixels) means some channel reached 1;
    # a coloured fringe just outside the core can saturate one channel too.
    assert 1e-3 <= np.mean(out.max(axis=0) >= 1.0) < 2e-3
    assert np.mean(out.max(axis=0) > 0) == pytest.approx(0.2, rel=0.05)


def test_render_light_source_deterministic_and_seed_dependent():
    a = render_light_source(np.random.default_rng(42), 128)
    b = render_light_source(np.random.default_rng(42), 128)
    c = render_light_source(np.random.default_rng(43), 128)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_render_light_source_overrides_keep_other_draws():
    _, p1 = render_light_source(np.random.default_rng(9), 96, return_params=True)
    _, p2 = render_light_source(np.random.default_rng(9), 96, cct_kelvin=6000.0,
                                return_params=True)
    assert p2["cct_kelvin"] == 6000.0
    for key in ("blades", "defocus_waves", "source_radius", "core_fraction", "lit_fraction"):
        assert p1[key] == p2[key]


def test_render_light_source_colour_follows_cct():
    kw = dict(size=128, wavelengths=9)
    warm = render_light_source(np.random.default_rng(1), cct_kelvin=2000.0, **kw)
    cool = render_light_source(np.random.default_rng(1), cct_kelvin=6500.0, **kw)
    halo = (warm.max(axis=0) > 0.02) & (warm.max(axis=0) < 0.5)
    assert warm[0][halo].sum() > 2 * warm[2][halo].sum()
    assert cool[2][halo].sum() > 0.5 * cool[0][halo].sum()


# --------------------------------------------------------------------------------------------------
# validation


def test_bad_inputs_raise_named_errors():
    with pytest.raises(ValueError, match="amplitude"):
        psf(circular_aperture(128, 60), None, wavelength_nm=380.0)  # does not fit when magnified
    with pytest.raises(ValueError, match="blades"):
        polygon_aperture(64, 20, 2)
    with pytest.raises(ValueError, match="roundness"):
        polygon_aperture(64, 20, 6, roundness=1.5)
    with pytest.raises(TypeError, match="rng"):
        random_pupil(64, 0)
    with pytest.raises(ValueError, match="phase_waves"):
        psf(circular_aperture(64, 10), np.zeros((32, 32)))
    with pytest.raises(ValueError, match="responses"):
        spectral_psf(circular_aperture(64, 10), None, [500.0, 600.0], np.ones((3, 3)))
    with pytest.raises(ValueError, match="amplitude"):
        psf(np.zeros((32, 32)))


def test_public_api():
    for name in optics.__all__:
        assert hasattr(optics, name), name
