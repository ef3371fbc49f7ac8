"""Calibrate your own camera: a :class:`NoiseProfile` from dark (bias) frames and flat-field pairs.

The procedure of ELD (Wei et al., CVPR 2020, Sec. 4 "Parameter calibration") with the system gain
from the photon transfer method of EMVA 1288 (Release 4.0). All values are in DN of the
camera's raw with the black level subtracted; ``K`` is in DN per electron. Per ISO:

* **System gain** ``K``: for each flat pair ``A, B`` at one exposure, the mean
  ``mu = (mean(A) + mean(B)) / 2`` and temporal variance
  ``var = mean((A - B)**2) / 2 - (mean(A) - mean(B))**2 / 2`` (pixel-fixed patterns, PRNU and
  DSNU, cancel in ``A - B``); likewise ``mu_dark, var_dark`` from dark pairs. Then
  ``var - var_dark = K (mu - mu_dark)``, fitted through the origin by least squares over the pairs
  below 70 % of the white level (EMVA 1288's linear range).
* **Colour bias**: the mean dark value of each of the four 2x2 Bayer sites, in ELD's packing
  order ``(0, 0), (0, 1), (1, 1), (1, 0)`` (R, G, B, G for an RGGB sensor).
* **Row noise** ``sigma_row``: dark frames minus the colour bias give row means ``r``;
  ``var(r) = sigma_row**2 + sigma_read**2 / W`` (``W`` pixels per row), solved for ``sigma_row``.
* **Read noise**: the dark residual after the colour bias and the row means. Its Gaussian
  ``sigma``; and the Tukey-lambda shape ``lambda`` maximising the probability-plot correlation
  (``scipy.stats.ppcc_max``) with its scale the slope of that probability plot
  (``scipy.stats.probplot``). Removing each row's mean removes ``1/W`` of the read variance (put
  back), and integer frames carry the quantisation variance ``1/12`` DN^2 (EMVA 1288;
  taken out, since ``ImagingNoise(quantize=True)`` adds it back).

Across ISOs, ``log(sigma) = slope * log(K) + bias`` is fitted by least squares for the Gaussian
sigma, the Tukey scale and the row sigma; ``sigma`` of a fit is the residual standard deviation
(``ddof = 2``; 0 with two ISOs), as in ELD's released profiles.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy import stats

from .profile import TUKEY_LAMBDA_RANGE, NoiseProfile

__all__ = [
    "IsoCalibration",
    "RAW_SUFFIXES",
    "calibrate_isos",
    "calibrate_profile",
    "frames_by_iso",
    "profile_from_isos",
    "save_profile",
    "write_plots",
]

RAW_SUFFIXES = (
    ".dng", ".cr2", ".cr3", ".crw", ".nef", ".nrw", ".arw", ".srf", ".sr2",
    ".raf", ".orf", ".rw2", ".pef", ".srw", ".raw", ".3fr", ".iiq",
)

# EMVA 1288: the gain is fitted on pairs between the dark level and 70 % of saturation.
LINEAR_RANGE = 0.7
# Read-noise samples given to the PPCC search: its lambda has a standard error of about
# 1/sqrt(n) (measured: 0.0070 at n = 20,000), i.e. 0.006 here, at about 0.2 s per ISO.
PPCC_SAMPLES = 32768
PPCC_PLOT_LAMBDAS = 21
QUANTISATION_VARIANCE = 1.0 / 12.0  # DN^2, a uniform rounding error of one DN step
SITE_ORDER = ((0, 0), (0, 1), (1, 1), (1, 0))  # ELD's packing of the 2x2 Bayer sites


@dataclass(frozen=True)
class IsoCalibration:
    """The measurements at one ISO (DN of black-subtracted raw; gain in DN per electron).

    Attributes
    ----------
    iso : float
        The ISO setting.
    gain : float
        System gain ``K``, DN/e-.
    gaussian_sigma, tukey_scale, row_sigma : float
        Gaussian read-noise sigma, Tukey-lambda scale and row-noise sigma, DN.
    tukey_lambda : float
        Tukey-lambda shape of the read noise (PPCC maximum).
    color_bias_dn : tuple of float
        Mean dark level of the Bayer sites ``(0, 0), (0, 1), (1, 1), (1, 0)``, DN.
    flat_means, flat_variances : numpy.ndarray
        Photon transfer points of the flat pairs: mean and temporal variance, DN and DN^2.
    dark_mean, dark_variance : float
        The same for the dark pairs.
    used : numpy.ndarray
        Bool per flat pair: inside the linear range and so used for ``gain``.
    ppcc_lambdas, ppcc : numpy.ndarray
        The probability-plot correlation of the read noise over Tukey lambdas in [-0.5, 0.5].
    """

    iso: float
    gain: float
    gaussian_sigma: float
    tukey_lambda: float
    tukey_scale: float
    row_sigma: float
    color_bias_dn: tuple[float, float, float, float]
    flat_means: np.ndarray
    flat_variances: np.ndarray
    dark_mean: float
    dark_variance: float
    used: np.ndarray
    ppcc_lambdas: np.ndarray
    ppcc: np.ndarray


def calibrate_profile(dark, flats, bit_depth: int, name: str, progress=None) -> NoiseProfile:
    """A camera's noise profile from its dark frames and flat-field pairs at several ISOs.

    Parameters
    ----------
    dark : mapping of ISO to frames
        Per ISO, bias frames (shortest exposure, lens capped): an ``(N, H, W)`` array in DN with the
        black level subtracted (``N >= 2``), or a list of raw file paths (read with
        :func:`daynight_aug.raw.read_raw`, which subtracts the black level).
    flats : mapping of ISO to pairs
        Per ISO, flat-field pairs at several exposures: a list of ``(2, H, W)`` arrays (or one
        ``(P, 2, H, W)`` array) in DN, or a list of raw file paths taken as consecutive pairs in the
        order given (two frames per exposure).
    bit_depth : int
        Raw bit depth; the white level is ``2**bit_depth - 1`` DN.
    name : str
        Camera name stored in the profile.
    progress : callable, optional
        Called with each ISO as it is done (the CLI's progress bar).

    Returns
    -------
    NoiseProfile
        Accepted by ``ImagingNoise(cameras=[profile], bit_depth=bit_depth)``; :func:`save_profile`
        writes it as TOML or JSON for :func:`~daynight_aug.cameras.load_profile`.
    """
    return profile_from_isos(calibrate_isos(dark, flats, bit_depth, progress), bit_depth, name)


def calibrate_isos(dark, flats, bit_depth: int, progress=None) -> list[IsoCalibration]:
    """The per-ISO measurements of :func:`calibrate_profile`, sorted by gain (see its parameters)."""
    if isinstance(bit_depth, bool) or not isinstance(bit_depth, int) or not 1 <= bit_depth <= 24:
        raise ValueError(f"bit_depth: expected an integer in [1, 24], got {bit_depth!r}")
    for arg, value in (("dark", dark), ("flats", flats)):
        if not isinstance(value, Mapping) or not value:
            raise TypeError(f"{arg}: expected a non-empty mapping of ISO to frames, got {type(value).__name__}")
    if set(dark) != set(flats):
        raise ValueError(f"flats: expected the ISOs of dark {sorted(dark)}, got {sorted(flats)}")
    white_level = float(2**bit_depth - 1)
    results = []
    for iso in sorted(dark):
        frames = _dark_frames(dark[iso], f"dark[{iso}]")
        pairs = _flat_pairs(flats[iso], frames.shape[1:], f"flats[{iso}]")
        results.append(_calibrate_iso(float(iso), frames, pairs, white_level, f"flats[{iso}]"))
        if progress is not None:
            progress(iso)
    return sorted(results, key=lambda r: r.gain)


def profile_from_isos(isos, bit_depth: int, name: str) -> NoiseProfile:
    """Fit ELD's log-linear regressions across the ISOs of :func:`calibrate_isos` into a profile."""
    isos = sorted(isos, key=lambda r: r.gain)
    gains = [r.gain for r in isos]
    if len(isos) < 2 or gains[0] == gains[-1]:
        raise ValueError(f"dark: expected at least two ISOs of different gain for the fits across ISOs, got gains {gains}")
    log_gain = np.log(gains)
    fits = {
        key: _log_linear_fit(log_gain, [getattr(r, attr) for r in isos])
        for key, attr in (("gaussian_read", "gaussian_sigma"), ("tukey_read", "tukey_scale"), ("row", "row_sigma"))
    }
    return NoiseProfile.from_dict(
        {
            "name": name,
            "profile": "calibrated",
            "gain_range": [gains[0], gains[-1]],
            "bit_depth": bit_depth,
            "tukey_lambdas": [r.tukey_lambda for r in isos],
            "color_bias_dn": [list(r.color_bias_dn) for r in isos],
            "color_bias_gains": gains,  # one row per ISO, at its measured gain
            **fits,
        },
        source=f"calibrate_profile({name!r})",
    )


def _log_linear_fit(log_gain: np.ndarray, sigmas) -> dict:
    """``log(sigma) = slope * log(K) + bias`` by least squares; ``sigma``: residual std (ddof 2)."""
    log_sigma = np.log(sigmas)
    slope, bias = np.polyfit(log_gain, log_sigma, 1)
    residual = log_sigma - (slope * log_gain + bias)
    spread = float(np.sqrt(np.sum(residual**2) / (len(residual) - 2))) if len(residual) > 2 else 0.0
    return {"slope": float(slope), "bias": float(bias), "sigma": spread}


def _calibrate_iso(iso: float, dark: np.ndarray, pairs: np.ndarray, white_level: float, where: str) -> IsoCalibration:
    dark_means, dark_variances = _pair_statistics(dark[: len(dark) // 2 * 2].reshape(-1, 2, *dark.shape[1:]))
    dark_mean, dark_variance = float(dark_means.mean()), float(dark_variances.mean())
    means, variances = _pair_statistics(pairs)
    signal, noise = means - dark_mean, variances - dark_variance
    used = (signal > 0) & (means <= LINEAR_RANGE * white_level)
    if not used.any():
        raise ValueError(
            f"{where}: expected flat pairs brighter than the dark frames and below {LINEAR_RANGE:.0%} of the white "
            f"level ({white_level:g} DN), got means {np.round(means, 1).tolist()} DN (dark: {dark_mean:.1f} DN)"
        )
    gain = float(np.sum(signal[used] * noise[used]) / np.sum(signal[used] ** 2))
    if gain <= 0:
        raise ValueError(f"{where}: the photon transfer slope (variance over mean) is {gain:.3g}, expected a positive gain")
    bias, row_means, residual = _dark_components(dark)
    correction = _row_mean_correction(dark)
    read_variance = float(np.mean(residual**2)) * correction
    row_variance = float(np.var(row_means)) - read_variance / dark.shape[2]
    # a camera without measurable row noise: a floor far below any read noise keeps log(sigma) finite
    row_sigma = math.sqrt(max(row_variance, 1e-6 * read_variance))
    # Sheppard's correction holds for noise wider than the ADC step (sigma > 0.58 DN)
    integer = np.all(dark == np.round(dark)) and read_variance > 4 * QUANTISATION_VARIANCE
    gaussian_variance = read_variance - (QUANTISATION_VARIANCE if integer else 0.0)
    sample = residual.reshape(-1)[:: max(1, residual.size // PPCC_SAMPLES)]
    tukey_lambda, tukey_scale = _tukey_fit(sample, iso)
    tukey_scale *= math.sqrt(correction * gaussian_variance / read_variance)
    lambdas, ppcc = stats.ppcc_plot(sample, *TUKEY_LAMBDA_RANGE, dist="tukeylambda", N=PPCC_PLOT_LAMBDAS)
    return IsoCalibration(
        iso=iso, gain=gain, gaussian_sigma=math.sqrt(gaussian_variance), tukey_lambda=tukey_lambda,
        tukey_scale=tukey_scale, row_sigma=row_sigma, color_bias_dn=bias, flat_means=means,
        flat_variances=variances, dark_mean=dark_mean, dark_variance=dark_variance, used=used,
        ppcc_lambdas=lambdas, ppcc=ppcc,
    )


def _pair_statistics(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """EMVA 1288 mean and temporal variance of frame pairs ``(P, 2, H, W)``: two ``(P,)`` arrays."""
    a_mean, b_mean = pairs[:, 0].mean(axis=(1, 2)), pairs[:, 1].mean(axis=(1, 2))
    difference = pairs[:, 0] - pairs[:, 1]
    variance = np.mean(difference**2, axis=(1, 2)) / 2 - (a_mean - b_mean) ** 2 / 2
    return (a_mean + b_mean) / 2, variance


def _dark_components(dark: np.ndarray):
    """Colour bias (4 values), row means ``(N, H)`` and read-noise residual ``(N, H, W)`` of dark frames, DN."""
    bias = tuple(float(dark[:, i::2, j::2].mean()) for i, j in SITE_ORDER)
    centred = dark.copy()
    for (i, j), value in zip(SITE_ORDER, bias):
        centred[:, i::2, j::2] -= value
    row_means = centred.mean(axis=2)
    return bias, row_means, centred - row_means[..., None]


def _row_mean_correction(dark: np.ndarray) -> float:
    """``W / (W - 1)``: subtracting each row's mean removes ``1/W`` of the read-noise variance."""
    width = dark.shape[2]
    return width / (width - 1)


def _tukey_fit(sample: np.ndarray, iso: float) -> tuple[float, float]:
    """Tukey-lambda shape by PPCC maximum, and scale by the probability plot's slope (DN)."""
    shape = float(stats.ppcc_max(sample, dist="tukeylambda"))
    low, high = TUKEY_LAMBDA_RANGE
    if not low <= shape <= high:
        raise ValueError(
            f"dark[{iso:g}]: the read noise's Tukey-lambda shape is {shape:.3g}, outside the supported "
            f"[{low}, {high}] (check the frames: hot pixels or clipping distort the tails)"
        )
    (_, _), (scale, _, _) = stats.probplot(sample, sparams=(shape,), dist="tukeylambda")
    return shape, float(scale)


def _dark_frames(value, where: str) -> np.ndarray:
    """Dark frames as a float64 ``(N, H, W)`` array, from an array or a list of raw file paths."""
    frames = _as_frames(value, where)
    if frames.ndim != 3 or frames.shape[0] < 2 or min(frames.shape[1:]) < 2:
        raise ValueError(f"{where}: expected at least two dark frames, shape (N >= 2, H >= 2, W >= 2), got {frames.shape}")
    return frames


def _flat_pairs(value, size: tuple[int, int], where: str) -> np.ndarray:
    """Flat pairs as a float64 ``(P, 2, H, W)`` array, from arrays or raw file paths."""
    if isinstance(value, np.ndarray) and value.ndim == 4:
        pairs = _as_frames(value, where)
    elif _is_path_list(value):
        frames = _as_frames(value, where)
        if len(frames) % 2:
            raise ValueError(f"{where}: expected an even number of flat files (consecutive pairs), got {len(frames)}")
        pairs = frames.reshape(-1, 2, *frames.shape[1:])
    elif isinstance(value, (list, tuple)) and value:
        if not _same_shapes(value):
            raise ValueError(f"{where}: expected (2, H, W) pairs of one shape, got shapes {[np.shape(p) for p in value]}")
        pairs = _as_frames(np.stack(value), where)
    else:
        raise TypeError(f"{where}: expected a list of (2, H, W) flat pairs or raw file paths, got {type(value).__name__}")
    if pairs.ndim != 4 or pairs.shape[1] != 2 or pairs.shape[2:] != tuple(size):
        expected = f"(P, 2, {size[0]}, {size[1]})"
        raise ValueError(f"{where}: expected flat pairs of shape {expected} like the dark frames, got {pairs.shape}")
    return pairs


def _same_shapes(values) -> bool:
    return len({np.shape(v) for v in values}) == 1


def _is_path_list(value) -> bool:
    return isinstance(value, (list, tuple)) and bool(value) and all(isinstance(v, (str, os.PathLike)) for v in value)


def _as_frames(value, where: str) -> np.ndarray:
    """A float64 array of frames from an array-like or a list of raw file paths (DN)."""
    if _is_path_list(value):
        from ..raw import read_raw

        frames = [read_raw(path).bayer_dn for path in value]
        if not _same_shapes(frames):
            raise ValueError(f"{where}: expected raw files of one size, got {[f.shape for f in frames]}")
        return np.stack(frames).astype(np.float64)
    frames = np.asarray(value, dtype=np.float64)
    if not np.isfinite(frames).all():
        raise ValueError(f"{where}: expected finite DN values, got NaN or Inf")
    return frames


def save_profile(profile: NoiseProfile, path) -> str:
    """Write ``profile`` to ``path`` (``.toml`` or ``.json``), readable by ``load_profile``; returns the path."""
    path = os.fspath(path)
    data = profile.to_dict()
    if path.lower().endswith(".json"):
        import json

        text = json.dumps(data, indent=1) + "\n"
    elif path.lower().endswith(".toml"):
        text = _to_toml(data)
    else:
        raise ValueError(f"path: expected a .toml or .json file, got {path!r}")
    with open(path, "w", encoding="utf-8") as file:
        file.write(text)
    return path


def _to_toml(data: dict) -> str:
    """TOML for a profile dict: scalars and arrays at the top, one table per fit."""
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables += ["", f"[{key}]", *(f"{k} = {_toml_value(v)}" for k, v in value.items())]
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines + tables) + "\n"


def _toml_value(value) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)  # int, or a finite float (repr round-trips exactly)


def frames_by_iso(directory, progress=None) -> tuple[dict[float, np.ndarray], int]:
    """Raw files under ``directory`` (recursive, sorted by path) grouped by ISO.

    The ISO comes from each file's metadata, else from the nearest folder named ``ISO<N>``
    (e.g. ``dark/ISO800/0001.dng``). Returns ``({iso: (N, H, W) DN array}, bit_depth)`` with the
    bit depth the smallest holding the white level; ``progress`` is called once per file read.
    """
    from ..raw import read_raw

    root = os.fspath(directory)
    if not os.path.isdir(root):
        raise ValueError(f"{root}: expected a folder of raw files, got no such folder")
    paths = sorted(
        os.path.join(folder, name)
        for folder, _, names in os.walk(root)
        for name in names
        if name.lower().endswith(RAW_SUFFIXES)
    )
    if not paths:
        raise ValueError(f"{root}: no raw files ({', '.join(RAW_SUFFIXES)})")
    groups, white = {}, 0.0
    for path in paths:
        frame = read_raw(path)
        iso = frame.iso or _folder_iso(os.path.relpath(path, root))
        if iso is None:
            raise ValueError(f"{path}: no ISO in the file's metadata or in an ISO<N> folder name")
        groups.setdefault(iso, []).append(frame.bayer_dn)
        white = max(white, frame.white_level)
        if progress is not None:
            progress(path)
    frames = {}
    for iso, group in groups.items():
        if not _same_shapes(group):
            raise ValueError(f"{root}: expected raw files of one size at ISO {iso:g}, got {sorted({g.shape for g in group})}")
        frames[iso] = np.stack(group).astype(np.float64)
    return frames, max(1, math.ceil(math.log2(white + 1)))


def _folder_iso(relative_path: str) -> float | None:
    """The ISO of the innermost folder named ``ISO<N>`` (any case) in ``relative_path``, or None."""
    for part in reversed(os.path.dirname(relative_path).split(os.sep)):
        match = re.fullmatch(r"iso[ _-]?(\d+(?:\.\d+)?)", part, flags=re.IGNORECASE)
        if match:
            return float(match.group(1))
    return None


_PLOT_SIZE = (480, 640)  # px, (height, width)
_MARGIN = 60  # px
_COLOURS = ((200, 80, 20), (30, 140, 30), (20, 60, 200), (150, 40, 150), (20, 150, 170), (90, 90, 90))  # BGR


def write_plots(isos, stem) -> tuple[str, str]:
    """Write the photon-transfer plot and the read-noise PPCC plot of :func:`calibrate_isos`.

    ``<stem>_photon_transfer.png``: temporal variance (DN^2) over mean (DN) of every flat pair per
    ISO, with the fitted line ``var_dark + K (mu - mu_dark)``; ``<stem>_ppcc.png``: the
    probability-plot correlation over Tukey lambda per ISO, the chosen lambda marked. Returns the
    two paths.
    """
    import cv2

    stem = os.fspath(stem)
    transfer, ppcc = [], []
    for r in isos:
        ends = np.array([r.dark_mean, r.flat_means.max()])
        fitted = (ends, r.dark_variance + r.gain * (ends - r.dark_mean))
        transfer.append((r.flat_means, r.flat_variances, f"ISO {r.iso:g}: K = {r.gain:.3g} DN/e-", fitted))
        chosen = (np.array([r.tukey_lambda]), np.array([r.ppcc.max()]))
        ppcc.append((*chosen, f"ISO {r.iso:g}: lambda = {r.tukey_lambda:.3f}", (r.ppcc_lambdas, r.ppcc)))
    transfer = _plot(transfer, "mean (DN)", "temporal variance (DN^2)", "Photon transfer (EMVA 1288)")
    ppcc = _plot(ppcc, "Tukey lambda", "PPCC", "Read-noise probability-plot correlation")
    paths = (f"{stem}_photon_transfer.png", f"{stem}_ppcc.png")
    for path, image in zip(paths, (transfer, ppcc)):
        if not cv2.imwrite(path, image):
            raise OSError(f"{path}: could not write the plot")
    return paths


def _plot(series, x_label: str, y_label: str, title: str) -> np.ndarray:
    """A BGR uint8 chart: per series, markers at ``(x, y)`` and a line through ``line`` points."""
    import cv2

    height, width = _PLOT_SIZE
    image = np.full((height, width, 3), 255, np.uint8)
    xs = np.concatenate([np.concatenate([x, line[0]]) for x, _, _, line in series])
    ys = np.concatenate([np.concatenate([y, line[1]]) for _, y, _, line in series])
    (x0, x1), (y0, y1) = _padded(xs), _padded(ys)

    def to_px(x, y):
        u = _MARGIN + (np.asarray(x) - x0) / (x1 - x0) * (width - 2 * _MARGIN)
        v = height - _MARGIN - (np.asarray(y) - y0) / (y1 - y0) * (height - 2 * _MARGIN)
        return np.stack([u, v], axis=-1).round().astype(np.int32)

    cv2.rectangle(image, (_MARGIN, _MARGIN), (width - _MARGIN, height - _MARGIN), (0, 0, 0), 1)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for value in np.linspace(x0, x1, 5):
        u = int(to_px(value, y0)[0])
        cv2.putText(image, f"{value:.3g}", (u - 15, height - _MARGIN + 18), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for value in np.linspace(y0, y1, 5):
        v = int(to_px(x0, value)[1])
        cv2.putText(image, f"{value:.3g}", (4, v + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, title, (_MARGIN, 30), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, x_label, (width // 2 - 40, height - 15), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, y_label, (_MARGIN, _MARGIN - 8), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for k, (x, y, label, line) in enumerate(series):
        colour = _COLOURS[k % len(_COLOURS)]
        cv2.polylines(image, [to_px(*line)], False, colour, 1, cv2.LINE_AA)
        for u, v in to_px(x, y):
            cv2.circle(image, (int(u), int(v)), 4, colour, -1, cv2.LINE_AA)
        cv2.putText(image, label, (_MARGIN + 10, _MARGIN + 20 + 18 * k), font, 0.45, colour, 1, cv2.LINE_AA)
    return image


def _padded(values: np.ndarray) -> tuple[float, float]:
    """The range of ``values`` widened by 5 % on each side (1 for a single value)."""
    low, high = float(np.min(values)), float(np.max(values))
    pad = 0.05 * (high - low) or 1.0
    return low - pad, high + pad
