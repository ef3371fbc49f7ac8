"""Pure ops on tensors: output depends only on inputs, explicit parameters and generators.

Each physics step has its one public op here, which checks what it is given (unless told
``check_input=False`` by a caller that has) and picks the fused CPU kernel (:mod:`.cpu`) or the
torch ops itself; the transforms call these ops. What ImagingNoise runs is
:func:`~.isp.noisy_capture` (gamma ISP) or :func:`~.unprocess.unprocess` /
:func:`~.noise.counter_noise` / :func:`~.unprocess.process`: noise from counter-based uniforms
of a per-sample seed. :func:`~.noise.shot_noise`, :func:`~.noise.read_noise` and
:func:`~.noise.poisson` are the same distributions drawn from ``torch.Generator`` streams, for
use outside the transforms.
"""

from . import camera, flare, geometry, ground, shading, unprocess
from .color import linear_to_srgb, safe_pow, srgb_to_linear
from .flare import composite_gamma, place_light_sources
from .geometry import backproject, depth_to_normals, depth_to_normals_and_mask, light_depth_limit, light_positions
from .ground import ground_scale
from .isp import dark_raw_to_rgb, noisy_capture, rgb_to_dark_raw, white_level
from .noise import counter_noise, poisson, quantize, read_noise, row_noise, sensor_rows, shot_noise, tukey_lambda_quantile
from .shading import coarse_material, phong_reflections

__all__ = [
    "backproject",
    "camera",
    "coarse_material",
    "composite_gamma",
    "counter_noise",
    "dark_raw_to_rgb",
    "depth_to_normals",
    "depth_to_normals_and_mask",
    "flare",
    "geometry",
    "ground",
    "ground_scale",
    "light_depth_limit",
    "light_positions",
    "linear_to_srgb",
    "noisy_capture",
    "phong_reflections",
    "place_light_sources",
    "poisson",
    "quantize",
    "read_noise",
    "rgb_to_dark_raw",
    "row_noise",
    "sensor_rows",
    "safe_pow",
    "shading",
    "shot_noise",
    "srgb_to_linear",
    "tukey_lambda_quantile",
    "unprocess",
    "white_level",
]
