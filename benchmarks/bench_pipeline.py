"""Throughput of DayToNight beside the Albumentations chain a user would pick instead, same run.

    python benchmarks/bench_pipeline.py [--seconds 1.0]

DayToNight is the paper preset forced to apply both stages (probabilities 1), with reflections
re-rendered from depth (a level road 1.65 m below a KITTI-like camera), on float32 (3, H, W)
tensors and on uint8 HWC arrays through the Albumentations adapter. The chain is
Compose([RandomSunFlare(p=1), ISONoise(p=1), RandomBrightnessContrast(p=1)]) on uint8.
Sizes 768x256 and 1242x375, 1 and 2 threads. On a machine with CUDA, also a batch of
12x3x256x768 on the GPU (milliseconds per batch).
"""

from __future__ import annotations

import time

import torch

from _timing import demo_inputs, images_per_second, print_table, set_threads, start
from bench_flares import road_scene

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from daynight_aug.flares import ProceduralBank

SIZES = [(256, 768), (375, 1242)]


def both_stages(bank) -> DayToNight:
    return DayToNight(BrightnessPeak(bank), ImagingNoise(), 1.0, 1.0, seed=0)


def gpu_batch(bank, seconds: float) -> None:
    device = torch.device("cuda")
    pipeline = both_stages(bank)
    images = torch.rand(12, 3, 256, 768, device=device)
    scene = road_scene(256, 768)
    depth = scene["depth"][None].expand(12, 1, 256, 768).to(device)
    k = scene["intrinsics"].to(device)
    g = torch.Generator().manual_seed(0)
    run = lambda: pipeline(images, generator=g, depth=depth, intrinsics=k, camera_height=None)
    run()
    torch.cuda.synchronize()
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        run()
        calls += 1
    torch.cuda.synchronize()
    ms = (time.perf_counter() - start) / calls * 1e3
    print(f"\nCUDA {torch.cuda.get_device_name()}: batch 12x3x256x768, both stages + reflections: {ms:.2f} ms per batch")


def main() -> None:
    args, A = start(__doc__.splitlines()[0])
    from daynight_aug.integrations.albumentations import DayToNight as AlbuDayToNight

    bank = ProceduralBank()
    chain = A.Compose([A.RandomSunFlare(p=1.0), A.ISONoise(p=1.0), A.RandomBrightnessContrast(p=1.0)])
    for h, w in SIZES:
        tensor, uint8 = demo_inputs(h, w)
        scene = road_scene(h, w)
        for threads in (1, 2):
            set_threads(threads)
            pipeline = both_stages(bank)
            g = torch.Generator().manual_seed(0)
            albu = A.Compose([AlbuDayToNight(pipeline, p=1.0)], seed=0)
            rows = [
                ("daynight_aug DayToNight (float32 tensor)", images_per_second(lambda: pipeline(tensor, generator=g, **scene), min_seconds=args.seconds)),
                ("daynight_aug DayToNight, no depth (float32)", images_per_second(lambda: pipeline(tensor, generator=g), min_seconds=args.seconds)),
                ("daynight_aug DayToNight via Albumentations (uint8)", images_per_second(lambda: albu(image=uint8), min_seconds=args.seconds)),
                ("albumentations SunFlare+ISONoise+BrightContrast", images_per_second(lambda: chain(image=uint8), min_seconds=args.seconds)),
            ]
            print_table(f"{w}x{h}, {threads} thread(s)", rows, {"chain": rows[-1][1]})
    if torch.cuda.is_available():
        gpu_batch(bank, args.seconds)
    else:
        print("\nno CUDA device: GPU batch not measured")


if __name__ == "__main__":
    main()
