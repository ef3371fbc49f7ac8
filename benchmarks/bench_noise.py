"""Throughput of ImagingNoise (P+TL) beside Albumentations' noise transforms, same run.

    python benchmarks/bench_noise.py [--seconds 1.0]

Prints images/second at 768x256 (the paper's training size) and 1242x375 (KITTI), with 1 and 2
threads, and the ratio of each row to Albumentations ShotNoise and ISONoise. ImagingNoise runs on
float32 (3, H, W) tensors, Albumentations on uint8 HWC arrays (what each is normally fed). The
input is the demo photo resized to each size (noise cost depends on brightness: dark pixels take
the exact Poisson path).
"""

from __future__ import annotations


import torch

from _timing import demo_inputs, images_per_second, print_table, set_threads, start

from daynight_aug import ImagingNoise

SIZES = [(256, 768), (375, 1242)]


def main() -> None:
    args, A = start(__doc__.splitlines()[0])
    for h, w in SIZES:
        tensor, uint8 = demo_inputs(h, w)
        for threads in (1, 2):
            set_threads(threads)
            ours = {
                "daynight_aug ImagingNoise P+TL (float32)": ImagingNoise(),
                "daynight_aug ImagingNoise P+TL+row+quant": ImagingNoise(row=True, quantize=True),
                "daynight_aug ImagingNoise P+TL unprocess ISP": ImagingNoise(isp="unprocess"),
            }
            theirs = {
                "albumentations ShotNoise (uint8)": A.ShotNoise(p=1.0),
                "albumentations ISONoise (uint8)": A.ISONoise(p=1.0),
                "albumentations GaussNoise (uint8)": A.GaussNoise(p=1.0),
            }
            g = torch.Generator().manual_seed(0)
            rows = [(n, images_per_second(lambda t=t: t(tensor, generator=g), min_seconds=args.seconds)) for n, t in ours.items()]
            rows += [(n, images_per_second(lambda t=t: t(image=uint8), min_seconds=args.seconds)) for n, t in theirs.items()]
            rates = dict(rows)
            reference = {"ShotNoise": rates["albumentations ShotNoise (uint8)"], "ISONoise": rates["albumentations ISONoise (uint8)"]}
            print_table(f"{w}x{h}, {threads} thread(s)", rows, reference)


if __name__ == "__main__":
    main()
