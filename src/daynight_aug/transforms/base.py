"""The transform protocol: declared settings, a separate sampler, and public hooks.

A transform is thin (the kornia shape: ``generate_parameters`` / ``apply_transform``):

* ``settings``: a frozen config dataclass (``transforms.settings``) whose field metadata drives
  the constructor's validation, :meth:`RandomTransform.config`, ``__repr__`` and the read-only
  attributes of the same names (``bpg.scale_range``);
* ``sampler``: draws a record (:mod:`daynight_aug.transforms.samplers`), called by
  :meth:`RandomTransform.sample_params`;
* :meth:`~RandomTransform.resolve` fills in what depends on the data (BrightnessPeak: the
  depth), :meth:`~RandomTransform.check_params` checks a record against its field metadata
  (``params.column``), :meth:`~RandomTransform.apply_transform` computes on a checked image and
  record.

:class:`RandomStages` is the base of containers of such stages, each firing per sample with its
probability (``DayToNight``).
"""

from __future__ import annotations

import dataclasses
import numbers
import operator
from typing import ClassVar

import torch

from .._checks import check_image, check_probability
from .._config import Settings, spec_of
from ..params import Params, check_record
from ..sampling import bernoulli


def batch_size_of(batch_shape) -> int:
    """``B`` from an int or a shape tuple whose first entry is ``B``."""
    size = batch_shape if isinstance(batch_shape, int) else (tuple(batch_shape) or (None,))[0]
    if not isinstance(size, int) or size < 1:
        raise ValueError(f"batch_shape: expected a positive int or a shape (B, ...), got {batch_shape!r}")
    return size


class RandomTransform:
    """Base class of the batched transforms.

    Subclasses set ``config_type`` (their settings dataclass) and ``params_type`` (their record
    class), build ``self.settings`` and ``self.sampler`` (a callable ``(B, generator) -> Params``)
    in ``__init__``, and implement ``_apply(image, params, **aux)`` on a validated float32
    ``(B, 3, H, W)`` image and a checked record. ``apply`` and ``__call__`` handle validation,
    ``(3, H, W)`` inputs and float16/bfloat16 dtypes.
    """

    config_type: ClassVar[type[Settings]]
    params_type: ClassVar[type[Params]]
    # Auxiliary inputs of ``__call__`` that only ``resolve`` reads: the record then holds what
    # they decided, so ``apply`` replays it without them.
    resolve_only: tuple[str, ...] = ()

    def __init_subclass__(cls, **kwargs):
        """Each setting readable as an attribute of the transform (read-only: build a new
        transform to change one)."""
        super().__init_subclass__(**kwargs)
        config_type = cls.__dict__.get("config_type")
        for field in dataclasses.fields(config_type) if config_type is not None else ():
            if field.name not in cls.__dict__:
                setattr(cls, field.name, property(operator.attrgetter(f"settings.{field.name}"), doc=spec_of(field).doc))

    # -- hooks ----------------------------------------------------------------------------------

    def sample_params(self, batch_shape, generator: torch.Generator | None = None) -> Params:
        """Draw a record of ``B`` samples on the CPU from ``generator`` (the sampler's fixed order)."""
        return self.sampler(batch_size_of(batch_shape), generator)

    def resolve(self, params: Params, image: torch.Tensor, **aux) -> Params:
        """Fill in the parts of a record that depend on the data (e.g. depth); default: none."""
        return params

    def needs_resolving(self, params: Params, **aux) -> bool:
        """Whether a call with ``aux`` must first fill in what :meth:`resolve` fills in; default: never."""
        return False

    def resolved(self, params: Params, batched: torch.Tensor, **aux) -> Params:
        """``params`` resolved from ``aux`` (on the float32 working image) where
        :meth:`needs_resolving` says a call must first do so: a sampled record given to
        ``apply``. ``__call__`` resolves every record it samples itself."""
        return self.resolve(params, working_image(batched), **aux) if self.needs_resolving(params, **aux) else params

    def record_bounds(self) -> dict:
        """Intervals of record fields that depend on this transform (e.g. its bank's size),
        replacing their field metadata's in :meth:`check_params`; default: none."""
        return {}

    def check_params(self, params: Params, name: str = "params") -> None:
        """Raise ``TypeError``/``ValueError`` naming ``name.field`` for a record this transform
        cannot use: another record type, or a field whose dtype, shape or values differ from its
        field metadata (:func:`daynight_aug.params.check_record`).

        Runs before every ``apply`` on the (small, ``(B,)``-sized) record, before any kernel, so
        a hand-edited or corrupted record fails clearly instead of giving NaN images, index
        errors or a failed kernel call. Cheap: checked on the host on CPU, asserted on the
        device elsewhere (:func:`~daynight_aug._checks.check_values`).
        """
        if not isinstance(params, self.params_type):
            raise TypeError(f"{name}: expected a {self.params_type.__name__} record, got {type(params).__name__}")
        check_record(params, name, within=self.record_bounds())

    def apply_transform(self, batched: torch.Tensor, params: Params, **aux) -> torch.Tensor:
        """The transform on a ``(B, 3, H, W)`` image from ``check_image`` and a record already
        checked (:meth:`check_params`) and resolved: the hook containers call per stage."""
        work = working_image(batched)
        return self._apply(work, params.to(work.device), **aux).to(batched.dtype)

    def _apply(self, image: torch.Tensor, params: Params, **aux) -> torch.Tensor:
        raise NotImplementedError

    # -- calls ------------------------------------------------------------------------------------

    def apply(self, image: torch.Tensor, params: Params, **aux) -> torch.Tensor:
        """Deterministic given ``params``: the same record gives bit-identical output on CPU.

        ``image``: sRGB-encoded ``(3, H, W)`` or ``(B, 3, H, W)`` in [0, 1] (resampling overshoot
        slightly outside is clamped, see :func:`daynight_aug._checks.check_image`); ``params`` is
        checked by :meth:`check_params`. A record sampled but not yet resolved
        (:meth:`needs_resolving`) is resolved from ``aux`` first, as ``__call__`` does.
        Returns the same shape and dtype, values in [0, 1].
        """
        batched, was_unbatched = check_image(image)
        self.check_params(params)
        self.check_apply_aux(aux)
        if params.batch_size != batched.shape[0]:
            raise ValueError(
                f"params: expected a record of {batched.shape[0]} samples for this image batch, "
                f"got {params.batch_size}"
            )
        out = self.apply_transform(batched, self.resolved(params, batched, **aux), **aux)
        return out[0] if was_unbatched else out

    def __call__(self, image: torch.Tensor, generator: torch.Generator | None = None, return_params: bool = False, **aux):
        """Sample parameters for every image of the batch, resolve them and apply them.

        Returns the transformed image, or ``(image, params)`` with ``return_params=True``.
        """
        batched, was_unbatched = check_image(image)
        params = self.resolve(self.sample_params(batched.shape[0], generator), batched, **aux)
        self.check_params(params)
        out = self.apply_transform(batched, params, **self.apply_aux(aux))
        out = out[0] if was_unbatched else out
        return (out, params) if return_params else out

    # -- configuration ----------------------------------------------------------------------------

    def config(self) -> dict:
        """JSON-safe constructor arguments: ``type(t)(**t.config())`` rebuilds the transform
        (subclasses add what is not a setting, such as the bank)."""
        return self.settings.to_dict()

    def _repr_head(self) -> str:
        """What ``__repr__`` shows before the changed settings (e.g. the bank); default nothing."""
        return ""

    def __repr__(self) -> str:
        """The leading arguments (:meth:`_repr_head`) and every setting that differs from the
        constructor's default."""
        parts = [self._repr_head()] if self._repr_head() else []
        parts += [f"{k}={v!r}" for k, v in self.settings.changed().items()]
        return f"{type(self).__name__}({', '.join(parts)})"

    def apply_aux(self, aux: dict) -> dict:
        """The auxiliary inputs of a call that ``apply`` takes: all but :attr:`resolve_only`."""
        return {k: v for k, v in aux.items() if k not in self.resolve_only}

    def check_apply_aux(self, aux: dict) -> None:
        """``TypeError`` naming an input of :attr:`resolve_only` given to ``apply``."""
        for name in self.resolve_only:
            if name in aux:
                raise TypeError(f"{name}: apply replays a record, which holds what {name} decided; pass {name} to __call__ or resolve")


class Probability:
    """A stage's firing probability as an attribute: any real number in [0, 1], checked on every
    assignment (``check_probability``), stored as ``_<name>``."""

    def __init__(self, doc: str = ""):
        self.__doc__ = doc

    def __set_name__(self, owner, name: str) -> None:
        self.name, self.slot = name, f"_{name}"

    def __get__(self, obj, owner=None):
        return self if obj is None else getattr(obj, self.slot)

    def __set__(self, obj, value) -> None:
        setattr(obj, self.slot, check_probability(value, self.name))


class RandomStages:
    """Base class of containers of stages, each applied per sample where it fired.

    Subclasses list ``stages``: ``(attribute, probability attribute)`` pairs in the order they
    run, each probability a :class:`Probability`. A record holds ``<attribute>_fired`` ``(B,)``
    bools and each stage's record under the attribute's name.
    """

    stages: ClassVar[tuple[tuple[str, str], ...]]

    def sample_fired(self, batch: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """``{"<stage>_fired": (B,) bool}`` drawn in stage order from ``generator``."""
        return {f"{stage}_fired": bernoulli(getattr(self, p), batch, generator) for stage, p in self.stages}

    def apply_stages(self, batched: torch.Tensor, params: Params, aux: dict, stage_aux: tuple[str, ...]) -> torch.Tensor:
        """Each stage on the samples where it fired (``stage_aux``: the stages that get ``aux``).

        The result never shares storage with ``batched``: where no stage fired on any sample, a
        copy (the one cost of that case), so an in-place edit of the output never changes the input.
        """
        out = batched
        for stage, _ in self.stages:
            fired, transform, record = getattr(params, f"{stage}_fired"), getattr(self, stage), getattr(params, stage)
            extra = aux if stage in stage_aux else {}
            index = torch.nonzero(fired).squeeze(1)
            if index.numel() == 0:
                continue
            if index.numel() == out.shape[0]:  # every sample: no copies in and out
                out = transform.apply_transform(out, transform.resolved(record, out, **extra), **extra)
                continue
            sub_aux = {k: select_rows(v, index, batched.shape[0]) for k, v in extra.items()}
            sub = out.index_select(0, index.to(out.device))
            done = transform.apply_transform(sub, transform.resolved(record.select(index), sub, **sub_aux), **sub_aux)
            out = out.index_copy(0, index.to(out.device), done)
        return out.clone() if out is batched else out


def working_image(batched: torch.Tensor) -> torch.Tensor:
    """The float32 image a transform computes on (float16, bfloat16 and float64 inputs are
    converted, and the result converted back)."""
    return batched if batched.dtype == torch.float32 else batched.float()


def select_rows(value, index: torch.Tensor, batch: int):
    """Rows ``index`` of a per-sample auxiliary input ((B, ...) depth, (B, 3, 3) intrinsics, B
    heights as a tensor or a sequence of numbers); anything else (a shared (3, 3) matrix, a
    scalar height, a flag) passes unchanged, for the stage to check."""
    if isinstance(value, (list, tuple)) and len(value) == batch and all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in value):
        value = torch.tensor(value, dtype=torch.float64)
    shared_matrix = isinstance(value, torch.Tensor) and value.shape == (3, 3)
    if isinstance(value, torch.Tensor) and value.ndim >= 1 and value.shape[0] == batch and not shared_matrix:
        return value.index_select(0, index.to(value.device))
    return value
