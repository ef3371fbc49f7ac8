"""Figures for docs/flares.md: procedural light sources, and BPG composites on the demo photo.

    python examples/flare_gallery.py [--out-dir docs/images]

Writes ``light_sources.jpg`` (8 wave-optics light sources of the default procedural bank,
shown as 8-bit images, i.e. linear light encoded with gamma 2.2) and ``bpg_examples.jpg`` (six
BrightnessPeak samples, three keeping the light's colour and three recoloured by CCT).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from daynight_aug import BrightnessPeak
from daynight_aug.demo import Panel, contact_sheet
from daynight_aug.flares import ProceduralBank
from daynight_aug.io import default_photo, save_image


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=Path("docs/images"))
    args = parser.parse_args()
    bank = ProceduralBank()
    sources = [Panel(f"procedural #{i}", bank[i].clamp(0, 1) ** (1 / 2.2)) for i in range(8)]
    print(f"wrote {save_image(args.out_dir / 'light_sources.jpg', contact_sheet(sources, columns=4, width=256))}")
    photo = default_photo()
    panels = []
    for colour in ("image", "cct"):
        bpg = BrightnessPeak(bank, colour=colour)
        for seed in range(3):
            out, p = bpg(photo, generator=torch.Generator().manual_seed(100 + seed), return_params=True)
            tint = f", {float(p.cct[0]):.0f} K" if bool(p.tinted[0]) else ""
            panels.append(Panel(f"N_F={int(p.light_count[0])} s_F={float(p.scale[0]):.2f} s_d={float(p.darken[0]):.2f}{tint}", out))
    print(f"wrote {save_image(args.out_dir / 'bpg_examples.jpg', contact_sheet(panels, columns=3, width=400))}")


if __name__ == "__main__":
    main()
