"""Batched random transforms: ``sample_params`` + deterministic ``apply``."""

from .base import RandomTransform
from .brightness_peak import BrightnessPeak, BrightnessPeakParams
from .imaging_noise import ImagingNoise, ImagingNoiseParams

__all__ = ["BrightnessPeak", "BrightnessPeakParams", "ImagingNoise", "ImagingNoiseParams", "RandomTransform"]
