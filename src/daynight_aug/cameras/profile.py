"""Camera noise profiles: ELD's calibrations of read and row noise against system gain.

ELD (Wei et al., CVPR 2020, Sec. 3.2 and 4.1) fits, per camera, ``log(sigma)`` of each noise
component linearly against ``log(K)`` with Gaussian residuals::

    log(sigma) ~ N(slope * log(K) + bias, sigma_hat)          (paper Eq. 10-11)

for the Gaussian read noise, the Tukey-lambda read-noise scale and the row-noise sigma. ``K`` is
the system gain in DN per electron; every sigma is in DN of the camera's raw (14-bit for the ELD
five, black level subtracted).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

_FIT_KEYS = ("slope", "bias", "sigma")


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
        Per-K-bin mean offsets in DN, columns R, G, B, G (ELD's release). Stored for reference;
        not applied by :class:`~daynight_aug.ImagingNoise`.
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
        return d

    @classmethod
    def from_dict(cls, data: dict, source: str = "profile") -> NoiseProfile:
        """Build and validate a profile; errors name the bad field as ``source.field``."""
        if not isinstance(data, dict):
            raise TypeError(f"{source}: expected a mapping, got {type(data).__name__}")
        name = _require(data, "name", source, str)
        gain_range = _require(data, "gain_range", source, list)
        if len(gain_range) != 2 or not all(_is_number(g) and g > 0 for g in gain_range) or gain_range[0] >= gain_range[1]:
            raise ValueError(f"{source}.gain_range: expected [K_min, K_max] with 0 < K_min < K_max, got {gain_range}")
        fits = {}
        for key in ("gaussian_read", "tukey_read", "row"):
            raw = _require(data, key, source, dict)
            for sub in _FIT_KEYS:
                if not _is_number(raw.get(sub)):
                    raise ValueError(f"{source}.{key}.{sub}: expected a number, got {raw.get(sub)!r}")
            if raw["sigma"] < 0:
                raise ValueError(f"{source}.{key}.sigma: expected a residual std >= 0, got {raw['sigma']}")
            fits[key] = LogLinearFit(*(float(raw[s]) for s in _FIT_KEYS))
        lambdas = _require(data, "tukey_lambdas", source, list)
        if not lambdas or not all(_is_number(v) for v in lambdas):
            raise ValueError(f"{source}.tukey_lambdas: expected a non-empty list of numbers, got {lambdas!r}")
        bit_depth = data.get("bit_depth", 14)
        if not isinstance(bit_depth, int) or not 1 <= bit_depth <= 24:
            raise ValueError(f"{source}.bit_depth: expected an integer in [1, 24], got {bit_depth!r}")
        bias = data.get("color_bias_dn", [])
        return cls(
            name=name,
            gain_range=(float(gain_range[0]), float(gain_range[1])),
            tukey_lambdas=tuple(float(v) for v in lambdas),
            color_bias_dn=tuple(tuple(float(v) for v in row) for row in bias),
            bit_depth=bit_depth,
            profile=str(data.get("profile", "Profile-1")),
            **fits,
        )


class ProfileTable:
    """Several profiles stacked into tensors so a batch samples mixed cameras without a loop."""

    def __init__(self, profiles):
        self.profiles = tuple(profiles)
        if not self.profiles:
            raise ValueError("cameras: expected at least one camera profile")
        fits = {
            key: torch.tensor([[getattr(getattr(p, key), s) for s in _FIT_KEYS] for p in self.profiles], dtype=torch.float64)
            for key in ("gaussian_read", "tukey_read", "row")
        }
        self._fits = fits
        longest = max(len(p.tukey_lambdas) for p in self.profiles)
        self._lambdas = torch.tensor(
            [list(p.tukey_lambdas) + [0.0] * (longest - len(p.tukey_lambdas)) for p in self.profiles], dtype=torch.float64
        )
        self._lambda_counts = torch.tensor([len(p.tukey_lambdas) for p in self.profiles], dtype=torch.float64)

    def __len__(self) -> int:
        return len(self.profiles)

    def sample(self, camera_index: torch.Tensor, gain: torch.Tensor, generator=None) -> NoiseDraw:
        """Draw :class:`NoiseDraw` for cameras ``camera_index`` (``(B,)`` long) at gains ``gain``.

        Draw order (fixed, so results are reproducible): three standard normals per sample for the
        Gaussian, Tukey and row fits, then one uniform per sample for the Tukey lambda.
        """
        log_gain = torch.log(gain.double())
        z = torch.randn((3, gain.shape[0]), generator=generator, dtype=torch.float64)
        scales = []
        for i, key in enumerate(("gaussian_read", "tukey_read", "row")):
            slope, bias, sigma = self._fits[key][camera_index].unbind(-1)
            scales.append(torch.exp(slope * log_gain + bias + sigma * z[i]).float())
        pick = torch.rand(gain.shape[0], generator=generator, dtype=torch.float64)
        slot = torch.floor(pick * self._lambda_counts[camera_index]).long()
        lambdas = self._lambdas[camera_index, slot].float()
        return NoiseDraw(gaussian_scale=scales[0], tukey_scale=scales[1], tukey_lambda=lambdas, row_scale=scales[2])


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
    """Read a user profile from a ``.json`` or ``.toml`` file (fields as in :meth:`NoiseProfile.to_dict`)."""
    path = Path(path)
    if path.suffix.lower() == ".toml":
        import tomllib

        with path.open("rb") as f:
            data = tomllib.load(f)
    elif path.suffix.lower() == ".json":
        data = json.loads(path.read_text())
    else:
        raise ValueError(f"path: expected a .json or .toml file, got {str(path)!r}")
    return NoiseProfile.from_dict(data, source=path.name)
