"""Throughput of ImagingNoise beside Albumentations' noise transforms, interleaved in one run.

    python benchmarks/bench_noise.py [--seconds 1.0] [--threads 1 2]

Prints images/second at 768x256 (the paper's training size) and 1242x375 (KITTI), at 1 and 2
threads, the ratio of each row to Albumentations ShotNoise and ISONoise fed uint8 and fed
float32 (four reference columns: their speeds differ by feed), and the load average
(the machine may be shared). Rows are timed in turn (``_timing.interleaved``) after a warm-up call
each (tables, numba JIT). ImagingNoise runs on float32 (3, H, W) tensors, Albumentations on HWC
arrays, uint8 and float32 in [0, 1] (``_timing.float_feed``); "torch path" is the same ImagingNoise with the fused CPU
kernel switched off (``DAYNIGHT_AUG_KERNELS=0``). The input is the demo photo resized to each size
(noise cost depends on brightness: dark pixels take the exact Poisson path). Each size's first
table is followed by the aten ops and full-image passes of one call (``_timing.passes_per_call``;
the fused kernel itself is one pass that torch does not see).
"""

from __future__ import annotations

import os

import torch

from _timing import demo_inputs, float_feed, interleaved, load_average, passes_per_call, print_table, set_threads, start

from daynight_aug import ImagingNoise
from daynight_aug.functional import cpu

SIZES = [(256, 768), (375, 1242)]
TARGETS = "targets (issue 21): P+TL >= 4x ShotNoise and >= 1.5x ISONoise, for both feeds"


def torch_path(transform, image, generator):
    os.environ[cpu.ENV_SWITCH] = "0"
    try:
        return transform(image, generator=generator)
    finally:
        os.environ.pop(cpu.ENV_SWITCH)


def main() -> None:
    args, A = start(__doc__.splitlines()[0], lambda p: p.add_argument("--threads", type=int, nargs="+", default=[1, 2]))
    print(TARGETS)
    for h, w in SIZES:
        tensor, uint8 = demo_inputs(h, w)
        float32 = float_feed(uint8)
        for threads in args.threads:
            set_threads(threads)
            g = torch.Generator().manual_seed(0)
            p_tl, full, unprocess = ImagingNoise(), ImagingNoise(row=True, quantize=True), ImagingNoise(isp="unprocess")
            shot, iso, gauss = A.ShotNoise(p=1.0), A.ISONoise(p=1.0), A.GaussNoise(p=1.0)
            rates = interleaved({
                "daynight_aug ImagingNoise P+TL (float32)": lambda: p_tl(tensor, generator=g),
                "daynight_aug ImagingNoise P+TL+row+quant": lambda: full(tensor, generator=g),
                "daynight_aug ImagingNoise P+TL unprocess ISP": lambda: unprocess(tensor, generator=g),
                "daynight_aug ImagingNoise P+TL, torch path": lambda: torch_path(p_tl, tensor, g),
                "albumentations ShotNoise (uint8)": lambda: shot(image=uint8),
                "albumentations ISONoise (uint8)": lambda: iso(image=uint8),
                "albumentations GaussNoise (uint8)": lambda: gauss(image=uint8),
                "albumentations ShotNoise (float32)": lambda: shot(image=float32),
                "albumentations ISONoise (float32)": lambda: iso(image=float32),
                "albumentations GaussNoise (float32)": lambda: gauss(image=float32),
            }, args.seconds)
            reference = {f"{name} {feed}": rates[f"albumentations {name} ({feed})"] for feed in ("uint8", "float32") for name in ("ShotNoise", "ISONoise")}
            print_table(f"{w}x{h}, {threads} thread(s), {load_average()}", list(rates.items()), reference)
            if threads == args.threads[0]:
                for name, fn in (("fused kernel", lambda: p_tl(tensor, generator=g)), ("torch path", lambda: torch_path(p_tl, tensor, g))):
                    ops, passes = passes_per_call(fn, h * w)
                    print(f"  ImagingNoise P+TL, {name}: {ops} aten ops, {passes} of them full-image passes per call")


if __name__ == "__main__":
    main()
