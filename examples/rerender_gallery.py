"""Figures for docs/rerender.md: normals from the real depth, and re-rendered reflections.

    python examples/rerender_gallery.py [--out-dir docs/images]

``normals.jpg``: the demo photo, its metric depth (Middlebury disparity), exact normals from the
back-projected point cloud and the paper's formula (shown as ``0.5 - 0.5 N``: a surface facing the
camera is light blue, the floor, facing up, is green). ``rerender.jpg``: light sources alone and
with reflections re-rendered from that depth.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from daynight_aug import BrightnessPeak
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
    bpg = BrightnessPeak(ProceduralBank(), reflection_gain=0.2)
    panels = []
    for seed in (30, 31, 34):
        p = bpg.sample_params(1, torch.Generator().manual_seed(seed))
        p = bpg.resolve(p, photo, depth=depth, intrinsics=k, camera_height=None)
        panels.append(Panel(f"lights only (seed {seed})", bpg.apply(photo, p)))
        z = float(p.light_position[0, 0, 2])
        panels.append(Panel(f"+ reflections x0.2, light at {z:.1f} m", bpg.apply(photo, p, depth=depth, intrinsics=k, camera_height=None)))
    print(f"wrote {save_image(args.out_dir / 'rerender.jpg', contact_sheet(panels, columns=2, width=400))}")


if __name__ == "__main__":
    main()
