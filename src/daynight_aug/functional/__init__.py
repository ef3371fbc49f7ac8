"""Pure ops on tensors: output depends only on inputs, explicit parameters and generators."""

from .color import linear_to_srgb, safe_pow, srgb_to_linear
from .isp import dark_raw_to_rgb, rgb_to_dark_raw, white_level
from .noise import poisson, quantize, read_noise, row_noise, shot_noise, tukey_lambda_quantile

__all__ = [
    "dark_raw_to_rgb",
    "linear_to_srgb",
    "poisson",
    "quantize",
    "read_noise",
    "rgb_to_dark_raw",
    "row_noise",
    "safe_pow",
    "shot_noise",
    "srgb_to_linear",
    "tukey_lambda_quantile",
    "white_level",
]
