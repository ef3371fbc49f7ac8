"""The draws of every record: uniform, log-uniform, normal, Bernoulli and categorical samples.

Every draw comes from the explicit ``generator`` (``None``: torch's global generator) as integers
(``torch.randint``, pure integer arithmetic on any device), which become float64 uniforms exactly.
Everything computed from them uses correctly rounded float64 ``+ - * / sqrt`` and the fixed
polynomials of :mod:`daynight_aug.portable_math`, and is then rounded once to the output dtype.
So a generator state gives the same bits on every CPU (torch's own ``uniform_``/``exp``/``randn``
are vectorised by instruction set and differ in the last bit between machines).
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
import torch

from . import portable_math

_GRID_BITS = 52  # k in [0, 2**52): the uniform (2k + 1) 2**-53 is exact in float64
_GRID_STEP = 2.0 ** -(_GRID_BITS + 1)


def unit_uniform(shape, generator=None) -> np.ndarray:
    """float64 uniforms on the open interval (0, 1), numpy array of ``shape``.

    ``(2k + 1) 2**-53`` for an integer ``k`` uniform on ``[0, 2**52)`` drawn from ``generator`` on
    its device: the midpoints of a ``2**-52`` grid, symmetric about 1/2, never 0 or 1.
    """
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    if generator is None or generator.device.type == "cpu":
        k = torch.randint(0, 2**_GRID_BITS, shape, generator=generator).numpy()
    else:
        k = torch.randint(0, 2**_GRID_BITS, shape, generator=generator, device=generator.device).cpu().numpy()
    return (k * 2 + 1) * _GRID_STEP  # the odd integer (< 2**53) converts to float64 exactly


def _tensor(values: np.ndarray, dtype) -> torch.Tensor:
    """float64 ``values`` rounded once (to nearest, as IEEE 754 converts) to ``dtype``, as a CPU
    tensor."""
    if dtype == torch.float32:  # numpy's conversion: the same rounding, without torch's overhead
        return torch.from_numpy(np.ascontiguousarray(values, dtype=np.float32))
    return torch.from_numpy(np.ascontiguousarray(values)).to(dtype)


def uniform(bounds, shape, generator=None, dtype=torch.float32) -> torch.Tensor:
    """``U(min, max)`` samples of ``shape``: ``min + (max - min) U`` in float64, then ``dtype``.
    ``bounds = (1, 0)`` gives ``1 - U``."""
    lo, hi = (float(v) for v in bounds)
    return _tensor(lo + (hi - lo) * unit_uniform(shape, generator), dtype)


def log_uniform(bounds, shape, generator=None, dtype=torch.float32) -> torch.Tensor:
    """Samples whose log is ``U(log min, log max)`` (the paper's intensity distributions)."""
    lo, hi = _log_bounds(*(float(v) for v in bounds))
    return _tensor(portable_math.exp(lo + (hi - lo) * unit_uniform(shape, generator)), dtype)


@functools.lru_cache(maxsize=64)
def _log_bounds(lo: float, hi: float) -> tuple[float, float]:
    """``(log lo, log hi)`` by :func:`daynight_aug.portable_math.log`, once per range."""
    return tuple(float(v) for v in portable_math.log(np.array([lo, hi])))


def normal(shape, generator=None, mean: float = 0.0, std: float = 1.0, dtype=torch.float32) -> torch.Tensor:
    """``N(mean, std**2)`` samples of ``shape`` by the Box-Muller transform (G. E. P. Box and
    M. E. Muller, Ann. Math. Statist. 29, 1958): ``sqrt(-2 log U1) cos(2 pi U2)`` per sample,
    ``U1`` of every element drawn first, then ``U2``."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    u1, u2 = unit_uniform((2, *shape), generator)
    z = np.sqrt(-2.0 * portable_math.log(u1)) * portable_math.cos_sin_turns(u2)[0]
    return _tensor(mean + std * z, dtype)


def bernoulli(probability: float, shape, generator=None) -> torch.Tensor:
    """Bool samples of ``shape``, each true with ``probability``: ``U < probability``."""
    return torch.from_numpy(unit_uniform(shape, generator) < float(probability))


def categorical(weights, shape, generator=None) -> torch.Tensor:
    """int64 samples of ``shape`` in ``[0, len(weights))``, ``i`` with probability
    ``weights[i] / sum(weights)``: the first ``i`` whose cumulative weight exceeds ``U sum``."""
    cumulative = np.array(list(itertools.accumulate(float(w) for w in weights)))
    u = unit_uniform(shape, generator) * cumulative[-1]
    return torch.from_numpy(np.searchsorted(cumulative, u, side="right").astype(np.int64))
