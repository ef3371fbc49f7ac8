"""Per-sample parameter records: frozen dataclasses of tensors with a leading batch dimension.

A transform's ``sample_params`` returns one; its ``apply`` is deterministic given it. Records are
small (a noise *seed* per sample, never a noise map), so they can be logged and replayed:
``to_dict()`` gives JSON-safe lists, ``from_dict()`` restores bit-identical tensors (float32,
int64 and bool survive the round trip through Python numbers exactly).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import torch


@dataclasses.dataclass(frozen=True)
class Params:
    """Base class. Subclass fields are ``torch.Tensor`` (leading dim B), nested records or None.

    ``nested`` maps a field name to the record class ``from_dict`` rebuilds it with.
    """

    nested: ClassVar[dict[str, type]] = {}

    def to_dict(self) -> dict:
        """JSON-safe nested dict of lists."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Params):
                out[f.name] = value.to_dict()
            elif isinstance(value, torch.Tensor):
                out[f.name] = value.detach().cpu().tolist()
            else:
                out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: dict):
        """Inverse of :meth:`to_dict`."""
        kwargs = {}
        for f in dataclasses.fields(cls):
            if f.name not in data:
                raise ValueError(f"{cls.__name__}.from_dict: missing field {f.name!r}")
            value = data[f.name]
            nested = cls.nested.get(f.name)
            if value is None:
                kwargs[f.name] = None
            elif nested is not None:
                kwargs[f.name] = nested.from_dict(value)
            else:
                kwargs[f.name] = torch.tensor(value, dtype=_dtype_of(value))
        return cls(**kwargs)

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
        """The same record with every tensor on ``device``."""
        return self.map(lambda t: t.to(device))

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


def _dtype_of(value) -> torch.dtype:
    probe = value
    while isinstance(probe, list) and probe:
        probe = probe[0]
    if isinstance(probe, bool):
        return torch.bool
    if isinstance(probe, int):
        return torch.int64
    return torch.float32
