"""Pure ops on tensors: output depends only on inputs, explicit parameters and generators."""

from . import flare, geometry, shading, unprocess
from .color import linear_to_srgb, safe_pow, srgb_to_linear
from .flare import composite_gamma, place_light_sources
from .geometry import backproject, depth_to_normals, depth_to_normals_and_mask, ground_scale, light_depth_limit, light_positions
from .isp import dark_raw_to_rgb, rgb_to_dark_raw, white_level
from .noise import poisson, quantize, read_noise, row_noise, sensor_rows, shot_noise, tukey_lambda_quantile
from .shading import coarse_material, phong_reflections

__all__ = [
    "backproject",
    "coarse_material",
    "composite_gamma",
    "dark_raw_to_rgb",
    "depth_to_normals",
    "depth_to_normals_and_mask",
    "flare",
    "geometry",
    "ground_scale",
    "light_depth_limit",
    "light_positions",
    "linear_to_srgb",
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
