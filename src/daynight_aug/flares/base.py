"""The light-source bank protocol and rebuilding a bank from its description.

A *bank* is anything with ``len(bank)`` and ``bank[i] -> torch.Tensor`` of shape ``(3, S, S)``,
``float32``, **linear light**, values ``>= 0`` with a bright core near 1 (``S`` may differ between
items of a bank that does not resize). :class:`LightSourceBank` is the base class of the banks
shipped here; it handles indexing (negative indices, ``IndexError``), iteration and the
description protocol, so a subclass only implements ``__len__`` and ``_get``.

``bank.describe()`` returns a JSON-safe dict from which :func:`from_description` rebuilds an
equivalent bank (in another process, a DataLoader worker, a later run): that is how transforms log
and replay which bank they used. In-memory banks have no such description and raise ``TypeError``.
"""

from __future__ import annotations

import json
import operator
from collections.abc import Iterator, Mapping

import torch

__all__ = ["LightSourceBank", "from_description"]


class LightSourceBank:
    """Base class of light-source banks: ``len(bank)`` items, ``bank[i]`` a ``(3, S, S)`` tensor.

    Items are ``torch.float32`` linear light, finite, ``>= 0``, core near 1. ``bank[i]`` accepts
    any integer (Python, numpy or 0-d tensor), negative ones counting from the end, and raises
    ``IndexError`` outside ``[-len, len)``. The returned tensor is the caller's: changing it in
    place does not change the bank.

    Subclasses implement ``__len__`` and ``_get(i)`` (``0 <= i < len``), and ``describe()`` when
    they can be rebuilt from plain data. Banks never have zero items: constructors raise
    ``ValueError`` (see :meth:`_check_not_empty`).
    """

    def __len__(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__} must implement __len__")

    def _get(self, index: int) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__} must implement _get")

    def __getitem__(self, index) -> torch.Tensor:
        if isinstance(index, bool):
            raise TypeError(f"{type(self).__name__} index: expected an int, got bool")
        try:
            i = operator.index(index)
        except TypeError:
            raise TypeError(
                f"{type(self).__name__} index: expected an int, got {type(index).__name__}"
            ) from None
        n = len(self)
        if not -n <= i < n:
            raise IndexError(
                f"{type(self).__name__} index {i} out of range for a bank of {n} light sources"
            )
        return self._get(i % n)

    def __iter__(self) -> Iterator[torch.Tensor]:
        for i in range(len(self)):
            yield self._get(i)

    def describe(self) -> dict:
        """JSON-safe description; :func:`from_description` rebuilds an equivalent bank from it."""
        raise TypeError(
            f"{type(self).__name__} holds its light sources in memory and cannot be described "
            "(nor rebuilt in another process from a description); use ProceduralBank or "
            "Flare7KBank, or pass the bank object itself"
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(<{len(self)} light sources>)"

    @staticmethod
    def _check_not_empty(count: int, bank: str, why: str) -> None:
        """Raise ``ValueError`` naming ``bank`` and ``why`` when ``count`` is 0."""
        if count <= 0:
            raise ValueError(f"{bank}: a light-source bank needs at least one image; {why}")


def _constructors() -> dict:
    # Imported here: the bank modules import this one.
    from .flare7k import Flare7KBank
    from .procedural import ProceduralBank

    return {"procedural": ProceduralBank, "flare7k": Flare7KBank}


def from_description(description) -> LightSourceBank:
    """Rebuild a bank from ``bank.describe()`` (a dict, or its JSON text).

    ``{"type": "procedural", ...}`` builds a :class:`~daynight_aug.flares.ProceduralBank` (which
    loads its disk cache, or regenerates it), ``{"type": "flare7k", "root": ..., ...}`` a
    :class:`~daynight_aug.flares.Flare7KBank`; the other keys are the constructor's arguments.
    """
    if isinstance(description, (str, bytes)):
        try:
            description = json.loads(description)
        except json.JSONDecodeError as error:
            raise ValueError(f"description: not valid JSON ({error})") from None
    if not isinstance(description, Mapping):
        raise TypeError(
            "description: expected a dict from bank.describe(), "
            f"got {type(description).__name__}"
        )
    params = dict(description)
    kinds = _constructors()
    if "type" not in params:
        raise ValueError(
            f"description: expected a 'type' key (one of {sorted(kinds)}), "
            f"got keys {sorted(params)}"
        )
    kind = params.pop("type")
    if kind not in kinds:
        raise ValueError(f"description['type']: expected one of {sorted(kinds)}, got {kind!r}")
    return kinds[kind](**params)
