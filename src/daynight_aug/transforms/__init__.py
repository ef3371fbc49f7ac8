"""Batched random transforms: ``sample_params`` + deterministic ``apply``."""

from .base import RandomTransform
from .imaging_noise import ImagingNoise, ImagingNoiseParams

__all__ = ["ImagingNoise", "ImagingNoiseParams", "RandomTransform"]
