"""Datasets for the DataLoader worker tests, in an importable module: workers started with spawn
or forkserver unpickle the dataset, which needs its class importable by name."""

import numpy as np
import torch


def day_image(height=12, width=16):
    """A small (3, H, W) float day image in [0.2, 0.8]."""
    return torch.from_numpy(np.random.default_rng(0).random((3, height, width), dtype=np.float32) * 0.6 + 0.2)


class EveryTransform(torch.utils.data.Dataset):
    """Item ``i``: every public transform applied to one small day image.

    The core calls are keyed (``key=(0, i)``, or a generator seeded with ``i``), so they do not
    depend on the worker; the adapters draw from their own streams.
    """

    def __init__(self, pipeline, bpg, ing, albumentations_compose, torchvision_transform, size=4):
        self.pipeline, self.bpg, self.ing = pipeline, bpg, ing
        self.albumentations_compose, self.torchvision_transform = albumentations_compose, torchvision_transform
        self.size = size

    def __len__(self):
        return self.size

    def __getitem__(self, i):
        day = day_image()
        hwc = day.permute(1, 2, 0).numpy()
        return {
            "pipeline": self.pipeline(day, key=(0, i)),
            "bpg": self.bpg(day, generator=torch.Generator().manual_seed(i)),
            "ing": self.ing(day, generator=torch.Generator().manual_seed(i)),
            "albumentations": torch.from_numpy(self.albumentations_compose(image=hwc)["image"]),
            "torchvision": self.torchvision_transform(day),
        }


class SameImage(torch.utils.data.Dataset):
    """``size`` copies of one day image through ``night``, a callable on a (3, H, W) tensor."""

    def __init__(self, night, size=8):
        self.night, self.size = night, size

    def __len__(self):
        return self.size

    def __getitem__(self, i):
        return self.night(day_image())


class AlbumentationsNight:
    """An Albumentations pipeline as a callable on (3, H, W) tensors (for :class:`SameImage`)."""

    def __init__(self, compose):
        self.compose = compose

    def __call__(self, day):
        return torch.from_numpy(self.compose(image=day.permute(1, 2, 0).numpy())["image"])


class KeyedNoise(torch.utils.data.Dataset):
    """Item ``i``: ``ing`` on one day image with the record sampled from a generator seeded ``i``
    (the fused CPU noise kernel on CPU)."""

    def __init__(self, ing, size=4):
        self.ing, self.size = ing, size

    def __len__(self):
        return self.size

    def __getitem__(self, i):
        day = day_image(32, 48)[None]
        return self.ing.apply(day, self.ing.sample_params(1, torch.Generator().manual_seed(i)))[0]


class KeyedNight(torch.utils.data.Dataset):
    """Item ``i``: ``pipeline`` with reflections re-rendered from a level-road depth map, keyed
    ``(0, i)`` (on CPU: every fused kernel, the noise, Eq. 4, the light preparation, the ground fit
    and the reflections)."""

    def __init__(self, pipeline, size=4):
        from daynight_aug.functional.camera import default_intrinsics, flat_ground_depth

        self.pipeline, self.size = pipeline, size
        self.intrinsics = default_intrinsics(32, 48)
        depth = flat_ground_depth(self.intrinsics, 1.65, 1, (32, 48))
        self.depth = torch.where(torch.isfinite(depth), depth, torch.full((), 30.0)).clamp(max=30.0)

    def __len__(self):
        return self.size

    def __getitem__(self, i):
        day = day_image(32, 48)[None]
        return self.pipeline(day, key=(0, i), depth=self.depth, intrinsics=self.intrinsics, camera_height=None)[0]
