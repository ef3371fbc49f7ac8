"""The unprocessing ISP's record and sampler (Brooks et al. 2019, Sec. 3): per-sample colour
matrices and white-balance and brightness gains, drawn with the portable samplers of
:mod:`daynight_aug.sampling`. The ops that use them are in :mod:`daynight_aug.functional.unprocess`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .._checks import check_tensor
from ..functional import unprocess
from ..functional.unprocess import SRGB_TO_XYZ_D65, XYZ_TO_CAM_MATRICES
from ..params import Params
from ..sampling import normal, uniform, unit_uniform

__all__ = ["BLUE_GAIN_RANGE", "BRIGHTNESS_NORMAL_CLAMP", "RED_GAIN_RANGE", "UnprocessParams", "random_rgb_to_cam", "sample_unprocess_params"]

#: Sampling ranges (Brooks et al. 2019, Sec. 3 "White Balance" and "Digital Gain").
RED_GAIN_RANGE = (1.9, 2.4)
BLUE_GAIN_RANGE = (1.5, 1.9)
BRIGHTNESS_NORMAL_MEAN = 0.8
BRIGHTNESS_NORMAL_STD = 0.1
#: The normal draw whose reciprocal is the brightness gain is clamped to this range so the gain
#: stays finite and positive (0.3 and 1.5 are 5 and 7 standard deviations from the mean: the clamp
#: changes the distribution by less than 3e-7 of its mass). Gains therefore lie in [1/1.5, 1/0.3].
BRIGHTNESS_NORMAL_CLAMP = (0.3, 1.5)


@dataclass(frozen=True, eq=False)
class UnprocessParams(Params):
    """Per-sample parameters of the unprocessing pipeline (Brooks et al. 2019, Sec. 3).

    Attributes
    ----------
    rgb_to_cam : torch.Tensor
        ``(B, 3, 3)``, linear sRGB -> camera-linear colour matrix, each row summing to 1 (so white
        maps to white). Its inverse ``cam_to_rgb`` is the camera's colour-correction matrix.
    red_gain : torch.Tensor
        ``(B,)``, white-balance gain of the red channel (forward ISP multiplies red by it).
    blue_gain : torch.Tensor
        ``(B,)``, white-balance gain of the blue channel.
    brightness_gain : torch.Tensor
        ``(B,)``, overall digital gain of the forward ISP (Brooks: ``1 / N(0.8, 0.1)``); the
        inverse ISP divides the linear image by it.

    The dataclass is frozen and compares by identity (``eq=False``: tensors have no boolean
    equality). ``to_dict()`` / ``from_dict()`` (from :class:`~daynight_aug.params.Params`) give
    JSON-safe nested lists for logging and replay.
    """

    rgb_to_cam: torch.Tensor
    red_gain: torch.Tensor
    blue_gain: torch.Tensor
    brightness_gain: torch.Tensor

    def __post_init__(self) -> None:
        check_tensor(self.rgb_to_cam, "rgb_to_cam")
        if self.rgb_to_cam.ndim != 3 or self.rgb_to_cam.shape[1:] != (3, 3):
            raise ValueError(
                f"rgb_to_cam: expected shape (B, 3, 3), got {tuple(self.rgb_to_cam.shape)}"
            )
        batch = self.rgb_to_cam.shape[0]
        for name in ("red_gain", "blue_gain", "brightness_gain"):
            unprocess.check_gain(getattr(self, name), name, batch)

    @property
    def cam_to_rgb(self) -> torch.Tensor:
        """``(B, 3, 3)`` camera-linear -> linear sRGB matrix, ``inverse(rgb_to_cam)``.

        Inverted in float64 (where the device supports it) and returned in ``rgb_to_cam``'s dtype.
        Rows sum to 1, like ``rgb_to_cam``'s, since ``M 1 = 1`` implies ``M^-1 1 = 1``.
        """
        return unprocess.cam_to_rgb(self.rgb_to_cam)

    @property
    def batch_size(self) -> int:
        """The leading batch dimension ``B``."""
        return self.rgb_to_cam.shape[0]


def random_rgb_to_cam(batch_size: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Random linear-sRGB -> camera-linear matrices: ``(B, 3, 3)`` float32, generator's device.

    Brooks et al. 2019, Sec. 3 "Color Correction": ``xyz_to_cam = sum_k w_k M_k`` over the four
    reference matrices with weights ``w ~ U(0, 1)^4`` normalised to sum 1, then
    ``rgb_to_cam = xyz_to_cam @ SRGB_TO_XYZ_D65`` with each row divided by its sum (white -> white).
    """
    batch_size = _check_batch_size(batch_size)
    generator = _generator(generator)
    dev = generator.device
    # float64 sums and products in a fixed order (no BLAS, no FMA): the same bits on every CPU
    weights = unit_uniform((batch_size, 4), generator)
    weights = weights / (((weights[:, 0] + weights[:, 1]) + weights[:, 2]) + weights[:, 3])[:, None]
    mats, srgb_to_xyz = np.array(XYZ_TO_CAM_MATRICES), np.array(SRGB_TO_XYZ_D65)
    xyz_to_cam = sum(weights[:, k, None, None] * mats[k] for k in range(4))
    rgb_to_cam = sum(xyz_to_cam[:, :, j, None] * srgb_to_xyz[j] for j in range(3))
    rgb_to_cam = rgb_to_cam / ((rgb_to_cam[..., 0] + rgb_to_cam[..., 1]) + rgb_to_cam[..., 2])[..., None]
    return torch.from_numpy(rgb_to_cam).float().to(dev)


def _check_batch_size(batch_size) -> int:
    if isinstance(batch_size, bool) or not isinstance(batch_size, int):
        raise TypeError(f"batch_size: expected an int, got {type(batch_size).__name__}")
    if batch_size < 1:
        raise ValueError(f"batch_size: expected an int >= 1, got {batch_size}")
    return batch_size


def _generator(generator) -> torch.Generator:
    if generator is None:
        g = torch.Generator()
        g.seed()  # fresh non-deterministic seed for this generator only; global RNG untouched
        return g
    if not isinstance(generator, torch.Generator):
        raise TypeError(
            f"generator: expected a torch.Generator or None, got {type(generator).__name__}"
        )
    return generator


def sample_unprocess_params(
    batch_size: int, generator: torch.Generator | None = None, device="cpu"
) -> UnprocessParams:
    """Sample ``UnprocessParams`` for ``batch_size`` images (Brooks et al. 2019, Sec. 3).

    - ``rgb_to_cam``: ``random_rgb_to_cam`` (random convex mix of the four XYZ->cam matrices times
      sRGB->XYZ (D65), rows normalised to sum 1).
    - ``red_gain ~ U(1.9, 2.4)``, ``blue_gain ~ U(1.5, 1.9)`` ("White Balance").
    - ``brightness_gain = 1 / n`` with ``n ~ N(0.8, 0.1)`` clamped to ``[0.3, 1.5]``
      (``BRIGHTNESS_NORMAL_CLAMP``, keeps the gain finite and positive) ("Digital Gain").

    Randomness comes only from ``generator`` (a ``torch.Generator``; draws happen on its device,
    then move to ``device``, so a seed gives the same numbers whatever ``device`` is, and on every
    CPU: :mod:`daynight_aug.sampling`). With ``generator=None`` a private generator with a fresh
    random seed is used (never the global RNG).
    Draw order is fixed: CCM weights ``(B, 4)``, red ``(B,)``, blue ``(B,)``, normal ``(B,)``.

    Returns float32 tensors on ``device``: ``rgb_to_cam (B, 3, 3)``, gains ``(B,)``.
    """
    batch_size = _check_batch_size(batch_size)
    generator = _generator(generator)
    rgb_to_cam = random_rgb_to_cam(batch_size, generator).cpu()
    red = uniform(RED_GAIN_RANGE, batch_size, generator)
    blue = uniform(BLUE_GAIN_RANGE, batch_size, generator)
    n = normal(batch_size, generator, BRIGHTNESS_NORMAL_MEAN, BRIGHTNESS_NORMAL_STD, torch.float64)
    brightness = (1.0 / n.clamp(*BRIGHTNESS_NORMAL_CLAMP)).float()
    return UnprocessParams(rgb_to_cam, red, blue, brightness).to(device)
