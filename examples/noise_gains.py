"""Figure for docs/noise.md: one photo through ImagingNoise at several system gains K.

    python examples/noise_gains.py [--out docs/images/noise_gains.jpg]

Same camera (SonyA7S2), light ratio s_n = 200 and seed for every panel; only K changes, so the
panels show how shot and read noise grow with gain (ELD's log-linear fits).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from daynight_aug import ImagingNoise
from daynight_aug.demo import Panel, contact_sheet
from daynight_aug.io import default_photo, save_image

GAINS = [0.1, 0.2, 0.4, 0.7, 1.0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/images/noise_gains.jpg"))
    args = parser.parse_args()
    photo = default_photo()[:, 120:376, 80:592]  # a 512x256 crop: engine, tank and floor
    panels = [Panel("input (day)", photo)]
    for gain in GAINS:
        ing = ImagingNoise(gain_range=(gain, gain), ratio_range=(200, 200), cameras=["SonyA7S2"])
        panels.append(Panel(f"SonyA7S2 P+TL K={gain:g} s_n=200", ing(photo, generator=torch.Generator().manual_seed(0))))
    print(f"wrote {save_image(args.out, contact_sheet(panels, columns=3, width=512))}")


if __name__ == "__main__":
    main()
