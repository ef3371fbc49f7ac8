"""Input validation shared by every public op.

Errors name the argument, what was expected and what was received, so a user can fix the call
without reading the source.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import operator
import os
from collections.abc import Mapping

import numpy as np
import torch

FLOAT_DTYPES = (torch.float32, torch.float64, torch.float16, torch.bfloat16)

# How far outside [0, 1] an image may lie and still be accepted (then clamped to [0, 1]).
# Resampling a [0, 1] image with a kernel that has negative lobes overshoots it. Measured on
# float32 images (skimage's astronaut, chelsea, coffee, rocket, checkerboard and text photos; a
# random binary image and a one-pixel checkerboard), 40 random crops to 96 x 160 each:
#
#   resampling                                     photos              worst-case patterns
#   bilinear, area (torchvision v2, OpenCV)        2.4e-7 (rounding)   1.2e-7
#   bicubic, torchvision v2 (antialias on / off)   0.105 / 0.187       0.286 / 0.444
#   cubic, Albumentations / OpenCV                 0.172               0.442
#   Lanczos-4, Albumentations / OpenCV             0.203               0.789
#
# Bicubic (Keys, a = -0.75, as torch and OpenCV use) is bounded: the negative taps of one axis
# sum to at most 3/16 (at phase 1/2), so a separable 2-D pass lies in
# [-2 (19/16)(3/16), (19/16)^2 + (3/16)^2] = [-0.4453, 1.4453]. The tolerance covers every
# bilinear and bicubic output (and bfloat16 rounding) with a margin; Lanczos ringing on fine
# one-pixel patterns can exceed it. Values further out are refused: they are not overshoot but
# another encoding (0-255 floats, [-1, 1] or mean/std-normalised images).
RESAMPLING_TOLERANCE = 0.5


def check_tensor(value, name: str) -> torch.Tensor:
    """Raise ``TypeError`` unless ``value`` is a floating-point ``torch.Tensor``."""
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(value).__name__}")
    if value.dtype not in FLOAT_DTYPES:
        raise TypeError(
            f"{name}: expected a floating-point tensor (float32, float64, float16 or bfloat16), "
            f"got {value.dtype}"
        )
    return value


def check_image(image, name: str = "image") -> tuple[torch.Tensor, bool]:
    """Validate an sRGB-encoded image and return it batched, resampling overshoot clamped.

    Parameters
    ----------
    image : torch.Tensor
        Shape ``(3, H, W)`` or ``(B, 3, H, W)`` with ``B >= 1``, floating point, finite, values in
        [0, 1]; values up to :data:`RESAMPLING_TOLERANCE` outside (bicubic overshoot) are clamped.
    name : str
        Argument name used in error messages.

    Returns
    -------
    batched : torch.Tensor
        Shape ``(B, 3, H, W)``: a view of ``image`` when its values lie in [0, 1], else a clamped
        copy (the input is never changed).
    was_unbatched : bool
        True when the input had no batch dimension.
    """
    check_tensor(image, name)
    if image.ndim not in (3, 4):
        raise ValueError(
            f"{name}: expected shape (3, H, W) or (B, 3, H, W), got {tuple(image.shape)}"
        )
    was_unbatched = image.ndim == 3
    batched = image.unsqueeze(0) if was_unbatched else image
    if batched.shape[1] != 3:
        raise ValueError(
            f"{name}: expected 3 colour channels in dimension {image.ndim - 3}, "
            f"got shape {tuple(image.shape)}"
        )
    if batched.shape[0] == 0:
        raise ValueError(f"{name}: expected a batch of at least one image, got shape {tuple(image.shape)}")
    if batched.shape[-1] == 0 or batched.shape[-2] == 0:
        raise ValueError(f"{name}: expected a non-empty image, got shape {tuple(image.shape)}")
    return clamp_unit_range(batched, name), was_unbatched


def clamp_unit_range(value: torch.Tensor, name: str) -> torch.Tensor:
    """``value`` if it lies in [0, 1]; clamped to [0, 1] if within :data:`RESAMPLING_TOLERANCE`.

    Raises ``ValueError`` for NaN or Inf and for values further outside. On the CPU: the range by
    :func:`value_range`, and the clamp makes a copy only when needed. On other devices (CUDA) the
    check needs no host sync: the same bounds are asserted on the device
    (``torch._assert_async``: a bad value fails at the next synchronisation, as a device-side
    assert rather than a ``ValueError``) and the value is always clamped (a copy).
    """
    if value.device.type != "cpu" and value.numel():
        lo, hi = torch.aminmax(value.detach())
        bounds = (lo >= -RESAMPLING_TOLERANCE) & (hi <= 1.0 + RESAMPLING_TOLERANCE)  # False for NaN
        require(bounds, f"{name}: expected finite values in [0, 1]")
        return value.clamp(0.0, 1.0)
    lo, hi = check_finite(value, name, "in [0, 1]")
    if lo >= 0.0 and hi <= 1.0:
        return value
    if lo >= -RESAMPLING_TOLERANCE and hi <= 1.0 + RESAMPLING_TOLERANCE:
        return value.clamp(0.0, 1.0)
    raise ValueError(
        f"{name}: expected values in [0, 1] (resampling overshoot of up to {RESAMPLING_TOLERANCE} "
        f"outside is clamped), got range [{lo:.9g}, {hi:.9g}]"
    )


_NUMPY_FLOATS = (torch.float16, torch.float32, torch.float64)


def value_range(value: torch.Tensor) -> tuple[float, float]:
    """``(min, max)`` of a non-empty tensor as Python floats; NaN propagates into both.

    On the CPU, for float16/32/64, these are numpy's SIMD reductions over the tensor's own
    storage: two passes, in half the time of one ``torch.aminmax`` (0.05 against 0.10 ms for a
    768x256 image, one thread). Other devices and dtypes use ``torch.aminmax``. The values are
    exact either way.
    """
    value = value.detach()
    if value.device.type == "cpu" and value.dtype in _NUMPY_FLOATS:
        array = value.numpy()
        return float(array.min()), float(array.max())
    return tuple(float(v) for v in torch.aminmax(value))


def check_finite(value: torch.Tensor, name: str, expected: str = "") -> tuple[float, float]:
    """Raise ``ValueError`` if ``value`` holds NaN or Inf; return its ``(min, max)``.

    NaN propagates into both, Inf into one (:func:`value_range`). ``expected`` adds to the
    message what else was expected (e.g. ``"in [0, 1]"``). An empty tensor gives ``(0.0, 0.0)``.
    """
    if value.numel() == 0:
        return 0.0, 0.0
    lo, hi = value_range(value)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        kind = "NaN" if math.isnan(lo) or math.isnan(hi) else "Inf"
        raise ValueError(f"{name}: expected finite values{' ' + expected if expected else ''}, got {kind}")
    return lo, hi


def require(condition: torch.Tensor, message: str, detail=None) -> None:
    """Raise ``ValueError(message + detail())`` unless the 0-dim bool tensor ``condition`` is True.

    On the CPU at once (``detail``, a callable returning text, may read values for the
    message). On other devices (CUDA) with no host sync: ``condition`` is asserted on the device
    (``torch._assert_async``), so a False fails at the next synchronisation, as a device-side
    assert naming ``message``. For checks in a transform's per-call path.
    """
    if condition.device.type == "cpu":
        if not bool(condition):
            raise ValueError(message + (detail() if detail is not None else ""))
    else:
        torch._assert_async(condition, f"daynight_aug: {message}")


def check_int(value, name: str, low: int | None = None, high: int | None = None) -> int:
    """An ``int`` from a Python, numpy or one-element torch integer, within ``[low, high]``.

    Floats (even integral ones such as ``2.0``), strings and bools raise ``TypeError``: nothing is
    truncated or parsed silently. Out-of-range values raise ``ValueError`` stating the range.
    """
    if isinstance(value, bool) or (isinstance(value, torch.Tensor) and value.dtype == torch.bool):
        raise TypeError(f"{name}: expected an int, got bool {value!r}")
    try:
        number = operator.index(value)
    except TypeError:
        raise TypeError(f"{name}: expected an int, got {type(value).__name__} {value!r}") from None
    if (low is not None and number < low) or (high is not None and number > high):
        lo = "-inf" if low is None else _int_text(low)
        hi = "inf" if high is None else _int_text(high)
        raise ValueError(f"{name}: expected an int in [{lo}, {hi}], got {number}")
    return number


def _int_text(n: int) -> str:
    """``n`` as written in messages: large powers of two (minus one) as ``2**k`` (``- 1``)."""
    for text, k in ((f"2**{(n + 1).bit_length() - 1} - 1", n + 1), (f"2**{n.bit_length() - 1}", n)):
        if k > 2**16 and k & (k - 1) == 0:
            return text
    return str(n)


def check_bool(value, name: str) -> bool:
    """A ``bool`` from a Python or numpy bool; anything else (``"False"``, ``1``, a tensor) raises
    ``TypeError``, so no string or number is read as a flag by its truthiness."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: expected a bool (True or False), got {type(value).__name__} {value!r}")
    return bool(value)


def check_device(value, name: str) -> str | None:
    """None, or a device name (``str`` or ``torch.device``) as a ``str``; ``TypeError`` for other
    types (an int would silently mean a CUDA index), ``ValueError`` for unknown names."""
    if value is None:
        return None
    if not isinstance(value, (str, torch.device)):
        raise TypeError(f"{name}: expected None or a device name such as 'cpu' or 'cuda', got {type(value).__name__} {value!r}")
    try:
        return str(torch.device(value))
    except RuntimeError as error:
        raise ValueError(f"{name}: expected a device name such as 'cpu' or 'cuda', got {value!r} ({error})") from None


def check_choice(value, options: tuple[str, ...], name: str) -> str:
    """``value`` if it is one of the strings ``options``: ``TypeError`` for a non-string (a numpy
    array of strings included: it is not an option), ``ValueError`` naming the options else."""
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected one of {options} (a str), got {type(value).__name__} {value!r}")
    if value not in options:
        raise ValueError(f"{name}: expected one of {options}, got {value!r}")
    return str(value)


def check_probability(value, name: str) -> float:
    """A ``float`` in [0, 1] from a real number; ``TypeError`` for other types (bools included)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}: expected a probability (a real number in [0, 1]), got {type(value).__name__} {value!r}")
    p = float(value)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name}: expected a probability in [0, 1], got {p!r}")
    return p


def check_bank(bank, name: str = "bank") -> None:
    """Raise ``TypeError`` unless ``bank`` looks like a light-source bank (``len(bank)`` and
    ``bank[i]``), naming the usual mix-ups: a folder path, or a tensor of light sources."""
    if isinstance(bank, (str, bytes, os.PathLike)):
        raise TypeError(
            f"{name}: expected a light-source bank, got the path {bank!r}; "
            "for a Flare7K folder pass daynight_aug.flares.Flare7KBank(path)"
        )
    if isinstance(bank, torch.Tensor):
        raise TypeError(
            f"{name}: expected a light-source bank, got a tensor of shape {tuple(bank.shape)}; "
            "wrap (N, 3, S, S) linear light sources in daynight_aug.flares.TensorBank(...)"
        )
    if not (hasattr(type(bank), "__len__") and hasattr(type(bank), "__getitem__")):
        raise TypeError(
            f"{name}: expected a light-source bank (len(bank) and bank[i] -> a (3, S, S) tensor, e.g. "
            f"daynight_aug.flares.ProceduralBank()), got {type(bank).__name__}"
        )


@dataclasses.dataclass(frozen=True)
class Interval:
    """Allowed values of a parameter: finite numbers from ``low`` to ``high``.

    ``open_low`` / ``open_high`` exclude the bound itself; ``str()`` gives the usual notation.
    """

    low: float = -math.inf
    high: float = math.inf
    open_low: bool = False
    open_high: bool = False

    def holds(self, values: torch.Tensor) -> torch.Tensor:
        """Boolean mask of the elements inside the interval (NaN and Inf are outside)."""
        inside = torch.isfinite(values) if values.is_floating_point() else torch.ones_like(values, dtype=torch.bool)
        if self.low > -math.inf:
            inside &= values > self.low if self.open_low else values >= self.low
        if self.high < math.inf:
            inside &= values < self.high if self.open_high else values <= self.high
        return inside

    def holds_all(self, values: torch.Tensor) -> bool:
        """Whether every element of a CPU float32, float64, int64 or bool tensor lies inside,
        compared on the host as Python numbers (no torch op): float32 values against the bounds
        rounded to float32, as :meth:`holds` compares them."""
        numbers = (values if values.ndim == 1 else values.reshape(-1)).tolist()
        if not numbers:
            return True
        if not all(map(math.isfinite, numbers)):
            return False
        low, high = self._float32_bounds if values.dtype == torch.float32 else (self.low, self.high)
        lo, hi = min(numbers), max(numbers)
        return (lo > low if self.open_low else lo >= low) and (hi < high if self.open_high else hi <= high)

    @functools.cached_property
    def _float32_bounds(self) -> tuple[float, float]:
        """``(low, high)`` rounded to float32, as torch compares a float32 tensor with them."""
        with np.errstate(over="ignore"):
            return float(np.float32(self.low)), float(np.float32(self.high))

    def __str__(self) -> str:
        left = "(" if self.open_low or self.low == -math.inf else "["
        right = ")" if self.open_high or self.high == math.inf else "]"
        return f"{left}{self.low:g}, {self.high:g}{right}"


POSITIVE = Interval(0.0, open_low=True)
NON_NEGATIVE = Interval(0.0)
FINITE = Interval()
UNIT = Interval(0.0, 1.0)


def check_values(checks: Mapping[str, tuple[torch.Tensor, Interval]]) -> None:
    """Raise ``ValueError`` naming the first argument (key of ``checks``, e.g. ``"params.gain"``)
    with a value outside its interval, with the value and its index.

    Meant for parameters and records (``(B,)`` or ``(B, N)`` tensors). CPU tensors: see
    :func:`values_hold` (no torch op for small ones). Tensors on another device (CUDA) are
    checked there with no host sync (:func:`require`, one assert per interval): a bad value
    fails at the next synchronisation, naming the fields of its interval.
    """
    on_cpu, elsewhere = {}, {}
    for name, (values, interval) in checks.items():
        if values.device.type == "cpu":
            on_cpu[name] = (values, interval)
        else:
            elsewhere.setdefault((interval, values.device, values.dtype), []).append((name, values.reshape(-1)))
    for (interval, _, _), fields in elsewhere.items():
        values = torch.cat([v for _, v in fields])
        require(interval.holds(values).all(), f"{', '.join(n for n, _ in fields)}: expected finite values in {interval}")
    if values_hold(on_cpu.values()):
        return
    for name, (values, interval) in on_cpu.items():
        bad = ~interval.holds(values)
        if bool(bad.any()):
            index = torch.nonzero(bad)[0].tolist()
            value = values[tuple(index)].item()
            at = f" at index {index}" if index else ""
            raise ValueError(f"{name}: expected finite values in {interval}, got {value:.9g}{at}")


# Tensors of at most this many elements on the CPU are checked on the host (Python numbers:
# about 1 us each, where each of the torch ops of a check costs several).
HOST_CHECK_MAX = 1024
_HOST_CHECK_DTYPES = (torch.float32, torch.float64, torch.int64, torch.bool)


def values_hold(checks) -> bool:
    """Whether every ``(values, interval)`` pair of ``checks`` holds (:meth:`Interval.holds`).

    Small CPU tensors (:data:`HOST_CHECK_MAX`) of the usual dtypes are checked as Python
    numbers (:meth:`Interval.holds_all`); the others by torch ops, one reduction per interval,
    device and dtype over all its tensors and one host read for all (a sync off the CPU).
    """
    groups: dict[tuple, list[torch.Tensor]] = {}
    for values, interval in checks:
        if values.device.type == "cpu" and values.numel() <= HOST_CHECK_MAX and values.dtype in _HOST_CHECK_DTYPES:
            if not interval.holds_all(values):
                return False
        else:
            groups.setdefault((interval, values.device, values.dtype), []).append(values.reshape(-1))
    if not groups:
        return True
    flags = [interval.holds(torch.cat(parts)).all() for (interval, _, _), parts in groups.items()]
    device = flags[0].device
    return bool(torch.stack([f.to(device) for f in flags]).all())


def check_parameter(value, name: str, interval: Interval) -> None:
    """A scalar or per-sample parameter (number, sequence or tensor): every value in ``interval``."""
    if isinstance(value, torch.Tensor):
        values = value
    else:
        try:
            values = torch.as_tensor(value, dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError):
            raise TypeError(f"{name}: expected a number, a sequence of numbers or a tensor, got {type(value).__name__} {value!r}") from None
    check_values({name: (values, interval)})


def check_number(value, name: str, interval: Interval) -> float:
    """A scalar parameter (a real number, not a bool or a sequence) inside ``interval``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    check_values({name: (torch.tensor(float(value), dtype=torch.float64), interval)})
    return float(value)


def as_batch_param(value, batch: int, name: str, device, dtype=torch.float32) -> torch.Tensor:
    """Turn a scalar or a ``(B,)`` sequence/tensor into a ``(B,)`` tensor on ``device``."""
    t = torch.as_tensor(value, dtype=dtype, device=device)
    if t.ndim == 0:
        return t.expand(batch)
    if t.shape != (batch,):
        raise ValueError(f"{name}: expected a scalar or shape ({batch},), got {tuple(t.shape)}")
    return t
