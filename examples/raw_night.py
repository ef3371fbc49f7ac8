"""Raw-domain night synthesis: a day raw file -> a noisy night raw (DNG) plus a processed preview.

    python examples/raw_night.py [DAY_RAW] [--camera SonyA7S2 | my_camera.toml] [--ratio 100]
                                 [--gain 2] [--seed 0] [--out-dir raw_night]

Without DAY_RAW, a day raw is made from scikit-image's Middlebury photo (inverse gamma, inverse
white balance, RGGB mosaic) and written as ``day.dng`` first, so the run is offline. The night raw
is ``day / ratio`` in the profile's DN with shot, Tukey-lambda read, row noise, colour bias and
quantisation of the camera at system gain K; it is written as ``night.dng`` (black level 512, so
negative read noise survives) and ``night.npy`` (float32 DN), and ``preview.png`` shows day and
night (brightened back by the ratio) side by side.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from daynight_aug import ImagingNoise
from daynight_aug.cameras import resolve_camera
from daynight_aug.functional.unprocess import gamma_expansion
from daynight_aug.io import default_photo, save_image, to_uint8
from daynight_aug.raw import RawFrame, day_to_night_raw, preview, read_raw, write_dng

WHITE_BALANCE = (2.0, 1.0, 1.7)  # R, G, B multipliers of the made-up day raw


def photo_day_raw(path: Path, white_level: float) -> Path:
    """Write a day DNG from the offline demo photo: linear light, inverse WB, RGGB mosaic."""
    linear = gamma_expansion(default_photo()[:, 120:376, 80:592]).numpy()  # (3, 256, 512)
    camera = linear / np.asarray(WHITE_BALANCE)[:, None, None]
    bayer = np.empty(camera.shape[1:], dtype=np.float32)
    bayer[0::2, 0::2], bayer[0::2, 1::2] = camera[0, 0::2, 0::2], camera[1, 0::2, 1::2]
    bayer[1::2, 0::2], bayer[1::2, 1::2] = camera[1, 1::2, 0::2], camera[2, 1::2, 1::2]
    frame = RawFrame(bayer * white_level, white_level=white_level, white_balance=WHITE_BALANCE)
    return Path(write_dng(path, frame, black_level=512))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("day_raw", nargs="?", type=Path, help="a day raw file (DNG, CR2, NEF, ARW ...)")
    parser.add_argument("--camera", default="SonyA7S2", help="built-in camera or a calibrated .toml/.json profile")
    parser.add_argument("--ratio", type=float, default=100.0, help="light ratio s_n (night = day / ratio)")
    parser.add_argument("--gain", type=float, default=2.0, help="system gain K, DN per electron")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out-dir", type=Path, default=Path("raw_night"))
    args = parser.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    profile = resolve_camera(args.camera)
    noise = ImagingNoise(
        cameras=[profile], bit_depth=profile.bit_depth, ratio_range=(args.ratio, args.ratio),
        gain_range=(args.gain, args.gain), row=True, quantize=True, color_bias=True,
    )
    day_path = args.day_raw or photo_day_raw(args.out_dir / "day.dng", noise.white_level)
    day = read_raw(day_path)
    night, params = day_to_night_raw(day, noise, torch.Generator().manual_seed(args.seed))
    np.save(args.out_dir / "night.npy", night.bayer_dn)
    write_dng(args.out_dir / "night.dng", night, black_level=512)
    panels = torch.cat([preview(day), preview(night, brightness=args.ratio)], dim=2)
    save_image(args.out_dir / "preview.png", to_uint8(panels))
    print(
        f"{day_path} -> {args.out_dir}/night.dng, night.npy, preview.png ({profile.name}, ratio {args.ratio:g}, "
        f"K {args.gain:g}, read scale {params.tukey_scale.item():.2f} DN, lambda {params.tukey_lambda.item():.3f})"
    )


if __name__ == "__main__":
    main()
