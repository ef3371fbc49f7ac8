"""Camera noise profiles: ELD's calibrations of read and row noise against system gain.

ELD (Wei et al., CVPR 2020, Sec. 3.2 and 4.1) fits, per camera, ``log(sigma)`` of each noise
component linearly against ``log(K)`` with Gaussian residuals::

    log(sigma) ~ N(slope * log(K) + bias, sigma_hat)          (paper Eq. 10-11)

for the Gaussian read noise, the Tukey-lambda read-noise scale and the row-noise sigma. ``K`` is
the system gain in DN per electron; every sigma is in DN of the camera's raw (14-bit for the ELD
five, black level subtracted).

Profiles are validated when built (:meth:`NoiseProfile.from_dict`): unknown fields are refused,
and values must be physically sensible:

* Tukey lambdas in :data:`TUKEY_LAMBDA_RANGE` = [-0.5, 0.5]. ELD's five cameras lie in
  [-0.243, 0.2]. A lambda below -0.5 has tails far heavier than any measured sensor (at -1, about
  Cauchy, 2 % of the pixels of a default night draw exceed 100 read-noise scales and saturate);
  above 0.5 the shape approaches the uniform (lambda = 1), which is no read noise.
* The fitted median sigma ``exp(slope log K + bias)`` of each component, at both ends of
  ``gain_range``, at most the white level (noise larger than the full scale is no calibration),
  and residual std ``sigma`` in [0, 1] (a spread of a factor e; ELD's are at most 0.39).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .. import portable_math
from ..sampling import normal, unit_uniform

_FIT_KEYS = ("slope", "bias", "sigma")
_FITS = ("gaussian_read", "tukey_read", "row")
_FIELDS = ("name", "gain_range", *_FITS, "tukey_lambdas", "color_bias_dn", "color_bias_gains", "bit_depth", "profile")
TUKEY_LAMBDA_RANGE = (-0.5, 0.5)
MAX_RESIDUAL_SIGMA = 1.0


@dataclass(frozen=True)
class LogLinearFit:
    """``log(sigma) ~ N(slope * log(K) + bias, sigma_hat)``; ``sigma_hat`` is the residual std."""

    slope: float
    bias: float
    sigma: float

    def mean_sigma(self, gain: float) -> float:
        """Median of the fitted sigma at ``gain`` (``exp(slope * log K + bias)``), in DN."""
        return math.exp(self.slope * math.log(gain) + self.bias)


@dataclass(frozen=True)
class NoiseDraw:
    """Per-sample read/row noise parameters drawn from a profile. Tensors of shape ``(B,)``."""

    gaussian_scale: torch.Tensor  # DN
    tukey_scale: torch.Tensor  # DN
    tukey_lambda: torch.Tensor  # dimensionless shape
    row_scale: torch.Tensor  # DN


@dataclass(frozen=True)
class NoiseProfile:
    """One camera's noise calibration.

    Attributes
    ----------
    name : str
        Camera name, e.g. ``"SonyA7S2"``.
    gain_range : tuple of float
        ``(K_min, K_max)`` over which the fits were calibrated, DN per electron.
    gaussian_read, tukey_read, row : LogLinearFit
        Fits of the Gaussian read-noise sigma, the Tukey-lambda scale and the row-noise sigma.
    tukey_lambdas : tuple of float
        Observed Tukey-lambda shapes; one is drawn uniformly per sample (0 is the logistic).
    color_bias_dn : tuple of tuple of float
        Per-K-bin mean dark offsets in DN, columns the Bayer sites (0, 0), (0, 1), (1, 1), (1, 0)
        (R, G, B, G for RGGB; ELD's release); applied by ``ImagingNoise(color_bias=True)`` from
        the row whose gain is nearest in ``log K``.
    color_bias_gains : tuple of float
        The gain (DN/e-) of each row of ``color_bias_dn`` (a calibration's ISOs), or empty: row
        ``i`` of ``n`` belongs to ``K_min (K_max / K_min)**(i / (n - 1))``. ELD's release gives
        no gains for its bins; evenly spaced in ``log K`` over its range is this library's
        reading of them (an assumption).
    bit_depth : int
        Raw bit depth; ``white_level = 2**bit_depth - 1``.
    profile : str
        Which of the camera's calibration profiles this is (ELD's NikonD850 has two).
    """

    name: str
    gain_range: tuple[float, float]
    gaussian_read: LogLinearFit
    tukey_read: LogLinearFit
    row: LogLinearFit
    tukey_lambdas: tuple[float, ...]
    color_bias_dn: tuple[tuple[float, ...], ...] = field(default=(), repr=False)
    color_bias_gains: tuple[float, ...] = field(default=(), repr=False)
    bit_depth: int = 14
    profile: str = "Profile-1"

    @property
    def white_level(self) -> float:
        """Largest raw value, ``2**bit_depth - 1`` DN."""
        return float(2**self.bit_depth - 1)

    def sample_noise_params(self, gain, generator: torch.Generator | None = None) -> NoiseDraw:
        """Draw read/row noise parameters for system gains ``gain`` (DN/e-, scalar or ``(B,)``).

        ``log(sigma) = slope * log(K) + bias + sigma_hat * z`` with ``z ~ N(0, 1)`` for each fit
        and a Tukey lambda drawn uniformly from ``tukey_lambdas`` (ELD's sampler).
        """
        gain = torch.as_tensor(gain, dtype=torch.float64).reshape(-1)
        return ProfileTable([self]).sample(torch.zeros(gain.shape, dtype=torch.long), gain, generator)

    def to_dict(self) -> dict:
        """JSON-safe dict accepted by :meth:`from_dict`."""
        d = asdict(self)
        d["gain_range"] = list(self.gain_range)
        d["tukey_lambdas"] = list(self.tukey_lambdas)
        d["color_bias_dn"] = [list(r) for r in self.color_bias_dn]
        if self.color_bias_gains:
            d["color_bias_gains"] = list(self.color_bias_gains)
        else:  # optional: a profile without gains keeps the format it had
            del d["color_bias_gains"]
        return d

    @classmethod
    def from_dict(cls, data: dict, source: str = "profile") -> NoiseProfile:
        """Build and validate a profile; errors name the bad field as ``source.field``."""
        if not isinstance(data, dict):
            raise TypeError(f"{source}: expected a mapping, got {type(data).__name__}")
        _refuse_unknown(data, _FIELDS, source)
        name = _require(data, "name", source, str)
        gain_range = _require(data, "gain_range", source, list)
        if len(gain_range) != 2 or not all(_is_number(g) and g > 0 for g in gain_range) or gain_range[0] >= gain_range[1]:
            raise ValueError(f"{source}.gain_range: expected [K_min, K_max] with 0 < K_min < K_max, got {gain_range}")
        bit_depth = data.get("bit_depth", 14)
        if isinstance(bit_depth, bool) or not isinstance(bit_depth, int) or not 1 <= bit_depth <= 24:
            raise ValueError(f"{source}.bit_depth: expected an integer in [1, 24], got {bit_depth!r}")
        fits = {key: _fit(_require(data, key, source, dict), gain_range, 2**bit_depth - 1, f"{source}.{key}") for key in _FITS}
        lambdas = _require(data, "tukey_lambdas", source, list)
        if not lambdas or not all(_is_number(v) for v in lambdas):
            raise ValueError(f"{source}.tukey_lambdas: expected a non-empty list of numbers, got {lambdas!r}")
        lo, hi = TUKEY_LAMBDA_RANGE
        if not all(lo <= v <= hi for v in lambdas):
            raise ValueError(
                f"{source}.tukey_lambdas: expected shapes in [{lo}, {hi}] (ELD's cameras: [-0.243, 0.2]), got {lambdas!r}"
            )
        bias = data.get("color_bias_dn", [])
        if not isinstance(bias, list) or not all(isinstance(r, list) and all(_is_number(v) for v in r) for r in bias):
            raise ValueError(f"{source}.color_bias_dn: expected a list of rows of numbers, got {bias!r}")
        bias_gains = data.get("color_bias_gains", [])
        if not isinstance(bias_gains, list) or not all(_is_number(g) for g in bias_gains) or not _gains_fit(bias_gains, bias):
            raise ValueError(
                f"{source}.color_bias_gains: expected one gain > 0 (DN/e-) per colour-bias row ({len(bias)}), or none, got {bias_gains!r}"
            )
        profile = data.get("profile", "Profile-1")
        if not isinstance(profile, str):
            raise ValueError(f"{source}.profile: expected str, got {type(profile).__name__}")
        return cls(
            name=name,
            gain_range=(float(gain_range[0]), float(gain_range[1])),
            tukey_lambdas=tuple(float(v) for v in lambdas),
            color_bias_dn=tuple(tuple(float(v) for v in row) for row in bias),
            color_bias_gains=tuple(float(g) for g in bias_gains),
            bit_depth=bit_depth,
            profile=profile,
            **fits,
        )


def _gains_fit(gains, rows) -> bool:
    """Whether colour-bias ``gains`` are none, or one gain > 0 per row of ``rows``."""
    return not gains or (len(gains) == len(rows) and all(g > 0 for g in gains))


class ProfileTable:
    """Several profiles stacked into tensors so a batch samples mixed cameras without a loop."""

    def __init__(self, profiles):
        self.profiles = tuple(profiles)
        if not self.profiles:
            raise ValueError("cameras: expected at least one camera profile")
        # numpy float64 tables (the sampler's per-call reads are a few values: no torch ops)
        self._fits = np.array([[[getattr(getattr(p, key), s) for s in _FIT_KEYS] for p in self.profiles] for key in _FITS])  # (3, P, 3)
        longest = max(len(p.tukey_lambdas) for p in self.profiles)
        self._lambdas = np.array([list(p.tukey_lambdas) + [0.0] * (longest - len(p.tukey_lambdas)) for p in self.profiles])
        self._lambda_counts = np.array([len(p.tukey_lambdas) for p in self.profiles], dtype=np.float64)

    def __len__(self) -> int:
        return len(self.profiles)

    @functools.cached_property
    def color_bias_table(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(rows (P, R, 4) DN, their log gains (P, R))``, padded with rows of +inf log gain; a
        profile without rows has one of zeros.

        Built (and the rows checked: 4 values each) on first use."""
        for p in self.profiles:
            if any(len(row) != 4 for row in p.color_bias_dn):
                lengths = sorted({len(r) for r in p.color_bias_dn})
                raise ValueError(f"cameras: profile {p.name!r} has colour-bias rows of {lengths} values, expected 4 (one per site)")
            if not _gains_fit(p.color_bias_gains, p.color_bias_dn):
                raise ValueError(
                    f"cameras: profile {p.name!r} has colour-bias gains {list(p.color_bias_gains)}, expected one gain > 0 "
                    f"(DN/e-) per row ({len(p.color_bias_dn)})"
                )
        longest = max(1, *(len(p.color_bias_dn) for p in self.profiles))
        rows = torch.zeros((len(self.profiles), longest, 4), dtype=torch.float64)
        log_gains = torch.full((len(self.profiles), longest), math.inf, dtype=torch.float64)
        for i, p in enumerate(self.profiles):
            n = len(p.color_bias_dn)
            if n:
                rows[i, :n] = torch.tensor(p.color_bias_dn, dtype=torch.float64)
            low, high = math.log(p.gain_range[0]), math.log(p.gain_range[1])
            evenly = [low + (high - low) * j / max(n - 1, 1) for j in range(max(n, 1))]
            log_gains[i, : max(n, 1)] = torch.tensor([math.log(g) for g in p.color_bias_gains] or evenly, dtype=torch.float64)
        return rows, log_gains

    def color_bias(self, camera_index: torch.Tensor, gain: torch.Tensor) -> torch.Tensor:
        """The colour bias at gains ``gain`` (DN/e-, ``(B,)``): ``(B, 4)`` DN, sites as in
        :attr:`NoiseProfile.color_bias_dn`, from the row whose gain is nearest in ``log K``
        (:attr:`NoiseProfile.color_bias_gains`); zeros for a profile without rows."""
        rows, log_gains = self.color_bias_table
        distance = (log_gains[camera_index] - torch.log(gain.double())[:, None]).abs()
        slot = distance.argmin(dim=1)
        return rows[camera_index, slot].float()

    def sample(self, camera_index: torch.Tensor, gain: torch.Tensor, generator=None) -> NoiseDraw:
        """Draw :class:`NoiseDraw` for cameras ``camera_index`` (``(B,)`` long) at gains ``gain``.

        Draw order (fixed, so results are reproducible): three standard normals per sample for the
        Gaussian, Tukey and row fits, then one uniform per sample for the Tukey lambda.
        """
        camera = camera_index.numpy()
        log_gain = portable_math.log(gain.double().numpy())  # float64 math with the same bits on every CPU
        z = normal((3, gain.shape[0]), generator, dtype=torch.float64).numpy()
        slope, bias, sigma = self._fits[:, camera].transpose(2, 0, 1)  # (3, B) each
        scales = torch.from_numpy(portable_math.exp(slope * log_gain + bias + sigma * z).astype(np.float32))
        slot = np.floor(unit_uniform(gain.shape[0], generator) * self._lambda_counts[camera]).astype(np.int64)
        lambdas = torch.from_numpy(self._lambdas[camera, slot].astype(np.float32))
        return NoiseDraw(gaussian_scale=scales[0], tukey_scale=scales[1], tukey_lambda=lambdas, row_scale=scales[2])


def _fit(raw: dict, gain_range, white_level: float, where: str) -> LogLinearFit:
    """A validated :class:`LogLinearFit` (see the module docstring for the bounds)."""
    _refuse_unknown(raw, _FIT_KEYS, where)
    for sub in _FIT_KEYS:
        if not _is_number(raw.get(sub)):
            raise ValueError(f"{where}.{sub}: expected a number, got {raw.get(sub)!r}")
    if not 0 <= raw["sigma"] <= MAX_RESIDUAL_SIGMA:
        raise ValueError(f"{where}.sigma: expected a residual std of log(sigma) in [0, {MAX_RESIDUAL_SIGMA:g}], got {raw['sigma']}")
    fit = LogLinearFit(*(float(raw[s]) for s in _FIT_KEYS))
    for gain in gain_range:
        exponent = fit.slope * math.log(gain) + fit.bias
        if exponent > math.log(white_level):
            raise ValueError(
                f"{where}: expected a fitted sigma of at most the white level ({white_level:g} DN) over gain_range, "
                f"got exp({fit.slope:g} log K + {fit.bias:g}) = {math.exp(min(exponent, 700)):.4g} DN at K = {gain:g}"
            )
    return fit


def _refuse_unknown(data: dict, known, where: str) -> None:
    unknown = sorted(str(k) for k in set(data) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown field{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; known: {', '.join(known)}")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _require(data: dict, key: str, source: str, kind: type):
    if key not in data:
        raise ValueError(f"{source}.{key}: missing required field")
    value = data[key]
    if not isinstance(value, kind):
        raise ValueError(f"{source}.{key}: expected {kind.__name__}, got {type(value).__name__}")
    return value


def load_profile(path) -> NoiseProfile:
    """Read a user profile from a ``.json`` or ``.toml`` file (fields as in :meth:`NoiseProfile.to_dict`).

    Syntax errors raise ``ValueError`` naming the file and the parser's message (with its position).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".toml"):
        raise ValueError(f"path: expected a .json or .toml file, got {str(path)!r}")
    try:
        text = path.read_text(encoding="utf-8")
        if suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except ValueError as error:  # JSONDecodeError, TOMLDecodeError, UnicodeDecodeError
        raise ValueError(f"{path}: not a valid {suffix[1:].upper()} camera profile ({error})") from None
    return NoiseProfile.from_dict(data, source=path.name)
