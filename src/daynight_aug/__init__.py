"""daynight-aug: physically based day-to-night augmentation.

Implements the data-distribution compensation of Yang et al., "Self-Supervised Monocular Depth
Estimation in the Dark: Towards Data Distribution Compensation" (IJCAI 2024).
"""

from . import cameras, functional
from .transforms import ImagingNoise, ImagingNoiseParams

__version__ = "0.1.0"

__all__ = ["ImagingNoise", "ImagingNoiseParams", "cameras", "functional", "__version__"]
