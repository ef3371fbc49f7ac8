"""Explicit random generators: per-sample seeds and per-sample streams.

Every random op in this library takes ``generator``: ``None`` (the global torch generator), one
``torch.Generator`` for the whole tensor, or a sequence of generators, one per leading index of
the tensor. The per-sample form is what makes a batch equal its samples run one by one: sample
``b`` is drawn from generator ``b`` only.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from ._checks import check_int

Generators = torch.Generator | Sequence[torch.Generator] | None

_SEED_HIGH = 2**62  # seeds drawn in [0, 2**62): exact in int64 and in JSON numbers as Python ints
SEED_MAX = 2**64 - 1  # torch.Generator.manual_seed takes any unsigned 64-bit integer


def check_seed(value, name: str = "seed") -> int:
    """A user seed as an ``int`` in ``[0, 2**64 - 1]``; non-integers raise ``TypeError``."""
    return check_int(value, name, 0, SEED_MAX)


def draw_seeds(batch_size: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Draw ``batch_size`` independent 62-bit seeds, shape ``(B,)`` int64 on CPU."""
    return torch.randint(0, _SEED_HIGH, (batch_size,), generator=generator, dtype=torch.int64)


def generators_from_seeds(seeds: torch.Tensor, device="cpu") -> list[torch.Generator]:
    """One ``torch.Generator`` on ``device`` per seed in ``seeds`` (shape ``(B,)``)."""
    device = torch.device(device)
    return [torch.Generator(device=device).manual_seed(int(s)) for s in seeds.tolist()]


def _fill(out: torch.Tensor, generator: Generators, kind: str) -> torch.Tensor:
    def draw(view: torch.Tensor, g: torch.Generator | None) -> None:
        if g is not None and g.device != view.device:
            tmp = torch.empty(view.shape, dtype=view.dtype, device=g.device)
            draw(tmp, g)
            view.copy_(tmp)
        elif kind == "uniform":
            view.uniform_(0.0, 1.0, generator=g)
        else:
            view.normal_(0.0, 1.0, generator=g)

    if generator is None or isinstance(generator, torch.Generator):
        draw(out, generator)
        return out
    generators = list(generator)
    if out.ndim == 0 or len(generators) != out.shape[0]:
        raise ValueError(
            f"generator: expected one generator per sample ({out.shape[0] if out.ndim else 0}), "
            f"got {len(generators)}"
        )
    for b, g in enumerate(generators):
        draw(out[b], g)
    return out


def uniform(shape, generator: Generators, device, dtype=torch.float32) -> torch.Tensor:
    """Uniform samples on the open interval (0, 1).

    ``torch.rand`` returns multiples of one ulp-at-1/2 (``2**-24`` in float32) in ``[0, 1)``; the
    single value 0 is moved to half a step, so inverse CDFs never see an endpoint. (Adding half a
    step to every value would round the largest one up to exactly 1.0.)
    """
    out = _fill(torch.empty(shape, dtype=dtype, device=device), generator, "uniform")
    return out.clamp_(min=torch.finfo(dtype).eps / 4)


def normal(shape, generator: Generators, device, dtype=torch.float32) -> torch.Tensor:
    """Standard normal samples."""
    return _fill(torch.empty(shape, dtype=dtype, device=device), generator, "normal")


def generator_state(generator: torch.Generator) -> tuple[str, bytes]:
    """A picklable snapshot of ``generator``: its device and its state as bytes.

    A ``torch.Generator`` pickles, but its state tensor fails to rebuild in DataLoader workers
    started with ``spawn`` or ``forkserver`` ("unable to resize file"); objects that hold one store
    this snapshot in ``__getstate__`` and rebuild it with :func:`generator_from_state`.
    """
    return str(generator.device), generator.get_state().numpy().tobytes()


def generator_from_state(snapshot: tuple[str, bytes]) -> torch.Generator:
    """The generator of a :func:`generator_state` snapshot, continuing where the original stood."""
    device, state = snapshot
    generator = torch.Generator(device=device)
    generator.set_state(torch.frombuffer(bytearray(state), dtype=torch.uint8))
    return generator
