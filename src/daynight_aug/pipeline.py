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

import torch

from ._checks import check_image
from ._rng import generator_from_state, generator_state
from .params import Params
from .transforms import BrightnessPeak, BrightnessPeakParams, ImagingNoise, ImagingNoiseParams
from .transforms.base import batch_size_of

_MASK64 = (1 << 64) - 1
PRESETS = ("paper", "bpg_only", "ing_only", "P", "N", "TL", "P+N", "P+TL")


def _mix64(x: int) -> int:
    """SplitMix64 finaliser (Steele, Lea, Flood 2014): a bijective 64-bit avalanche mix."""
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9 & _MASK64
    x = (x ^ (x >> 27)) * 0x94D049BB133111EB & _MASK64
    return x ^ (x >> 31)


def sample_seed(seed: int, epoch: int, index: int) -> int:
    """The 62-bit seed of sample ``index`` in ``epoch`` for pipeline seed ``seed``.

    Each number is folded in through the SplitMix64 mix, so nearby keys give unrelated seeds.
    """
    h = _mix64(int(seed) & _MASK64)
    for part in (epoch, index):
        h = _mix64((h + 0x9E3779B97F4A7C15 + (int(part) & _MASK64)) & _MASK64)
    return h >> 2


@dataclasses.dataclass(frozen=True)
class DayToNightParams(Params):
    """One record for the whole pipeline: which stages fired per sample and each stage's params.

    ``bpg`` and ``ing`` hold parameters for every sample; they are used where the stage fired.
    """

    bpg_fired: torch.Tensor
    ing_fired: torch.Tensor
    bpg: BrightnessPeakParams
    ing: ImagingNoiseParams

    nested = {"bpg": BrightnessPeakParams, "ing": ImagingNoiseParams}


class DayToNight:
    """BrightnessPeak then ImagingNoise, each applied with its own probability (paper: 0.5 each,
    independent), on sRGB-encoded ``(3, H, W)`` or ``(B, 3, H, W)`` float tensors in [0, 1].

    Parameters
    ----------
    bpg, ing : BrightnessPeak, ImagingNoise, optional
        The stages; defaults are the paper's (``BrightnessPeak()`` renders or loads the
        procedural light-source bank).
    bpg_probability, ing_probability : float
        Probability that each stage fires for a sample (paper: 0.5, 0.5). Change them during
        training, e.g. with :func:`ramp_probability` (the paper starts at step 20,000).
    seed : int, optional
        Pipeline seed ``S`` of the seeding scheme (module docstring); None: a random one.

    Depth for the re-rendering (``depth``, ``intrinsics``, ``camera_height``, ``flat_ground``)
    is passed through to BrightnessPeak. In training, compensate only the depth network's input,
    never the pose network's or the loss images (paper Sec. 3.1).
    """

    def __init__(self, bpg=None, ing=None, bpg_probability: float = 0.5, ing_probability: float = 0.5, seed=None):
        self.bpg = BrightnessPeak() if bpg is None else bpg
        self.ing = ImagingNoise() if ing is None else ing
        self.bpg_probability = _probability(bpg_probability, "bpg_probability")
        self.ing_probability = _probability(ing_probability, "ing_probability")
        self.seed = int(torch.randint(0, 2**62, ()).item()) if seed is None else int(seed)
        self._generator = torch.Generator().manual_seed(self.seed)
        self._worker_id = None

    @classmethod
    def preset(cls, name: str, seed=None, bank=None) -> DayToNight:
        """``paper`` (both stages at 0.5), ``bpg_only``, ``ing_only`` (each at probability 1), or a
        noise composition of the paper's ablations (``P``, ``N``, ``TL``, ``P+N``, ``P+TL``: ING
        only, probability 1). ``bank`` replaces the procedural light-source bank."""
        if name not in PRESETS:
            raise ValueError(f"name: expected one of {PRESETS}, got {name!r}")
        if name == "paper":
            return cls(BrightnessPeak(bank), ImagingNoise(), 0.5, 0.5, seed)
        if name == "bpg_only":
            return cls(BrightnessPeak(bank), ImagingNoise(), 1.0, 0.0, seed)
        from .flares import ProceduralBank

        noise = "P+TL" if name == "ing_only" else name
        bpg = BrightnessPeak(ProceduralBank(lazy=True) if bank is None else bank)  # never fires
        return cls(bpg, ImagingNoise(noise=noise), 0.0, 1.0, seed)

    @classmethod
    def from_any(cls, pipeline=None, **kwargs) -> DayToNight:
        """A pipeline from a ``DayToNight``, its :meth:`to_dict`, or (None) constructor kwargs.

        The adapters' constructors take any of the three.
        """
        if pipeline is None:
            return cls(**kwargs)
        if kwargs:
            raise TypeError(f"DayToNight: pass either pipeline or pipeline kwargs, got both (pipeline and {sorted(kwargs)})")
        if isinstance(pipeline, dict):
            return cls.from_dict(pipeline)
        if not isinstance(pipeline, cls):
            raise TypeError(f"pipeline: expected a daynight_aug.DayToNight, its to_dict(), or None, got {type(pipeline).__name__}")
        return pipeline

    # -- randomness -------------------------------------------------------------------------------

    def generator_for(self, key) -> list[torch.Generator]:
        """One generator per sample from keys ``(epoch, index)`` or a ``(B, 2)`` tensor of them."""
        keys = torch.as_tensor(key, dtype=torch.int64)
        if keys.ndim == 1:
            keys = keys[None]
        if keys.ndim != 2 or keys.shape[1] != 2:
            raise ValueError(f"key: expected (epoch, index) or a (B, 2) tensor of keys, got shape {tuple(keys.shape)}")
        return [torch.Generator().manual_seed(sample_seed(self.seed, e, i)) for e, i in keys.tolist()]

    def _own_generator(self) -> torch.Generator:
        info = torch.utils.data.get_worker_info()
        if info is not None and self._worker_id != info.id:
            self._generator = torch.Generator().manual_seed(info.seed % 2**62)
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
        bpg_fired = torch.rand(b, generator=g) < self.bpg_probability
        ing_fired = torch.rand(b, generator=g) < self.ing_probability
        return DayToNightParams(bpg_fired, ing_fired, self.bpg.sample_params(b, g), self.ing.sample_params(b, g))

    def sample_params_for_keys(self, key) -> DayToNightParams:
        """One record per key, each drawn from its own keyed generator, concatenated."""
        return DayToNightParams.cat(self.sample_params(1, g) for g in self.generator_for(key))

    def apply(self, image: torch.Tensor, params: DayToNightParams, **aux) -> torch.Tensor:
        """Deterministic given ``params``; stages run only on the samples where they fired."""
        batched, was_unbatched = check_image(image)
        if params.batch_size != batched.shape[0]:
            raise ValueError(f"params: expected a record of {batched.shape[0]} samples, got {params.batch_size}")
        out = batched
        for fired, stage, stage_params, stage_aux in (
            (params.bpg_fired, self.bpg, params.bpg, aux),
            (params.ing_fired, self.ing, params.ing, {}),
        ):
            index = torch.nonzero(fired).squeeze(1)
            if index.numel() == 0:
                continue
            sub_aux = {k: _select(v, index, batched.shape[0]) for k, v in stage_aux.items()}
            done = stage.apply(out.index_select(0, index.to(out.device)), stage_params.select(index), **sub_aux)
            out = out.index_copy(0, index.to(out.device), done) if index.numel() < out.shape[0] else done
        return out[0] if was_unbatched else out

    def __call__(self, image, key=None, generator=None, return_params: bool = False, **aux):
        """Sample (from ``key`` or ``generator`` or the pipeline's own generator) and apply.

        ``aux`` (depth, intrinsics, camera_height, flat_ground) goes to BrightnessPeak; with depth,
        the returned record holds the resolved metric scale and light positions.
        """
        batched, _ = check_image(image)
        b = batched.shape[0]
        if key is not None:
            params = self.sample_params_for_keys(key)
            if params.batch_size != b:
                raise ValueError(f"key: expected {b} keys for {b} images, got {params.batch_size}")
        else:
            params = self.sample_params(b, generator)
        params = dataclasses.replace(params, bpg=self.bpg.resolve(params.bpg, batched, **aux))
        out = self.apply(image, params, **aux)
        return (out, params) if return_params else out

    # -- configuration ---------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """JSON-safe configuration (the light-source bank by its description)."""
        return {
            "seed": self.seed,
            "bpg_probability": self.bpg_probability,
            "ing_probability": self.ing_probability,
            "bpg": self.bpg.config(),
            "ing": self.ing.config(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> DayToNight:
        """Rebuild a pipeline from :meth:`to_dict`."""
        from .flares import from_description

        bpg = dict(data["bpg"])
        bank = from_description(bpg.pop("bank"))
        return cls(BrightnessPeak(bank, **bpg), ImagingNoise(**data["ing"]), data["bpg_probability"], data["ing_probability"], data["seed"])

    def __repr__(self) -> str:
        return f"DayToNight(bpg_probability={self.bpg_probability}, ing_probability={self.ing_probability}, seed={self.seed}, ing={self.ing!r})"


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


def _probability(value, name: str) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name}: expected a probability in [0, 1], got {value}")
    return value


def _select(value, index: torch.Tensor, batch: int):
    """Rows ``index`` of a per-sample auxiliary input ((B, ...) depth or (B, 3, 3) intrinsics);
    anything else (a shared (3, 3) matrix, a scalar height, a flag) passes unchanged."""
    shared_matrix = isinstance(value, torch.Tensor) and value.shape == (3, 3)
    if isinstance(value, torch.Tensor) and value.ndim >= 1 and value.shape[0] == batch and not shared_matrix:
        return value.index_select(0, index.to(value.device))
    return value
