"""The transforms' per-sample records. Each field's metadata (``params.column``: kind, shape,
allowed values, unit, doc) is what ``check_params`` checks, before any computation."""

from __future__ import annotations

import dataclasses

import torch

from .._checks import FINITE, NON_NEGATIVE, POSITIVE, UNIT, Interval
from ..cameras import TUKEY_LAMBDA_RANGE
from ..params import Column, Params, column
from .settings import BLUR_SIGMA, FRACTION
from .unprocessing import UnprocessParams

B, N = ("B",), ("B", "N")


@dataclasses.dataclass(frozen=True)
class BrightnessPeakParams(Params):
    """Per-sample BPG parameters. Per-image fields ``(B,)``; per-light fields ``(B, N)`` padded
    to the batch's largest light count ``N`` with ``light_mask`` False.

    Every field's unit and meaning is in its metadata (``params.record_columns``). Drawn by the
    sampler: ``scale`` ... ``exposure_target`` (the paper's Sec. 3.3 and appendix; ``light_xy``
    are light centres ``p_i`` as fractions of (width, height); ``light_depth_fraction`` the
    placement draw, see ``BrightnessPeak.resolve``). Filled in from the depth by ``resolve``
    (0 until then, and when no depth is given; 0 rather than NaN keeps the record strict JSON):
    ``metric_scale``, ``scale_fallback`` (True where up-to-scale depth showed no ground to make
    it metric: that sample gets no reflections) and ``light_position``.
    """

    # Format 5: the CPU path blurs and places the light sources with the same bits on every CPU
    # (older records replay within float32 rounding of their night, not bit for bit): refused.
    oldest_format = 5

    scale: torch.Tensor = column("s_F: light-source size", within=POSITIVE, unit="fraction of the image's long side")
    intensity: torch.Tensor = column("F: the light count is N_F = max(round(F / s_F), 1)", within=POSITIVE)
    darken: torch.Tensor = column("s_d: the day image is multiplied by it before compositing", within=UNIT)
    gamma: torch.Tensor = column("g_f: the compositing gamma of paper Eq. 4", within=POSITIVE)
    light_index: torch.Tensor = column("which bank image (one per image, at every light position)", "int", within=NON_NEGATIVE)
    angle: torch.Tensor = column("light-source rotation", within=FINITE, unit="rad")
    flip: torch.Tensor = column("light source flipped", "bool")
    brightness: torch.Tensor = column("light-source brightness factor", within=NON_NEGATIVE)
    contrast: torch.Tensor = column("light-source contrast factor", within=NON_NEGATIVE)
    saturation: torch.Tensor = column("light-source saturation factor", within=NON_NEGATIVE)
    blur_sigma: torch.Tensor = column("light-source blur", within=BLUR_SIGMA, unit="px of a 512 px light source")
    tinted: torch.Tensor = column("light source recoloured to cct", "bool")
    cct: torch.Tensor = column("colour temperature when tinted", within=POSITIVE, unit="K")
    light_xy: torch.Tensor = column("light centres p_i as fractions of (width, height)", shape=(*N, 2), within=FINITE)
    light_mask: torch.Tensor = column("which of the N slots hold a light", "bool", shape=N)
    light_depth_fraction: torch.Tensor = column("placement draw of each light, in (0, 1]", shape=N, within=UNIT)
    light_intensity: torch.Tensor = column("radiant intensity J of each light", shape=N, within=NON_NEGATIVE, unit="white level x m^2")
    background_darken: torch.Tensor = column("extra factor on sky and far background", within=FRACTION)
    exposure_target: torch.Tensor = column("auto-exposure target mean linear luminance (1: off)", within=FRACTION)
    metric_scale: torch.Tensor = column("metres per depth unit (0: not resolved)", within=NON_NEGATIVE, unit="m")
    scale_fallback: torch.Tensor = column("no ground found to make the depth metric: no reflections", "bool")
    light_position: torch.Tensor = column("light positions P_i, camera frame", shape=(*N, 3), within=FINITE, unit="m")

    @property
    def resolved(self) -> bool:
        """Whether the depth-dependent fields are filled in (a metric scale is always > 0)."""
        return bool((self.metric_scale > 0).all())

    @property
    def light_count(self) -> torch.Tensor:
        """``N_F`` per image, ``(B,)`` int64."""
        return self.light_mask.sum(1)


@dataclasses.dataclass(frozen=True)
class ImagingNoiseParams(Params):
    """Per-sample ING parameters, each ``(B,)``; ``isp``: unprocessing parameters when
    ``isp="unprocess"``, else None. Units and meanings in the fields' metadata."""

    ratio: torch.Tensor = column("s_n: light scale factor; the digital gain that brightens back", within=POSITIVE)
    gain: torch.Tensor = column("K: system gain", within=POSITIVE, unit="DN per electron")
    camera_index: torch.Tensor = column("index into the transform's cameras", "int", within=NON_NEGATIVE)
    gaussian_scale: torch.Tensor = column("Gaussian read-noise sigma from the camera fit", within=NON_NEGATIVE, unit="DN")
    tukey_scale: torch.Tensor = column("Tukey-lambda read-noise scale", within=NON_NEGATIVE, unit="DN")
    tukey_lambda: torch.Tensor = column("Tukey-lambda shape", within=Interval(*TUKEY_LAMBDA_RANGE))
    row_scale: torch.Tensor = column("row-noise sigma", within=NON_NEGATIVE, unit="DN")
    noise_seed: torch.Tensor = column("seed of this sample's counter-based noise uniforms", "int", within=NON_NEGATIVE)
    isp: UnprocessParams | None = None

    nested = {"isp": UnprocessParams}
    # Format 3: noise from counter-based uniforms of noise_seed (older records seeded torch
    # generator streams). Format 4: one row-noise offset per sensor row (format 3: per row and
    # channel). Replaying an older record would give other noise, so it is refused.
    oldest_format = 4


# The unprocessing record's fields (``transforms.unprocessing.UnprocessParams``), as ImagingNoise checks them.
UNPROCESS_COLUMNS = {
    "rgb_to_cam": Column("sRGB-to-camera colour matrix", shape=("B", 3, 3), within=FINITE),
    "red_gain": Column("white-balance red gain", within=POSITIVE),
    "blue_gain": Column("white-balance blue gain", within=POSITIVE),
    "brightness_gain": Column("brightness gain", within=POSITIVE),
}
