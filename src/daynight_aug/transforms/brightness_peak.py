"""BrightnessPeak: the paper's Brightness Peak Generator (BPG, Sec. 3.3), light sources part."""

from __future__ import annotations

import dataclasses
import inspect
import math

import torch
import torch.nn.functional as F

from .._checks import FINITE, NON_NEGATIVE, POSITIVE, UNIT, Interval, check_bank, check_int, check_probability, check_tensor, check_values
from ..functional import flare as fn
from ..functional import geometry, shading
from ..optics.light_source import LIGHT_TYPES
from ..params import Params
from ..sampling import check_range, log_uniform
from ..sampling import uniform as draw_uniform
from .base import RandomTransform, batch_size_of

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
    light_depth_fraction : (B, N) each light's depth as a fraction of its limit
        ``min(scene depth at p_i, max_light_depth)`` (re-rendering).

    Filled in from the depth by ``resolve`` (0 until then, and when no depth is given; 0 rather
    than NaN keeps the record strict JSON):

    metric_scale : (B,) metres per depth unit (1 for metric depth).
    scale_fallback : (B,) bool, True where no ground was found and the depth was taken as metric.
    light_position : (B, N, 3) light positions ``P_i`` in metres (camera frame).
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
    light_depth_fraction: torch.Tensor
    metric_scale: torch.Tensor
    scale_fallback: torch.Tensor
    light_position: torch.Tensor

    @property
    def resolved(self) -> bool:
        """Whether the depth-dependent fields are filled in (a metric scale is always > 0)."""
        return bool((self.metric_scale > 0).all())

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
    depth_fraction_range : (float, float)
        Re-rendering: a light's depth is this fraction (uniform) of ``min(scene depth at p_i,
        max_light_depth)``, so it sits in front of the surface it is seen against. The paper
        only bounds it; the default keeps lights near the surfaces, like lamps on poles.
    max_light_depth : float
        Farthest light in metres (paper: 25 m).
    k_d, k_s, shininess : float
        Coarse-material and Phong constants (paper: 2, 5, 8).
    normals : {"exact", "paper"}
        Surface normals from the back-projected point cloud (default), or the paper's
        orthographic formula (see ``functional.geometry.depth_to_normals``).
    reflection_gain : float
        Multiplies the reflections (1 reproduces the paper). The paper's ``1 / r^2`` with ``r`` in
        metres was tuned for street scenes with lights up to 25 m away; in a room (lights 1-5 m
        from the surfaces) reflections saturate, and a gain of ~0.2 looks natural.
    shading_scale : float
        Resolution of the shading pass relative to the image (reflections are smooth; the
        result is upsampled bilinearly and masked by the full-resolution depth's validity).
        1 shades every pixel.

    Re-rendering (paper "Re-rendering"): call with ``depth`` ``(B, 1, H, W)`` and ``intrinsics``
    ``(B, 3, 3)`` (pixels of this image). With ``camera_height`` (metres, default KITTI's
    1.65) the depth may be up to scale: it is made metric from the ground plane; pass
    ``camera_height=None`` for depth already in metres. ``flat_ground=True`` without depth
    assumes a level ground plane at ``camera_height`` (and KITTI-like intrinsics if none are
    given) so images without depth still get road reflections. Invalid depth (0, inf, NaN)
    gets no reflection. Without depth only the light sources are composited.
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
        depth_fraction_range=(0.5, 1.0),
        max_light_depth: float = 25.0,
        k_d: float = shading.K_D,
        k_s: float = shading.K_S,
        shininess: float = shading.SHININESS,
        normals: str = "exact",
        reflection_gain: float = 1.0,
        shading_scale: float = 0.5,
    ):
        if bank is not None:
            check_bank(bank)
        light_resolution = check_int(light_resolution, "light_resolution", 8)
        cct_probability = check_probability(cct_probability, "cct_probability")
        if bank is None:
            from ..flares import ProceduralBank

            bank = ProceduralBank()
        if len(bank) == 0:
            raise ValueError("bank: expected a light-source bank with at least one image, got an empty one")
        self.bank = bank
        self.scale_range = check_range(scale_range, "scale_range")
        self.intensity_range = check_range(intensity_range, "intensity_range")
        self.darken_range = check_range(darken_range, "darken_range")
        self.gamma_range = check_range(gamma_range, "gamma_range")
        self.brightness_range = check_range(brightness_range, "brightness_range")
        self.contrast_range = check_range(contrast_range, "contrast_range")
        self.saturation_range = check_range(saturation_range, "saturation_range")
        self.blur_range = check_range(blur_range, "blur_range")
        if self.darken_range[1] > 1:
            raise ValueError(f"darken_range: expected s_d <= 1 (a darkening), got {darken_range!r}")
        if colour not in COLOUR_MODES:
            raise ValueError(f"colour: expected one of {COLOUR_MODES}, got {colour!r}")
        self.colour, self.cct_probability = colour, cct_probability
        self.light_resolution = light_resolution
        self.depth_fraction_range = check_range(depth_fraction_range, "depth_fraction_range")
        if self.depth_fraction_range[1] > 1:
            raise ValueError(f"depth_fraction_range: expected fractions in (0, 1], got {depth_fraction_range!r}")
        if not max_light_depth > 0:
            raise ValueError(f"max_light_depth: expected metres > 0, got {max_light_depth}")
        if normals not in ("exact", "paper"):
            raise ValueError(f"normals: expected 'exact' or 'paper', got {normals!r}")
        self.max_light_depth, self.normals = float(max_light_depth), normals
        self.k_d, self.k_s, self.shininess = float(k_d), float(k_s), float(shininess)
        if not reflection_gain >= 0:
            raise ValueError(f"reflection_gain: expected a factor >= 0, got {reflection_gain}")
        self.reflection_gain = float(reflection_gain)
        if not 0 < shading_scale <= 1:
            raise ValueError(f"shading_scale: expected a resolution factor in (0, 1], got {shading_scale}")
        self.shading_scale = float(shading_scale)
        self._working: dict[tuple[int, str], torch.Tensor] = {}

    def config(self) -> dict:
        """JSON-safe constructor arguments, the bank by its description (``bank.describe()``):
        ``BrightnessPeak(bank=flares.from_description(c.pop("bank")), **c)`` rebuilds it."""
        ranges = ("scale", "intensity", "darken", "gamma", "brightness", "contrast", "saturation", "blur", "depth_fraction")
        return {
            "bank": self.bank.describe(),
            **{f"{r}_range": list(getattr(self, f"{r}_range")) for r in ranges},
            "colour": self.colour,
            "cct_probability": self.cct_probability,
            "light_resolution": self.light_resolution,
            "max_light_depth": self.max_light_depth,
            "k_d": self.k_d,
            "k_s": self.k_s,
            "shininess": self.shininess,
            "normals": self.normals,
            "reflection_gain": self.reflection_gain,
            "shading_scale": self.shading_scale,
        }

    @property
    def max_lights(self) -> int:
        """Largest possible ``N_F``: ``max(round(F_max / s_F_min), 1)``."""
        return max(math.floor(self.intensity_range[1] / self.scale_range[0] + 0.5), 1)

    def sample_params(self, batch_shape, generator: torch.Generator | None = None) -> BrightnessPeakParams:
        """Draw per-image parameters (on CPU) in a fixed order from ``generator``."""
        b = batch_size_of(batch_shape)

        def uniform(bounds, shape=(b,)):
            return draw_uniform(bounds, shape, generator)

        scale, intensity = log_uniform(self.scale_range, b, generator), log_uniform(self.intensity_range, b, generator)
        count = torch.clamp(torch.floor(intensity / scale + 0.5), min=1).long()  # paper Eq. 3
        slots = torch.arange(self.max_lights)
        light_xy = uniform((0.0, 1.0), (b, self.max_lights, 2))
        cct = _sample_cct(b, generator)
        tinted = torch.rand(b, generator=generator) < self.cct_probability
        fraction = uniform(self.depth_fraction_range, (b, self.max_lights))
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
            light_depth_fraction=fraction[:, :n].contiguous(),
            metric_scale=torch.zeros(b),
            scale_fallback=torch.zeros(b, dtype=torch.bool),
            light_position=torch.zeros(b, n, 3),
        )

    def check_params(self, params: BrightnessPeakParams, name: str = "params") -> None:
        """Raise ``TypeError``/``ValueError`` naming ``name.field`` for a record :meth:`apply`
        cannot use (NaN, a negative blur, a light index outside the bank, inconsistent light
        slots). Cheap: the fields are ``(B,)`` and ``(B, N)`` tensors, checked with one sync."""
        if not isinstance(params, BrightnessPeakParams):
            raise TypeError(f"{name}: expected a BrightnessPeakParams record, got {type(params).__name__}")
        b, mask = params.batch_size, params.light_mask
        for field in ("flip", "tinted", "light_mask", "scale_fallback"):
            if getattr(params, field).dtype != torch.bool:
                raise ValueError(f"{name}.{field}: expected a bool tensor, got {getattr(params, field).dtype}")
        n = mask.shape[1] if mask.ndim == 2 else -1
        for field, trailing in (("light_mask", ()), ("light_xy", (2,)), ("light_depth_fraction", ()), ("light_position", (3,))):
            shape = tuple(getattr(params, field).shape)
            if n < 0 or shape != (b, n, *trailing):
                expected = ", ".join(("B", "N", *map(str, trailing)))
                raise ValueError(f"{name}.{field}: expected shape ({expected}), N light slots as light_mask (B, N), got {shape}")
        intervals = {
            "scale": POSITIVE, "intensity": POSITIVE, "darken": UNIT, "gamma": POSITIVE,
            "light_index": Interval(0, len(self.bank) - 1), "angle": FINITE, "brightness": NON_NEGATIVE,
            "contrast": NON_NEGATIVE, "saturation": NON_NEGATIVE, "blur_sigma": POSITIVE, "cct": POSITIVE,
            "light_xy": FINITE, "light_depth_fraction": UNIT,
            "metric_scale": NON_NEGATIVE, "light_position": FINITE,
        }
        check_values({f"{name}.{field}": (getattr(params, field), interval) for field, interval in intervals.items()})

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

    def _apply(
        self, image: torch.Tensor, params: BrightnessPeakParams, depth=None, intrinsics=None,
        camera_height=1.65, flat_ground: bool = False,
    ) -> torch.Tensor:
        b, _, h, w = image.shape
        lights = self.light_sources(params, image.device)
        encoded = fn.encode_light_source(lights, params.gamma)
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
        scene = self._scene(image, depth, intrinsics, camera_height, flat_ground)
        if scene is not None:
            if not params.resolved:
                params = self.resolve(params, image, depth, intrinsics, camera_height, flat_ground)
            depth, intrinsics, _ = scene
            light_sum = light_sum + self.reflections(image, params, lights, depth * params.metric_scale.reshape(-1, 1, 1, 1), intrinsics)
        return fn.composite_gamma(image, light_sum, params.darken, params.gamma)

    def reflections(self, image, params, lights, metric_depth, intrinsics) -> torch.Tensor:
        """Sum of the Phong reflections ``I_R`` of every light, (B, 3, H, W) (paper appendix).

        Shaded at ``shading_scale`` of the resolution (nearest-neighbour depth, area-averaged
        image for the material, intrinsics rescaled), then upsampled bilinearly.
        """
        h, w = image.shape[-2:]
        small = (max(1, round(h * self.shading_scale)), max(1, round(w * self.shading_scale)))
        depth_s, image_s, k_s = metric_depth, image, intrinsics
        if small != (h, w):
            depth_s = F.interpolate(metric_depth, size=small, mode="nearest")
            image_s = F.interpolate(image, size=small, mode="area")
            k_s = rescale_intrinsics(intrinsics, small[1] / w, small[0] / h)
        points = geometry.backproject(depth_s, k_s)
        normals, valid = geometry.depth_to_normals_and_mask(depth_s, k_s, method=self.normals)
        points = torch.where(valid, points, torch.full((), math.nan, dtype=points.dtype, device=points.device))
        diffuse, specular = shading.coarse_material(image_s, self.k_d, self.k_s)
        colour = light_colour(lights)[:, None, :].expand(-1, params.light_mask.shape[1], -1)
        shaded = shading.phong_reflections(
            points, normals, diffuse, specular, params.light_position.to(image), colour,
            params.light_mask, params.scale * self.reflection_gain, self.shininess,
        )
        if small == (h, w):
            return shaded
        valid_full = torch.isfinite(metric_depth) & (metric_depth > 0)
        return F.interpolate(shaded, size=(h, w), mode="bilinear", align_corners=False) * valid_full

    def resolve(self, params, image, depth=None, intrinsics=None, camera_height=1.65, flat_ground=False):
        """Metric scale, fallback flag and light positions from the depth, recorded in ``params``.

        Without depth (and ``flat_ground=False``) the record is returned unchanged.
        """
        batched = image if image.ndim == 4 else image[None]
        scene = self._scene(batched, depth, intrinsics, camera_height, flat_ground)
        if scene is None:
            return params
        depth, intrinsics, height = scene
        params = params.to(depth.device)
        if height is None:
            scale = torch.ones(depth.shape[0], dtype=depth.dtype, device=depth.device)
            fallback = torch.zeros(depth.shape[0], dtype=torch.bool, device=depth.device)
        else:
            scale, fallback, _ = geometry.ground_scale(depth, intrinsics, height)
        metric = depth * scale.reshape(-1, 1, 1, 1)
        h, w = depth.shape[-2:]
        # light centres are in continuous pixel coordinates (pixel i spans [i, i + 1)); the
        # geometry puts pixel centres at integers
        pixel_xy = params.light_xy.to(depth) * torch.tensor([w, h], dtype=depth.dtype, device=depth.device) - 0.5
        limit = geometry.light_depth_limit(pixel_xy, metric, self.max_light_depth)
        z = limit * params.light_depth_fraction.to(depth)
        position = geometry.light_positions(pixel_xy, z, intrinsics)
        return dataclasses.replace(params, metric_scale=scale, scale_fallback=fallback, light_position=position)

    def _scene(self, image, depth, intrinsics, camera_height, flat_ground):
        """Validated ``(depth, intrinsics, camera_height or None)``, or None without depth."""
        b, _, h, w = image.shape
        if depth is None and not flat_ground:
            return None
        if depth is None:
            if camera_height is None:
                raise ValueError("camera_height: flat_ground=True needs the camera height in metres, got None")
            intrinsics = default_intrinsics(h, w, b, image.device) if intrinsics is None else intrinsics
            return flat_ground_depth(intrinsics, camera_height, b, (h, w)).to(image), intrinsics.to(image), None
        check_tensor(depth, "depth")
        given = tuple(depth.shape)
        if depth.ndim == 3:
            depth = depth.unsqueeze(1)  # (B, H, W)
        if depth.shape != (b, 1, h, w):
            raise ValueError(f"depth: expected shape {(b, 1, h, w)} or {(b, h, w)} to match the image {tuple(image.shape)}, got {given}")
        if intrinsics is None:
            raise ValueError("intrinsics: re-rendering from depth needs the (B, 3, 3) camera matrix in pixels, got None")
        check_tensor(intrinsics, "intrinsics")
        given = tuple(intrinsics.shape)
        if given == (3, 3):
            intrinsics = intrinsics.expand(b, 3, 3)
        if intrinsics.shape != (b, 3, 3):
            raise ValueError(f"intrinsics: expected shape {(b, 3, 3)} or (3, 3), got {given}")
        if camera_height is not None and not float(torch.as_tensor(camera_height).min()) > 0:
            raise ValueError(f"camera_height: expected metres > 0 (or None for metric depth), got {camera_height}")
        return depth.to(image), intrinsics.to(image), camera_height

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

    def __repr__(self) -> str:
        """The bank by its ``describe()`` (or its repr, for in-memory banks) and every setting
        that differs from the constructor's default."""
        try:
            bank = self.bank.describe()
        except (TypeError, AttributeError):
            bank = self.bank
        defaults = {k: p.default for k, p in inspect.signature(type(self)).parameters.items() if k != "bank"}
        changed = "".join(f", {k}={getattr(self, k)!r}" for k, d in defaults.items() if hasattr(self, k) and getattr(self, k) != d)
        return f"BrightnessPeak(bank={bank!r}{changed})"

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


def light_colour(lights: torch.Tensor) -> torch.Tensor:
    """Colour ``I_F`` of each light source (B, 3): its mean linear colour, scaled to max 1."""
    mean = lights.mean(dim=(-2, -1))
    return mean / mean.amax(dim=1, keepdim=True).clamp(min=1e-12)


def default_intrinsics(height: int, width: int, batch: int = 1, device="cpu") -> torch.Tensor:
    """KITTI-like pinhole matrix for an image of this size: f = width * 721.5 / 1242 px, centred."""
    f = width * 721.5377 / 1242.0
    k = torch.tensor([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]], device=device)
    return k.expand(batch, 3, 3)


def flat_ground_depth(intrinsics: torch.Tensor, camera_height, batch: int, size) -> torch.Tensor:
    """Depth (B, 1, H, W) of a level ground plane ``camera_height`` metres below the camera.

    Row ``v`` below the principal point sees the ground at ``Z = f_y h / (v - c_y)``; rows at or
    above the horizon see no ground (depth +inf: no reflection).
    """
    h, w = size
    k = intrinsics.expand(batch, 3, 3) if intrinsics.ndim == 2 else intrinsics
    v = torch.arange(h, dtype=k.dtype, device=k.device)[None, :] - k[:, 1, 2:3]
    height = torch.as_tensor(camera_height, dtype=k.dtype, device=k.device).reshape(-1, 1)
    z = torch.where(v > 0, k[:, 1, 1:2] * height / v.clamp(min=1e-6), torch.full((), math.inf, dtype=k.dtype))
    return z[:, None, :, None].expand(batch, 1, h, w).contiguous()


def rescale_intrinsics(intrinsics: torch.Tensor, sx: float, sy: float) -> torch.Tensor:
    """The pinhole matrix of the same camera for an image resized by ``(sx, sy)``.

    Pixel centres at integer coordinates: ``f' = s f`` and ``c' = s (c + 0.5) - 0.5``.
    """
    k = intrinsics.clone()
    k[..., 0, 0] *= sx
    k[..., 1, 1] *= sy
    k[..., 0, 2] = sx * (k[..., 0, 2] + 0.5) - 0.5
    k[..., 1, 2] = sy * (k[..., 1, 2] + 0.5) - 0.5
    return k
