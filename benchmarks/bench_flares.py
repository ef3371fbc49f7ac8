"""Throughput of BrightnessPeak (with and without re-rendering) beside RandomSunFlare, same run.

    python benchmarks/bench_flares.py [--seconds 1.0] [--threads 1 2]

Prints images/second at 768x256 and 1242x375 (1 and 2 threads by default): BrightnessPeak with
the paper's sampling (1-4 lights) and with exactly 1 and 4 lights, with and without reflections
re-rendered from depth (a level road 1.65 m below a KITTI-like camera, and a wall at 30 m above
the horizon), the paper's sampling once more on the torch path (``DAYNIGHT_AUG_KERNELS=0``:
whole-frame grid_sample, kornia blur, whole-frame Eq. 4, what CUDA runs), against RandomSunFlare
with its defaults and with method="physics_based". BrightnessPeak runs on float32 (3, H, W)
tensors, Albumentations on HWC arrays, uint8 and float32 in [0, 1] (``_timing.float_feed``). The rows of a table are timed in turn
(``_timing.interleaved``), after every bank item's working copy is prepared; each table prints
the load average. The light-source bank is built (or loaded from the cache) before timing;
building it is timed on its own line.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time

import torch

from _timing import demo_inputs, float_feed, interleaved, load_average, print_table, set_threads, start

from daynight_aug import BrightnessPeak
from daynight_aug.flares import ProceduralBank
from daynight_aug.functional import cpu
from daynight_aug.functional.camera import default_intrinsics, flat_ground_depth

SIZES = [(256, 768), (375, 1242)]
TARGET = 1.0  # issue 21: BrightnessPeak, paper defaults, no depth, >= 1x RandomSunFlare(), one thread
PAPER = "daynight_aug BrightnessPeak paper (1-4 lights)"
SUNFLARE = "albumentations RandomSunFlare()"


def torch_path(fn):
    """``fn`` run with the CPU fast path switched off (``DAYNIGHT_AUG_KERNELS=0``)."""

    def run(image):
        os.environ[cpu.ENV_SWITCH] = "0"
        try:
            return fn(image)
        finally:
            del os.environ[cpu.ENV_SWITCH]

    return run


def fixed_count(transform: BrightnessPeak, count: int, generator: torch.Generator, **scene):
    """Sample params, force ``count`` lights (positions and depths drawn uniformly), apply."""

    def run(image):
        p = transform.sample_params(1, generator)
        forced = {
            "light_xy": torch.rand(1, count, 2, generator=generator),
            "light_mask": torch.ones(1, count, dtype=torch.bool),
            "light_depth_fraction": 1 - torch.rand(1, count, generator=generator),
            "light_intensity": torch.full((1, count), 3.0),
            "light_position": torch.zeros(1, count, 3),
        }
        p = dataclasses.replace(p, **forced)
        return transform.apply(image, p, **scene)

    return run


def road_scene(height: int, width: int) -> dict:
    """Metric depth of a level road 1.65 m below a KITTI-like camera, a wall at 30 m above it."""
    k = default_intrinsics(height, width)
    depth = flat_ground_depth(k, 1.65, 1, (height, width)).clamp(max=30.0)[0]
    return {"depth": depth, "intrinsics": k[0], "camera_height": None}


def main() -> None:
    def options(parser):
        parser.add_argument("--bank-size", type=int, default=512, help="light-source side in pixels")
        parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts to time")

    args, A = start(__doc__.splitlines()[0], options)
    set_threads(1)
    with tempfile.TemporaryDirectory() as cold:
        began = time.perf_counter()
        ProceduralBank(count=2, size=args.bank_size, cache_dir=cold, progress=False)
        per_item = (time.perf_counter() - began) / 2
    print(f"procedural bank: {per_item:.2f} s per {args.bank_size}px light source to render (1 thread), once, then cached")
    bank = ProceduralBank(size=args.bank_size)
    for h, w in SIZES:
        tensor, uint8 = demo_inputs(h, w)
        for threads in args.threads:
            set_threads(threads)
            g = torch.Generator().manual_seed(0)
            bp = BrightnessPeak(bank).prepare(tensor.device)  # every bank item loaded and resized before timing
            scene = road_scene(h, w)
            variants = {
                PAPER: lambda x: bp(x, generator=g),
                "daynight_aug BrightnessPeak 1 light": fixed_count(bp, 1, g),
                "daynight_aug BrightnessPeak 4 lights": fixed_count(bp, 4, g),
                "daynight_aug BrightnessPeak paper + reflections": lambda x: bp(x, generator=g, **scene),
                "daynight_aug BrightnessPeak 1 light + reflections": fixed_count(bp, 1, g, **scene),
                "daynight_aug BrightnessPeak 4 lights + reflections": fixed_count(bp, 4, g, **scene),
                "daynight_aug BrightnessPeak paper, torch path": torch_path(lambda x: bp(x, generator=g)),
            }
            fns = {n: (lambda f=f: f(tensor)) for n, f in variants.items()}
            float32 = float_feed(uint8)
            for name, t in [(SUNFLARE, A.RandomSunFlare(p=1.0)), ("albumentations RandomSunFlare(physics_based)", A.RandomSunFlare(p=1.0, method="physics_based"))]:
                fns[f"{name} uint8"] = lambda t=t: t(image=uint8)
                fns[f"{name} float32"] = lambda t=t: t(image=float32)
            rates = interleaved(fns, seconds=args.seconds * len(fns))
            reference = {f"SunFlare {feed}": rates[f"{SUNFLARE} {feed}"] for feed in ("uint8", "float32")}
            print_table(f"{w}x{h}, {threads} thread(s), {load_average()}", list(rates.items()), reference)
            if threads == 1:
                ratio = rates[PAPER] / max(reference.values())
                verdict = "met" if ratio >= TARGET else "not met"
                print(f"  target: paper, no depth >= {TARGET}x RandomSunFlare() (its faster feed), one thread: {ratio:.2f}x, {verdict}")


if __name__ == "__main__":
    main()
