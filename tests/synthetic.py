"""Small synthetic inputs shared by the tests."""

import torch

from daynight_aug.flares import TensorBank


def blob_bank(n=3, size=64):
    """A TensorBank of radial blobs with a bright core, each of a different colour."""
    yy, xx = torch.meshgrid(torch.arange(size) + 0.5, torch.arange(size) + 0.5, indexing="ij")
    r = torch.hypot(xx - size / 2, yy - size / 2) / (size / 2)
    base = torch.clamp(1 - r, min=0) ** 2
    colours = torch.tensor([[1.0, 0.3, 0.05], [0.9, 0.9, 1.0], [0.6, 1.0, 0.4]])
    return TensorBank(torch.stack([base * colours[i % 3, :, None, None] for i in range(n)]))
