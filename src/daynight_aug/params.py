"""Per-sample parameter records: frozen dataclasses of tensors with a leading batch dimension.

A transform's ``sample_params`` returns one; its ``apply`` is deterministic given it. Records are
small (a noise *seed* per sample, never a noise map), so they can be logged and replayed:
``to_dict()`` gives JSON-safe lists, ``from_dict()`` restores bit-identical tensors: every value
of a float16/32/64, int64 or bool tensor survives the round trip through Python numbers (and
JSON text) exactly, and the record stores the dtypes the values do not imply.

Record format (the ``"format"`` key of ``to_dict()``):

* 4 (current): as 3. ImagingNoise records: the row noise draws one offset per sensor row
  (``functional.noise.sensor_rows``) where format 3 drew one per row and channel, so
  ``ImagingNoiseParams`` (and records nesting one) refuse formats 1 to 3 (``oldest_format``).
* 3: as 2. ImagingNoise records: ``noise_seed`` keys counter-based uniforms
  (``daynight_aug._rng``) instead of torch generator streams (formats 1 and 2).
* 2: the fields, ``"format": 2`` and ``"dtypes"``, a dict giving the dtype name
  (``"float64"``, ...) of each tensor field whose dtype differs from what its values imply
  (bools: bool, ints: int64, floats: float32; an empty tensor always has its dtype stored).
* 1 (no ``"format"`` key, daynight-aug 0.1): the fields only; dtypes are implied by the values,
  so float64 fields were read back as float32. Such records still load.

Every record checks on construction that its tensor fields and nested records share one batch
size ``B`` (their leading dimension).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import ClassVar

import torch

from ._checks import FINITE, Interval, check_values

RECORD_FORMAT = 4
_META_KEYS = ("format", "dtypes")
_DTYPES = {str(d).removeprefix("torch."): d for d in (
    torch.float16, torch.bfloat16, torch.float32, torch.float64,
    torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64, torch.bool,
)}


@dataclasses.dataclass(frozen=True)
class Column:
    """What a record field holds: its ``kind`` (``"float"``: a floating-point tensor, ``"int"``:
    int64, ``"bool"``), its ``shape`` in symbols (``"B"`` the batch size, other letters bound by
    the first field that uses them, numbers as they are), the interval ``within`` its values lie,
    a one-line ``doc`` and its ``unit``."""

    doc: str
    kind: str = "float"
    shape: tuple = ("B",)
    within: Interval = FINITE
    unit: str = ""


def column(doc: str, kind: str = "float", shape: tuple = ("B",), within: Interval = FINITE, unit: str = ""):
    """A record field described by a :class:`Column` (used by :func:`check_record`)."""
    return dataclasses.field(metadata={"column": Column(doc, kind, tuple(shape), within, unit)})


_KINDS = {
    "float": ("a floating-point tensor", lambda t: t.is_floating_point()),
    "int": ("an int64 tensor", lambda t: t.dtype == torch.int64),
    "bool": ("a bool tensor", lambda t: t.dtype == torch.bool),
}


def check_record(params, name: str, columns: Mapping[str, Column] | None = None, within: Mapping[str, Interval] | None = None) -> None:
    """Raise ``ValueError`` naming ``name.field`` unless every described field of ``params`` has
    its column's kind, shape and values.

    ``columns`` (default: the record class's field metadata) describes the fields; ``within``
    replaces the intervals of some (bounds only the transform knows, such as its bank's size).
    Dtypes and shapes are checked before any value, so no kernel ever sees a malformed record.
    """
    columns = record_columns(type(params)) if columns is None else columns
    sizes, bound_by = {"B": params.batch_size}, {"B": "the batch size"}
    for field, col in columns.items():
        values = getattr(params, field)
        expected, holds = _KINDS[col.kind]
        if not holds(values):
            raise ValueError(f"{name}.{field}: expected {expected}, got {values.dtype}")
        wanted = tuple(sizes.get(s, n) if isinstance(s, str) else s for s, n in zip(col.shape, values.shape))
        if values.ndim != len(col.shape) or wanted != tuple(values.shape):
            known = ", ".join(f"{s} = {sizes[s]} ({bound_by[s]})" for s in col.shape if s in sizes)
            raise ValueError(
                f"{name}.{field}: expected shape ({', '.join(map(str, col.shape))}){' with ' + known if known else ''}, "
                f"got {tuple(values.shape)}"
            )
        for s, n in zip(col.shape, values.shape):
            if isinstance(s, str) and s not in sizes:
                sizes[s], bound_by[s] = n, f"as {name}.{field}"
    within = within or {}
    check_values({f"{name}.{field}": (getattr(params, field), within.get(field, col.within)) for field, col in columns.items()})


@functools.cache
def record_columns(record_type: type) -> dict[str, Column]:
    """The described fields of a record class, by name, in field order."""
    return {f.name: f.metadata["column"] for f in dataclasses.fields(record_type) if "column" in f.metadata}


@dataclasses.dataclass(frozen=True)
class Params:
    """Base class. Subclass fields are ``torch.Tensor`` (leading dim B), nested records or None.

    ``nested`` maps a field name to the record class ``from_dict`` rebuilds it with.
    """

    nested: ClassVar[dict[str, type]] = {}
    # The oldest record format this class replays; a record type whose apply changed raises it.
    oldest_format: ClassVar[int] = 1

    def __post_init__(self):
        sizes = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (torch.Tensor, Params)) and not (value is None and f.default is None):
                raise TypeError(f"{type(self).__name__}.{f.name}: expected a torch.Tensor{' or a record' if f.name in self.nested else ''}, got {type(value).__name__}")
            if isinstance(value, torch.Tensor):
                if value.ndim == 0:
                    raise ValueError(f"{type(self).__name__}.{f.name}: expected a leading batch dimension, got a 0-dim tensor")
                sizes[f.name] = value.shape[0]
            elif isinstance(value, Params):
                sizes[f.name] = value.batch_size
        if len(set(sizes.values())) > 1:
            listed = ", ".join(f"{k}: {v}" for k, v in sizes.items())
            raise ValueError(f"{type(self).__name__}: expected every field to have the same batch size, got {listed}")

    def to_dict(self) -> dict:
        """JSON-safe nested dict of lists, with the record format and the non-implied dtypes."""
        out = {"format": RECORD_FORMAT, "dtypes": {}}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Params):
                out[f.name] = value.to_dict()
            elif isinstance(value, torch.Tensor):
                out[f.name] = value.detach().cpu().tolist()
                if value.numel() == 0 or _dtype_of(out[f.name]) != value.dtype:
                    out["dtypes"][f.name] = str(value.dtype).removeprefix("torch.")
            else:
                out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: dict, name: str | None = None):
        """Inverse of :meth:`to_dict`; reads formats 1 to 4 (module docstring), from ``oldest_format`` on.

        Errors name the field as ``name.field`` (``name`` defaults to the class name).
        """
        name = cls.__name__ if name is None else name
        if not isinstance(data, Mapping):
            raise TypeError(f"{name}: expected a dict from to_dict(), got {type(data).__name__}")
        version = data.get("format", 1)
        if version not in range(1, RECORD_FORMAT + 1):
            raise ValueError(f"{name}.format: expected record format 1 to {RECORD_FORMAT}, got {version!r}")
        if version < cls.oldest_format:
            raise ValueError(
                f"{name}.format: a format-{version} {cls.__name__} record would replay differently in this "
                f"version (format {cls.oldest_format} changed what it means); expected format >= "
                f"{cls.oldest_format}: sample a new record"
            )
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - set(fields) - set(_META_KEYS))
        if unknown:
            raise ValueError(f"{name}: unknown fields {unknown} for {cls.__name__} (fields: {sorted(fields)})")
        dtypes = data.get("dtypes", {})
        if not isinstance(dtypes, Mapping):
            raise TypeError(f"{name}.dtypes: expected a dict of dtype names, got {type(dtypes).__name__}")
        kwargs = {}
        for field_name, f in fields.items():
            where = f"{name}.{field_name}"
            if field_name not in data:
                raise ValueError(f"{name}.from_dict: missing field {field_name!r}")
            value = data[field_name]
            nested = cls.nested.get(field_name)
            if value is None and f.default is None:
                kwargs[field_name] = None
            elif nested is not None:
                kwargs[field_name] = nested.from_dict(value, where)
            else:
                kwargs[field_name] = _tensor_from_list(value, dtypes.get(field_name), where)
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as error:  # a record's own check: name it as the caller does
            text = str(error)
            if text.startswith(cls.__name__):
                text = name + text[len(cls.__name__):]
            elif text.split(":")[0] in fields:
                text = f"{name}.{text}"
            raise type(error)(text) from None

    @property
    def batch_size(self) -> int:
        """Number of samples ``B``."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (torch.Tensor, Params)):
                return value.shape[0] if isinstance(value, torch.Tensor) else value.batch_size
        raise ValueError(f"{type(self).__name__}: no tensor fields")

    def select(self, index) -> Params:
        """The record of samples ``index`` (int, slice, list or index tensor), batch dim kept."""
        if isinstance(index, int):
            index = [index]
        return self.map(lambda t: t[index])

    def to(self, device) -> Params:
        """The same record with every tensor on ``device`` (the record itself if they all are)."""
        device = torch.device(device)
        if all(t.device == device for t in self._tensors()):
            return self
        return self.map(lambda t: t.to(device))

    def _tensors(self):
        """Every tensor of the record (recursively)."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Params):
                yield from value._tensors()
            elif isinstance(value, torch.Tensor):
                yield value

    @classmethod
    def cat(cls, records) -> Params:
        """Concatenate records along the batch dimension.

        Per-item tensors that differ in their second dimension (per-light fields padded to each
        record's own light count) are zero-padded to the largest, so padded slots read as
        absent (mask False, zeros).
        """
        records = list(records)
        if not records:
            raise ValueError(f"{cls.__name__}.cat: expected at least one record")
        kwargs = {}
        for f in dataclasses.fields(cls):
            values = [getattr(r, f.name) for r in records]
            if values[0] is None:
                kwargs[f.name] = None
            elif isinstance(values[0], Params):
                kwargs[f.name] = type(values[0]).cat(values)
            else:
                kwargs[f.name] = _cat_padded(values)
        return cls(**kwargs)

    def map(self, fn) -> Params:
        """Apply ``fn`` to every tensor (recursively)."""
        changes = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Params):
                changes[f.name] = value.map(fn)
            elif isinstance(value, torch.Tensor):
                changes[f.name] = fn(value)
        return dataclasses.replace(self, **changes)


def _cat_padded(tensors: list[torch.Tensor]) -> torch.Tensor:
    if tensors[0].ndim >= 2:
        width = max(t.shape[1] for t in tensors)
        padded = []
        for t in tensors:
            extra = torch.zeros((t.shape[0], width - t.shape[1], *t.shape[2:]), dtype=t.dtype, device=t.device)
            padded.append(torch.cat([t, extra], dim=1))
        tensors = padded
    return torch.cat(tensors)


def _tensor_from_list(value, dtype_name, where: str) -> torch.Tensor:
    """The tensor of a field's (nested) list, in ``dtype_name`` or the dtype its values imply."""
    if not isinstance(value, list):
        raise ValueError(f"{where}: expected a (nested) list of numbers, got {type(value).__name__}")
    if dtype_name is None:
        dtype = _dtype_of(value)
    elif dtype_name in _DTYPES:
        dtype = _DTYPES[dtype_name]
    else:
        raise ValueError(f"{where}: expected a dtype in {sorted(_DTYPES)}, got {dtype_name!r}")
    try:
        return torch.tensor(value, dtype=dtype)
    except (TypeError, ValueError, RuntimeError) as error:
        raise ValueError(f"{where}: expected a rectangular (nested) list of numbers ({error})") from None


def _dtype_of(value) -> torch.dtype:
    probe = value
    while isinstance(probe, list) and probe:
        probe = probe[0]
    if isinstance(probe, bool):
        return torch.bool
    if isinstance(probe, int):
        return torch.int64
    return torch.float32
