"""Batched random transforms: declared settings, a sampler, and a deterministic ``apply``."""

from .base import RandomTransform
from .brightness_peak import BrightnessPeak, BrightnessPeakParams
from .imaging_noise import ImagingNoise, ImagingNoiseParams
from .settings import BrightnessPeakConfig, DayToNightConfig, ImagingNoiseConfig

__all__ = [
    "BrightnessPeak", "BrightnessPeakConfig", "BrightnessPeakParams", "DayToNightConfig", "ImagingNoise",
    "ImagingNoiseConfig", "ImagingNoiseParams", "RandomTransform",
]
