"""Figures for docs/flares.md: procedural light sources, and BPG composites on the demo photo.

    python examples/flare_gallery.py [--out-dir docs/images]

Writes ``light_sources.jpg`` (8 wave-optics light sources of the default procedural bank,
shown as 8-bit images, i.e. linear light encoded with gamma 2.2), ``bpg_examples.jpg`` (six
BrightnessPeak samples, three keeping the light's colour and three recoloured by CCT) and
``bpg_examples.json`` (the bank and each panel's colour mode, seed and BrightnessPeak record).

Deterministic: the bank's parameters are named here (not taken from the library's defaults),
every draw comes from a seeded generator and the photo ships with scikit-image, so two runs write
the same files byte for byte with the same library versions. ``tests/test_docs.py`` checks that
the records in ``bpg_examples.json`` are still what these seeds draw, so a change of the sampling
order that makes the committed figure stale fails a test instead of passing unnoticed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from daynight_aug import BrightnessPeak
from daynight_aug.demo import Panel, contact_sheet
from daynight_aug.flares import ProceduralBank
from daynight_aug.io import default_photo, save_image

#: The procedural bank shown (the library's default one, named so the figure never follows a
#: change of defaults).
BANK = {"count": 32, "size": 512, "seed": 0}
#: Generator seed of each panel in a row; rows are the colour modes.
SEEDS = (100, 101, 102)
COLOURS = ("image", "cct")


def panel_draws(bank) -> list[tuple[str, int, BrightnessPeak]]:
    """``(colour, seed, transform)`` of each BrightnessPeak panel, row by row."""
    return [(colour, seed, BrightnessPeak(bank, colour=colour)) for colour in COLOURS for seed in SEEDS]


def bpg_panels(bank, photo: torch.Tensor) -> tuple[list[Panel], list[dict]]:
    """The labelled BrightnessPeak panels on ``photo`` and their JSON records."""
    panels, records = [], []
    for colour, seed, bpg in panel_draws(bank):
        out, p = bpg(photo, generator=torch.Generator().manual_seed(seed), return_params=True)
        tint = f", {float(p.cct[0]):.0f} K" if bool(p.tinted[0]) else ""
        label = f"N_F={int(p.light_count[0])} s_F={float(p.scale[0]):.2f} s_d={float(p.darken[0]):.2f}{tint}"
        panels.append(Panel(label, out))
        records.append({"colour": colour, "seed": seed, "params": p.to_dict()})
    return panels, records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=Path("docs/images"))
    args = parser.parse_args()
    bank = ProceduralBank(**BANK)
    sources = [Panel(f"procedural #{i}", bank[i].clamp(0, 1) ** (1 / 2.2)) for i in range(8)]
    print(f"wrote {save_image(args.out_dir / 'light_sources.jpg', contact_sheet(sources, columns=4, width=256))}")
    panels, records = bpg_panels(bank, default_photo())
    print(f"wrote {save_image(args.out_dir / 'bpg_examples.jpg', contact_sheet(panels, columns=3, width=400))}")
    record_path = args.out_dir / "bpg_examples.json"
    record_path.write_text(json.dumps({"bank": BANK, "panels": records}, indent=1) + "\n")
    print(f"wrote {record_path}")


if __name__ == "__main__":
    main()
