"""The GPU checks of issue 9 as one prepared script, for a machine with CUDA.

    python benchmarks/gpu_check.py [--seconds 2]

1. The CUDA tests (every test that is skipped without CUDA), through pytest.
2. DayToNight, both stages and reflections from depth, on a 12x3x256x768 batch: milliseconds per
   batch (target < 2 ms on an H100), after a warm-up.
3. Host syncs per call: ``torch.cuda.set_sync_debug_mode("warn")`` around one call, each sync
   site printed as file:line (target: none in the hot path, validation included).

Without CUDA it says so and exits with status 2.
"""

from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import time
import warnings

import torch

from bench_flares import road_scene

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from daynight_aug.flares import ProceduralBank

CUDA_TESTS = "cuda or CUDA or gpu"


def batch_inputs(device):
    scene = road_scene(256, 768)
    images = torch.rand(12, 3, 256, 768, generator=torch.Generator().manual_seed(0)).to(device)
    depth = scene["depth"][None].expand(12, 1, 256, 768).contiguous().to(device)
    return images, {"depth": depth, "intrinsics": scene["intrinsics"].to(device), "camera_height": None}


def time_batch(pipeline, images, aux, seconds: float) -> float:
    g = torch.Generator().manual_seed(0)
    for _ in range(3):
        pipeline(images, generator=g, **aux)
    torch.cuda.synchronize()
    calls, began = 0, time.perf_counter()
    while time.perf_counter() - began < seconds:
        pipeline(images, generator=g, **aux)
        calls += 1
    torch.cuda.synchronize()
    return (time.perf_counter() - began) / calls * 1e3


def sync_sites(pipeline, images, aux) -> collections.Counter:
    """file:line (the Python line that made torch wait for the GPU) of every host sync in one call."""
    g = torch.Generator().manual_seed(1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            pipeline(images, generator=g, **aux)
        finally:
            torch.cuda.set_sync_debug_mode("default")
    return collections.Counter(f"{w.filename.split('src/')[-1]}:{w.lineno}" for w in caught if "synchroniz" in str(w.message))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    if not torch.cuda.is_available():
        print("no CUDA device: nothing measured")
        sys.exit(2)
    print(f"device: {torch.cuda.get_device_name()}, torch {torch.__version__}")
    tests = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", CUDA_TESTS, "tests"])
    print(f"CUDA tests: exit status {tests.returncode}")
    device = torch.device("cuda")
    pipeline = DayToNight(BrightnessPeak(ProceduralBank()), ImagingNoise(), 1.0, 1.0, seed=0).prepare(device)
    images, aux = batch_inputs(device)
    ms = time_batch(pipeline, images, aux, args.seconds)
    print(f"DayToNight, both stages + reflections, 12x3x256x768: {ms:.2f} ms per batch (target < 2 ms)")
    sites = sync_sites(pipeline, images, aux)
    print(f"host syncs in one call: {sum(sites.values())}")
    for site, count in sites.most_common():
        print(f"  {count:4d}  {site}")


if __name__ == "__main__":
    main()
