"""Throughput of DayToNight beside the Albumentations chain a user would pick instead, interleaved.

    python benchmarks/bench_pipeline.py [--seconds 1.0] [--threads 1 2]

DayToNight is forced to apply both stages (probabilities 1) with the default BrightnessPeak and
ImagingNoise, with reflections re-rendered from depth (a level road 1.65 m below a KITTI-like
camera, ``bench_flares.road_scene``) and without depth, on float32 (3, H, W) tensors and on
uint8 HWC arrays through the Albumentations adapter. The chain is
Compose([RandomSunFlare(p=1), ISONoise(p=1), RandomBrightnessContrast(p=1)]) fed uint8 and fed
float32 in [0, 1] (``_timing.float_feed``); the target compares with the faster feed. "torch
path" is the same DayToNight with the fused CPU kernels switched off (``DAYNIGHT_AUG_KERNELS=0``,
what CUDA and the fallback run). Rows are timed in turn after every bank item is prepared and
each row has run once (``_timing.interleaved``); each table prints the load average, the ratios
to the chain on each feed and the issue-21 target (>= 1x the chain's faster feed, one thread), then the aten ops and
full-image passes of one call (``_timing.passes_per_call``). Sizes 768x256 and 1242x375. On a
machine with CUDA, also a batch of 12x3x256x768 on the GPU (milliseconds per batch; target < 2 ms).
"""

from __future__ import annotations

import os
import time

import torch

from _timing import demo_inputs, float_feed, interleaved, load_average, passes_per_call, print_table, set_threads, start
from bench_flares import road_scene

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from daynight_aug.flares import ProceduralBank
from daynight_aug.functional import cpu

SIZES = [(256, 768), (375, 1242)]
TARGET = "target (issue 21): DayToNight with reflections >= 1x the chain (its faster feed), one thread"


def both_stages(bank) -> DayToNight:
    return DayToNight(BrightnessPeak(bank), ImagingNoise(), 1.0, 1.0, seed=0)


def kernels_off(fn):
    """``fn`` run with the fused CPU kernels switched off (the torch path)."""

    def run():
        os.environ[cpu.ENV_SWITCH] = "0"
        try:
            return fn()
        finally:
            os.environ.pop(cpu.ENV_SWITCH)

    return run


def gpu_batch(bank, seconds: float) -> None:
    device = torch.device("cuda")
    pipeline = both_stages(bank).prepare(device)
    images = torch.rand(12, 3, 256, 768, device=device)
    scene = road_scene(256, 768)
    depth = scene["depth"][None].expand(12, 1, 256, 768).to(device)
    k = scene["intrinsics"].to(device)
    g = torch.Generator().manual_seed(0)
    run = lambda: pipeline(images, generator=g, depth=depth, intrinsics=k, camera_height=None)
    run()
    torch.cuda.synchronize()
    calls, began = 0, time.perf_counter()
    while time.perf_counter() - began < seconds:
        run()
        calls += 1
    torch.cuda.synchronize()
    ms = (time.perf_counter() - began) / calls * 1e3
    print(f"\nCUDA {torch.cuda.get_device_name()}: batch 12x3x256x768, both stages + reflections: {ms:.2f} ms per batch (target < 2 ms)")


def main() -> None:
    args, A = start(__doc__.splitlines()[0], lambda p: p.add_argument("--threads", type=int, nargs="+", default=[1, 2]))
    from daynight_aug.integrations.albumentations import DayToNight as AlbuDayToNight

    print(TARGET)
    bank = ProceduralBank()
    for _ in bank:  # load every item once: the first use of an item is not what a loop pays
        pass
    chain = A.Compose([A.RandomSunFlare(p=1.0), A.ISONoise(p=1.0), A.RandomBrightnessContrast(p=1.0)])
    for h, w in SIZES:
        tensor, uint8 = demo_inputs(h, w)
        float32 = float_feed(uint8)
        scene = road_scene(h, w)
        for threads in args.threads:
            set_threads(threads)
            pipeline = both_stages(bank).prepare()  # every bank item's working copy, before timing
            g = torch.Generator().manual_seed(0)
            albu = A.Compose([AlbuDayToNight(pipeline, p=1.0)], seed=0)
            with_depth = lambda: pipeline(tensor, generator=g, **scene)
            rows = {
                "daynight_aug DayToNight + reflections": with_depth,
                "daynight_aug DayToNight + refl., torch path": kernels_off(with_depth),
                "daynight_aug DayToNight, no depth": lambda: pipeline(tensor, generator=g),
                "daynight_aug DayToNight via Albumentations": lambda: albu(image=uint8),
                "albumentations SunFlare+ISONoise+BrightContr uint8": lambda: chain(image=uint8),
                "albumentations SunFlare+ISONoise+BrightContr float32": lambda: chain(image=float32),
            }
            rates = interleaved(rows, args.seconds)
            reference = {f"chain {feed}": rates[f"albumentations SunFlare+ISONoise+BrightContr {feed}"] for feed in ("uint8", "float32")}
            print_table(f"{w}x{h}, {threads} thread(s), {load_average()}", list(rates.items()), reference)
            if threads == args.threads[0]:
                for name in ("daynight_aug DayToNight + reflections", "daynight_aug DayToNight + refl., torch path"):
                    ops, passes = passes_per_call(rows[name], h * w)
                    print(f"  {name}: {ops} aten ops, {passes} of them full-image passes per call")
    if torch.cuda.is_available():
        gpu_batch(bank, args.seconds)
    else:
        print("\nno CUDA device: GPU batch not measured")


if __name__ == "__main__":
    main()
