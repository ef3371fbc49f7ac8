"""DayToNight: the paper's compensation, BrightnessPeak then ImagingNoise, reproducibly seeded.

Seeding scheme (see ``docs/pipeline.md``):

* ``DayToNight(seed=S)(image, key=(epoch, index))`` (or a ``(B, 2)`` tensor of keys for a batch)
  draws sample ``i``'s parameters from a generator seeded with ``sample_seed(S, epoch, index)``,
  a 64-bit mix of the three numbers: the night of a sample depends on ``(S, epoch, index)`` only,
  whichever DataLoader worker renders it and whatever batch it is in.
* Without a key, draws come from the pipeline's own generator, seeded from ``S`` and re-seeded
  once in each DataLoader worker from ``torch.utils.data.get_worker_info().seed`` (which the
  DataLoader makes different per worker and per epoch), so workers never repeat each other.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from ._checks import check_image, check_int
from ._rng import check_seed, generator_from_state, generator_state
from .functional import night as night_fn
from .functional.camera import DEFAULT_CAMERA_HEIGHT, default_intrinsics
from .night import NightExposure, NightParams
from .params import Params, check_record, column
from .transforms import BrightnessPeak, BrightnessPeakParams, ImagingNoise, ImagingNoiseParams
from .transforms.base import Probability, RandomStages, batch_size_of
from .transforms.settings import DayToNightConfig

_MASK64 = (1 << 64) - 1
KEY_MAX = 2**63 - 1  # keys travel as int64 tensors
PRESETS = ("paper", "physical", "night", "bpg_only", "ing_only", "P", "N", "TL", "P+N", "P+TL")
LIGHT_PRESETS = PRESETS[:4]  # the presets that place light sources (the others are noise only)
# preset("night"): the ambient light and the camera's exposure are NightExposure's
# (functional.night); s_d is then set from them per sample, so its drawn range does not matter.
# Sky and far background (a sky= mask, depth +inf or beyond 60 m) are darker still: no lamp
# lights them. Pixels without depth are not sky: they are lit as the geometric prior says.
NIGHT_BACKGROUND = (0.2, 0.5)
# Auto-exposure target, mean linear luminance (encoded ~0.07-0.12): where the lights would
# make the frame brighter, the camera exposes it down (a lamp in a room), never up.
NIGHT_EXPOSURE = (0.005, 0.015)
# The placed lights' intensity against the ambient's illuminance, I / E_ambient in m^2 (the
# record's light_intensity is this times the ambient's exposed level): a lamp h metres from the
# surfaces it lights gives them E ~ I / h^2, and where N such lamps make a scene's ambient, each
# gives I / E ~ h^2 / N: 1-9 m^2 for h = 2-6 m (a porch or ceiling lamp to a residential street
# lamp) and N ~ 4 (lamps 3-5 mounting heights apart, EN 13201, light a point from both sides).
# Measured on the motorcycle's real depth: 4-36 m^2 (N = 1) floods the near surfaces with the
# reflections of the one lamp in view (structure correlation 0.55 at 128 px, 0.62 at 256 px;
# 0.63 and 0.70 with 1-9 m^2).
NIGHT_LIGHTS = (1.0, 9.0)
# Light-source size s_F as a fraction of the long side (paper: 0.5-2): at a night exposure the
# lights are the scene's main light, and a glare as large as the frame would hide what they
# light; a quarter to the whole long side (measured in docs/pipeline.md#the-night-preset).
NIGHT_FLARE_SCALE = (0.25, 1.0)


def _mix64(x: int) -> int:
    """SplitMix64 finaliser (Steele, Lea, Flood 2014): a bijective 64-bit avalanche mix."""
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9 & _MASK64
    x = (x ^ (x >> 27)) * 0x94D049BB133111EB & _MASK64
    return x ^ (x >> 31)


def sample_seed(seed: int, epoch: int, index: int) -> int:
    """The 62-bit seed of sample ``index`` in ``epoch`` for pipeline seed ``seed``.

    Each number is folded in through the SplitMix64 mix, so nearby keys give unrelated seeds.
    ``seed`` is an int in ``[0, 2**64 - 1]``, ``epoch`` and ``index`` ints in ``[0, 2**63 - 1]``.
    """
    h = _mix64(check_seed(seed))
    for name, part in (("epoch", epoch), ("index", index)):
        h = _mix64((h + 0x9E3779B97F4A7C15 + check_int(part, name, 0, KEY_MAX)) & _MASK64)
    return h >> 2


@dataclasses.dataclass(frozen=True)
class DayToNightParams(Params):
    """One record for the whole pipeline: which stages fired per sample and each stage's params.

    ``bpg`` and ``ing`` hold parameters for every sample; they are used where the stage fired.
    """

    bpg_fired: torch.Tensor = column("BrightnessPeak fired for the sample", "bool")
    ing_fired: torch.Tensor = column("ImagingNoise fired for the sample", "bool")
    bpg: BrightnessPeakParams
    ing: ImagingNoiseParams
    night: NightParams | None = None

    nested = {"bpg": BrightnessPeakParams, "ing": ImagingNoiseParams, "night": NightParams}

    def to_dict(self) -> dict:
        """:meth:`Params.to_dict`, without ``night`` where there is none (records of pipelines
        without a night exposure are as they were before it existed)."""
        data = super().to_dict()
        if self.night is None:
            del data["night"]
        return data

    @classmethod
    def from_dict(cls, data: dict, name: str | None = None):
        """:meth:`Params.from_dict`; a record without ``night`` has none."""
        if isinstance(data, dict) and "night" not in data:
            data = {**data, "night": None}
        return super().from_dict(data, name)


class DayToNight(RandomStages):
    """BrightnessPeak then ImagingNoise, each applied with its own probability (paper: 0.5 each,
    independent), on sRGB-encoded ``(3, H, W)`` or ``(B, 3, H, W)`` float tensors in [0, 1].

    Parameters
    ----------
    bpg, ing : BrightnessPeak, ImagingNoise, optional
        The stages; defaults ``BrightnessPeak()`` (physical lighting; it renders or loads the
        procedural light-source bank) and ``ImagingNoise()`` (the paper's). The paper's
        lighting is ``DayToNight.preset("paper")``.
    bpg_probability, ing_probability : float
        Probability that each stage fires for a sample (paper: 0.5, 0.5). Change them during
        training through these attributes (validated: a real number in [0, 1]), e.g. with
        :func:`ramp_probability` (the paper starts at step 20,000).
    seed : int, optional
        Pipeline seed ``S`` of the seeding scheme (module docstring), an int in
        ``[0, 2**64 - 1]``; None: a random one.
    night : NightExposure, optional
        A night exposure (``docs/pipeline.md``): the ambient light, auto-exposure and the
        capture's gain set BrightnessPeak's ``darken`` and ImagingNoise's ``ratio`` per sample,
        and images without depth get the geometric prior's. ``preset("night")`` has one.
    depth_estimator : callable, optional
        ``image (B, 3, H, W) -> depth (B, 1, H, W)`` (or ``(B, H, W)``), larger is farther, up to
        scale (made metric from ``camera_height``, as given depth) or metric with
        ``camera_height=None``: a monocular network the user has. Called, without gradients,
        where no depth is passed; without ``intrinsics``, KITTI's camera resized to the image.
        Not part of :meth:`to_dict`.

    Depth for the re-rendering (``depth``, ``intrinsics``, ``camera_height``, ``flat_ground``)
    is passed through to BrightnessPeak; ``sky`` ``(B, 1, H, W)`` bool marks the sky for a
    night exposure: its depth becomes +inf, so it gets ``background_darken`` and no reflection. In training, compensate only the depth network's input,
    never the pose network's or the loss images (paper Sec. 3.1).
    """

    stages = (("bpg", "bpg_probability"), ("ing", "ing_probability"))
    bpg_probability = Probability("Probability that BrightnessPeak fires for a sample; set it to any real number in [0, 1].")
    ing_probability = Probability("Probability that ImagingNoise fires for a sample; set it to any real number in [0, 1].")

    def __init__(
        self, bpg=None, ing=None, bpg_probability: float = 0.5, ing_probability: float = 0.5, seed=None, night=None, depth_estimator=None,
    ):
        settings = DayToNightConfig(bpg_probability=bpg_probability, ing_probability=ing_probability)
        self.bpg = BrightnessPeak() if bpg is None else _stage(bpg, BrightnessPeak, "bpg")
        self.ing = ImagingNoise() if ing is None else _stage(ing, ImagingNoise, "ing")
        self.night = None if night is None else _stage(night, NightExposure, "night")
        self.depth_estimator = _estimator(depth_estimator)
        self.bpg_probability, self.ing_probability = settings.bpg_probability, settings.ing_probability
        self.seed = int(torch.randint(0, 2**62, ()).item()) if seed is None else check_seed(seed)
        self._generator = torch.Generator().manual_seed(self.seed)
        self._worker_id = None

    @property
    def settings(self) -> DayToNightConfig:
        """The firing probabilities as they are now (they may be changed during training,
        e.g. with :func:`ramp_probability`; each assignment is checked)."""
        return DayToNightConfig(bpg_probability=self.bpg_probability, ing_probability=self.ing_probability)

    @classmethod
    def preset(cls, name: str, seed=None, bank=None, depth_estimator=None) -> DayToNight:
        """A named configuration. ``bank`` replaces the procedural light-source bank;
        ``depth_estimator``: see the class.

        * ``paper``: every choice of the paper, its lighting model included
          (``BrightnessPeak(lighting="paper")``), both stages at probability 0.5.
        * ``physical``: the library's defaults (physical lighting), both stages at 0.5.
        * ``night``: a relit night (beyond the paper), both stages always: an ambient light of
          a sampled level and colour and the camera's auto-exposure (:class:`NightExposure`),
          sky and far background darker still (:data:`NIGHT_BACKGROUND`, from depth or a
          ``sky=`` mask), the placed lights lighting the scene through the re-rendering (the
          geometric prior where there is no depth), then the sensor noise of that capture.
          Unlike the paper's ING, which restores the input's brightness, the frame stays dark.
        * ``bpg_only``, ``ing_only``: one stage at probability 1 (physical lighting).
        * ``P``, ``N``, ``TL``, ``P+N``, ``P+TL``: a noise composition of the paper's ablations,
          ING only, probability 1.
        """
        if name not in PRESETS:
            raise ValueError(f"name: expected one of {PRESETS}, got {name!r}")
        pipeline = cls._preset(name, seed, bank)
        return pipeline if depth_estimator is None else cls.from_any(pipeline, depth_estimator=depth_estimator)

    @classmethod
    def _preset(cls, name: str, seed, bank) -> DayToNight:
        """:meth:`preset` without the depth estimator."""
        if name == "paper":
            return cls(BrightnessPeak(bank, lighting="paper"), ImagingNoise(), 0.5, 0.5, seed)
        if name == "physical":
            return cls(BrightnessPeak(bank), ImagingNoise(), 0.5, 0.5, seed)
        if name == "night":
            bpg = BrightnessPeak(
                bank, scale_range=NIGHT_FLARE_SCALE, background_darken_range=NIGHT_BACKGROUND, exposure_target_range=NIGHT_EXPOSURE,
                light_intensity_range=NIGHT_LIGHTS,
            )
            return cls(bpg, ImagingNoise(), 1.0, 1.0, seed, night=NightExposure())
        if name == "bpg_only":
            return cls(BrightnessPeak(bank), ImagingNoise(), 1.0, 0.0, seed)
        from .flares import ProceduralBank

        noise = "P+TL" if name == "ing_only" else name
        bpg = BrightnessPeak(ProceduralBank(lazy=True) if bank is None else bank)  # never fires
        return cls(bpg, ImagingNoise(noise=noise), 0.0, 1.0, seed)

    @classmethod
    def from_any(cls, pipeline=None, **kwargs) -> DayToNight:
        """A pipeline from a ``DayToNight``, its :meth:`to_dict`, or (None) constructor kwargs.

        The adapters' constructors take any of the three. ``depth_estimator`` alone may come
        with a pipeline: the result is a copy of it (sharing its stages) with that estimator.
        """
        if pipeline is None:
            return cls(**kwargs)
        if set(kwargs) == {"depth_estimator"}:
            base = cls.from_any(pipeline)
            copy = cls.__new__(cls)
            copy.__setstate__(base.__getstate__())  # its own generator, in the same state
            copy.depth_estimator = _estimator(kwargs["depth_estimator"])
            return copy
        if kwargs:
            raise TypeError(f"DayToNight: pass either pipeline or pipeline kwargs, got both (pipeline and {sorted(kwargs)})")
        if isinstance(pipeline, dict):
            return cls.from_dict(pipeline)
        if not isinstance(pipeline, cls):
            raise TypeError(f"pipeline: expected a daynight_aug.DayToNight, its to_dict(), or None, got {type(pipeline).__name__}")
        return pipeline

    def prepare(self, device="cpu") -> DayToNight:
        """Build the light sources' working copies on ``device`` now (:meth:`BrightnessPeak.prepare`);
        returns ``self``."""
        self.bpg.prepare(device)
        return self

    # -- randomness -------------------------------------------------------------------------------

    def generator_for(self, key) -> list[torch.Generator]:
        """One generator per sample from keys ``(epoch, index)`` or a ``(B, 2)`` tensor of them.

        Epochs and indices are ints in ``[0, 2**63 - 1]``; floats are refused, never truncated.
        """
        return [torch.Generator().manual_seed(sample_seed(self.seed, e, i)) for e, i in _keys(key)]

    def _own_generator(self) -> torch.Generator:
        info = torch.utils.data.get_worker_info()
        if info is not None and self._worker_id != info.id:
            # the worker seed differs per worker and epoch; mixing in the pipeline seed makes
            # DayToNight(seed=0) and seed=1 differ inside workers too
            self._generator = torch.Generator().manual_seed(sample_seed(self.seed, info.seed % 2**63, 0))
            self._worker_id = info.id
        return self._generator

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_generator"] = generator_state(self._generator)  # picklable for spawn workers
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state, _generator=generator_from_state(state["_generator"]))

    # -- parameters and application ------------------------------------------------------------

    def sample_params(self, batch_shape, generator: torch.Generator | None = None) -> DayToNightParams:
        """Draw a record for ``B`` samples from one generator (fired flags first, then BPG, ING)."""
        b = batch_size_of(batch_shape)
        g = self._own_generator() if generator is None else generator
        fired = self.sample_fired(b, g)
        bpg, ing = self.bpg.sample_params(b, g), self.ing.sample_params(b, g)
        return DayToNightParams(**fired, bpg=bpg, ing=ing, night=None if self.night is None else self.night.sample_params(b, g))

    def sample_params_for_keys(self, key) -> DayToNightParams:
        """One record per key, each drawn from its own keyed generator, concatenated."""
        return DayToNightParams.cat(self.sample_params(1, g) for g in self.generator_for(key))

    def check_params(self, params, name: str = "params") -> None:
        """Raise ``TypeError``/``ValueError`` naming the field (e.g. ``params.bpg.cct``) for a
        record this pipeline cannot apply; cheap (the fields are ``(B,)``-sized)."""
        if not isinstance(params, DayToNightParams):
            hint = " (DayToNightParams.from_dict reads a to_dict() record)" if isinstance(params, dict) else ""
            raise TypeError(f"{name}: expected a DayToNightParams record, got {type(params).__name__}{hint}")
        check_record(params, name)
        self.bpg.check_params(params.bpg, f"{name}.bpg")
        self.ing.check_params(params.ing, f"{name}.ing")
        if (params.night is None) != (self.night is None):
            expected = "no night draws" if self.night is None else "a record with night draws"
            raise ValueError(f"{name}.night: this pipeline expects {expected}, got {'none' if params.night is None else 'some'}")

    def apply(self, image: torch.Tensor, params: DayToNightParams, **aux) -> torch.Tensor:
        """Deterministic given ``params``; stages run only on the samples where they fired.

        The record is validated first (:meth:`check_params`); a BrightnessPeak record sampled
        but not resolved is resolved from ``aux`` on the samples where it fired
        (:meth:`RandomStages.apply_stages`). Never returns the input's storage.
        """
        batched, was_unbatched = check_image(image)
        self._check_record(params, batched)
        self.bpg.check_apply_aux(aux)
        aux = self._scene_aux(batched, params, aux)
        if params.night is not None:  # resolved before the ambient joins the stage's inputs
            params = dataclasses.replace(params, bpg=self.bpg.resolved(params.bpg, batched, **aux))
        out = self.apply_stages(batched, params, self._with_ambient(batched, params, aux), stage_aux=("bpg",))
        return out[0] if was_unbatched else out

    def _scene_aux(self, batched: torch.Tensor, params, aux: dict) -> dict:
        """``aux`` with depth where none is given (:meth:`_depth_aux`) and the ``sky`` mask, if
        any, made infinitely far in it (it then gets the background factor and no reflection)."""
        sky = _sky_mask(aux.get("sky"), batched)
        aux = self._depth_aux(batched, params, {k: v for k, v in aux.items() if k != "sky"})
        if sky is None:
            return aux
        if self.night is None:
            raise ValueError("sky: a sky mask is used by a night exposure (DayToNight(night=...), preset('night')), this pipeline has none")
        depth = aux.get("depth")
        if not isinstance(depth, torch.Tensor) or depth.numel() != sky.numel():
            raise ValueError(f"sky: expected depth of the image's size to mark the sky in (given, estimated or the prior's; not flat_ground), got {type(depth).__name__}")
        return {**aux, "depth": torch.where(sky.to(depth.device), torch.full((), math.inf, dtype=depth.dtype, device=depth.device), depth.reshape(sky.shape))}

    def _depth_aux(self, batched: torch.Tensor, params, aux: dict) -> dict:
        """``aux`` with depth where none is given: the ``depth_estimator``'s, else (with a night
        exposure) the geometric prior's (metric, so ``camera_height`` becomes None)."""
        if aux.get("depth") is not None or aux.get("flat_ground", False) is True:
            return aux
        if self.depth_estimator is not None:
            intrinsics = aux.get("intrinsics")
            if intrinsics is None:
                intrinsics = default_intrinsics(*batched.shape[-2:], batched.shape[0], batched.device)
            return {**aux, "depth": _estimated_depth(self.depth_estimator, batched), "intrinsics": intrinsics}
        if isinstance(params, DayToNightParams) and params.night is not None and self.night is not None:
            depth, intrinsics = self.night.prior_depth(batched, params.night, aux.get("intrinsics"), aux.get("camera_height", DEFAULT_CAMERA_HEIGHT))
            return {**aux, "depth": depth, "intrinsics": intrinsics, "camera_height": None}
        return aux

    def _with_ambient(self, batched: torch.Tensor, params: DayToNightParams, aux: dict) -> dict:
        """``aux`` and, with a night exposure, BrightnessPeak's ``ambient`` colour factor."""
        if params.night is None:
            return aux
        return {**aux, "ambient": night_fn.ambient_multiplier(params.night.ambient_cct.to(batched.device), params.bpg.gamma.to(batched.device))}

    def _check_record(self, params: DayToNightParams, batched: torch.Tensor) -> None:
        """:meth:`check_params`, and one record sample per image of ``batched``."""
        self.check_params(params)
        if params.batch_size != batched.shape[0]:
            raise ValueError(f"params: expected a record of {batched.shape[0]} samples, got {params.batch_size}")

    def __call__(self, image, key=None, generator=None, return_params: bool = False, **aux):
        """Sample (from ``key`` or ``generator`` or the pipeline's own generator) and apply.

        ``aux`` (depth, intrinsics, camera_height, flat_ground, avoid) goes to BrightnessPeak; with
        depth, the returned record holds the resolved metric scale and light positions, with
        ``avoid`` the light centres moved off the objects (:meth:`BrightnessPeak.resolve`).
        ``sky``: see the class. With a night exposure, the record holds the exposure's
        ``bpg.darken``, ``bpg.light_intensity`` and ``ing.ratio``.
        """
        batched, was_unbatched = check_image(image)
        b = batched.shape[0]
        if key is not None:
            params = self.sample_params_for_keys(key)
            if params.batch_size != b:
                raise ValueError(f"key: expected {b} keys for {b} images, got {params.batch_size}")
        else:
            params = self.sample_params(b, generator)
        aux = self._scene_aux(batched, params, aux)
        params = dataclasses.replace(params, bpg=self.bpg.resolve(params.bpg, batched, **aux))
        if params.night is not None:
            darken, ratio, level = self.night.expose(batched, params.night, params.bpg.gamma, params.bpg.exposure_target)
            bpg = params.bpg
            intensity = bpg.light_intensity * level.to(bpg.light_intensity.device)[:, None]  # NIGHT_LIGHTS: J / E_ambient
            params = dataclasses.replace(
                params, bpg=dataclasses.replace(bpg, darken=darken.to(bpg.darken.device), light_intensity=intensity),
                ing=dataclasses.replace(params.ing, ratio=ratio.to(params.ing.ratio.device)),
            )
        self._check_record(params, batched)
        out = self.apply_stages(batched, params, self._with_ambient(batched, params, self.bpg.apply_aux(aux)), stage_aux=("bpg",))
        out = out[0] if was_unbatched else out
        return (out, params) if return_params else out

    # -- configuration ---------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """JSON-safe configuration (the light-source bank by its description; ``night`` only
        where there is a night exposure; the ``depth_estimator`` is not saved)."""
        data = {"seed": self.seed, **self.settings.to_dict(), "bpg": self.bpg.config(), "ing": self.ing.config()}
        if self.night is not None:
            data["night"] = self.night.config()
        return data

    @classmethod
    def from_dict(cls, data: dict) -> DayToNight:
        """Rebuild a pipeline from :meth:`to_dict`."""
        from .flares import from_description

        bpg = dict(data["bpg"])
        bank = from_description(bpg.pop("bank"))
        night = None if data.get("night") is None else NightExposure(**data["night"])
        return cls(
            BrightnessPeak(bank, **bpg), ImagingNoise(**data["ing"]), data["bpg_probability"], data["ing_probability"], data["seed"], night=night,
        )

    def __repr__(self) -> str:
        return (
            f"DayToNight(bpg={self.bpg!r}, ing={self.ing!r}, bpg_probability={self.bpg_probability}, "
            f"ing_probability={self.ing_probability}, seed={self.seed}"
            + ("" if self.night is None else f", night={self.night!r}")
            + ("" if self.depth_estimator is None else f", depth_estimator={self.depth_estimator!r}")
            + ")"
        )


def ramp_probability(step: int, start: int = 20_000, ramp_steps: int = 0, final: float = 0.5) -> float:
    """Stage probability at training ``step``: 0 before ``start``, then a linear ramp over
    ``ramp_steps`` steps to ``final`` (paper: compensation from step 20,000, probability 0.5).

    >>> [ramp_probability(s, start=10, ramp_steps=10) for s in (0, 10, 15, 20, 99)]
    [0.0, 0.0, 0.25, 0.5, 0.5]
    """
    if step < start:
        return 0.0
    if ramp_steps <= 0:
        return float(final)
    return float(final) * min(1.0, (step - start) / ramp_steps)


def _stage(value, kind: type, name: str):
    """``value`` if it is a ``kind`` (or a subclass), else ``TypeError`` naming ``name``."""
    if not isinstance(value, kind):
        raise TypeError(f"{name}: expected a daynight_aug.{kind.__name__} or None, got {type(value).__name__}")
    return value


def _estimator(value):
    """``value`` if it is a callable or None, else ``TypeError``."""
    if value is not None and not callable(value):
        raise TypeError(f"depth_estimator: expected a callable image -> depth or None, got {type(value).__name__}")
    return value


def _estimated_depth(estimator, image: torch.Tensor) -> torch.Tensor:
    """The estimator's depth of ``image`` as ``(B, 1, H, W)`` in the image's dtype, checked."""
    with torch.no_grad():
        depth = estimator(image)
    b, _, h, w = image.shape
    if not isinstance(depth, torch.Tensor):
        raise TypeError(f"depth_estimator: expected it to return a torch.Tensor, got {type(depth).__name__}")
    if tuple(depth.shape) not in ((b, 1, h, w), (b, h, w)):
        raise ValueError(f"depth_estimator: expected it to return depth of shape {(b, 1, h, w)} or {(b, h, w)}, got {tuple(depth.shape)}")
    return depth.reshape(b, 1, h, w).to(image)


def _sky_mask(sky, image: torch.Tensor):
    """A ``sky`` mask as ``(B, 1, H, W)`` bool on the image's device, or None."""
    if sky is None:
        return None
    b, _, h, w = image.shape
    if not isinstance(sky, torch.Tensor) or sky.dtype != torch.bool:
        raise TypeError(f"sky: expected a bool torch.Tensor, got {getattr(sky, 'dtype', type(sky).__name__)}")
    if tuple(sky.shape) not in ((b, 1, h, w), (b, h, w), (1, h, w), (h, w)):
        raise ValueError(f"sky: expected a mask of shape {(b, 1, h, w)} or {(b, h, w)}, got {tuple(sky.shape)}")
    return sky.reshape(-1, 1, h, w).expand(b, 1, h, w).to(image.device)


def _keys(key) -> list[tuple[int, int]]:
    """``[(epoch, index), ...]`` from one key or a ``(B, 2)`` tensor, array or sequence of keys."""
    rows = key.tolist() if hasattr(key, "tolist") else key
    if not isinstance(rows, (list, tuple)):
        raise TypeError(f"key: expected (epoch, index) or a (B, 2) tensor of keys, got {type(key).__name__}")
    if len(rows) == 2 and not any(isinstance(part, (list, tuple)) for part in rows):
        rows = [rows]
    if not rows:
        raise ValueError("key: expected at least one (epoch, index) key, got none")
    keys = []
    for b, row in enumerate(rows):
        if not isinstance(row, (list, tuple)) or len(row) != 2:
            shape = tuple(key.shape) if hasattr(key, "shape") else key
            raise ValueError(f"key: expected (epoch, index) or a (B, 2) tensor of keys, got {shape!r}")
        keys.append(tuple(check_int(part, f"key[{b}][{j}]", 0, KEY_MAX) for j, part in enumerate(row)))
    return keys
