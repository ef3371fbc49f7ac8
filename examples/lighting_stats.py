"""What a user sees of the re-rendered lights on a real photo: clipping, brightness, falloff.

Scikit-image's Middlebury "motorcycle" with its real stereo depth (metric, so
``camera_height=None``), ``BrightnessPeak`` with every sample lit (reflections on), over 50 keys:

* newly clipped: output pixels at 8-bit white (>= 254.5 / 255 in any channel) that were not
  white in the day photo, as a fraction of the image;
* mean luminance of the output against the day photo's;
* falloff: the mean reflected light on surfaces within 1 m of a light against beyond 3 m.

Run: ``python examples/lighting_stats.py [--keys 50] [--lighting physical|paper] [--bank blob|procedural]``.
"""

from __future__ import annotations

import argparse

import torch

from daynight_aug import BrightnessPeak
from daynight_aug.functional import geometry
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


if __name__ == "__main__":
    main()
