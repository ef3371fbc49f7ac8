"""``daynight-aug demo``: a labelled contact sheet of night renderings of one photo."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from .io import to_uint8
from .pipeline import DayToNight
from .transforms import BrightnessPeak, ImagingNoise


@dataclass(frozen=True)
class Panel:
    label: str
    image: torch.Tensor  # (3, H, W) sRGB in [0, 1]


def _generator(seed: int, offset: int) -> torch.Generator:
    """The generator of one panel: seed ``seed + offset``, wrapped to 64 bits (seeds < 2**64)."""
    return torch.Generator().manual_seed((seed + offset) % 2**64)


# (camera, system gain K in DN/e-, light ratio s_n): from clean-ish to the paper's harshest corner
NOISE_SETTINGS = [
    ("SonyA7S2", 0.1, 100.0),
    ("NikonD850", 0.3, 200.0),
    ("CanonEOS5D4", 0.6, 150.0),
    ("CanonEOS70D", 1.0, 250.0),
    ("CanonEOS700D", 1.0, 300.0),
]


def noise_panels(image: torch.Tensor, seed: int) -> list[Panel]:
    """ImagingNoise (P+TL, paper defaults) at fixed cameras, gains and ratios."""
    panels = []
    for i, (camera, gain, ratio) in enumerate(NOISE_SETTINGS):
        ing = ImagingNoise(gain_range=(gain, gain), ratio_range=(ratio, ratio), cameras=[camera])
        out = ing(image, generator=_generator(seed, i))
        panels.append(Panel(f"ING {camera} K={gain:g} s_n={ratio:g}", out))
    return panels


def light_panels(image: torch.Tensor, seed: int, bank) -> list[Panel]:
    """BrightnessPeak (paper sampling), then BrightnessPeak followed by ImagingNoise."""
    ing = ImagingNoise()
    panels = []
    for i, bpg in enumerate([BrightnessPeak(bank), BrightnessPeak(bank, colour="cct")]):
        lit, p = bpg(image, generator=_generator(seed, 10 + i), return_params=True)
        n, s_f, s_d = int(p.light_count[0]), float(p.scale[0]), float(p.darken[0])
        tint = f" {float(p.cct[0]):.0f}K" if bool(p.tinted[0]) else ""
        panels.append(Panel(f"BPG {n} light(s){tint} s_F={s_f:.2f} s_d={s_d:.2f}", lit))
        noisy, q = ing(lit, generator=_generator(seed, 20 + i), return_params=True)
        camera = ing.cameras[int(q.camera_index[0])]
        panels.append(Panel(f"BPG + ING {camera} K={float(q.gain[0]):.2f}", noisy))
    return panels


def rerender_panels(image: torch.Tensor, depth, intrinsics, seed: int, bank) -> list[Panel]:
    """The same lights re-rendered from metric depth with the physical and the paper's lighting."""
    aux = {"depth": depth, "intrinsics": intrinsics, "camera_height": None}
    panels = []
    for i in range(2):
        for lighting in ("physical", "paper"):
            bpg = BrightnessPeak(bank, lighting=lighting)
            params = bpg.resolve(bpg.sample_params(1, _generator(seed, 30 + i)), image, **aux)
            z = float(params.light_position[0, 0, 2])
            label = f"BPG + reflections, {lighting} lighting ({int(params.light_count[0])} light(s), first at {z:.1f} m)"
            panels.append(Panel(label, bpg.apply(image, params, **aux)))
    return panels


def pipeline_panels(image: torch.Tensor, seed: int, bank, depth=None, intrinsics=None) -> list[Panel]:
    """DayToNight on the photo: both stages (physical and paper lighting) and the night preset."""
    aux = {} if depth is None else {"depth": depth, "intrinsics": intrinsics, "camera_height": None}
    panels = []
    for name, pipeline in [
        ("DayToNight both stages", DayToNight(BrightnessPeak(bank), ImagingNoise(), 1.0, 1.0, seed)),
        ("both stages, paper lighting", DayToNight(BrightnessPeak(bank, lighting="paper"), ImagingNoise(), 1.0, 1.0, seed)),
        ("DayToNight.preset('night')", DayToNight.preset("night", seed=seed, bank=bank)),
    ]:
        panels.append(Panel(f"{name}, key (0, 0)", pipeline(image, key=(0, 0), **aux)))
    return panels


def build_panels(image: torch.Tensor, seed: int = 0, bank=None, depth=None, intrinsics=None) -> list[Panel]:
    """The demo's panels: the input, light sources (and light + noise), re-rendered reflections
    when metric ``depth`` and ``intrinsics`` are given, then sensor noise alone."""
    if bank is None:
        from .flares import ProceduralBank

        bank = ProceduralBank()
    rerendered = rerender_panels(image, depth, intrinsics, seed, bank) if depth is not None else []
    return [
        Panel("input (day)", image),
        *pipeline_panels(image, seed, bank, depth, intrinsics),
        *light_panels(image, seed, bank),
        *rerendered,
        *noise_panels(image, seed),
    ]


def contact_sheet(panels: list[Panel], columns: int = 3, width: int = 480) -> np.ndarray:
    """Tile panels (each resized to ``width`` px wide) with a label bar; HWC uint8 RGB."""
    tiles = []
    for panel in panels:
        rgb = to_uint8(panel.image)
        h = round(rgb.shape[0] * width / rgb.shape[1])
        rgb = cv2.resize(rgb, (width, h), interpolation=cv2.INTER_AREA)
        bar = np.full((26, width, 3), 24, np.uint8)
        cv2.putText(bar, panel.label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (240, 240, 240), 1, cv2.LINE_AA)
        tiles.append(np.vstack([bar, rgb]))
    blank = np.zeros_like(tiles[0])
    tiles += [blank] * (-len(tiles) % columns)
    rows = [np.hstack(tiles[i : i + columns]) for i in range(0, len(tiles), columns)]
    return np.vstack(rows)
