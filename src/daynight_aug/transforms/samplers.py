"""The transforms' samplers: a record of ``B`` samples from a generator, in a fixed order.

Each sampler holds what its draws need (the settings, the bank's size, the camera profiles)
and nothing of the image: ``sampler(B, generator) -> Params`` on the CPU. Every draw comes
from the explicit ``generator`` (``None``: torch's global generator), with the same bits on
every CPU (:mod:`daynight_aug.sampling`). The order of the draws
is part of the record format: changing it changes every seeded night.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .._rng import draw_seeds
from ..cameras import ProfileTable
from ..optics.light_source import LIGHT_TYPES
from ..sampling import bernoulli, categorical, log_uniform, uniform, unit_uniform
from .records import BrightnessPeakParams, ImagingNoiseParams
from .settings import BrightnessPeakConfig, ImagingNoiseConfig
from .unprocessing import sample_unprocess_params


def sample_cct(batch: int, generator) -> torch.Tensor:
    """Colour temperatures (K) from :data:`~daynight_aug.optics.light_source.LIGHT_TYPES`:
    a light type, then a uniform temperature in its range, float32 ``(B,)``."""
    kind = categorical([p for p, _ in LIGHT_TYPES], batch, generator)
    low, high = np.array([r for _, r in LIGHT_TYPES])[kind.numpy()].T
    return torch.from_numpy(low + (high - low) * unit_uniform(batch, generator)).float()


def light_counts(intensity: torch.Tensor, scale: torch.Tensor) -> np.ndarray:
    """``N_F = max(round(F / s_F), 1)`` (paper Eq. 3) of CPU float32 ``(B,)`` draws, as int64
    ``(B,)``: float32 arithmetic (numpy's, as torch's: IEEE), half-way cases rounded up."""
    ratio = intensity.numpy() / scale.numpy()
    return np.maximum(np.floor(ratio + np.float32(0.5)), 1).astype(np.int64)


class BrightnessPeakSampler:
    """The draws of :class:`~daynight_aug.transforms.BrightnessPeak` (its docstring has the
    distributions) for a bank of ``bank_size`` light sources."""

    def __init__(self, settings: BrightnessPeakConfig, bank_size: int):
        self.settings, self.bank_size = settings, bank_size

    def __call__(self, b: int, generator: torch.Generator | None = None) -> BrightnessPeakParams:
        s, n_max = self.settings, self.settings.max_lights

        def draw(bounds, shape=(b,)):
            return uniform(bounds, shape, generator)

        scale, intensity = log_uniform(s.scale_range, b, generator), log_uniform(s.intensity_range, b, generator)
        count = light_counts(intensity, scale)
        light_xy = draw((0.0, 1.0), (b, n_max, 2))
        cct = sample_cct(b, generator)
        tinted = bernoulli(s.cct_probability, b, generator)
        placement_draw = draw((1.0, 0.0), (b, n_max))  # 1 - U: (0, 1] once rounded
        light_intensity = log_uniform(s.light_intensity_range, (b, n_max), generator)
        background = draw(s.background_darken_range)
        exposure_target = draw(s.exposure_target_range)
        n = int(count.max())
        mask = torch.from_numpy(np.arange(n) < count[:, None])
        return BrightnessPeakParams(
            scale=scale,
            intensity=intensity,
            darken=draw(s.darken_range),
            gamma=draw(s.gamma_range),
            light_index=torch.randint(self.bank_size, (b,), generator=generator),
            angle=draw((0.0, 2 * math.pi)),
            flip=bernoulli(0.5, b, generator),
            brightness=draw(s.brightness_range),
            contrast=draw(s.contrast_range),
            saturation=draw(s.saturation_range),
            blur_sigma=draw(s.blur_range),
            tinted=tinted & (s.colour == "cct"),
            cct=cct,
            light_xy=light_xy[:, :n].contiguous(),
            light_mask=mask,
            light_depth_fraction=placement_draw[:, :n].contiguous(),
            light_intensity=light_intensity[:, :n] * mask,
            background_darken=background,
            exposure_target=exposure_target,
            metric_scale=torch.zeros(b),
            scale_fallback=torch.zeros(b, dtype=torch.bool),
            light_position=torch.zeros(b, n, 3),
        )


class ImagingNoiseSampler:
    """The draws of :class:`~daynight_aug.transforms.ImagingNoise`: ``s_n`` uniform, ``K``
    log-uniform, a camera uniformly from ``profiles`` and its read-noise parameters at ``K``,
    the unprocessing parameters with ``isp="unprocess"``, then the noise seeds."""

    def __init__(self, settings: ImagingNoiseConfig, profiles: ProfileTable):
        self.settings, self.profiles = settings, profiles

    def __call__(self, b: int, generator: torch.Generator | None = None) -> ImagingNoiseParams:
        ratio = uniform(self.settings.ratio_range, b, generator)
        gain = log_uniform(self.settings.gain_range, b, generator, torch.float64)
        camera_index = torch.randint(len(self.profiles), (b,), generator=generator)
        draw = self.profiles.sample(camera_index, gain, generator)
        isp = sample_unprocess_params(b, generator) if self.settings.isp == "unprocess" else None
        return ImagingNoiseParams(
            ratio=ratio,
            gain=gain.float(),
            camera_index=camera_index,
            gaussian_scale=draw.gaussian_scale,
            tukey_scale=draw.tukey_scale,
            tukey_lambda=draw.tukey_lambda,
            row_scale=draw.row_scale,
            noise_seed=draw_seeds(b, generator),
            isp=isp,
        )
