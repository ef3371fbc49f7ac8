"""Monodepth2's training augmentation, drawn per sample from its key ``(epoch, index)``.

The paper (appendix "Training detail") uses the augmentation of Monodepth2: each sample is
flipped left-right with probability 0.5 (every frame of it together, with its camera), and with
probability 0.5 its network inputs get a colour jitter (brightness, contrast and saturation
factors in [0.8, 1.2], a hue shift in [-0.1, 0.1] turns, in a random order; one draw for all the
frames of a sample). The jittered frames feed the depth and pose networks; the photometric loss
and the ICN see the frames without jitter (flipped or not). The draws come from
``daynight_aug.sample_seed(seed, epoch, index)``, so they do not depend on the batch or the
DataLoader workers.
"""

from __future__ import annotations

import torch
from torchvision.transforms.v2 import functional as TF

from daynight_aug import sample_seed

FLIP_PROBABILITY = 0.5
JITTER_PROBABILITY = 0.5
BRIGHTNESS = CONTRAST = SATURATION = 0.2  # factors in [1 - x, 1 + x]
HUE = 0.1  # shift in [-x, x] turns
_MIRROR = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0]))  # x -> -x in the camera frame
_IMAGES = ("target", "sources", "depth")


def draws(seed: int, epoch: int, index: int) -> dict:
    """One sample's augmentation: ``flip`` (bool) and ``jitter`` (None, or the factors
    ``brightness``, ``contrast``, ``saturation``, ``hue`` and the ``order`` they apply in)."""
    g = torch.Generator().manual_seed(sample_seed(seed, epoch, index))
    u = torch.rand(6, generator=g, dtype=torch.float64).tolist()
    order = torch.randperm(4, generator=g).tolist()
    jitter = None
    if u[1] < JITTER_PROBABILITY:
        jitter = {
            "brightness": 1 - BRIGHTNESS + 2 * BRIGHTNESS * u[2],
            "contrast": 1 - CONTRAST + 2 * CONTRAST * u[3],
            "saturation": 1 - SATURATION + 2 * SATURATION * u[4],
            "hue": -HUE + 2 * HUE * u[5],
            "order": order,
        }
    return {"flip": u[0] < FLIP_PROBABILITY, "jitter": jitter}


def flip_camera(k: torch.Tensor, width: int) -> torch.Tensor:
    """``(..., 3, 3)`` intrinsics of the mirrored image: ``cx -> W - 1 - cx`` (pixel centres at
    integer coordinates)."""
    k = k.clone()
    k[..., 0, 2] = width - 1 - k[..., 0, 2]
    return k


def flip_sample(sample: dict) -> dict:
    """One sample (unbatched: ``target (3, H, W)``, ``sources (S, 3, H, W)``, ``K (3, 3)``,
    ``depth``; stereo ``pose (S, 4, 4)`` and ``K_source (S, 3, 3)``) mirrored left-right. A
    mirrored scene seen by the mirrored camera: a pose ``T`` becomes ``M T M``, ``M = diag(-1, 1, 1, 1)``."""
    width = sample["target"].shape[-1]
    out = dict(sample)
    for key in _IMAGES:
        if key in sample:
            out[key] = sample[key].flip(-1)
    out["K"] = flip_camera(sample["K"], width)
    if "K_source" in sample:
        out["K_source"] = flip_camera(sample["K_source"], width)
    if "pose" in sample:
        mirror = _MIRROR.to(sample["pose"])
        out["pose"] = mirror @ sample["pose"] @ mirror
    return out


def colour_jitter(frames: torch.Tensor, jitter: dict) -> torch.Tensor:
    """``frames (..., 3, H, W)`` in [0, 1] with one sample's jitter (:func:`draws`)."""
    ops = (
        lambda x: TF.adjust_brightness(x, jitter["brightness"]),
        lambda x: TF.adjust_contrast(x, jitter["contrast"]),
        lambda x: TF.adjust_saturation(x, jitter["saturation"]),
        lambda x: TF.adjust_hue(x, jitter["hue"]),
    )
    for i in jitter["order"]:
        frames = ops[i](frames)
    return frames.clamp(0, 1)


def augment_batch(batch: dict, seed: int, epoch: int) -> tuple[dict, torch.Tensor, torch.Tensor]:
    """``(batch, target_in, sources_in)``: the batch with its flipped samples mirrored, and the
    networks' inputs (the target and sources with each sample's jitter, where it has one)."""
    samples = [{k: v[i] for k, v in batch.items()} for i in range(batch["target"].shape[0])]
    targets, sources = [], []
    for i, sample in enumerate(samples):
        drawn = draws(seed, epoch, int(sample["index"]))
        if drawn["flip"]:
            samples[i] = sample = flip_sample(sample)
        target, source = sample["target"], sample["sources"]
        if drawn["jitter"] is not None:
            target, source = colour_jitter(target, drawn["jitter"]), colour_jitter(source, drawn["jitter"])
        targets.append(target)
        sources.append(source)
    flipped = {k: torch.stack([s[k] for s in samples]) for k in batch}
    return flipped, torch.stack(targets), torch.stack(sources)
