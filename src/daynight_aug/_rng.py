"""Explicit random generators: per-sample seeds, per-sample streams and a counter-based RNG.

Every random op in this library takes ``generator``: ``None`` (the global torch generator), one
``torch.Generator`` for the whole tensor, or a sequence of generators, one per leading index of
the tensor. The per-sample form is what makes a batch equal its samples run one by one: sample
``b`` is drawn from generator ``b`` only.

Counter-based uniforms (what the transforms' ``apply`` draws from): element ``i`` of stream ``s``
of a sample with noise seed ``seed`` gets ::

    key = mix64(mix64(seed) + s)                        one 64-bit key per sample and stream
    U   = max(top24(mix64(key + (i + 1) * GAMMA)) / 2**24, 2**-25)

with all arithmetic modulo ``2**64``, ``GAMMA = 0x9E3779B97F4A7C15`` (the golden-ratio Weyl
increment) and ``mix64`` the SplitMix64 finaliser (Steele, Lea & Flood, "Fast splittable
pseudorandom number generators", OOPSLA 2014; the variant with Stafford's "Mix13" constants).
``U`` is a pure function of (seed, stream, element index): the same on CPU and CUDA, in any
batch, worker or thread, with nothing to carry between calls. The torch functions below use only
int64 tensor ops (multiplication wraps modulo ``2**64``; logical right shifts are arithmetic
shifts masked); ``daynight_aug.functional.kernels`` computes the same bits in numba.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from ._checks import check_int
from .constants import GAMMA, MIX_1, MIX_2, UNIFORM_BITS, UNIFORM_FLOOR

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


# SplitMix64 constants (daynight_aug.constants, shared with the numba kernels) as the int64 values
# with the same bits (what torch's int64 arithmetic needs).


def _signed(value: int) -> int:
    """The int64 with the bits of the unsigned 64-bit ``value``."""
    return value - 2**64 if value >= 2**63 else value


def _shift_right(x: torch.Tensor, bits: int) -> torch.Tensor:
    """Logical right shift of int64 bit patterns (torch's ``>>`` is arithmetic)."""
    return (x >> bits) & ((1 << (64 - bits)) - 1)


def mix64(x: torch.Tensor) -> torch.Tensor:
    """SplitMix64 finaliser of int64 bit patterns (a bijection of 64-bit words), elementwise."""
    x = (x ^ _shift_right(x, 30)) * _signed(MIX_1)
    x = (x ^ _shift_right(x, 27)) * _signed(MIX_2)
    return x ^ _shift_right(x, 31)


def stream_keys(seeds: torch.Tensor, stream: int) -> torch.Tensor:
    """Per-sample keys ``mix64(mix64(seed) + stream)`` of counter stream ``stream``, int64 ``(B,)``."""
    return mix64(mix64(seeds.to(torch.int64)) + stream)


def counter_uniform(keys: torch.Tensor, count: int, device=None) -> torch.Tensor:
    """Counter-based uniforms on (0, 1): ``(B, count)`` float32, row ``b`` from ``keys[b]``.

    Element ``i`` is ``top24(mix64(key + (i + 1) * GAMMA)) * 2**-24`` with 0 moved to ``2**-25``
    (module docstring): the grid and endpoint handling of :func:`uniform`.
    """
    keys = keys.to(device=device, dtype=torch.int64)
    counters = (torch.arange(1, count + 1, device=keys.device, dtype=torch.int64) * _signed(GAMMA))
    bits = _shift_right(mix64(keys[:, None] + counters), 64 - UNIFORM_BITS)
    return bits.float().mul_(2.0**-UNIFORM_BITS).clamp_(min=UNIFORM_FLOOR)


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
