"""Declarative settings: a transform's configuration as a frozen dataclass whose field metadata
(kind, allowed values, unit, doc) drives validation, ``config()``, ``__repr__`` and the records'
checks.

One validator per kind of value (:data:`VALIDATORS`): ``range`` (a ``(min, max)`` pair of
numbers), ``number``, ``integer``, ``probability``, ``option`` (one of a few strings) and
``bool``. Nothing is coerced silently: a string, bytes, a set, a dict or a bool is not a range
or a number, a numpy array is not an option, ``True`` is not a height. Every number a transform
samples or computes with in float32 must be representable there with room to spare
(:data:`FLOAT32_LIMIT`), so a finite but huge value (``ratio_range=(1, 1e300)``) is refused at
construction, naming the argument, rather than failing inside torch's float32 sampling.

Errors follow ``_checks``: ``"<argument>: expected <what>, got <value>"``, ``TypeError`` for a
wrong type and ``ValueError`` for a wrong value.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Mapping, Sequence, Set

import numpy as np
import torch

from ._checks import FINITE, POSITIVE, Interval, check_bool, check_choice, check_int, check_number, check_probability

# Half of float32's largest finite value (3.4e38): bounds, their difference (``uniform_`` draws
# ``min + (max - min) u``) and the exp of their float32 logs (log-uniform draws) stay finite.
FLOAT32_LIMIT = 2.0**127


@dataclasses.dataclass(frozen=True)
class Spec:
    """What a setting holds: its ``kind`` (a key of :data:`VALIDATORS`), a one-line ``doc``, its
    ``unit`` ("" for dimensionless), the ``within`` interval of its numbers, the ``options`` of
    an option, and whether ``None`` is allowed (``optional``: a value that follows another
    setting, filled in by the settings' ``resolve_defaults``)."""

    kind: str
    doc: str
    unit: str = ""
    within: Interval = FINITE
    options: tuple[str, ...] = ()
    optional: bool = False


def setting(kind: str, default, doc: str, unit: str = "", within: Interval = FINITE, options=(), optional=False):
    """A dataclass field of a :class:`Settings` class, described by a :class:`Spec`."""
    spec = Spec(kind, doc, unit, within, tuple(options), optional)
    return dataclasses.field(default=default, metadata={"spec": spec})


def spec_of(field: dataclasses.Field) -> Spec:
    """The :class:`Spec` of a settings field."""
    return field.metadata["spec"]


def check_range(value, name: str, within: Interval = POSITIVE) -> tuple[float, float]:
    """A ``(min, max)`` pair of real numbers with ``min <= max``, both in ``within`` and within
    :data:`FLOAT32_LIMIT`, as two floats.

    Accepted: a 2-element list or tuple of real numbers (Python or numpy), or a 1-D numpy array
    or tensor of 2 real numbers. ``TypeError`` for anything else (strings, bytes, sets, dicts,
    bools); ``ValueError`` for NaN, Inf, a reversed pair or values outside ``within``.
    """
    if isinstance(value, (np.ndarray, torch.Tensor)):
        if value.ndim != 1:
            raise ValueError(f"{name}: expected a (min, max) pair of numbers, got an array of shape {tuple(value.shape)}")
        items = value.tolist()  # Python numbers (or bools, strings: refused below)
    elif isinstance(value, Sequence) and not isinstance(value, (str, bytes, bytearray)):
        items = list(value)
    else:
        kind = "a set" if isinstance(value, Set) else "a dict" if isinstance(value, Mapping) else type(value).__name__
        raise TypeError(f"{name}: expected a (min, max) pair of numbers, got {kind} {value!r}")
    if len(items) != 2:
        raise ValueError(f"{name}: expected a (min, max) pair of numbers, got {len(items)} values {value!r}")
    for i, item in enumerate(items):
        if isinstance(item, (bool, np.bool_)) or not isinstance(item, numbers.Real):
            raise TypeError(f"{name}[{i}]: expected a real number, got {type(item).__name__} {item!r}")
    lo, hi = float(items[0]), float(items[1])
    pair = torch.tensor([lo, hi], dtype=torch.float64)
    if not (FINITE.holds_all(pair) and lo <= hi):
        raise ValueError(f"{name}: expected finite min <= max, got {value!r}")
    if not within.holds_all(pair):
        raise ValueError(f"{name}: expected min and max in {within}, got {value!r}")
    _check_float32(max(abs(lo), abs(hi)), name, value)
    return lo, hi


def check_real(value, name: str, within: Interval = FINITE) -> float:
    """A real number (not a bool, a string or a sequence) in ``within`` and within
    :data:`FLOAT32_LIMIT`, as a float."""
    number = check_number(value, name, within)
    _check_float32(abs(number), name, value)
    return number


def check_key(value, name: str) -> str:
    """A non-empty string naming an entry of a data dict (``None`` is not the key ``"None"``)."""
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected a str (a key of the data dict), got {type(value).__name__} {value!r}")
    if not value:
        raise ValueError(f"{name}: expected a non-empty key, got ''")
    return str(value)


def _check_float32(magnitude: float, name: str, value) -> None:
    if magnitude > FLOAT32_LIMIT:
        raise ValueError(f"{name}: expected magnitudes up to 2**127 (values are sampled and used in float32), got {value!r}")


def _integer(value, name: str, spec: Spec) -> int:
    low = None if spec.within.low == -float("inf") else int(spec.within.low)
    high = None if spec.within.high == float("inf") else int(spec.within.high)
    return check_int(value, name, low, high)


VALIDATORS = {
    "range": lambda value, name, spec: check_range(value, name, spec.within),
    "number": lambda value, name, spec: check_real(value, name, spec.within),
    "integer": _integer,
    "probability": lambda value, name, spec: check_probability(value, name),
    "option": lambda value, name, spec: check_choice(value, spec.options, name),
    "bool": lambda value, name, spec: check_bool(value, name),
}


@dataclasses.dataclass(frozen=True)
class Settings:
    """Base class of the settings dataclasses: every field is validated on construction by the
    validator of its kind (in field order, so the first bad argument is named), then
    :meth:`resolve_defaults` fills in the optional ones and :meth:`check` relates fields."""

    def __post_init__(self):
        for field in dataclasses.fields(self):
            spec, value = spec_of(field), getattr(self, field.name)
            if not (value is None and spec.optional):
                object.__setattr__(self, field.name, VALIDATORS[spec.kind](value, field.name, spec))
        for name, value in self.resolve_defaults().items():
            object.__setattr__(self, name, value)
        self.check()

    def resolve_defaults(self) -> dict:
        """Values for the optional fields given as None (they follow other settings); default none."""
        return {}

    def check(self) -> None:
        """Raise ``ValueError`` for settings that are valid one by one but not together."""

    def to_dict(self) -> dict:
        """JSON-safe values of every field (ranges as lists)."""
        return {f.name: _json(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def defaults(self) -> Settings:
        """The settings the constructor's defaults give (where optional fields follow others,
        as they follow them here)."""
        return type(self)()

    def changed(self) -> dict:
        """The fields whose value differs from :meth:`defaults` (for ``__repr__``)."""
        defaults = self.defaults()
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) != getattr(defaults, f.name)}


def _json(value):
    return list(value) if isinstance(value, tuple) else value
