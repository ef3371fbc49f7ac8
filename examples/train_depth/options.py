"""Every knob of the trainer, with the paper's defaults (appendix "Training detail")."""

from __future__ import annotations

import argparse
import dataclasses

DATA = ("synthetic", "kitti", "folder", "stereo")


@dataclasses.dataclass
class Options:
    data: str = "synthetic"
    root: str | None = None  # kitti / folder
    split: str | None = None  # kitti: a Monodepth2-format split file (Eigen–Zhou train_files.txt)
    out: str = "runs/depth"
    height: int | None = None  # default: 256 (32 synthetic, 128 stereo)
    width: int | None = None  # default: 768 (96 synthetic, 192 stereo)
    steps: int = 40_000
    batch_size: int | None = None  # default: 12 (paper); 4 synthetic
    lr: float = 1e-4
    lr_pretrained: float = 5e-5  # the encoder's, when --weights loads a pretrained one
    lr_decay: float = 0.9  # exponential, per epoch
    weights: str | None = None  # local torchvision resnet18 state dict; nothing is downloaded
    icn: bool = True
    automask: bool = True
    augment: bool = True  # Monodepth2's flips and colour jitter (augment.py)
    min_depth: float = 0.1
    max_depth: float = 100.0
    preset: str = "paper"  # DayToNight.preset
    compensation: bool = True
    compensation_start: int | None = None  # default: half of --steps (paper: step 20,000 of 40,000)
    compensation_ramp: int = 0
    camera_height: float = 1.65
    seed: int = 0
    num_workers: int = 0
    frames: int = 50  # synthetic: frames rendered
    cpu: bool = False
    progress: bool = True
    resume: str | None = None  # a last.pt to continue from (weights, optimizer, scheduler, step)

    def resolved_size(self) -> tuple[int, int]:
        """``(H, W)``: the given size or the data's default."""
        default = {"synthetic": (32, 96), "stereo": (128, 192)}.get(self.data, (256, 768))
        return (self.height or default[0], self.width or default[1])

    def resolved_compensation_start(self) -> int:
        """The given start step, or half of ``steps``: the paper's 20,000 of 40,000, and a
        quick run (``--steps 40``) that compensates its second half."""
        return self.steps // 2 if self.compensation_start is None else self.compensation_start

    def resolved_batch_size(self) -> int:
        """The given batch size, or 12 (paper; 4 on the small synthetic and stereo data)."""
        return self.batch_size or (4 if self.data in ("synthetic", "stereo") else 12)


def parse(argv=None) -> Options:
    """Options from the command line: ``--steps 40`` sets ``steps``, ``--no-icn`` turns the ICN off."""
    parser = argparse.ArgumentParser(description="Self-supervised depth with day-to-night compensation (example)")
    for field in dataclasses.fields(Options):
        flag = "--" + field.name.replace("_", "-")
        if field.type == "bool" or isinstance(field.default, bool):
            parser.add_argument(flag, dest=field.name, action=argparse.BooleanOptionalAction, default=field.default)
        else:
            kind = {"int": int, "float": float}.get(str(field.type).split(" ")[0], str)
            parser.add_argument(flag, dest=field.name, type=kind, default=field.default,
                                choices=DATA if field.name == "data" else None)
    return Options(**vars(parser.parse_args(argv)))
