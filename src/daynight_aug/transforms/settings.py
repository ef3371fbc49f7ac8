"""The transforms' settings, declared once: each field's kind, allowed values, unit and doc drive
the constructors' validation, ``config()`` and ``__repr__`` (``daynight_aug._config``).

The constructors keep their keyword arguments; each builds its settings from them, so
``BrightnessPeak(scale_range="12")`` and ``BrightnessPeakConfig(scale_range="12")`` fail alike.
"""

from __future__ import annotations

import dataclasses
import math

from .._checks import NON_NEGATIVE, POSITIVE, UNIT, Interval
from .._config import Settings, setting
from ..functional import noise as noise_ops
from ..functional import shading

FRACTION = Interval(0.0, 1.0, open_low=True)  # (0, 1]: a darkening factor, a target mean luminance
COLOUR_MODES = ("image", "cct")
LIGHTING_MODELS = ("physical", "paper")
PLACEMENTS = ("height", "paper")
NORMALS = ("exact", "paper")
SCALE_FAILURES = ("skip", "raise")
NOISE_COMPOSITIONS = ("P", "N", "TL", "P+N", "P+TL")
ISP_MODELS = ("gamma", "unprocess")
# Blinn-Phong exponent of the physical model's specular lobe (a soft sheen of paint or asphalt).
PHYSICAL_SHININESS = 16.0
# The light-source blur sigma is given in pixels of a 512 px light source (Flare7K-like scale);
# a sigma beyond that side blurs the light source flat, and its kernel would outgrow any image.
BLUR_REFERENCE_SIZE = 512
BLUR_SIGMA = Interval(0.0, float(BLUR_REFERENCE_SIZE), open_low=True)
# Most lights one image may get, N_F = max(round(F_max / s_F_min), 1): per-light fields are
# (B, N) and every light is placed and shaded (the paper's ranges give at most 4).
MAX_LIGHTS = 1024


@dataclasses.dataclass(frozen=True)
class BrightnessPeakConfig(Settings):
    """The settings of :class:`~daynight_aug.transforms.BrightnessPeak` (its docstring has the
    model); every constructor argument except the bank."""

    scale_range: tuple = setting("range", (0.5, 2.0), "s_F: light-source size, log-uniform", "fraction of the image's long side", POSITIVE)
    intensity_range: tuple = setting("range", (0.5, 2.0), "F: light-source intensity, log-uniform; N_F = max(round(F / s_F), 1)", "", POSITIVE)
    darken_range: tuple = setting("range", (0.4, 1.0), "s_d: the day image's darkening factor", "", FRACTION)
    gamma_range: tuple = setting("range", (1.8, 2.2), "g_f: compositing gamma of paper Eq. 4", "", POSITIVE)
    brightness_range: tuple = setting("range", (1.0, 3.0), "light-source brightness factor", "", POSITIVE)
    contrast_range: tuple = setting("range", (0.8, 1.2), "light-source contrast factor", "", POSITIVE)
    saturation_range: tuple = setting("range", (0.8, 1.2), "light-source saturation factor", "", POSITIVE)
    blur_range: tuple = setting("range", (0.1, 3.0), "light-source Gaussian blur sigma", "px of a 512 px light source", BLUR_SIGMA)
    colour: str = setting("option", "image", "keep the light source's colour, or recolour it to a lamp's CCT", options=COLOUR_MODES)
    cct_probability: float = setting("probability", 1.0, "with colour='cct', the fraction of images recoloured")
    light_resolution: int = setting("integer", 256, "side at which light sources are augmented", "px", Interval(8))
    lighting: str = setting("option", "physical", "lighting model of the reflections", options=LIGHTING_MODELS)
    placement: str | None = setting("option", None, "where a light sits on its ray (None: follows lighting)", options=PLACEMENTS, optional=True)
    depth_fraction_range: tuple = setting("range", (0.0, 1.0), "paper placement: depth fraction of the limit", "", UNIT)
    street_lamp_height: tuple = setting("range", (4.0, 10.0), "height placement: street lamps above the ground", "m", POSITIVE)
    headlight_height: tuple = setting("range", (0.5, 1.2), "height placement: headlights above the road", "m", POSITIVE)
    max_light_depth: float = setting("number", 25.0, "farthest light", "m", POSITIVE)
    min_light_depth: float = setting("number", 1.0, "height placement: nearest light", "m", POSITIVE)
    light_intensity_range: tuple = setting("range", (1.0, 10.0), "physical lighting: radiant intensity J, log-uniform", "white level x m^2", POSITIVE)
    min_light_distance: float = setting("number", shading.MIN_LIGHT_DISTANCE, "nearest surface to a light", "m", POSITIVE)
    specular_f0: float = setting("number", shading.SPECULAR_F0, "physical lighting: Fresnel reflectance at normal incidence", "", UNIT)
    rolloff: bool | None = setting("bool", None, "soft highlight shoulder instead of a hard clip (None: follows lighting)", optional=True)
    k_d: float = setting("number", shading.K_D, "paper lighting: diffuse material constant", "", NON_NEGATIVE)
    k_s: float = setting("number", shading.K_S, "paper lighting: specular material constant", "", NON_NEGATIVE)
    shininess: float | None = setting("number", None, "specular exponent (None: follows lighting)", "", NON_NEGATIVE, optional=True)
    normals: str = setting("option", "exact", "surface normals: back-projected, or the paper's formula", options=NORMALS)
    reflection_gain: float = setting("number", 1.0, "factor on the reflections", "", NON_NEGATIVE)
    background_darken_range: tuple = setting("range", (1.0, 1.0), "extra factor on s_d for sky and far background", "", FRACTION)
    far_depth: float = setting("number", 60.0, "depth beyond which the background counts as far", "m", POSITIVE)
    exposure_target_range: tuple = setting("range", (1.0, 1.0), "auto-exposure target mean linear luminance", "", FRACTION)
    on_scale_failure: str = setting("option", "skip", "up-to-scale depth without a ground plane: skip or raise", options=SCALE_FAILURES)
    shading_scale: float = setting("number", 0.5, "resolution of the shading pass relative to the image", "", FRACTION)

    def resolve_defaults(self) -> dict:
        """``placement``, ``rolloff`` and ``shininess`` given as None follow ``lighting``."""
        physical = self.lighting == "physical"
        follows = {
            "placement": "height" if physical else "paper",
            "rolloff": physical,
            "shininess": PHYSICAL_SHININESS if physical else shading.SHININESS,
        }
        return {name: value for name, value in follows.items() if getattr(self, name) is None}

    def check(self) -> None:
        if self.depth_fraction_range[1] == 0:
            raise ValueError(f"depth_fraction_range: expected fractions in [0, 1] with max > 0, got {self.depth_fraction_range!r}")
        if self.max_lights > MAX_LIGHTS:
            raise ValueError(
                f"intensity_range: expected at most {MAX_LIGHTS} lights per image, max(round(F_max / s_F_min), 1) with "
                f"scale_range={self.scale_range!r}, got intensity_range={self.intensity_range!r} ({self.max_lights} lights)"
            )

    def defaults(self) -> BrightnessPeakConfig:
        return BrightnessPeakConfig(lighting=self.lighting)

    @property
    def max_lights(self) -> int:
        """Largest possible ``N_F``: ``max(round(F_max / s_F_min), 1)``."""
        return max(math.floor(self.intensity_range[1] / self.scale_range[0] + 0.5), 1)


@dataclasses.dataclass(frozen=True)
class ImagingNoiseConfig(Settings):
    """The settings of :class:`~daynight_aug.transforms.ImagingNoise` (its docstring has the
    model); every constructor argument except ``cameras`` and the deprecated ``rng_device``."""

    gain_range: tuple = setting("range", (0.1, 1.0), "K: system gain, log-uniform", "DN per electron", POSITIVE)
    ratio_range: tuple = setting("range", (100.0, 300.0), "s_n: light scale factor (the image is darkened)", "", Interval(1.0))
    noise: str = setting("option", "P+TL", "noise composition", options=NOISE_COMPOSITIONS)
    row: bool = setting("bool", False, "add row noise (ELD)")
    quantize: bool = setting("bool", False, "round the noisy raw to integer DN (ELD)")
    bit_depth: int = setting("integer", 14, "raw bit depth", "bits", Interval(1, 24))
    isp: str = setting("option", "gamma", "ISP model: the paper's gamma, or Brooks et al.'s unprocessing", options=ISP_MODELS)
    exact_poisson_below: float = setting(
        "number", noise_ops.EXACT_POISSON_BELOW, "electron count below which shot noise is exact Poisson", "electrons",
        Interval(0.0, noise_ops.MAX_EXACT_POISSON_BELOW, open_low=True),
    )
    color_bias: bool = setting("bool", False, "add ELD's per-K colour bias (the camera's dark offset)")


@dataclasses.dataclass(frozen=True)
class DayToNightConfig(Settings):
    """The firing probabilities of :class:`~daynight_aug.DayToNight`'s two stages (paper: 0.5
    each, independent)."""

    bpg_probability: float = setting("probability", 0.5, "probability that BrightnessPeak fires for a sample")
    ing_probability: float = setting("probability", 0.5, "probability that ImagingNoise fires for a sample")
