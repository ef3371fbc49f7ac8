"""Start-up cost of the fused CPU kernels: first call with an empty numba cache (JIT compile)
and with a warm one (load from disk), each in a fresh process.

    python benchmarks/bench_startup.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

CHILD = """
import time
start = time.perf_counter()
import torch
from daynight_aug import ImagingNoise
imported = time.perf_counter()
t = ImagingNoise(row=True, quantize=True)
x = torch.rand(1, 3, 256, 768)
t(x, generator=torch.Generator().manual_seed(0))
first = time.perf_counter()
t(x, generator=torch.Generator().manual_seed(0))
second = time.perf_counter()
print(f"import {imported - start:.2f} s, first call {first - imported:.2f} s, second call {1e3 * (second - first):.1f} ms")
"""


def main() -> None:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("empty numba cache (compiles)", "warm numba cache (loads)"):
            out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True)
            print(f"{label:32s} {out.stdout.strip()}")


if __name__ == "__main__":
    main()
