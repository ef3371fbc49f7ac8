"""Camera noise profiles: the five ELD calibrations, and user profiles from JSON/TOML files.

>>> from daynight_aug.cameras import list_cameras, get_camera
>>> list_cameras()
['CanonEOS5D4', 'CanonEOS700D', 'CanonEOS70D', 'NikonD850', 'SonyA7S2']
>>> round(get_camera("SonyA7S2").gaussian_read.mean_sigma(1.0), 2)
3.38

Your own camera: :func:`calibrate_profile` measures a profile from dark and flat-field frames
(ELD's procedure, see ``docs/cameras.md``) and :func:`save_profile` writes it for
:func:`load_profile`.
"""

from __future__ import annotations

import functools
import json
import os
from importlib import resources

from .calibrate import (
    IsoCalibration,
    calibrate_isos,
    calibrate_profile,
    frames_by_iso,
    profile_from_isos,
    save_profile,
    write_plots,
)
from .profile import TUKEY_LAMBDA_RANGE, LogLinearFit, NoiseDraw, NoiseProfile, ProfileTable, load_profile

__all__ = [
    "IsoCalibration",
    "LogLinearFit",
    "NoiseDraw",
    "NoiseProfile",
    "ProfileTable",
    "TUKEY_LAMBDA_RANGE",
    "calibrate_isos",
    "calibrate_profile",
    "frames_by_iso",
    "get_camera",
    "list_cameras",
    "load_profile",
    "profile_from_isos",
    "resolve_camera",
    "save_profile",
    "write_plots",
]


@functools.lru_cache(maxsize=1)
def _eld_data() -> dict:
    return json.loads(resources.files(__package__).joinpath("data/eld.json").read_text())["cameras"]


def list_cameras() -> list[str]:
    """Names of the built-in cameras (ELD's five), sorted."""
    return sorted(_eld_data())


def get_camera(name: str, profile: str = "Profile-1") -> NoiseProfile:
    """The built-in profile of camera ``name`` (ELD calibration; ``profile`` picks among several)."""
    cameras = _eld_data()
    if name not in cameras:
        raise ValueError(f"camera: unknown camera {name!r}; known cameras: {', '.join(list_cameras())}")
    entry = cameras[name]
    if profile not in entry["profiles"]:
        raise ValueError(f"profile: camera {name!r} has profiles {sorted(entry['profiles'])}, got {profile!r}")
    fits = entry["profiles"][profile]
    return NoiseProfile.from_dict(
        {
            "name": name,
            "profile": profile,
            "gain_range": entry["gain_range"],
            "bit_depth": entry["bit_depth"],
            "tukey_lambdas": entry["tukey_lambdas"],
            "color_bias_dn": entry["color_bias_dn"],
            **fits,
        },
        source=f"cameras.{name}",
    )


def resolve_camera(camera) -> NoiseProfile:
    """A :class:`NoiseProfile` from a profile, its ``to_dict()``, a built-in name, or a
    ``.json``/``.toml`` path (``str`` or ``os.PathLike``)."""
    if isinstance(camera, NoiseProfile):
        return camera
    if isinstance(camera, dict):
        return NoiseProfile.from_dict(camera)
    if isinstance(camera, os.PathLike) or (isinstance(camera, str) and camera.lower().endswith((".json", ".toml"))):
        return load_profile(camera)
    if isinstance(camera, str):
        return get_camera(camera)
    raise TypeError(
        f"camera: expected a NoiseProfile, a profile dict, a camera name or a profile path, got {type(camera).__name__}"
    )
