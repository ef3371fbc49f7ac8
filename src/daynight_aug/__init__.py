"""daynight-aug: physically based day-to-night augmentation.

Implements the data-distribution compensation of Yang et al., "Self-Supervised Monocular Depth
Estimation in the Dark: Towards Data Distribution Compensation" (IJCAI 2024).
"""

from . import cameras, flares, functional, optics
from .pipeline import DayToNight, DayToNightParams, ramp_probability, sample_seed
from .transforms import BrightnessPeak, BrightnessPeakParams, ImagingNoise, ImagingNoiseParams

__version__ = "0.1.0"

__all__ = [
    "DayToNight",
    "DayToNightParams",
    "ramp_probability",
    "sample_seed",
    "BrightnessPeak",
    "BrightnessPeakParams",
    "ImagingNoise",
    "ImagingNoiseParams",
    "cameras",
    "flares",
    "functional",
    "optics",
    "__version__",
]
