"""Start-up cost of the fused CPU kernels: first call with an empty numba cache (JIT compile)
and with a warm one (load from disk), each in a fresh process: ImagingNoise alone, then
DayToNight with both stages and reflections from depth (every kernel). The light-source bank is
read from its cache (render it once first, e.g. ``daynight-aug demo``).

    python benchmarks/bench_startup.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

CHILD = """
import sys, time
sys.path.insert(0, "benchmarks")
start = time.perf_counter()
import torch
from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from daynight_aug.flares import ProceduralBank
from bench_flares import road_scene
imported = time.perf_counter()
x = torch.rand(1, 3, 256, 768)
for name, call in (
    ("ImagingNoise", lambda t: t(x, generator=torch.Generator().manual_seed(0))),
    ("DayToNight + reflections", lambda t: t(x, generator=torch.Generator().manual_seed(0), **road_scene(256, 768))),
):
    t = ImagingNoise(row=True, quantize=True) if name == "ImagingNoise" else DayToNight(BrightnessPeak(ProceduralBank()), ImagingNoise(), 1.0, 1.0)
    began = time.perf_counter()
    call(t)
    first = time.perf_counter()
    call(t)
    second = time.perf_counter()
    print(f"{name}: first call {first - began:.2f} s, second call {1e3 * (second - first):.1f} ms")
print(f"import {imported - start:.2f} s")
"""


def main() -> None:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("empty numba cache (compiles)", "warm numba cache (loads)"):
            out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True)
            for line in out.stdout.strip().splitlines():
                print(f"{label:32s} {line}")


if __name__ == "__main__":
    main()
