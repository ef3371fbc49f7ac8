"""BrightnessPeak: the paper's Brightness Peak Generator (BPG, Sec. 3.3), light sources part."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .._checks import Interval, check_bank, require
from ..flares.memory import check_light_source
from ..functional import flare as fn
from ..functional import clearance, shading
from ..functional.camera import DEFAULT_CAMERA_HEIGHT
from ..scene import Scene
from .base import RandomTransform
from .placement import LightPlacement, resolve_lights
from .records import BrightnessPeakParams
from .samplers import BrightnessPeakSampler, light_counts  # noqa: F401  (light_counts: its old home)
from .settings import BLUR_REFERENCE_SIZE, COLOUR_MODES, LIGHTING_MODELS, PHYSICAL_SHININESS, PLACEMENTS, BrightnessPeakConfig  # noqa: F401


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
        With depth: an extra factor on ``s_d`` for sky and far background (depth +inf or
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
    composited. ``avoid=`` (``__call__``, :meth:`resolve`) keeps the lights off labelled objects.

    The settings are declared in :class:`~daynight_aug.transforms.settings.BrightnessPeakConfig`
    (``self.settings``; each readable as an attribute), the draws made by
    :class:`~daynight_aug.transforms.samplers.BrightnessPeakSampler` (``self.sampler``).
    """

    config_type = BrightnessPeakConfig
    params_type = BrightnessPeakParams
    resolve_only = ("avoid",)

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
        settings = {k: v for k, v in locals().items() if k not in ("self", "bank")}  # the arguments, by name
        self.settings = BrightnessPeakConfig(**settings)
        if bank is not None:
            check_bank(bank)
        else:
            from ..flares import ProceduralBank

            bank = ProceduralBank()
        if len(bank) == 0:
            raise ValueError("bank: expected a light-source bank with at least one image, got an empty one")
        self.bank = bank
        self.sampler = BrightnessPeakSampler(self.settings, len(bank))
        self._working: dict[tuple[int, str], torch.Tensor] = {}

    def config(self) -> dict:
        """JSON-safe constructor arguments, the bank by its description (``bank.describe()``):
        ``BrightnessPeak(bank=flares.from_description(c.pop("bank")), **c)`` rebuilds it."""
        return {"bank": self.bank.describe(), **self.settings.to_dict()}

    @property
    def max_lights(self) -> int:
        """Largest possible ``N_F``: ``max(round(F_max / s_F_min), 1)``."""
        return self.settings.max_lights

    def record_bounds(self) -> dict:
        """``light_index`` within the bank."""
        return {"light_index": Interval(0, len(self.bank) - 1)}

    def needs_resolving(self, params: BrightnessPeakParams, depth=None, flat_ground=False, **aux) -> bool:
        """Whether a call with this depth (or ``flat_ground``) must first resolve the record's
        depth-dependent fields (see :func:`_needs_resolving`)."""
        if depth is None and flat_ground is False:
            return False
        return _needs_resolving(params)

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

    def apply_transform(self, batched: torch.Tensor, params: BrightnessPeakParams, **aux) -> torch.Tensor:
        """The base class's, with the record as given (on the CPU where it was sampled) kept
        for the reads that decide the work: no host sync for them where the image is on CUDA."""
        return super().apply_transform(batched, params, host=params, **aux)

    def _apply(
        self, image: torch.Tensor, params: BrightnessPeakParams, depth=None, intrinsics=None,
        camera_height=DEFAULT_CAMERA_HEIGHT, flat_ground: bool = False, host=None, ambient=None,
    ) -> torch.Tensor:
        """``ambient`` (B, 3, 1, 1), optional: a factor in [0, 1] on the day image in Eq. 4 only,
        not in the albedo (``functional.night.ambient_multiplier``: the night's ambient colour)."""
        b, _, h, w = image.shape
        lit_day = image if ambient is None else image * ambient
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
        scene = Scene.from_inputs(image, depth, intrinsics, camera_height, flat_ground)
        if scene is None:
            return self._composite(lit_day, light_sum, params, host)
        measured = scene.measured  # a flat-ground depth knows nothing of the sky
        intrinsics = scene.intrinsics
        metric = scene.depth * params.metric_scale.reshape(-1, 1, 1, 1)
        if self.lighting == "paper":  # paper Eq. 6: I_LR = I_L + sum_i I_R, after Eq. 4
            reflected = self.reflections(image, params, lights, metric, intrinsics)
            darkened = self._darken_background(lit_day, params, metric, measured)
            return torch.clamp(self._composite(darkened, light_sum, params, host) + reflected, 0.0, 1.0)
        # the placed lights are this call's own tensor: the kernel adds the reflections into it
        lit = self.reflections(image, params, lights, metric, intrinsics, add_to=light_sum)
        return self._composite(self._darken_background(lit_day, params, metric, measured), lit, params, host)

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
        """(B, 1, H, W): ``background_darken`` on sky and far pixels (depth +inf or beyond
        ``far_depth``), 1 elsewhere; applied to the day image before Eq. 4. On CPU, where no
        sample darkens its background (the default), None (no full-image passes)."""
        factor = params.background_darken.to(metric_depth).reshape(-1, 1, 1, 1)
        if metric_depth.device.type == "cpu" and bool((factor == 1).all()):  # no host sync on CPU
            return None
        far = metric_depth > self.far_depth  # +inf (sky) too; 0 and NaN are unknown, not sky
        return torch.where(far, factor, torch.ones((), dtype=metric_depth.dtype, device=metric_depth.device))

    def reflections(self, image, params, lights, metric_depth, intrinsics, add_to=None) -> torch.Tensor:
        """Sum of the reflections of every light, (B, 3, H, W), in the domain the lighting model
        adds them in (physical: Eq. 4's linear space; paper: the encoded output). With
        ``add_to`` (B, 3, H, W), ``add_to`` plus that sum (in place where the CPU kernel runs
        and ``add_to`` is ``torch.channels_last``).

        :func:`functional.shading.reflections <daynight_aug.functional.shading.reflections>`
        computes them (and picks the fused CPU kernel or the torch path) from this record's
        lights. Samples whose scale could not be recovered (``params.scale_fallback``) get none.
        """
        lit = params.light_mask & ~params.scale_fallback[:, None]
        colour = light_colour(lights)[:, None, :].expand(-1, params.light_mask.shape[1], -1)
        if self.lighting == "paper":  # s_F per light
            weight = lit * (params.scale * self.reflection_gain).to(lit.device, torch.float32)[:, None]
        else:  # J per light
            weight = params.light_intensity.to(image) * lit * self.reflection_gain
        return shading.reflections(
            image, metric_depth, intrinsics, params.light_position.to(image), colour, weight, params.gamma.to(image),
            lighting=self.lighting, normals=self.normals, shading_scale=self.shading_scale, shininess=self.shininess,
            specular_f0=self.specular_f0, min_distance=self.min_light_distance, k_d=self.k_d, k_s=self.k_s, add_to=add_to,
        )

    def resolve(self, params, image, depth=None, intrinsics=None, camera_height=DEFAULT_CAMERA_HEIGHT, flat_ground=False, avoid=None):
        """Metric scale, fallback flag and light positions from the depth, recorded in ``params``
        (:func:`~daynight_aug.transforms.placement.resolve_lights`).

        ``avoid`` (bool mask or xyxy pixel boxes): lights moved off those objects, or turned off
        where no room is left (:func:`~daynight_aug.functional.clearance.spare_lights`).

        Without depth (and ``flat_ground=False``) nothing more is filled in. Each sample is
        resolved from its own depth only, so a batch gives its samples' records exactly.
        The resolved fields are on the depth's device, the others where they were.
        """
        batched = image if image.ndim == 4 else image[None]
        if avoid is not None:
            params = clearance.spare_lights(params, avoid, batched.shape[-2:])
        scene = Scene.from_inputs(batched, depth, intrinsics, camera_height, flat_ground)
        return params if scene is None else self.resolve_scene(params, scene)

    def resolve_scene(self, params, scene: Scene):
        """:meth:`resolve` from a checked :class:`~daynight_aug.scene.Scene`."""
        return resolve_lights(params, scene, LightPlacement.of(self))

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

    def _repr_head(self) -> str:
        """The bank by its ``describe()`` (or its repr, for in-memory banks)."""
        try:
            bank = self.bank.describe()
        except (TypeError, AttributeError):
            bank = self.bank
        return f"bank={bank!r}"

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_working"] = {}  # rebuilt lazily in each worker
        return state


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


def light_colour(lights: torch.Tensor) -> torch.Tensor:
    """Colour ``I_F`` of each light source (B, 3): its mean linear colour, scaled to max 1."""
    mean = lights.mean(dim=(-2, -1))
    return mean / mean.amax(dim=1, keepdim=True).clamp(min=1e-12)


