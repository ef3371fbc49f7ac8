"""What a user sees of the re-rendered lights on a real photo: clipping, brightness, falloff.

Scikit-image's Middlebury "motorcycle" with its real stereo depth (metric, so
``camera_height=None``), ``BrightnessPeak`` with every sample lit (reflections on), over 50 keys:

* newly clipped: output pixels at 8-bit white (>= 254.5 / 255 in any channel) that were not
  white in the day photo, as a fraction of the image;
* mean luminance of the output against the day photo's;
* falloff: the mean reflected light on surfaces within 1 m of a light against beyond 3 m.

Then the albedo check of issue 18: a checkerboard of dark (0.03) and bright (0.7) squares of 4
and 64 px on a level ground 1.65 m below the camera, one light 2 m up and 6 m ahead, at
``shading_scale`` 0.5 (the default) and 1.0: the mean reflected light on the dark squares over
that on the bright ones, where the light reaches (physical lighting: about the albedo ratio
``(0.03 / 0.7) ** g_f`` ~ 0.001; the paper's material makes every grey the same reflector).

Run: ``python examples/lighting_stats.py [--keys 50] [--lighting physical|paper] [--bank blob|procedural]``.
"""

from __future__ import annotations

import argparse
import dataclasses

import torch

from daynight_aug import BrightnessPeak
from daynight_aug.functional import geometry
from daynight_aug.functional.camera import default_intrinsics, flat_ground_depth
from daynight_aug.functional.flare import LUMA
from daynight_aug.io import default_depth, default_photo

WHITE = 254.5 / 255


def luminance(image: torch.Tensor) -> float:
    return float(sum(w * image[..., c, :, :].mean() for c, w in enumerate(LUMA)))


def stats(bpg: BrightnessPeak, keys: int, scale: float = 1.0) -> dict:
    """Median newly clipped fraction, mean luminance and the falloff ratio over ``keys`` keys."""
    image, (depth, k) = default_photo()[None], default_depth()
    if scale != 1:
        full = tuple(image.shape[-2:])
        size = (round(full[0] * scale), round(full[1] * scale))
        image = torch.nn.functional.interpolate(image, size=size, mode="area")
        depth = torch.nn.functional.interpolate(depth[None], size=size, mode="nearest")[0]
        k = geometry.resize_intrinsics(k, full, size)
    depth = depth[None]
    clipped, lum, near, far = [], [], [], []
    was_white = (image >= WHITE).any(1)
    points = geometry.backproject(depth, k)
    for key in range(keys):
        g = torch.Generator().manual_seed(key)
        params = bpg.resolve(bpg.sample_params(1, g), image, depth=depth, intrinsics=k, camera_height=None)
        out = bpg.apply(image, params, depth=depth, intrinsics=k, camera_height=None)
        clipped.append(float(((out >= WHITE).any(1) & ~was_white).float().mean()))
        lum.append(luminance(out))
        lights = bpg.light_sources(params, image.device)
        reflected = bpg.reflections(image, params, lights, depth, k[None]).sum(1)[0]
        distance = (points[0, :, None] - params.light_position[0, :, :, None, None].permute(1, 0, 2, 3)).norm(dim=0)
        nearest = distance.min(0).values
        valid = depth[0, 0] > 0
        for values, region in ((near, valid & (nearest < 1)), (far, valid & (nearest > 3))):
            values.append(float(reflected[region].sum()) / max(int(region.sum()), 1))
    near_mean, far_mean = sum(near) / keys, sum(far) / keys
    return {
        "median_newly_clipped": float(torch.tensor(clipped).median()),
        "mean_luminance": sum(lum) / keys,
        "day_luminance": luminance(image),
        "falloff_near_over_far": near_mean / max(far_mean, 1e-12),
    }


def checkerboard_ratio(bpg: BrightnessPeak, square: int, height: int = 128, width: int = 256) -> float:
    """Mean reflected light on the dark squares over the bright squares' (module docstring)."""
    yy, xx = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    dark = (yy // square + xx // square) % 2 == 0
    image = torch.where(dark, 0.03, 0.7).expand(1, 3, height, width).contiguous()
    k = default_intrinsics(height, width)
    depth = flat_ground_depth(k, 1.65, 1, (height, width))
    params = bpg.resolve(bpg.sample_params(1, torch.Generator().manual_seed(3)), image, flat_ground=True)
    position = torch.tensor([[[0.0, -2.0, 6.0]]]).expand_as(params.light_position).contiguous()
    params = dataclasses.replace(params, light_position=position)
    lights = bpg.light_sources(params, image.device)
    reflected = bpg.reflections(image, params, lights, depth, k).sum(1)[0]
    grey = bpg.reflections(torch.full_like(image, 0.5), params, lights, depth, k).sum(1)[0]
    lit = grey > 1e-3 * grey.max()  # where the light reaches, whatever the albedo
    return float(reflected[dark & lit].mean() / reflected[~dark & lit].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keys", type=int, default=50)
    parser.add_argument("--lighting", default="physical", choices=("physical", "paper"))
    parser.add_argument("--bank", default="procedural", choices=("procedural", "blob"))
    parser.add_argument("--scale", type=float, default=1.0)
    args = parser.parse_args()
    if args.bank == "blob":
        import sys
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from synthetic import blob_bank

        bank = blob_bank()
    else:
        from daynight_aug.flares import ProceduralBank

        bank = ProceduralBank()
    for name, value in stats(BrightnessPeak(bank, lighting=args.lighting), args.keys, args.scale).items():
        print(f"{name:>24}: {value:.4f}")
    for square in (4, 64):
        for shading_scale in (0.5, 1.0):
            ratio = checkerboard_ratio(BrightnessPeak(bank, lighting=args.lighting, shading_scale=shading_scale), square)
            print(f"{f'dark/bright {square} px, scale {shading_scale}':>24}: {ratio:.4f}")


if __name__ == "__main__":
    main()
