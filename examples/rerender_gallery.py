"""Figures for docs/rerender.md: normals from the real depth, and re-rendered reflections.

    python examples/rerender_gallery.py [--out-dir docs/images]

``normals.jpg``: the demo photo, its metric depth (Middlebury disparity), exact normals from the
back-projected point cloud and the paper's formula (shown as ``0.5 - 0.5 N``: a surface facing the
camera is light blue, the floor, facing up, is green). ``rerender.jpg``: per row, the same lights
(one key) alone, re-rendered with the default physical lighting, with the paper's lighting, and
the ``night`` preset on the same key.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from daynight_aug import BrightnessPeak, DayToNight
from daynight_aug.demo import Panel, contact_sheet
from daynight_aug.flares import ProceduralBank
from daynight_aug.functional import geometry
from daynight_aug.io import default_depth, default_photo, save_image


def show_normals(normals: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    return ((0.5 - 0.5 * normals) * valid)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=Path("docs/images"))
    args = parser.parse_args()
    photo, (depth, k) = default_photo(), default_depth()
    depth, k = depth[None], k[None]
    exact, valid = geometry.depth_to_normals_and_mask(depth, k)
    # the paper's formula with s = f / depth makes its units consistent (see geometry docs)
    paper, valid_p = geometry.depth_to_normals_and_mask(depth, k, method="paper", scale=k[:, 0, 0, None, None, None] / depth.clamp(min=1e-6))
    shown_depth = (depth / depth.max()).clamp(0, 1).expand(1, 3, -1, -1)[0]
    panels = [
        Panel("day photo", photo),
        Panel("metric depth (2.1-5.0 m; black: invalid)", shown_depth),
        Panel("normals: exact (point cloud)", show_normals(exact, valid)),
        Panel("normals: paper formula, s = f / D", show_normals(paper, valid_p)),
    ]
    print(f"wrote {save_image(args.out_dir / 'normals.jpg', contact_sheet(panels, columns=2, width=400))}")
    bank = ProceduralBank()
    physical, paper = BrightnessPeak(bank), BrightnessPeak(bank, lighting="paper")
    night = DayToNight.preset("night", seed=0, bank=bank)
    aux = dict(depth=depth, intrinsics=k, camera_height=None)
    panels = []
    for seed in (30, 31, 34):
        p = physical.resolve(physical.sample_params(1, torch.Generator().manual_seed(seed)), photo, **aux)
        q = paper.resolve(paper.sample_params(1, torch.Generator().manual_seed(seed)), photo, **aux)
        z = float(p.light_position[0, 0, 2])
        panels.append(Panel(f"light sources only (seed {seed})", physical.apply(photo, p)))
        panels.append(Panel(f"physical lighting (first light at {z:.1f} m)", physical.apply(photo, p, **aux)))
        panels.append(Panel("paper lighting (K_d, Phong, Eq. 6)", paper.apply(photo, q, **aux)))
        panels.append(Panel(f"preset('night'), key (0, {seed})", night(photo, key=(0, seed), **aux)))
    print(f"wrote {save_image(args.out_dir / 'rerender.jpg', contact_sheet(panels, columns=4, width=360))}")


if __name__ == "__main__":
    main()
