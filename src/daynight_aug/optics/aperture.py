"""Pupil (aperture) functions on a square grid: shapes, dust, scratches, defocus and haze.

Conventions shared by every function here:

- A pupil lives on an ``n x n`` grid of *pupil pixels*; lengths (radii, widths, lengths of
  scratches) are in pupil pixels. Pixel ``(i, j)`` has its centre at ``(y, x) = (i, j)`` and the
  default pupil centre is the grid centre ``((n - 1) / 2, (n - 1) / 2)``, so a default pupil is
  symmetric under ``a[::-1, ::-1]``. (The centre does not move the PSF: translating a pupil only
  adds a linear phase to its Fourier transform, and the PSF is its squared modulus.)
- Amplitudes are float64 transmissions in [0, 1] (1 = clear glass, 0 = opaque).
- Phases are float64 optical path differences in *waves* at the reference wavelength.
- Edges are anti-aliased with a signed-distance coverage, ``clip(0.5 + d, 0, 1)`` for a pixel
  whose centre lies ``d`` pixels inside the edge; this is the exact area fraction for an edge
  parallel to a grid axis and within a few per cent otherwise, at the cost of one distance
  evaluation per pixel (no supersampling needed).
- Random functions take ``rng``, a :class:`numpy.random.Generator`; the same generator state gives
  the same pupil. Inputs are never modified in place.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "Pupil",
    "add_dust",
    "add_scratches",
    "circular_aperture",
    "defocus_phase",
    "haze_phase",
    "polygon_aperture",
    "random_pupil",
]


# --------------------------------------------------------------------------------------------------
# helpers


def _check_n(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise TypeError(f"n: expected an int grid size, got {type(n).__name__}")
    if n < 2:
        raise ValueError(f"n: expected a grid size >= 2, got {n}")
    return int(n)


def _check_positive(value, name: str) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name}: expected a finite positive number, got {value}")
    return value


def check_rng(rng) -> np.random.Generator:
    """``rng`` if it is a ``numpy.random.Generator`` (the optics draw only from one), else ``TypeError``."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            "rng: expected a numpy.random.Generator (e.g. numpy.random.default_rng(seed)), "
            f"got {type(rng).__name__}"
        )
    return rng


def _check_aperture(aperture, name: str = "aperture") -> np.ndarray:
    a = np.asarray(aperture, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"{name}: expected a square 2-D array (n, n), got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: expected finite values, got NaN or Inf")
    return a


def _check_range(value, name: str, lo_min: float = 0.0, hi_max: float = np.inf) -> tuple:
    lo, hi = (float(v) for v in value)
    if not (lo_min <= lo <= hi <= hi_max):
        raise ValueError(
            f"{name}: expected (low, high) with {lo_min} <= low <= high <= {hi_max}, got {value}"
        )
    return lo, hi


def _centre(n: int, center) -> tuple[float, float]:
    if center is None:
        c = (n - 1) / 2.0
        return c, c
    cy, cx = (float(v) for v in center)
    return cy, cx


def _coords(n: int, center=None) -> tuple[np.ndarray, np.ndarray]:
    """Broadcastable ``(y, x)`` offsets of pixel centres from ``center``, in pixels."""
    cy, cx = _centre(n, center)
    y = np.arange(n, dtype=np.float64)[:, None] - cy
    x = np.arange(n, dtype=np.float64)[None, :] - cx
    return y, x


def _support_points(aperture: np.ndarray, rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` random (y, x) points, uniform over the pixels where ``aperture > 0``."""
    idx = np.flatnonzero(aperture > 0)
    if idx.size == 0:
        raise ValueError("aperture: expected some non-zero transmission, got an all-zero aperture")
    pick = idx[rng.integers(0, idx.size, size=count)]
    n = aperture.shape[1]
    pts = np.stack([pick // n, pick % n], axis=1).astype(np.float64)
    return pts + rng.uniform(-0.5, 0.5, size=(count, 2))


def _box(lo_y, hi_y, lo_x, hi_x, n):
    """Integer slice bounds covering [lo, hi] (inclusive), clipped to the grid; None if empty."""
    y0, y1 = max(int(np.floor(lo_y)), 0), min(int(np.ceil(hi_y)) + 1, n)
    x0, x1 = max(int(np.floor(lo_x)), 0), min(int(np.ceil(hi_x)) + 1, n)
    if y0 >= y1 or x0 >= x1:
        return None
    return y0, y1, x0, x1


# --------------------------------------------------------------------------------------------------
# shapes


def _prepare_defects(aperture, rng, count):
    """Validated copy of ``aperture``, the generator and the defect count (>= 0)."""
    count = int(count)
    if count < 0:
        raise ValueError(f"count: expected a non-negative int, got {count}")
    return _check_aperture(aperture).copy(), check_rng(rng), count


def circular_aperture(n: int, radius: float, *, center=None) -> np.ndarray:
    """Clear circular pupil of ``radius`` pupil pixels on an ``n x n`` grid.

    Parameters
    ----------
    n : int
        Grid size in pupil pixels. The zero padding of the PSF is set by ``n / (2 * radius)``:
        the Airy first dark ring lies at ``1.2197 * n / (2 * radius)`` PSF pixels.
    radius : float
        Pupil radius in pupil pixels (> 0).
    center : (float, float), optional
        Pupil centre ``(y, x)`` in pixels; default the grid centre ``((n-1)/2, (n-1)/2)``.

    Returns
    -------
    numpy.ndarray
        ``(n, n)`` float64 transmission in [0, 1], edges anti-aliased by signed-distance coverage.
    """
    n = _check_n(n)
    radius = _check_positive(radius, "radius")
    y, x = _coords(n, center)
    return np.clip(radius - np.hypot(y, x) + 0.5, 0.0, 1.0)


def polygon_aperture(
    n: int,
    radius: float,
    blades: int,
    rotation: float = 0.0,
    roundness: float = 0.0,
    *,
    center=None,
) -> np.ndarray:
    """Iris of ``blades`` straight or curved blades: a regular polygon, optionally rounded.

    Parameters
    ----------
    n : int
        Grid size in pupil pixels.
    radius : float
        Circumradius in pupil pixels: the polygon's corners lie on this circle.
    blades : int
        Number of blades = number of polygon sides (>= 3). A polygon with ``N`` straight edges
        diffracts into ``N`` spikes when ``N`` is even (opposite edges are parallel and share a
        spike) and ``2 N`` spikes when ``N`` is odd.
    rotation : float, default 0
        Rotation in radians (counter-clockwise in ``(x, y)`` with y down, i.e. clockwise on
        screen) of the first side's outward normal from the +x axis.
    roundness : float, default 0
        0 gives straight edges; values in (0, 1] replace each edge by a circular arc through the
        same two corners with radius ``radius / roundness``, so 1 gives the circumscribed circle
        (identical to :func:`circular_aperture`). Curved blades shorten and blur the spikes.
    center : (float, float), optional
        Pupil centre ``(y, x)`` in pixels; default the grid centre.

    Returns
    -------
    numpy.ndarray
        ``(n, n)`` float64 transmission in [0, 1], anti-aliased edges.
    """
    n = _check_n(n)
    radius = _check_positive(radius, "radius")
    if isinstance(blades, bool) or not isinstance(blades, (int, np.integer)) or blades < 3:
        raise ValueError(f"blades: expected an int >= 3, got {blades!r}")
    roundness = float(roundness)
    if not 0.0 <= roundness <= 1.0:
        raise ValueError(f"roundness: expected a value in [0, 1], got {roundness}")
    y, x = _coords(n, center)
    half = np.pi / blades
    apothem = radius * np.cos(half)
    half_side = radius * np.sin(half)
    sd = None
    for i in range(int(blades)):
        theta = float(rotation) + 2.0 * np.pi * i / blades
        c, s = np.cos(theta), np.sin(theta)
        if roundness < 1e-6:
            d = apothem - (x * c + y * s)
        else:
            # Arc of radius rho through both corners of this side; its centre lies on the side's
            # inward normal at signed distance `off` from the pupil centre (off = 0 when rho = R).
            rho = radius / roundness
            off = np.sqrt(max(rho * rho - half_side * half_side, 0.0)) - apothem
            d = rho - np.hypot(x + off * c, y + off * s)
        sd = d if sd is None else np.minimum(sd, d)
    return np.clip(sd + 0.5, 0.0, 1.0)


def defocus_phase(n: int, radius: float, waves: float, *, center=None) -> np.ndarray:
    """Zernike defocus ``waves * (2 r^2 - 1)``, ``r`` = distance / ``radius``, in waves.

    Parameters
    ----------
    n : int
        Grid size in pupil pixels.
    radius : float
        Pupil radius in pupil pixels that normalises ``r`` (``r = 1`` at the pupil edge).
    waves : float
        Defocus coefficient in waves at the reference wavelength (peak-to-valley over the pupil
        is ``2 * waves``). A defocus of ``W`` waves spreads the PSF over a disc of radius about
        ``4 * W * n / radius`` PSF pixels (geometric optics), i.e. about ``6.6 W`` Airy radii.
    center : (float, float), optional
        Pupil centre ``(y, x)``; default the grid centre (use the aperture's centre).

    Returns
    -------
    numpy.ndarray
        ``(n, n)`` float64 phase in waves, defined on the whole grid (the polynomial simply
        continues outside the pupil, where the amplitude is zero).
    """
    n = _check_n(n)
    radius = _check_positive(radius, "radius")
    waves = float(waves)
    if not np.isfinite(waves):
        raise ValueError(f"waves: expected a finite number, got {waves}")
    y, x = _coords(n, center)
    r2 = (x * x + y * y) / (radius * radius)
    return waves * (2.0 * r2 - 1.0)


# --------------------------------------------------------------------------------------------------
# contaminants


def add_dust(
    aperture,
    rng: np.random.Generator,
    count: int = 30,
    radius_range: tuple[float, float] = (1.0, 6.0),
    opacity_range: tuple[float, float] = (0.5, 1.0),
) -> np.ndarray:
    """Multiply ``aperture`` by ``count`` opaque or semi-transparent dust discs.

    Parameters
    ----------
    aperture : array_like
        ``(n, n)`` transmission, not modified.
    rng : numpy.random.Generator
        Source of randomness.
    count : int, default 30
        Number of dust discs (Wu et al. 2021 use about 30).
    radius_range : (float, float), default (1, 6)
        Disc radii in pupil pixels, drawn log-uniformly (small specks are more common).
    opacity_range : (float, float), default (0.5, 1)
        Opacity ``1 - transmission`` of each disc, drawn uniformly; 1 is fully opaque.

    Returns
    -------
    numpy.ndarray
        ``(n, n)`` float64 transmission. Centres are uniform over the pixels where the input is
        non-zero; overlapping discs multiply their transmissions (independent absorbers).

    Notes
    -----
    A dust disc of diameter ``d`` scatters into an Airy-like halo of radius ``1.22 n / d`` PSF
    pixels: the "glare" around a light; many discs interfering give its "shimmer" (speckle).
    """
    a, rng, count = _prepare_defects(aperture, rng, count)
    if count == 0:
        return a
    r_lo, r_hi = _check_range(radius_range, "radius_range", lo_min=1e-3)
    o_lo, o_hi = _check_range(opacity_range, "opacity_range", hi_max=1.0)
    n = a.shape[0]
    centres = _support_points(a, rng, count)
    radii = np.exp(rng.uniform(np.log(r_lo), np.log(r_hi), size=count))
    opac = rng.uniform(o_lo, o_hi, size=count)
    for (cy, cx), r, o in zip(centres, radii, opac):
        box = _box(cy - r - 1, cy + r + 1, cx - r - 1, cx + r + 1, n)
        if box is None:
            continue
        y0, y1, x0, x1 = box
        yy = np.arange(y0, y1, dtype=np.float64)[:, None] - cy
        xx = np.arange(x0, x1, dtype=np.float64)[None, :] - cx
        cov = np.clip(r - np.hypot(yy, xx) + 0.5, 0.0, 1.0)
        a[y0:y1, x0:x1] *= 1.0 - o * cov
    return a


def _segment_coverage(yy, xx, p0, p1, width):
    """Anti-aliased coverage of a capsule (segment p0-p1 of ``width`` pixels) at (yy, xx)."""
    dy, dx = p1[0] - p0[0], p1[1] - p0[1]
    ll = dy * dy + dx * dx
    py, px = yy - p0[0], xx - p0[1]
    t = np.clip((py * dy + px * dx) / ll, 0.0, 1.0) if ll > 0 else 0.0
    dist = np.hypot(py - t * dy, px - t * dx)
    if width >= 1.0:
        return np.clip(width / 2.0 - dist + 0.5, 0.0, 1.0)
    # Sub-pixel line: a one-pixel tent scaled so the blocked area per unit length is `width`.
    return width * np.clip(1.0 - dist, 0.0, 1.0)


def add_scratches(
    aperture,
    rng: np.random.Generator,
    count: int = 30,
    length_range: tuple[float, float] = (10.0, 80.0),
    width_range: tuple[float, float] = (0.5, 1.5),
    opacity_range: tuple[float, float] = (0.6, 1.0),
    segments: int = 6,
    bend_std: float = 0.15,
) -> np.ndarray:
    """Multiply ``aperture`` by ``count`` thin, light-blocking scratch polylines.

    Parameters
    ----------
    aperture : array_like
        ``(n, n)`` transmission, not modified.
    rng : numpy.random.Generator
        Source of randomness.
    count : int, default 30
        Number of scratches (Wu et al. 2021 use about 30).
    length_range : (float, float), default (10, 80)
        Total polyline length in pupil pixels, drawn log-uniformly.
    width_range : (float, float), default (0.5, 1.5)
        Line width in pupil pixels, drawn uniformly; widths below one pixel are drawn as a
        one-pixel tent whose blocked area per unit length equals the width.
    opacity_range : (float, float), default (0.6, 1)
        Opacity of each scratch, drawn uniformly.
    segments : int, default 6
        Straight segments per polyline.
    bend_std : float, default 0.15
        Standard deviation in radians of the heading change between segments (a random walk:
        0 gives straight scratches, larger values curved ones).

    Returns
    -------
    numpy.ndarray
        ``(n, n)`` float64 transmission. Each scratch starts at a point uniform over the
        non-zero pixels of the input, with a uniform heading; its segments are united (max
        coverage) before blocking, and scratches multiply their transmissions.

    Notes
    -----
    A thin line diffracts into a streak perpendicular to it; a curved scratch fans its streak
    over the range of normals it sweeps.
    """
    a, rng, count = _prepare_defects(aperture, rng, count)
    segments = int(segments)
    if segments < 1:
        raise ValueError(f"segments: expected an int >= 1, got {segments}")
    if count == 0:
        return a
    l_lo, l_hi = _check_range(length_range, "length_range", lo_min=1e-3)
    w_lo, w_hi = _check_range(width_range, "width_range", lo_min=1e-3)
    o_lo, o_hi = _check_range(opacity_range, "opacity_range", hi_max=1.0)
    n = a.shape[0]
    starts = _support_points(a, rng, count)
    lengths = np.exp(rng.uniform(np.log(l_lo), np.log(l_hi), size=count))
    widths = rng.uniform(w_lo, w_hi, size=count)
    opac = rng.uniform(o_lo, o_hi, size=count)
    headings = rng.uniform(0.0, 2.0 * np.pi, size=count)
    bends = rng.normal(0.0, float(bend_std), size=(count, segments))
    for k in range(count):
        step = lengths[k] / segments
        ang = headings[k] + np.cumsum(bends[k])
        pts = np.empty((segments + 1, 2))
        pts[0] = starts[k]
        pts[1:, 0] = starts[k, 0] + np.cumsum(step * np.sin(ang))
        pts[1:, 1] = starts[k, 1] + np.cumsum(step * np.cos(ang))
        pad = widths[k] / 2.0 + 1.5
        box = _box(
            pts[:, 0].min() - pad, pts[:, 0].max() + pad, pts[:, 1].min() - pad,
            pts[:, 1].max() + pad, n,
        )
        if box is None:
            continue
        y0, y1, x0, x1 = box
        yy = np.arange(y0, y1, dtype=np.float64)[:, None]
        xx = np.arange(x0, x1, dtype=np.float64)[None, :]
        cov = np.zeros((y1 - y0, x1 - x0))
        for s in range(segments):
            np.maximum(cov, _segment_coverage(yy, xx, pts[s], pts[s + 1], widths[k]), out=cov)
        a[y0:y1, x0:x1] *= 1.0 - opac[k] * cov
    return a


def haze_phase(
    n: int,
    rng: np.random.Generator,
    rms_waves: float = 0.03,
    correlation_px: float = 3.0,
) -> np.ndarray:
    """Random phase screen of a hazy / micro-rough lens surface, in waves.

    Not part of Wu et al. (2021): a small extension that gives the smooth glare halo around a
    light. A Gaussian random field with an exponential autocorrelation of length
    ``correlation_px`` (power spectrum ``(1 + (2 pi L f)^2)^(-3/2)``, the usual model of polished
    surfaces), periodic on the grid, scaled to ``rms_waves`` RMS.

    For small RMS the scattered fraction of the light is about ``(2 pi rms_waves)^2`` (3.5 % at
    0.03 waves) and it lands in a halo with the phase's power spectrum as profile,
    ``(1 + (k / k0)^2)^(-3/2)`` with ``k0 = n / (2 pi L)`` PSF pixels: a glow with a power-law
    (``k^-3``) tail. Being a phase in waves at the reference wavelength, it scatters
    ``(lambda_ref / lambda)^2`` times more at shorter wavelengths.

    Parameters
    ----------
    n : int
        Grid size in pupil pixels.
    rng : numpy.random.Generator
        Source of randomness.
    rms_waves : float, default 0.03
        Root-mean-square phase over the grid, in waves at the reference wavelength (>= 0).
    correlation_px : float, default 3
        Correlation length ``L`` in pupil pixels (> 0); a shorter length gives a wider halo.

    Returns
    -------
    numpy.ndarray
        ``(n, n)`` float64 phase in waves with zero mean; add it to :func:`defocus_phase`.
    """
    n = _check_n(n)
    rng = check_rng(rng)
    rms = float(rms_waves)
    if not np.isfinite(rms) or rms < 0:
        raise ValueError(f"rms_waves: expected a finite value >= 0, got {rms_waves}")
    corr = _check_positive(correlation_px, "correlation_px")
    f = np.fft.fftfreq(n)
    f2 = f[:, None] ** 2 + np.fft.rfftfreq(n)[None, :] ** 2
    amp = (1.0 + (2.0 * np.pi * corr) ** 2 * f2) ** -0.75
    amp[0, 0] = 0.0
    spec = np.fft.rfft2(rng.standard_normal((n, n))) * amp
    screen = np.fft.irfft2(spec, s=(n, n))
    std = screen.std()
    return screen * (rms / std) if std > 0 else screen


# --------------------------------------------------------------------------------------------------
# random pupil


class Pupil(NamedTuple):
    """A sampled pupil: ``amplitude`` and ``phase_waves`` arrays, and the drawn ``params``."""

    amplitude: np.ndarray
    """``(n, n)`` float64 transmission in [0, 1]."""
    phase_waves: np.ndarray
    """``(n, n)`` float64 phase in waves at the reference wavelength."""
    params: dict
    """The drawn parameters (plain Python numbers), for logging and cache keys."""


def random_pupil(
    n: int,
    rng: np.random.Generator,
    *,
    radius: float | None = None,
    blade_choices: tuple[int, ...] = (0, 0, 5, 6, 7, 8, 9),
    roundness_range: tuple[float, float] = (0.0, 0.4),
    dust_count: int = 30,
    dust_radius_range: tuple[float, float] = (0.01, 0.05),
    scratch_count: int = 30,
    scratch_length_range: tuple[float, float] = (0.1, 0.8),
    scratch_width_range: tuple[float, float] = (0.5, 1.5),
    scratch_opacity_range: tuple[float, float] = (0.3, 0.9),
    defocus_std: float = 1.0,
    haze_rms_range: tuple[float, float] = (0.01, 0.06),
    haze_correlation_range: tuple[float, float] = (0.01, 0.05),
) -> Pupil:
    """Draw a dirty lens pupil: iris, dust, scratches, defocus (Wu et al. 2021 style) and haze.

    Parameters
    ----------
    n : int
        Grid size in pupil pixels.
    rng : numpy.random.Generator
        Source of randomness; draws happen in a fixed order, so a seed gives one pupil.
    radius : float, optional
        Pupil (circum)radius in pupil pixels. Default ``0.3 * n``: the Airy core's first zero is
        then at about 2 PSF pixels, and the pupil still fits the grid when magnified by
        ``550 / 380`` for the shortest wavelength (see :func:`daynight_aug.optics.psf`).
    blade_choices : tuple of int, default (0, 0, 5, 6, 7, 8, 9)
        Blade counts drawn uniformly; 0 means a circular aperture (so circles come up 2 times in 7
        by default). Polygons get a rotation ~ U(0, 2 pi) and a roundness ~ U(roundness_range).
    roundness_range : (float, float), default (0, 0.4)
        Range of :func:`polygon_aperture` ``roundness``.
    dust_count, scratch_count : int, default 30
        Numbers of dust discs and scratches (as in the reference).
    dust_radius_range : (float, float), default (0.01, 0.05)
        Dust radii as fractions of ``radius`` (converted to pixels, floored at 0.5 px).
    scratch_length_range : (float, float), default (0.1, 0.8)
        Scratch lengths as fractions of ``radius``.
    scratch_width_range : (float, float), default (0.5, 1.5)
        Scratch widths in pupil pixels.
    scratch_opacity_range : (float, float), default (0.3, 0.9)
        Scratch opacities; streak brightness grows as opacity squared, so this sets how strongly
        the radial "shimmer" rays compete with the glare.
    defocus_std : float, default 1.0
        Standard deviation in waves of the Zernike defocus coefficient, ``waves ~ N(0, std)``.
        Wu et al. use a wider spread (std ~5 waves) for their PSF bank; at that setting the
        defocus disc spans ~33 Airy radii, large next to a light source's saturated core, so
        the default here is narrower. Pass ``defocus_std=5`` for the reference's spread.
    haze_rms_range : (float, float), default (0.01, 0.06)
        RMS in waves of a :func:`haze_phase` screen (the glare halo: 0.4-13 % of the light
        scattered), drawn uniformly; ``(0, 0)`` turns the haze off (the pure Wu et al. pupil).
    haze_correlation_range : (float, float), default (0.01, 0.05)
        Haze correlation length as fractions of ``radius``, drawn log-uniformly.

    Returns
    -------
    Pupil
        ``(amplitude, phase_waves, params)``.
    """
    n = _check_n(n)
    rng = check_rng(rng)
    radius = 0.3 * n if radius is None else _check_positive(radius, "radius")
    blades = int(blade_choices[int(rng.integers(0, len(blade_choices)))])
    rotation = float(rng.uniform(0.0, 2.0 * np.pi))
    roundness = float(rng.uniform(*_check_range(roundness_range, "roundness_range", 0.0, 1.0)))
    if blades == 0:
        amp = circular_aperture(n, radius)
    else:
        amp = polygon_aperture(n, radius, blades, rotation, roundness)
    d_lo, d_hi = _check_range(dust_radius_range, "dust_radius_range", lo_min=1e-6)
    amp = add_dust(
        amp, rng, count=dust_count,
        radius_range=(max(d_lo * radius, 0.5), max(d_hi * radius, 0.5)),
    )
    s_lo, s_hi = _check_range(scratch_length_range, "scratch_length_range", lo_min=1e-6)
    amp = add_scratches(
        amp, rng, count=scratch_count,
        length_range=(max(s_lo * radius, 1.0), max(s_hi * radius, 1.0)),
        width_range=scratch_width_range, opacity_range=scratch_opacity_range,
    )
    waves = float(rng.normal(0.0, float(defocus_std))) if defocus_std > 0 else 0.0
    phase = defocus_phase(n, radius, waves)
    h_lo, h_hi = _check_range(haze_rms_range, "haze_rms_range")
    c_lo, c_hi = _check_range(haze_correlation_range, "haze_correlation_range", lo_min=1e-6)
    haze_rms = float(rng.uniform(h_lo, h_hi))
    haze_corr = float(np.exp(rng.uniform(np.log(c_lo * radius), np.log(c_hi * radius))))
    if haze_rms > 0:
        phase = phase + haze_phase(n, rng, haze_rms, haze_corr)
    params = {
        "n": n,
        "radius": float(radius),
        "blades": blades,
        "rotation": rotation if blades else 0.0,
        "roundness": roundness if blades else 1.0,
        "dust_count": int(dust_count),
        "scratch_count": int(scratch_count),
        "defocus_waves": waves,
        "haze_rms_waves": haze_rms,
        "haze_correlation_px": haze_corr,
    }
    return Pupil(amp, phase, params)
