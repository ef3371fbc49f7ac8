"""Light-source banks: the images BPG composites onto a day image to make street lights.

A bank is anything with ``len(bank)`` and ``bank[i] -> torch.Tensor`` of shape ``(3, S, S)``,
float32, **linear light** (``>= 0``, a bright core near 1). An 8-bit (sRGB-like encoded)
light-source image ``E`` in [0, 1] corresponds to ``L = E ** 2.2``; compositing re-encodes.

- :class:`Flare7KBank` reads Flare7K / Flare7K++ folders when the user has them.
- :class:`ProceduralBank` renders a seeded wave-optics bank once and caches it on disk.
- :class:`TensorBank` wraps tensors already in memory.
- ``bank.describe()`` / :func:`from_description` rebuild a bank elsewhere (workers, replay).
"""

from .base import LightSourceBank, from_description
from .flare7k import Flare7KBank
from .memory import TensorBank
from .procedural import ProceduralBank, default_cache_dir

__all__ = [
    "Flare7KBank",
    "LightSourceBank",
    "ProceduralBank",
    "TensorBank",
    "default_cache_dir",
    "from_description",
]
