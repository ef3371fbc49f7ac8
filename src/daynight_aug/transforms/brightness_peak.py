"""BrightnessPeak: the paper's Brightness Peak Generator (BPG, Sec. 3.3), light sources part."""

from __future__ import annotations

import dataclasses
import math

import torch
import torch.nn.functional as F

from ..functional import flare as fn
from ..optics.light_source import LIGHT_TYPES
from ..params import Params
from .base import RandomTransform, batch_size_of
from .imaging_noise import _check_range

COLOUR_MODES = ("image", "cct")
# The light-source blur sigma is given in pixels of a 512 px light source (Flare7K-like scale).
BLUR_REFERENCE_SIZE = 512


@dataclasses.dataclass(frozen=True)
class BrightnessPeakParams(Params):
    """Per-sample BPG parameters. Per-image fields ``(B,)``; per-light fields ``(B, N)`` padded
    to the batch's largest light count ``N`` with ``light_mask`` False.

    Attributes
    ----------
    scale : ``s_F``, light-source size as a fraction of the image's long side.
    intensity : ``F``; the light count is ``N_F = max(round(F / s_F), 1)``.
    darken : ``s_d``, the day image is multiplied by it before compositing.
    gamma : ``g_f``, the compositing gamma of paper Eq. 4.
    light_index : which bank image (one per image, placed at every light position, as the paper).
    angle (rad), flip (bool), brightness, contrast, saturation, blur_sigma (px at 512 px):
        the light-source augmentation of the paper's appendix.
    tinted (bool), cct (K): the light source recoloured to that colour temperature when tinted.
    light_xy : (B, N, 2) light centres ``p_i`` as fractions of (width, height), in [0, 1).
    light_mask : (B, N) which of the N slots hold a light.
    """

    scale: torch.Tensor
    intensity: torch.Tensor
    darken: torch.Tensor
    gamma: torch.Tensor
    light_index: torch.Tensor
    angle: torch.Tensor
    flip: torch.Tensor
    brightness: torch.Tensor
    contrast: torch.Tensor
    saturation: torch.Tensor
    blur_sigma: torch.Tensor
    tinted: torch.Tensor
    cct: torch.Tensor
    light_xy: torch.Tensor
    light_mask: torch.Tensor

    @property
    def light_count(self) -> torch.Tensor:
        """``N_F`` per image, ``(B,)`` int64."""
        return self.light_mask.sum(1)


class BrightnessPeak(RandomTransform):
    """Street lights and headlights composited onto a day image in gamma space (paper Eq. 4).

    Per image (paper Sec. 3.3 and appendix; every range a constructor argument)::

        log s_F ~ U(log 0.5, log 2),  log F ~ U(log 0.5, log 2),  N_F = max(round(F / s_F), 1)
        s_d ~ U(0.4, 1),  g_f ~ U(1.8, 2.2)
        L_S: one bank image, rotated U(0, 2 pi), flipped w.p. 1/2, brightness x U(1, 3),
             contrast and saturation x U(0.8, 1.2), Gaussian blur sigma U(0.1, 3)
        I_L = ((s_d I) ** g_f + sum_i ss(L_S, s_F, p_i) ** g_f) ** (1 / g_f),  p_i uniform

    ``ss`` scales ``L_S`` to a square of side ``s_F`` times the image's long side centred at
    ``p_i``. Reflections of the lights on the scene (re-rendering from depth) come in a later
    release; this transform composites the light sources only.

    Parameters
    ----------
    bank : light-source bank, optional
        Anything with ``len`` and ``bank[i] -> (3, S, S)`` linear light; default
        :class:`~daynight_aug.flares.ProceduralBank` (rendered once, then cached on disk).
    scale_range, intensity_range, darken_range, gamma_range, brightness_range, contrast_range,
    saturation_range, blur_range : (float, float)
        The paper's ranges (defaults).
    colour : {"image", "cct"}
        Keep the light source's own colour (paper), or recolour it to a colour temperature drawn
        from street-light and headlight types (sodium ~2000 K, halogen, LED, xenon).
    cct_probability : float
        With ``colour="cct"``, the fraction of images recoloured.
    light_resolution : int
        Side in pixels at which light sources are augmented before placement (speed; bank
        images are resized once to it and kept in memory).
    """

    def __init__(
        self,
        bank=None,
        scale_range=(0.5, 2.0),
        intensity_range=(0.5, 2.0),
        darken_range=(0.4, 1.0),
        gamma_range=(1.8, 2.2),
        brightness_range=(1.0, 3.0),
        contrast_range=(0.8, 1.2),
        saturation_range=(0.8, 1.2),
        blur_range=(0.1, 3.0),
        colour: str = "image",
        cct_probability: float = 1.0,
        light_resolution: int = 256,
    ):
        if bank is None:
            from ..flares import ProceduralBank

            bank = ProceduralBank()
        if len(bank) == 0:
            raise ValueError("bank: expected a light-source bank with at least one image, got an empty one")
        self.bank = bank
        self.scale_range = _check_range(scale_range, "scale_range")
        self.intensity_range = _check_range(intensity_range, "intensity_range")
        self.darken_range = _check_range(darken_range, "darken_range")
        self.gamma_range = _check_range(gamma_range, "gamma_range")
        self.brightness_range = _check_range(brightness_range, "brightness_range")
        self.contrast_range = _check_range(contrast_range, "contrast_range")
        self.saturation_range = _check_range(saturation_range, "saturation_range")
        self.blur_range = _check_range(blur_range, "blur_range")
        if self.darken_range[1] > 1:
            raise ValueError(f"darken_range: expected s_d <= 1 (a darkening), got {darken_range!r}")
        if colour not in COLOUR_MODES:
            raise ValueError(f"colour: expected one of {COLOUR_MODES}, got {colour!r}")
        if not 0 <= cct_probability <= 1:
            raise ValueError(f"cct_probability: expected a probability in [0, 1], got {cct_probability}")
        if int(light_resolution) < 8:
            raise ValueError(f"light_resolution: expected an int >= 8, got {light_resolution}")
        self.colour, self.cct_probability = colour, float(cct_probability)
        self.light_resolution = int(light_resolution)
        self._working: dict[tuple[int, str], torch.Tensor] = {}

    @property
    def max_lights(self) -> int:
        """Largest possible ``N_F``: ``max(round(F_max / s_F_min), 1)``."""
        return max(math.floor(self.intensity_range[1] / self.scale_range[0] + 0.5), 1)

    def sample_params(self, batch_shape, generator: torch.Generator | None = None) -> BrightnessPeakParams:
        """Draw per-image parameters (on CPU) in a fixed order from ``generator``."""
        b = batch_size_of(batch_shape)

        def uniform(lo_hi, shape=(b,)):
            return torch.empty(shape).uniform_(*lo_hi, generator=generator)

        def log_uniform(lo_hi):
            return torch.exp(uniform((math.log(lo_hi[0]), math.log(lo_hi[1]))))

        scale, intensity = log_uniform(self.scale_range), log_uniform(self.intensity_range)
        count = torch.clamp(torch.floor(intensity / scale + 0.5), min=1).long()  # paper Eq. 3
        slots = torch.arange(self.max_lights)
        light_xy = uniform((0.0, 1.0), (b, self.max_lights, 2))
        cct = _sample_cct(b, generator)
        tinted = torch.rand(b, generator=generator) < self.cct_probability
        n = int(count.max())
        return BrightnessPeakParams(
            scale=scale,
            intensity=intensity,
            darken=uniform(self.darken_range),
            gamma=uniform(self.gamma_range),
            light_index=torch.randint(len(self.bank), (b,), generator=generator),
            angle=uniform((0.0, 2 * math.pi)),
            flip=torch.rand(b, generator=generator) < 0.5,
            brightness=uniform(self.brightness_range),
            contrast=uniform(self.contrast_range),
            saturation=uniform(self.saturation_range),
            blur_sigma=uniform(self.blur_range),
            tinted=tinted & (self.colour == "cct"),
            cct=cct,
            light_xy=light_xy[:, :n].contiguous(),
            light_mask=(slots[None, :n] < count[:, None]),
        )

    def light_sources(self, params: BrightnessPeakParams, device) -> torch.Tensor:
        """The augmented light source of each image, bank linear light, ``(B, 3, S, S)``."""
        copies = [self._working_copy(int(i), device) for i in params.light_index.tolist()]
        lights = torch.stack([light for light, _ in copies])
        mean_luma = torch.stack([luma for _, luma in copies])
        lights = fn.adjust_light_source(lights, params.brightness, params.contrast, params.saturation, mean_luma)
        if bool(params.tinted.any()):
            tint = fn.tint_light_source(lights, fn.cct_to_rgb(params.cct).to(device))
            lights = torch.where(params.tinted.reshape(-1, 1, 1, 1), tint, lights)
        to_working = self.light_resolution / BLUR_REFERENCE_SIZE
        largest = max(self.blur_range[1], float(params.blur_sigma.max()))  # batch-independent kernel
        return fn.blur_light_source(lights, params.blur_sigma * to_working, largest * to_working)

    def _apply(self, image: torch.Tensor, params: BrightnessPeakParams) -> torch.Tensor:
        b, _, h, w = image.shape
        encoded = fn.encode_light_source(self.light_sources(params, image.device), params.gamma)
        owner, slot = torch.nonzero(params.light_mask, as_tuple=True)
        centres = params.light_xy[owner, slot] * torch.tensor([w, h], dtype=image.dtype, device=image.device)
        light_sum = fn.place_light_sources(
            encoded.index_select(0, owner),
            owner,
            centres,
            side=params.scale[owner] * max(h, w),
            angle=params.angle[owner],
            flip=params.flip[owner],
            batch_size=b,
            image_size=(h, w),
        )
        return fn.composite_gamma(image, light_sum, params.darken, params.gamma)

    def _working_copy(self, index: int, device) -> tuple[torch.Tensor, torch.Tensor]:
        """Bank item ``index`` at ``light_resolution`` on ``device``, and its mean luminance."""
        key = (index, str(device))
        if key not in self._working:
            item = self.bank[index].float()
            if item.ndim != 3 or item.shape[0] != 3 or item.shape[1] != item.shape[2]:
                raise ValueError(f"bank[{index}]: expected a (3, S, S) light source, got {tuple(item.shape)}")
            if item.shape[-1] != self.light_resolution:
                item = F.interpolate(item[None], size=self.light_resolution, mode="area")[0]
            item = item.to(device)
            self._working[key] = (item, fn.mean_luminance(item[None])[0])
        return self._working[key]

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_working"] = {}  # rebuilt lazily in each worker
        return state


def _sample_cct(batch: int, generator) -> torch.Tensor:
    """Colour temperatures (K) from :data:`~daynight_aug.optics.light_source.LIGHT_TYPES`."""
    probs = torch.tensor([p for p, _ in LIGHT_TYPES])
    kind = torch.multinomial(probs / probs.sum(), batch, replacement=True, generator=generator)
    bounds = torch.tensor([r for _, r in LIGHT_TYPES])[kind]
    return bounds[:, 0] + (bounds[:, 1] - bounds[:, 0]) * torch.rand(batch, generator=generator)
