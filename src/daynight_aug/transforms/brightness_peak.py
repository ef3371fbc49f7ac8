"""BrightnessPeak: the paper's Brightness Peak Generator (BPG, Sec. 3.3), light sources part."""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np
import torch
import torch.nn.functional as F

from .._checks import FINITE, NON_NEGATIVE, POSITIVE, UNIT, Interval, check_bank, check_bool, check_choice, check_int, check_number, check_parameter, check_probability, check_tensor, check_values, require
from ..flares.memory import check_light_source
from ..functional import flare as fn
from ..functional import cpu, geometry, shading
from ..functional.kernels import shading as shading_kernel
from ..functional.color import safe_pow
from ..optics.light_source import LIGHT_TYPES
from ..params import Params
from ..sampling import check_range, log_uniform
from ..sampling import uniform as draw_uniform
from .base import RandomTransform, batch_size_of

_FRACTION = Interval(0.0, 1.0, open_low=True)  # (0, 1]: a darkening factor, a target mean luminance

COLOUR_MODES = ("image", "cct")
LIGHTING_MODELS = ("physical", "paper")
PLACEMENTS = ("height", "paper")
# Blinn-Phong exponent of the physical model's specular lobe (a soft sheen of paint or asphalt).
PHYSICAL_SHININESS = 16.0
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
    light_depth_fraction : (B, N) the placement draw of each light, in (0, 1]: its depth as a
        fraction of the allowed range (``placement="paper"``), or its height within the
        street-lamp or headlight height range (``placement="height"``); see ``resolve``.
    light_intensity : (B, N) radiant intensity ``J`` of each light in white level x m^2
        (``lighting="physical"``).
    background_darken : (B,) extra factor on sky and far background (invalid depth or beyond
        ``far_depth``), multiplying ``s_d`` there; 1 leaves them as the rest.
    exposure_target : (B,) the auto-exposure's target mean linear luminance; 1 (the default)
        never changes the exposure.

    Filled in from the depth by ``resolve`` (0 until then, and when no depth is given; 0 rather
    than NaN keeps the record strict JSON):

    metric_scale : (B,) metres per depth unit (1 for metric depth).
    scale_fallback : (B,) bool, True where up-to-scale depth showed no ground to make it metric:
        that sample gets no reflections (never silently taken as metric).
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
    light_intensity: torch.Tensor
    background_darken: torch.Tensor
    exposure_target: torch.Tensor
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
    """Street lights and headlights composited onto a day image in gamma space (paper Eq. 4),
    and, given depth, their reflections on the scene (paper Sec. 3.3 "Re-rendering").

    Per image (paper Sec. 3.3 and appendix; every range a constructor argument)::

        log s_F ~ U(log 0.5, log 2),  log F ~ U(log 0.5, log 2),  N_F = max(round(F / s_F), 1)
        s_d ~ U(0.4, 1),  g_f ~ U(1.8, 2.2)
        L_S: one bank image, rotated U(0, 2 pi), flipped w.p. 1/2, brightness x U(1, 3),
             contrast and saturation x U(0.8, 1.2), Gaussian blur sigma U(0.1, 3)
        I_L = ((s_d I) ** g_f + sum_i ss(L_S, s_F, p_i) ** g_f) ** (1 / g_f),  p_i uniform

    ``ss`` scales ``L_S`` to a square of side ``s_F`` times the image's long side centred at
    ``p_i``.

    Re-rendering: call with ``depth`` ``(B, 1, H, W)`` and ``intrinsics`` ``(B, 3, 3)`` (pixels
    of this image). Light ``i`` sits on the ray through ``p_i`` (so its reflections match its
    light source), at a depth set by ``placement``. Two lighting models (``docs/rerender.md``):

    * ``"physical"`` (default): albedo from the linear day image (<= 1), Lambertian diffuse plus
      a dielectric specular lobe (``F0 = 0.04``, energy-conserving), each light of radiant
      intensity ``J ~ logU(light_intensity_range)`` in white level x m^2, surfaces never
      nearer than ``min_light_distance`` to a light. The reflections are added with the light
      sources in Eq. 4's linear space (light adds in linear light), and the sum rolls off
      softly toward white (``functional.flare.soft_add``) instead of clipping.
    * ``"paper"``: the paper's coarse material (``K_d = k_d I_p / max_c I_p``,
      ``K_s = k_s mean_c I_p``) and Phong terms, ``I_R = s_F I_F (K_d C1 + K_s C2)`` with
      ``r`` in metres, added after Eq. 4 as the paper's Eq. 6 (``I_LR = I_L + sum_i I_R``),
      hard clip. The library's fixes stay: exact normals (``normals="paper"`` for the paper's),
      the scale ``H_c / H'_c`` (the paper prints it inverted), no highlight from a light behind
      a surface.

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
    lighting : {"physical", "paper"}
        The lighting model of the reflections (above).
    placement : {"height", "paper"}, optional
        Where a light sits on its ray. ``"height"`` (default with physical lighting): lights
        seen above the horizon are street lamps ``street_lamp_height`` metres above the ground
        plane, lights below it are headlights ``headlight_height`` metres above the road (the
        ground plane is fitted to the depth; where none is found, the paper's rule is used).
        ``"paper"`` (default with paper lighting): depth ``z`` a fraction
        ``U(depth_fraction_range)`` of ``min(scene depth at p_i, max_light_depth)``. Either way
        a light stays at least ``min_light_distance`` in front of the surface behind it (half
        the surface's depth when that is nearer than twice the distance).
    depth_fraction_range : (float, float)
        Paper placement: fractions in [0, 1] (paper: the whole ``(0, limit]``).
    street_lamp_height, headlight_height : (float, float)
        Height placement: metres above the ground (street lamps 4-10 m, EN 13201 lighting
        classes; headlights 0.5-1.2 m, UN ECE R48 mounts low beams 0.5-1.2 m high).
    max_light_depth : float
        Farthest light in metres (paper: 25 m).
    min_light_depth : float
        Height placement: nearest light in metres from the camera (a light source in view is
        not on the lens; a light beside the camera would light the scene like a flash), unless
        the surface behind it is nearer.
    light_intensity_range : (float, float)
        Physical lighting: radiant intensity ``J`` of a light in white level x m^2, log-uniform.
    min_light_distance : float
        Physical lighting and placement: metres, > 0.
    specular_f0 : float
        Physical lighting: Fresnel reflectance at normal incidence, in [0, 1] (dielectrics 0.04).
    rolloff : bool, optional
        Soft highlight shoulder instead of the hard clip; default: on for physical, off for paper.
    k_d, k_s : float
        Paper lighting: coarse-material constants (paper: 2, 5), >= 0.
    shininess : float, optional
        Specular exponent, >= 0 (paper's Phong: 8, the default with paper lighting; 16 for the
        physical Blinn-Phong lobe).
    normals : {"exact", "paper"}
        Surface normals from the back-projected point cloud (default), or the paper's
        orthographic formula (see ``functional.geometry.depth_to_normals``), its derivatives
        per pixel of the full-resolution image whatever ``shading_scale``.
    reflection_gain : float
        Multiplies the reflections, >= 0 (1: the model as stated).
    background_darken_range : (float, float)
        With depth: an extra factor on ``s_d`` for sky and far background (invalid depth or
        beyond ``far_depth`` metres), in (0, 1]. Default (1, 1): none (paper).
    far_depth : float
        Metres beyond which the background counts as far.
    exposure_target_range : (float, float)
        Auto-exposure: the target mean linear luminance of the frame, in (0, 1]; a frame that
        its lights make brighter is exposed down to it, a darker one is left as it is
        (``functional.flare.auto_exposure``). Default (1, 1): off (paper).
    on_scale_failure : {"skip", "raise"}
        Up-to-scale depth in which no ground plane is found cannot be made metric: skip that
        sample's reflections (recorded as ``scale_fallback``), or raise.
    shading_scale : float
        Resolution of the shading pass relative to the image (reflections are smooth; the
        result is upsampled bilinearly and masked by the full-resolution depth's validity).
        1 shades every pixel.

    With ``camera_height`` (metres, default KITTI's 1.65) the depth may be up to scale: it is
    made metric from the ground plane; pass ``camera_height=None`` for depth already in metres.
    ``flat_ground=True`` without depth assumes a level ground plane at ``camera_height`` (and
    KITTI-like intrinsics if none are given) so images without depth still get road reflections.
    Invalid depth (0, inf, NaN) gets no reflection. Without depth only the light sources are
    composited.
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
        lighting: str = "physical",
        placement: str | None = None,
        depth_fraction_range=(0.0, 1.0),
        street_lamp_height=(4.0, 10.0),
        headlight_height=(0.5, 1.2),
        max_light_depth: float = 25.0,
        min_light_depth: float = 1.0,
        light_intensity_range=(1.0, 10.0),
        min_light_distance: float = shading.MIN_LIGHT_DISTANCE,
        specular_f0: float = shading.SPECULAR_F0,
        rolloff: bool | None = None,
        k_d: float = shading.K_D,
        k_s: float = shading.K_S,
        shininess: float | None = None,
        normals: str = "exact",
        reflection_gain: float = 1.0,
        background_darken_range=(1.0, 1.0),
        far_depth: float = 60.0,
        exposure_target_range=(1.0, 1.0),
        on_scale_failure: str = "skip",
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
        check_choice(colour, COLOUR_MODES, "colour")
        self.colour, self.cct_probability = colour, cct_probability
        self.light_resolution = light_resolution
        self.lighting = check_choice(lighting, LIGHTING_MODELS, "lighting")
        physical = self.lighting == "physical"
        self.placement = check_choice(self._lighting_defaults()["placement"] if placement is None else placement, PLACEMENTS, "placement")
        self.depth_fraction_range = check_range(depth_fraction_range, "depth_fraction_range", positive=False)
        if not (self.depth_fraction_range[0] >= 0 and 0 < self.depth_fraction_range[1] <= 1):
            raise ValueError(f"depth_fraction_range: expected fractions in [0, 1] with max > 0, got {depth_fraction_range!r}")
        self.street_lamp_height = check_range(street_lamp_height, "street_lamp_height")
        self.headlight_height = check_range(headlight_height, "headlight_height")
        self.max_light_depth = check_number(max_light_depth, "max_light_depth", POSITIVE)
        self.min_light_depth = check_number(min_light_depth, "min_light_depth", POSITIVE)
        self.light_intensity_range = check_range(light_intensity_range, "light_intensity_range")
        self.min_light_distance = check_number(min_light_distance, "min_light_distance", POSITIVE)
        self.specular_f0 = check_number(specular_f0, "specular_f0", UNIT)
        self.rolloff = self._lighting_defaults()["rolloff"] if rolloff is None else check_bool(rolloff, "rolloff")
        self.k_d, self.k_s = check_number(k_d, "k_d", NON_NEGATIVE), check_number(k_s, "k_s", NON_NEGATIVE)
        self.shininess = check_number(self._lighting_defaults()["shininess"] if shininess is None else shininess, "shininess", NON_NEGATIVE)
        self.normals = check_choice(normals, ("exact", "paper"), "normals")
        self.reflection_gain = check_number(reflection_gain, "reflection_gain", NON_NEGATIVE)
        self.background_darken_range = check_range(background_darken_range, "background_darken_range")
        if self.background_darken_range[1] > 1:
            raise ValueError(f"background_darken_range: expected factors in (0, 1], got {background_darken_range!r}")
        self.far_depth = check_number(far_depth, "far_depth", POSITIVE)
        self.exposure_target_range = check_range(exposure_target_range, "exposure_target_range")
        if self.exposure_target_range[1] > 1:
            raise ValueError(f"exposure_target_range: expected mean linear luminances in (0, 1], got {exposure_target_range!r}")
        self.on_scale_failure = check_choice(on_scale_failure, ("skip", "raise"), "on_scale_failure")
        self.shading_scale = check_number(shading_scale, "shading_scale", Interval(0.0, 1.0, open_low=True))
        self._working: dict[tuple[int, str], torch.Tensor] = {}

    def _lighting_defaults(self) -> dict:
        """``placement``, ``rolloff`` and ``shininess`` when not given: they follow ``lighting``."""
        physical = self.lighting == "physical"
        return {
            "placement": "height" if physical else "paper",
            "rolloff": physical,
            "shininess": PHYSICAL_SHININESS if physical else shading.SHININESS,
        }

    def config(self) -> dict:
        """JSON-safe constructor arguments, the bank by its description (``bank.describe()``):
        ``BrightnessPeak(bank=flares.from_description(c.pop("bank")), **c)`` rebuilds it."""
        ranges = (
            "scale", "intensity", "darken", "gamma", "brightness", "contrast", "saturation", "blur",
            "depth_fraction", "light_intensity", "background_darken", "exposure_target",
        )
        names = (
            "colour", "cct_probability", "light_resolution", "lighting", "placement", "max_light_depth", "min_light_depth",
            "min_light_distance", "specular_f0", "rolloff", "k_d", "k_s", "shininess", "normals",
            "reflection_gain", "far_depth", "on_scale_failure", "shading_scale",
        )
        return {
            "bank": self.bank.describe(),
            **{f"{r}_range": list(getattr(self, f"{r}_range")) for r in ranges},
            "street_lamp_height": list(self.street_lamp_height),
            "headlight_height": list(self.headlight_height),
            **{name: getattr(self, name) for name in names},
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
        count = light_counts(intensity, scale)
        light_xy = uniform((0.0, 1.0), (b, self.max_lights, 2))
        cct = _sample_cct(b, generator)
        tinted = torch.rand(b, generator=generator) < self.cct_probability
        placement_draw = 1.0 - uniform((0.0, 1.0), (b, self.max_lights))  # (0, 1]
        light_intensity = log_uniform(self.light_intensity_range, (b, self.max_lights), generator)
        background = uniform(self.background_darken_range)
        exposure_target = uniform(self.exposure_target_range)
        n = int(count.max())
        mask = torch.from_numpy(np.arange(n) < count[:, None])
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
            light_mask=mask,
            light_depth_fraction=placement_draw[:, :n].contiguous(),
            light_intensity=light_intensity[:, :n] * mask,
            background_darken=background,
            exposure_target=exposure_target,
            metric_scale=torch.zeros(b),
            scale_fallback=torch.zeros(b, dtype=torch.bool),
            light_position=torch.zeros(b, n, 3),
        )

    def check_params(self, params: BrightnessPeakParams, name: str = "params") -> None:
        """Raise ``TypeError``/``ValueError`` naming ``name.field`` for a record :meth:`apply`
        cannot use (NaN, a negative blur, a light index outside the bank, inconsistent light
        slots). Cheap: the fields are ``(B,)`` and ``(B, N)`` tensors, checked on the host on CPU
        and asserted on the device elsewhere (:func:`~daynight_aug._checks.check_values`)."""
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
            "light_intensity": NON_NEGATIVE, "background_darken": _FRACTION, "exposure_target": _FRACTION,
        }
        check_values({f"{name}.{field}": (getattr(params, field), interval) for field, interval in intervals.items()})

    def light_sources(self, params: BrightnessPeakParams, device, host=None) -> torch.Tensor:
        """The augmented light source of each image, bank linear light, ``(B, 3, S, S)``.

        ``host``: the same record where its values can be read without a device sync (the CPU
        record a call sampled; default ``params``): it gives the bank items and the flags.
        """
        host = params if host is None else host
        copies = [self._working_copy(i, device) for i in host.light_index.tolist()]
        mean_luma = torch.stack([luma for _, luma in copies])
        tinted = any(host.tinted.tolist())
        rgb = fn.cct_to_rgb(params.cct).to(device) if tinted else None
        sources = [light for light, _ in copies]
        tinted_flags = params.tinted if tinted else None
        lights = fn.adjust_light_sources(sources, mean_luma, params.brightness, params.contrast, params.saturation, rgb, tinted_flags)
        to_working = self.light_resolution / BLUR_REFERENCE_SIZE
        largest = max(self.blur_range[1], *host.blur_sigma.tolist())  # batch-independent kernel
        return fn.blur_light_source(lights, params.blur_sigma * to_working, largest * to_working, check_input=False)  # checked record

    def _apply_validated(self, batched: torch.Tensor, params: BrightnessPeakParams, **aux) -> torch.Tensor:
        """The base class's, with the record as given (on the CPU where it was sampled) kept
        for the reads that decide the work: no host sync for them where the image is on CUDA."""
        return super()._apply_validated(batched, params, host=params, **aux)

    def _apply(
        self, image: torch.Tensor, params: BrightnessPeakParams, depth=None, intrinsics=None,
        camera_height=1.65, flat_ground: bool = False, host=None,
    ) -> torch.Tensor:
        b, _, h, w = image.shape
        host = params if host is None else host
        lights = self.light_sources(params, image.device, host)
        encoded = fn.encode_light_source(lights, params.gamma)
        owner, slot = (i.to(image.device) for i in torch.nonzero(host.light_mask, as_tuple=True))
        centres = params.light_xy[owner, slot] * torch.tensor([w, h], dtype=image.dtype, device=image.device)
        light_sum = fn.place_light_sources(
            encoded,
            owner,
            centres,
            side=params.scale[owner] * max(h, w),
            angle=params.angle[owner],
            flip=params.flip[owner],
            batch_size=b,
            image_size=(h, w),
            source=owner,  # every light of an image is its one light source
        )
        scene = self._scene(image, depth, intrinsics, camera_height, flat_ground)
        if scene is None:
            return self._composite(image, light_sum, params, host)
        if _needs_resolving(host):
            params = self.resolve(params, image, depth, intrinsics, camera_height, flat_ground)
        measured = depth is not None  # a flat-ground depth knows nothing of the sky
        depth, intrinsics, _ = scene
        metric = depth * params.metric_scale.reshape(-1, 1, 1, 1)
        if self.lighting == "paper":  # paper Eq. 6: I_LR = I_L + sum_i I_R, after Eq. 4
            reflected = self.reflections(image, params, lights, metric, intrinsics)
            darkened = self._darken_background(image, params, metric, measured)
            return torch.clamp(self._composite(darkened, light_sum, params, host) + reflected, 0.0, 1.0)
        # the placed lights are this call's own tensor: the kernel adds the reflections into it
        lit = self.reflections(image, params, lights, metric, intrinsics, add_to=light_sum)
        return self._composite(self._darken_background(image, params, metric, measured), lit, params, host)

    def _darken_background(self, image, params, metric_depth, measured: bool) -> torch.Tensor:
        """``image`` times :meth:`_background_factor` where the depth is measured; the image
        itself where no sample darkens its background on CPU (no pass)."""
        if not measured:
            return image
        factor = self._background_factor(params, metric_depth)
        return image if factor is None else image * factor

    def _composite(self, image, light_sum, params, host) -> torch.Tensor:
        """Paper Eq. 4 with the roll-off and, where a sample's target is below 1, auto-exposure
        (``host``: see :meth:`light_sources`)."""
        exposure = None
        if any(target < 1 for target in host.exposure_target.tolist()):
            exposure = fn.auto_exposure(image, light_sum, params.darken, params.gamma, params.exposure_target)
        return fn.composite_gamma(image, light_sum, params.darken, params.gamma, self.rolloff, exposure)

    def _background_factor(self, params, metric_depth) -> torch.Tensor:
        """(B, 1, H, W): ``background_darken`` on sky and far pixels (invalid depth or beyond
        ``far_depth``), 1 elsewhere; applied to the day image before Eq. 4. On CPU, where no
        sample darkens its background (the default), None (no full-image passes)."""
        factor = params.background_darken.to(metric_depth).reshape(-1, 1, 1, 1)
        if metric_depth.device.type == "cpu" and bool((factor == 1).all()):  # no host sync on CPU
            return None
        far = ~(torch.isfinite(metric_depth) & (metric_depth > 0) & (metric_depth <= self.far_depth))
        return torch.where(far, factor, torch.ones((), dtype=metric_depth.dtype, device=metric_depth.device))

    def reflections(self, image, params, lights, metric_depth, intrinsics, add_to=None) -> torch.Tensor:
        """Sum of the reflections of every light, (B, 3, H, W), in the domain the lighting model
        adds them in (physical: Eq. 4's linear space; paper: the encoded output). With
        ``add_to`` (B, 3, H, W), ``add_to`` plus that sum; where the CPU kernel runs and
        ``add_to`` is in ``torch.channels_last`` format, added into ``add_to`` in place.

        Shaded at ``shading_scale`` of the resolution (nearest-neighbour depth, area-averaged
        image for the material, intrinsics rescaled), then upsampled bilinearly. Samples whose
        scale could not be recovered (``params.scale_fallback``) get none. On CPU, physical
        lighting with exact normals runs as one fused kernel (``functional.kernels.shading``)
        of the same math; the torch ops are the reference, the CUDA path and the fallback.
        """
        h, w = image.shape[-2:]
        small = (max(1, round(h * self.shading_scale)), max(1, round(w * self.shading_scale)))
        k_s = intrinsics if small == (h, w) else geometry.resize_intrinsics(intrinsics, (h, w), small)
        lit = params.light_mask & ~params.scale_fallback[:, None]
        colour = light_colour(lights)[:, None, :].expand(-1, params.light_mask.shape[1], -1)
        position = params.light_position.to(image)
        intensity = params.light_intensity.to(image) * lit * self.reflection_gain
        in_place = add_to is not None and add_to.is_contiguous(memory_format=torch.channels_last)
        if self._fused_shading_applies(image, metric_depth) and (add_to is None or in_place):
            fused = shading_kernel.fused_reflections(
                image, metric_depth, k_s, small, params.gamma.to(image), position, colour, intensity,
                self.shininess, self.specular_f0, self.min_light_distance, add_to,
            )
            if fused is not None:
                return fused
        depth_s, image_s = metric_depth, image
        if small != (h, w):
            depth_s = F.interpolate(metric_depth, size=small, mode="nearest")
            image_s = F.interpolate(image, size=small, mode="area")
        points = geometry.backproject(depth_s, k_s)
        # the paper formula's derivatives are per full-resolution pixel: a shading pixel spans
        # 1 / shading_scale of them (the two axes agree to the rounding of the shading size)
        per_pixel = (small[0] / h + small[1] / w) / 2
        normals, valid = geometry.depth_to_normals_and_mask(depth_s, k_s, method=self.normals, scale=per_pixel)
        points = torch.where(valid, points, torch.full((), math.nan, dtype=points.dtype, device=points.device))
        if self.lighting == "paper":
            diffuse, specular = shading.coarse_material(image_s, self.k_d, self.k_s)
            shaded = shading.phong_reflections(
                points, normals, diffuse, specular, position, colour, lit,
                params.scale * self.reflection_gain, self.shininess,
            )
        else:
            rho = shading.albedo(safe_pow(image_s, params.gamma.to(image).reshape(-1, 1, 1, 1)))
            shaded = shading.physical_reflections(
                points, normals, rho, position, colour, intensity, self.shininess, self.specular_f0, self.min_light_distance,
            )
        if small != (h, w):
            shaded = shading.upsample(shaded, (h, w)) * (torch.isfinite(metric_depth) & (metric_depth > 0))
        return shaded if add_to is None else add_to + shaded

    def _fused_shading_applies(self, image, metric_depth) -> bool:
        """Whether :meth:`reflections` may use the fused CPU kernel: physical lighting, exact
        normals, float32 CPU tensors without autograd, kernels enabled."""
        return self.lighting == "physical" and self.normals == "exact" and cpu.accepts(image, metric_depth)

    def resolve(self, params, image, depth=None, intrinsics=None, camera_height=1.65, flat_ground=False):
        """Metric scale, fallback flag and light positions from the depth, recorded in ``params``.

        Without depth (and ``flat_ground=False``) the record is returned unchanged. Each sample
        is resolved from its own depth only, so a batch gives its samples' records exactly.
        The resolved fields are on the depth's device, the others where they were.
        """
        batched = image if image.ndim == 4 else image[None]
        scene = self._scene(batched, depth, intrinsics, camera_height, flat_ground)
        if scene is None:
            return params
        flat = depth is None
        depth, intrinsics, height = scene
        given, params = params, params.to(depth.device)
        b = depth.shape[0]
        plane = None  # the ground (normal, metres, found) when the scale fit gives it
        if height is None:
            scale = torch.ones(b, dtype=depth.dtype, device=depth.device)
            fallback = torch.zeros(b, dtype=torch.bool, device=depth.device)
        else:  # geometry.ground_scale, keeping the plane for the height placement (one fit)
            normal, estimate, found = geometry.ground_plane(depth, intrinsics)
            scale64, _ = geometry.scale_from_ground(estimate, found, height)
            scale, fallback = scale64.to(depth.dtype), ~found
            plane = (normal, estimate * scale64, found)
            if self.on_scale_failure == "raise" and bool(fallback.any()):
                raise ValueError(
                    f"depth: no ground plane found in sample(s) {torch.nonzero(fallback).flatten().tolist()} to make "
                    "the up-to-scale depth metric from camera_height; pass camera_height=None if the depth is "
                    "in metres, or on_scale_failure='skip'"
                )
        metric = depth if height is None else depth * scale.reshape(-1, 1, 1, 1)  # metric depth: as it is
        h, w = depth.shape[-2:]
        # light centres are in continuous pixel coordinates (pixel i spans [i, i + 1)); the
        # geometry puts pixel centres at integers
        pixel_xy = params.light_xy.to(depth) * torch.tensor([w, h], dtype=depth.dtype, device=depth.device) - 0.5
        limit = geometry.light_depth_limit(pixel_xy, metric, self.max_light_depth)
        z_max = limit - torch.minimum(torch.full_like(limit, self.min_light_distance), limit / 2)
        u = params.light_depth_fraction.to(depth)
        if self.placement == "paper":
            lo, hi = self.depth_fraction_range
            z = (lo + (hi - lo) * u) * z_max  # paper: z_i in (0, limit]
        else:  # at the sampled height; where that is impossible, uniform in [z_min, z_max]
            z_min = torch.minimum(torch.full_like(z_max, self.min_light_depth), z_max)
            if plane is None:
                plane = self._ground(metric, intrinsics, camera_height if flat else None)
            at_height = self._height_depth(pixel_xy, u, intrinsics, *plane)
            z = torch.where(torch.isfinite(at_height), at_height, z_min + u * (z_max - z_min))
            z = torch.maximum(z, z_min)
        z = torch.where(params.light_mask, torch.minimum(z, z_max), z_max)  # padded slots: any valid depth
        position = geometry.light_positions(pixel_xy, z, intrinsics)
        # the sampled fields stay where they were (the CPU): their reads need no device sync
        return dataclasses.replace(given, metric_scale=scale, scale_fallback=fallback, light_position=position)

    def _ground(self, metric_depth, intrinsics, flat_height=None):
        """Ground plane ``(normal (B, 3), camera height (B,) m, found (B,))`` of metric depth:
        fitted to it, or the level plane ``flat_height`` metres below the camera."""
        b = metric_depth.shape[0]
        if flat_height is not None:
            normal = torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64, device=metric_depth.device).expand(b, 3)
            height = torch.as_tensor(flat_height, dtype=torch.float64, device=metric_depth.device).reshape(-1).expand(b)
            return normal, height, torch.ones(b, dtype=torch.bool, device=metric_depth.device)
        return geometry.ground_plane(metric_depth, intrinsics)

    def _height_depth(self, pixel_xy, u, intrinsics, normal, camera_height, found) -> torch.Tensor:
        """Depth (B, N) putting each light at its sampled height above the ground: street lamps
        on rays above the horizon, headlights below it; NaN where there is no ground or the
        height cannot be reached on that ray (the caller falls back to the paper's rule).

        On the ray ``P = z d`` (``d = K^-1 [p, 1]``), the height above the plane is
        ``H_c + z (n . d)``, so height ``h`` is at ``z = (h - H_c) / (n . d)``.
        """
        ray = geometry.light_positions(pixel_xy, torch.ones_like(u), intrinsics).to(torch.float64)
        rise = (ray * normal[:, None, :]).sum(-1)  # n . d: > 0 above the horizon
        lamp = self.street_lamp_height[0] + (self.street_lamp_height[1] - self.street_lamp_height[0]) * u.double()
        head = self.headlight_height[0] + (self.headlight_height[1] - self.headlight_height[0]) * u.double()
        target = torch.where(rise > 0, lamp, head)
        z = (target - camera_height[:, None]) / rise
        ok = found[:, None] & (rise.abs() > 1e-6) & torch.isfinite(z) & (z > 0)
        return torch.where(ok, z, torch.full_like(z, math.nan)).to(u.dtype)

    def _scene(self, image, depth, intrinsics, camera_height, flat_ground):
        """Validated ``(depth, intrinsics, camera_height or None)``, or None without depth."""
        b, _, h, w = image.shape
        flat_ground = check_bool(flat_ground, "flat_ground")
        if depth is None and not flat_ground:
            return None
        if camera_height is not None:  # metres; None: the depth is metric
            _check_camera_height(camera_height, b)
        if depth is None:
            if camera_height is None:
                raise ValueError("camera_height: flat_ground=True needs the camera height in metres, got None")
            intrinsics = default_intrinsics(h, w, b, image.device) if intrinsics is None else intrinsics
            intrinsics = _camera_matrix(intrinsics, image)
            return flat_ground_depth(intrinsics, camera_height, b, (h, w)).to(image), intrinsics, None
        check_tensor(depth, "depth")
        given = tuple(depth.shape)
        if depth.ndim == 3:
            depth = depth.unsqueeze(1)  # (B, H, W)
        if depth.shape != (b, 1, h, w):
            raise ValueError(f"depth: expected shape {(b, 1, h, w)} or {(b, h, w)} to match the image {tuple(image.shape)}, got {given}")
        if intrinsics is None:
            raise ValueError("intrinsics: re-rendering from depth needs the (B, 3, 3) camera matrix in pixels, got None")
        return depth.to(image), _camera_matrix(intrinsics, image), camera_height

    def prepare(self, device="cpu") -> BrightnessPeak:
        """Build every bank item's working copy on ``device`` now; returns ``self``.

        Each item is otherwise checked, resized to ``light_resolution`` and cached on its first
        use (about 5 ms for a 512 px item on one CPU thread), so the first calls of an epoch
        cost more than later ones. Call it before timing, or once per DataLoader worker (e.g.
        in ``worker_init_fn``) for even step times. The images are the same either way.
        """
        device = torch.device(device)
        if device.type == "cuda" and device.index is None:  # the key a CUDA image's device gives
            device = torch.device("cuda", torch.cuda.current_device())
        for index in range(len(self.bank)):
            self._working_copy(index, device)
        return self

    def _working_copy(self, index: int, device) -> tuple[torch.Tensor, torch.Tensor]:
        """Bank item ``index`` at ``light_resolution`` on ``device``, and its mean luminance."""
        key = (index, str(device))
        if key not in self._working:
            item = check_light_source(self.bank[index], f"bank[{index}]")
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
        defaults.update(self._lighting_defaults())  # the arguments whose default (None) follows lighting
        changed = "".join(f", {k}={getattr(self, k)!r}" for k, d in defaults.items() if hasattr(self, k) and getattr(self, k) != d)
        return f"BrightnessPeak(bank={bank!r}{changed})"

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_working"] = {}  # rebuilt lazily in each worker
        return state


_CCT_PROBS = torch.tensor([p for p, _ in LIGHT_TYPES])
_CCT_PROBS = _CCT_PROBS / _CCT_PROBS.sum()
_CCT_LOW, _CCT_HIGH = torch.tensor([r for _, r in LIGHT_TYPES]).unbind(1)
_CCT_WIDTH = _CCT_HIGH - _CCT_LOW


def _sample_cct(batch: int, generator) -> torch.Tensor:
    """Colour temperatures (K) from :data:`~daynight_aug.optics.light_source.LIGHT_TYPES`."""
    kind = torch.multinomial(_CCT_PROBS, batch, replacement=True, generator=generator)
    return _CCT_LOW[kind] + _CCT_WIDTH[kind] * torch.rand(batch, generator=generator)


def _needs_resolving(host: BrightnessPeakParams) -> bool:
    """Whether ``_apply`` must resolve the record from the depth first. Read on the host where
    the metric scale is on the CPU (a sampled record, or one resolved from CPU depth). Elsewhere
    it was put there by :meth:`BrightnessPeak.resolve` (or the whole record was moved there),
    so it is asserted on the device instead of read: a record moved to CUDA unresolved fails
    there (resolve it first, or pass it on the CPU)."""
    if host.metric_scale.device.type == "cpu":
        return not host.resolved
    require((host.metric_scale > 0).all(), "params: expected a record resolved from the depth (BrightnessPeak.resolve)")
    return False


def light_counts(intensity: torch.Tensor, scale: torch.Tensor) -> np.ndarray:
    """``N_F = max(round(F / s_F), 1)`` (paper Eq. 3) of CPU float32 ``(B,)`` draws, as int64
    ``(B,)``: float32 arithmetic (numpy's, as torch's: IEEE), half-way cases rounded up."""
    ratio = intensity.numpy() / scale.numpy()
    return np.maximum(np.floor(ratio + np.float32(0.5)), 1).astype(np.int64)


def light_colour(lights: torch.Tensor) -> torch.Tensor:
    """Colour ``I_F`` of each light source (B, 3): its mean linear colour, scaled to max 1."""
    mean = lights.mean(dim=(-2, -1))
    return mean / mean.amax(dim=1, keepdim=True).clamp(min=1e-12)


def default_intrinsics(height: int, width: int, batch: int = 1, device="cpu") -> torch.Tensor:
    """KITTI-like pinhole matrix for an image of this size, centred: KITTI's 1242x375 camera
    (f = 721.5377 px) resized to ``width x height``, so ``fx = width 721.5 / 1242`` and
    ``fy = height 721.5 / 375`` (768x256: 446 px and 492.6 px)."""
    fx, fy = width * 721.5377 / 1242.0, height * 721.5377 / 375.0
    k = torch.tensor([[fx, 0.0, (width - 1) / 2], [0.0, fy, (height - 1) / 2], [0.0, 0.0, 1.0]], device=device)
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


def _camera_matrix(intrinsics, image: torch.Tensor) -> torch.Tensor:
    """The ``(B, 3, 3)`` camera matrix (pixels) in the image's dtype and device, from a
    ``(B, 3, 3)``, ``(1, 3, 3)`` or ``(3, 3)`` tensor."""
    b = image.shape[0]
    check_tensor(intrinsics, "intrinsics")
    given = tuple(intrinsics.shape)
    if given in ((3, 3), (1, 3, 3)):
        intrinsics = intrinsics.expand(b, 3, 3)
    if intrinsics.shape != (b, 3, 3):
        raise ValueError(f"intrinsics: expected shape {(b, 3, 3)}, (1, 3, 3) or (3, 3), got {given}")
    return intrinsics.to(image)


def _check_camera_height(camera_height, batch: int) -> None:
    """A positive height in metres: one number, or one per sample (``(B,)``)."""
    check_parameter(camera_height, "camera_height", POSITIVE)
    shape = tuple(torch.as_tensor(camera_height).shape)  # a tensor as it is, on its device
    if shape not in ((), (1,), (batch,)):
        raise ValueError(f"camera_height: expected a number or {batch} per-sample heights in metres, got shape {shape}")
