"""Cost of the kornia module beside the core pipeline on the same batch, interleaved.

    python benchmarks/bench_kornia.py [--seconds 2.0] [--batch 4]

A ``(B, 3, 256, 768)`` batch (the demo photo) with both stages forced on (probabilities 1),
no depth: the core ``DayToNight`` with keys, ``integrations.kornia.DayToNight`` drawing from
the global generator and with keys, and inside ``AugmentationSequential`` after a flip with a
mask. Also the per-sample record draws (``sample_params_for_keys``), which every keyed call
pays on the host. Rows are timed in turn after a warm-up (``_timing.interleaved``), as batches
per second times ``B`` (images/s). On CUDA, the same rows on the GPU.
"""

from __future__ import annotations

import kornia.augmentation as K
import torch

from _timing import demo_inputs, interleaved, load_average, print_table, set_threads, start

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from daynight_aug.flares import ProceduralBank
from daynight_aug.integrations.kornia import DayToNight as KorniaDayToNight


def rows(bank, batch: int, device) -> dict:
    pipeline = DayToNight(BrightnessPeak(bank), ImagingNoise(), 1.0, 1.0, seed=0).prepare(device)
    module = KorniaDayToNight(pipeline)
    sequential = K.AugmentationSequential(K.RandomHorizontalFlip(), module, data_keys=["input", "mask"])
    images = demo_inputs(256, 768)[0][None].expand(batch, -1, -1, -1).contiguous().to(device)
    masks = torch.zeros(batch, 1, 256, 768, device=device)
    keys = torch.stack([torch.zeros(batch, dtype=torch.int64), torch.arange(batch)], dim=1)
    return {
        "core DayToNight, keys": lambda: pipeline(images, key=keys),
        "kornia module, global generator": lambda: module(images),
        "kornia module, keys": lambda: module(images, key=keys),
        "AugmentationSequential(flip, module), mask": lambda: sequential(images, masks),
        "record draws only (sample_params_for_keys)": lambda: pipeline.sample_params_for_keys(keys),
    }


def main() -> None:
    args, _ = start(__doc__.splitlines()[0], lambda p: p.add_argument("--batch", type=int, default=4))
    set_threads(1)
    bank = ProceduralBank()
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    for device in devices:
        timed = rows(bank, args.batch, device)
        if device.type == "cuda":
            timed = {name: _synchronised(fn) for name, fn in timed.items()}
        rates = {name: rate * args.batch for name, rate in interleaved(timed, args.seconds).items()}
        core = rates["core DayToNight, keys"]
        print_table(f"{device}, batch {args.batch}x3x256x768, 1 thread, {load_average()}", list(rates.items()), {"core": core})


def _synchronised(fn):
    def run():
        fn()
        torch.cuda.synchronize()

    return run


if __name__ == "__main__":
    main()
