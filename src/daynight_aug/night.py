"""The night exposure of ``DayToNight.preset("night")``: its draws, its record, and the
geometric prior that stands in for depth. The physics is in :mod:`daynight_aug.functional.night`.
"""

from __future__ import annotations

import dataclasses

import torch

from ._checks import POSITIVE, check_number
from .functional import night as fn
from .params import Params
from ._config import check_range
from .transforms.samplers import uniform
from .functional.camera import DEFAULT_CAMERA_HEIGHT, default_intrinsics, flat_ground_depth

_SOURCE_PROBS = torch.tensor([p for p, _, _ in fn.AMBIENT_SOURCES])
_SOURCE_PROBS = _SOURCE_PROBS / _SOURCE_PROBS.sum()


@dataclasses.dataclass(frozen=True)
class NightParams(Params):
    """Per-sample draws of the night exposure, each ``(B,)``.

    Attributes
    ----------
    ambient_ratio : ``a = E_night / E_day``, the ambient illuminance against the day's.
    ambient_cct : the ambient's colour temperature, K.
    backdrop_distance : metres to the fronto-parallel backdrop of the geometric prior (used
        where a sample has no depth).
    """

    ambient_ratio: torch.Tensor
    ambient_cct: torch.Tensor
    backdrop_distance: torch.Tensor


class NightExposure:
    """Ambient light, auto-exposure and the capture's gain of a night frame
    (:mod:`daynight_aug.functional.night`), and the geometric prior for photos without depth.

    Parameters
    ----------
    backdrop_range : (float, float)
        Metres, uniform: the distance of the prior's fronto-parallel backdrop (facades across a
        street are 10-40 m away; nearer objects stand in front of it and are lit as it is).
    optical_gain_max, noise_ratio_max : float
        The camera's exposure headroom over the day shot from light and from gain (>= 1).

    The ambient is drawn as a source of :data:`~daynight_aug.functional.night.AMBIENT_SOURCES`
    (its colour temperature uniform in the source's range), its illuminance log-uniform in the
    source's :data:`~daynight_aug.functional.night.NIGHT_ILLUMINANCE_LUX` range and the day's
    log-uniform in :data:`~daynight_aug.functional.night.DAYLIGHT_LUX`.
    """

    def __init__(self, backdrop_range=(10.0, 40.0), optical_gain_max: float = fn.OPTICAL_GAIN_MAX, noise_ratio_max: float = fn.NOISE_RATIO_MAX):
        self.backdrop_range = check_range(backdrop_range, "backdrop_range")
        self.optical_gain_max = check_number(optical_gain_max, "optical_gain_max", POSITIVE)
        self.noise_ratio_max = check_number(noise_ratio_max, "noise_ratio_max", POSITIVE)
        for name in ("optical_gain_max", "noise_ratio_max"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected a gain >= 1, got {getattr(self, name)!r}")

    def sample_params(self, batch: int, generator=None) -> NightParams:
        """Draw ``batch`` samples (on the CPU) in a fixed order from ``generator``."""
        source = torch.multinomial(_SOURCE_PROBS, batch, replacement=True, generator=generator).tolist()
        unit = uniform((0.0, 1.0), (4, batch), generator, torch.float64)
        ratio, cct = [], []
        for s, u_lux, u_day, u_cct in zip(source, *unit[:3].tolist()):
            _, key, (lo, hi) = fn.AMBIENT_SOURCES[s]
            ratio.append(_log_uniform(fn.NIGHT_ILLUMINANCE_LUX[key], u_lux) / _log_uniform(fn.DAYLIGHT_LUX, u_day))
            cct.append(lo + (hi - lo) * u_cct)
        lo, hi = self.backdrop_range
        return NightParams(
            ambient_ratio=torch.tensor(ratio, dtype=torch.float32),
            ambient_cct=torch.tensor(cct, dtype=torch.float32),
            backdrop_distance=(lo + (hi - lo) * unit[3]).float(),
        )

    def expose(self, image: torch.Tensor, night: NightParams, gamma, target) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(s_d, s_n, level)`` ``(B,)`` float32 of ``image`` ``(B, 3, H, W)``: the Eq. 4
        darkening that puts the ambient at its exposed level (the colour's luminance folded in),
        the capture's darkness against the output (``BrightnessPeakParams.darken`` and
        ``ImagingNoiseParams.ratio``), and the ambient's exposed linear luminance ``level``
        (:func:`~daynight_aug.functional.night.exposure`)."""
        level, ratio = fn.exposure(
            fn.mean_linear_luminance(image, gamma.to(image)).cpu(), night.ambient_ratio, target, self.optical_gain_max, self.noise_ratio_max,
        )
        _, luminance = fn.ambient_colour(night.ambient_cct)
        linear = (level / luminance.double()).clamp(max=1.0)
        return (linear ** (1.0 / gamma.double())).float(), ratio.float(), level.float()

    def prior_depth(self, image: torch.Tensor, night: NightParams, intrinsics, camera_height) -> tuple[torch.Tensor, torch.Tensor]:
        """Metric depth ``(B, 1, H, W)`` and intrinsics ``(B, 3, 3)`` of the geometric prior: a
        level ground ``camera_height`` metres below the camera (None: KITTI's 1.65), horizon
        through the principal point, in front of the backdrop
        (:func:`~daynight_aug.functional.night.backdrop_depth`). Without ``intrinsics``, KITTI's
        camera resized to the image."""
        b, _, h, w = image.shape
        k = default_intrinsics(h, w, b, image.device) if intrinsics is None else intrinsics
        k = (k.expand(b, 3, 3) if k.ndim == 2 else k).to(image)
        ground = flat_ground_depth(k, DEFAULT_CAMERA_HEIGHT if camera_height is None else camera_height, b, (h, w)).to(image)
        return fn.backdrop_depth(ground, night.backdrop_distance), k

    def config(self) -> dict:
        """JSON-safe constructor arguments."""
        return {"backdrop_range": list(self.backdrop_range), "optical_gain_max": self.optical_gain_max, "noise_ratio_max": self.noise_ratio_max}

    def __repr__(self) -> str:
        return f"NightExposure(backdrop_range={self.backdrop_range}, optical_gain_max={self.optical_gain_max}, noise_ratio_max={self.noise_ratio_max})"


def _log_uniform(bounds, u: float) -> float:
    """``lo (hi / lo) ** u``: log-uniform in ``bounds`` for a uniform ``u`` in [0, 1), in Python
    floats (one libm ``pow``, the same on every CPU's vector units)."""
    lo, hi = bounds
    return lo * (hi / lo) ** u
