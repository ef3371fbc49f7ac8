"""Does a night keep the scene? Every preset measured as a user would, and a gallery figure.

Photos: scikit-image's coffee, chelsea, astronaut and rocket without depth, and the Middlebury
"motorcycle" with its real stereo depth (metric, ``camera_height=None``), each resized so its
long side is ``--side`` pixels, over ``--keys`` keys. Measures (issue 18), on encoded luminance
(Rec. 709 weights on the sRGB values) blurred by a 9 x 9 box (valid pixels only):

* structure correlation: the Pearson correlation of the day's and the night's blurred
  luminance over the pixels below the 80th percentile of the blurred night (the light cores
  and glows, rightly bright, do not decide it); "whole" is over every pixel;
* mean encoded luminance of the night;
* lights visible: the night's 99.95th-percentile luminance (unblurred) is at least 0.45 and at
  least five times its median (a bright light against a dark frame); the fraction of nights so;
* newly clipped: pixels at 8-bit white (>= 254.5 / 255 in any channel) in the night that were
  not in the day photo, as a fraction of the frame (motorcycle with depth).

Medians over photos x keys. Run: ``python examples/night_gallery.py [--side 256] [--keys 8]
[--figure docs/images/night_gallery.jpg]``; it prints a Markdown table.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
import torch
import torch.nn.functional as F

from daynight_aug import DayToNight
from daynight_aug.functional import geometry
from daynight_aug.functional.flare import LUMA
from daynight_aug.io import default_depth, default_photo, to_tensor
from daynight_aug.pipeline import PRESETS

PHOTOS = ("coffee", "chelsea", "astronaut", "rocket")
GALLERY_PRESETS = ("paper", "physical", "night", "bpg_only", "ing_only")
WHITE = 254.5 / 255
BLUR = 9
QUANTILE = 0.8


def blurred_luminance(image: torch.Tensor) -> torch.Tensor:
    """Encoded luminance of ``image`` ``(3, H, W)`` blurred by a 9 x 9 box, ``(H - 8) x (W - 8)``, flattened."""
    luma = luminance(image).reshape(1, 1, *image.shape[-2:])
    return F.avg_pool2d(luma, BLUR, 1).flatten()


def _pearson(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.double() - a.double().mean(), b.double() - b.double().mean()
    return float((a * b).sum() / (a.norm() * b.norm()).clamp(min=1e-12))


def structure_correlation(day: torch.Tensor, night: torch.Tensor) -> tuple[float, float]:
    """``(below the night's 80th percentile, whole frame)`` Pearson correlations of the blurred luminances."""
    d, n = blurred_luminance(day), blurred_luminance(night)
    keep = n < torch.quantile(n, QUANTILE)
    return _pearson(d[keep], n[keep]), _pearson(d, n)


def luminance(image: torch.Tensor) -> torch.Tensor:
    """Encoded luminance of ``image`` ``(3, H, W)``, flattened."""
    return (image * torch.tensor(LUMA).reshape(3, 1, 1)).sum(0).flatten()


def lights_visible(night: torch.Tensor) -> bool:
    """Whether a bright light stands out: the brightest 0.05 % of the pixels (the 99.95th
    percentile of the unblurred luminance) are >= 0.45 and >= 5 x the median."""
    n = luminance(night)
    top, median = float(torch.quantile(n, 0.9995)), float(n.median())
    return top >= 0.45 and top >= 5 * median


def newly_clipped(day: torch.Tensor, night: torch.Tensor) -> float:
    """Fraction of pixels at 8-bit white in ``night`` and not in ``day``."""
    return float(((night >= WHITE).any(0) & ~(day >= WHITE).any(0)).float().mean())


def resized(image: torch.Tensor, side: int) -> torch.Tensor:
    """``image`` ``(3, H, W)`` area-resized so that its long side is ``side`` pixels."""
    h, w = image.shape[-2:]
    s = side / max(h, w)
    return F.interpolate(image[None], size=(round(h * s), round(w * s)), mode="area")[0]


def photos(side: int) -> dict[str, torch.Tensor]:
    """scikit-image's photos without depth, resized."""
    from skimage import data

    return {name: resized(to_tensor(getattr(data, name)()), side) for name in PHOTOS}


def motorcycle(side: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The motorcycle photo, its metric depth ``(1, 1, h, w)`` and intrinsics, resized (depth nearest)."""
    image, (depth, k) = default_photo(), default_depth()
    small = resized(image, side)
    size = tuple(small.shape[-2:])
    depth = F.interpolate(depth[None], size=size, mode="nearest")
    return small, depth, geometry.resize_intrinsics(k, tuple(image.shape[-2:]), size)


def measure(preset: str, side: int = 256, keys: int = 8, seed: int = 0) -> dict:
    """The measures of ``preset`` (medians; ``lights_visible`` a fraction) without and with depth."""
    pipeline = DayToNight.preset(preset, seed=seed)
    rows = []
    for image in photos(side).values():
        for key in range(keys):
            night = pipeline(image, key=(0, key))
            rows.append((*structure_correlation(image, night), float(blurred_luminance(night).mean()), lights_visible(night)))
    image, depth, k = motorcycle(side)
    with_depth = []
    for key in range(keys):
        night = pipeline(image, key=(0, key), depth=depth, intrinsics=k, camera_height=None)
        with_depth.append((*structure_correlation(image, night), newly_clipped(image, night)))
    median = statistics.median
    return {
        "correlation": median(r[0] for r in rows),
        "correlation_whole": median(r[1] for r in rows),
        "luminance": median(r[2] for r in rows),
        "lights_visible": sum(r[3] for r in rows) / len(rows),
        "depth_correlation": median(r[0] for r in with_depth),
        "depth_correlation_whole": median(r[1] for r in with_depth),
        "depth_newly_clipped": median(r[2] for r in with_depth),
    }


def table(presets, side: int, keys: int) -> str:
    """A Markdown table of :func:`measure` for each preset."""
    lines = [
        "| preset | correlation (whole) | mean luminance | lights visible | with depth: correlation (whole) | newly clipped |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name in presets:
        m = measure(name, side, keys)
        lines.append(
            f"| `{name}` | {m['correlation']:.2f} ({m['correlation_whole']:.2f}) | {m['luminance']:.3f} | "
            f"{m['lights_visible']:.0%} | {m['depth_correlation']:.2f} ({m['depth_correlation_whole']:.2f}) | {m['depth_newly_clipped']:.1%} |"
        )
    return "\n".join(lines)


def figure(path: str, side: int = 256, key: int = 0, seed: int = 0) -> None:
    """A JPEG grid: a row per photo (the motorcycle last, with depth), the day then each of
    :data:`GALLERY_PRESETS`, all at height ``side * 3 // 4``."""
    import cv2

    from daynight_aug.io import quantise

    scenes = [(image, {}) for image in photos(side).values()]
    image, depth, k = motorcycle(side)
    scenes.append((image, {"depth": depth, "intrinsics": k, "camera_height": None}))
    pipelines = [DayToNight.preset(name, seed=seed) for name in GALLERY_PRESETS]
    height = side * 3 // 4
    rows = []
    for row, (image, aux) in enumerate(scenes):
        panels = [image] + [p(image, key=(0, key), **aux) for p in pipelines]
        width = round(image.shape[-1] * height / image.shape[-2])
        tiles = [np.ascontiguousarray(quantise(F.interpolate(x[None], size=(height, width), mode="area")[0])) for x in panels]
        for tile, label in zip(tiles, ("day" + (" (depth)" if aux else ""), *GALLERY_PRESETS)):
            if row == 0 or aux:  # names on the first row, and "depth" on the motorcycle's
                cv2.putText(tile, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        rows.append(np.concatenate(tiles, axis=1))
    grid_width = max(r.shape[1] for r in rows)
    grid = np.concatenate([np.pad(r, ((0, 4), (0, grid_width - r.shape[1]), (0, 0))) for r in rows], axis=0)
    cv2.imwrite(path, cv2.cvtColor(grid, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--side", type=int, default=256, help="long side of the photos, px")
    parser.add_argument("--keys", type=int, default=8, help="keys per photo")
    parser.add_argument("--presets", nargs="*", default=list(PRESETS[:6]), help="presets to measure")
    parser.add_argument("--figure", help="write the gallery JPEG here")
    args = parser.parse_args()
    print(table(args.presets, args.side, args.keys))
    if args.figure:
        figure(args.figure, args.side)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
