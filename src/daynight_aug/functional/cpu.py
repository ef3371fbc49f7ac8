"""The CPU path: torch tensors through the fused numba kernels (:mod:`.kernels`) and back.

The functional ops call these wrappers where :func:`accepts` says a kernel may replace their
torch ops (CPU, float32, no autograd, kernels :func:`enabled`); a wrapper returns None where its
kernel does not apply or failed, and the op then runs its torch path (the CUDA path, and the
reference of the kernels' tests). Kernels write into output arrays allocated here.

Failures: a kernel that numba cannot compile for the arguments' types (numba missing a feature,
an argument of an unexpected type) warns once and is not tried again for arguments of those
types; any other failure warns once per kernel and falls back for that call only. A failing call
never switches the kernels off for later, valid ones. ``DAYNIGHT_AUG_KERNELS=0`` switches them
all off (read at each call).
"""

from __future__ import annotations

import functools
import os
import warnings

import numpy as np
import torch

from ..constants import BANK_GAMMA
from .kernels import flare as flare_kernels
from .kernels import geometry as geometry_kernels
from .kernels import noise as noise_kernels
from .kernels import numba
from .kernels import shading as shading_kernels
from .poisson_tables import largest_count, poisson_table_arrays

ENV_SWITCH = "DAYNIGHT_AUG_KERNELS"
# (kernel name, argument types) numba could not compile, and every failure's message, in order
_uncompilable: set[tuple] = set()
_failures: list[str] = []


def enabled() -> bool:
    """Whether the CPU kernels are used: numba imports and ``DAYNIGHT_AUG_KERNELS`` is not ``"0"``."""
    return numba is not None and os.environ.get(ENV_SWITCH, "1") != "0"


def accepts(*tensors, dtypes=(torch.float32,)) -> bool:
    """Whether a CPU kernel may replace the torch ops on ``tensors``: the kernels are
    :func:`enabled`, and every tensor is on the CPU, of one of ``dtypes`` and without autograd
    history (a kernel gives no gradient: those take the torch path)."""
    return enabled() and all(t.device.type == "cpu" and t.dtype in dtypes and not t.requires_grad for t in tensors)


def failures() -> list[str]:
    """The messages of the kernel failures of this process, oldest first (diagnostics, tests)."""
    return list(_failures)


def _argument_types(args) -> tuple:
    return tuple((a.dtype.str, a.ndim, a.flags.c_contiguous) if isinstance(a, np.ndarray) else type(a).__name__ for a in args)


def run(kernel, *args) -> bool:
    """Run ``kernel(*args)`` (kernels write into output arrays) if the kernels are :func:`enabled`.

    Returns True if it ran, False if the kernels are disabled, numba could not compile the
    kernel for these argument types before, or it failed now (see the module docstring).
    """
    if not enabled():
        return False
    name = getattr(kernel, "__name__", repr(kernel))
    key = (name, _argument_types(args))
    if key in _uncompilable:
        return False
    try:
        kernel(*args)
        return True
    except Exception as error:  # noqa: BLE001 - any numba failure means: use the torch path
        compile_error = numba is not None and isinstance(error, numba.core.errors.NumbaError)
        if compile_error:
            _uncompilable.add(key)
        first = not any(f.startswith(f"{name}: ") for f in _failures)
        _failures.append(f"{name}: {type(error).__name__}: {error}")
        if first or compile_error:
            what = "for arguments of these types from now on" if compile_error else "for this call"
            warnings.warn(
                f"daynight_aug: CPU kernel {name} failed ({type(error).__name__}: {error}); using the torch path {what}",
                RuntimeWarning,
                stacklevel=2,
            )
        return False


def float32_array(tensor: torch.Tensor) -> np.ndarray:
    """A CPU tensor as a C-contiguous float32 array: its own storage where it is one already,
    else a copy rounded as ``Tensor.float`` rounds (one torch op where torch's way took two)."""
    return np.ascontiguousarray(tensor.float().numpy())


def channels_last(tensor: torch.Tensor) -> np.ndarray:
    """The C-contiguous (B, H, W, C) numpy array of a CPU (B, C, H, W) tensor: a view where the
    tensor is in ``torch.channels_last`` format, else a copy."""
    return tensor.permute(0, 2, 3, 1).contiguous().numpy()


# -- noise (functional.noise, functional.isp) --------------------------------------------------


# u bins of the kernel's code table: int8 at 1024 bins (2 MiB at exact_below = 64) where its
# counts fit in int8, else int16 at 256. Of a night frame's elements 3.7 % against 7.7 % then fall
# in ambiguous cells (each a short search of the CDF table); measured on Zen 5 with the table
# read for the whole row: shot noise 2.16 ms against 2.49 (256 int16), 2.43 (1024 int16), 2.42
# (2048 int8) at 768x256.
INT8_U_BINS, INT16_U_BINS = 1024, 256


@functools.lru_cache(maxsize=8)
def poisson_tables(exact_below: float) -> tuple[np.ndarray, np.ndarray]:
    """``(code, cdf)`` for :func:`.kernels.noise.shot_noise_`: the code table of
    :func:`~.poisson_tables.poisson_table_arrays` as int8 at :data:`INT8_U_BINS` u bins where its
    counts fit in int8 (``exact_below`` up to about 80), else int16 at :data:`INT16_U_BINS`, and its
    float64 CDF table (``cdf[j, c] = F(c - 7; lam_j)``)."""
    small = largest_count(exact_below) <= np.iinfo(np.int8).max
    # uncached: the int16 table at 1024 bins (4 MiB) is only the int8 one's source
    code, cdf, _ = poisson_table_arrays.__wrapped__(float(exact_below), INT8_U_BINS if small else INT16_U_BINS)
    return code.astype(np.int8 if small else np.int16), cdf


def noise_chain(
    data: torch.Tensor, seeds: torch.Tensor, ratio: torch.Tensor, gamma_isp: bool, white_level: float, g_n: float,
    *, gain, read, read_scale, tukey_lambda, row_scale, bias_dn, quantize, exact_below,
) -> torch.Tensor | None:
    """:func:`.kernels.noise.noise_chain` on a CPU float32 ``(B, C, H, W)`` tensor; None if the kernel failed.

    The keyword arguments are those of :func:`daynight_aug.functional.noise.counter_noise`
    (None: that term is off); ``gamma_isp`` also runs the gamma ISP in and out (``data`` is then
    an image, else raw DN), with white level ``white_level`` (DN) and gamma ``g_n``.
    """
    batch, channels = data.shape[:2]

    def per_sample(value, shape=(batch,)):
        return np.zeros(shape, np.float32) if value is None else float32_array(value)

    code, cdf_table = poisson_tables(float(exact_below))
    out = torch.empty_like(data)
    done = run(
        noise_kernels.noise_chain, data.contiguous().numpy(), out.numpy(), gamma_isp, per_sample(ratio), per_sample(gain),
        per_sample(read_scale), per_sample(tukey_lambda), per_sample(row_scale), per_sample(bias_dn, (batch, channels)),
        np.ascontiguousarray(seeds.to(torch.int64).numpy()).view(np.uint64), gain is not None, int(read), row_scale is not None, bool(quantize),
        np.float32(white_level), np.float32(g_n), np.float32(1.0 / g_n), np.float32(exact_below),
        code, cdf_table,
    )
    return out if done else None


# -- light sources and Eq. 4 (functional.flare) ------------------------------------------------


def per_sample_array(value, batch: int) -> np.ndarray | None:
    """A scalar or ``(B,)`` value as a float32 ``(B,)`` array, None for any other shape."""
    if isinstance(value, (int, float)):
        return np.full(batch, value, np.float32)
    t = torch.as_tensor(value, dtype=torch.float32)
    if t.ndim == 0:
        t = t.expand(batch)
    if t.shape != (batch,):
        return None
    return t.contiguous().numpy()


def composite(image, light_sum, darken, gamma, rolloff: bool, exposure=None) -> torch.Tensor | None:
    """:func:`.kernels.flare.composite_` on CPU float32 (B, C, H, W) tensors (``flare.composite_gamma``'s
    arguments); None where it does not apply (per-sample values of another shape, a light sum
    of another shape) or the kernel failed."""
    b = image.shape[0]
    if image.ndim != 4 or image.shape[1] != 3 or light_sum.shape != image.shape:
        return None
    exposure = 1.0 if exposure is None else exposure
    d, g, e = (per_sample_array(v, b) for v in (darken, gamma, exposure))
    if d is None or g is None or e is None:
        return None
    inv_g = np.float32(1.0) / g  # float32 division: as the torch path rounds it (IEEE), without two torch ops
    image = image.contiguous()
    out = torch.empty_like(image)
    done = run(flare_kernels.composite_, image.numpy(), channels_last(light_sum), out.numpy(), d, g, inv_g, e, bool(rolloff))
    return out if done else None


def meter(image, light_sum, darken, gamma) -> torch.Tensor | None:
    """The mean metered luminance (B,) float64 of ``flare.auto_exposure`` by :func:`.kernels.flare.meter_`, or None
    (as :func:`composite`)."""
    b = image.shape[0]
    d, g = per_sample_array(darken, b), per_sample_array(gamma, b)
    if image.ndim != 4 or image.shape[1] != 3 or light_sum.shape != image.shape or d is None or g is None:
        return None
    sums = np.zeros(b, np.float64)
    done = run(flare_kernels.meter_, image.contiguous().numpy(), channels_last(light_sum), d, g, sums)
    return torch.from_numpy(sums / (image.shape[-2] * image.shape[-1])) if done else None


def prepare_lights(sources, mean_luma, brightness, contrast, saturation, tint=None) -> torch.Tensor | None:
    """:func:`.kernels.flare.prepare_light_` of each ``sources[i]`` (3, S, S) into a (B, 3, S, S) tensor;
    ``tint`` (B, 3) ``rgb / Y(rgb)`` with NaN rows for untinted samples, or None. None where
    the kernel failed."""
    b = len(sources)
    factors = [per_sample_array(v, b) for v in (mean_luma, brightness, contrast, saturation)]
    if any(f is None for f in factors):
        return None
    tint = np.full((b, 3), np.nan, np.float32) if tint is None else tint.float().contiguous().numpy()
    out = torch.empty(b, *sources[0].shape, memory_format=torch.channels_last)
    target = channels_last(out)
    for i, source in enumerate(sources):
        tinted = not np.isnan(tint[i, 0])
        luma, bright, c, s = (f[i] for f in factors)  # float32 scalars
        if not run(flare_kernels.prepare_light_, source.contiguous().numpy(), target[i], luma, bright, c, s, tinted, tint[i]):
            return None
    return out


def blur(light, taps) -> torch.Tensor | None:
    """``flare.blur_light_source`` of a CPU float32 (B, C, S, S) tensor by
    :func:`.kernels.flare.blur_`, sample ``i`` with the float32 taps ``taps[i]``; channels last,
    as the result keeps. None if the kernel did not run."""
    b, c, h, w = light.shape
    source = channels_last(light).reshape(b, h, w * c)
    out = torch.empty(light.shape, memory_format=torch.channels_last)
    target = channels_last(out).reshape(b, h, w * c)
    row = np.empty(w * c, dtype=np.float32)
    for i in range(b):
        if not run(flare_kernels.blur_, source[i], taps[i], c, row, target[i]):
            return None
    return out


def encode(light, gamma) -> torch.Tensor | None:
    """``flare.encode_light_source`` of a CPU float32 (B, 3, S, S) tensor by :func:`.kernels.flare.encode_`,
    or None (as :func:`composite`)."""
    b = light.shape[0]
    g = per_sample_array(gamma, b)
    if g is None:
        return None
    exponent = g / np.float32(BANK_GAMMA)  # float32 division: as the torch path rounds it (IEEE)
    if not light.is_contiguous(memory_format=torch.channels_last):
        light = light.contiguous()
    out = torch.empty_like(light)  # the same layout: the kernel works on the flat storage
    if light.is_contiguous():
        source, target = light.numpy().reshape(b, -1), out.numpy().reshape(b, -1)
    else:  # channels last: its (B, H, W, C) view is C-contiguous
        source, target = channels_last(light).reshape(b, -1), channels_last(out).reshape(b, -1)
    for i in range(b):
        if not run(flare_kernels.encode_, source[i], target[i], exponent[i]):
            return None
    return out


# -- geometry (functional.geometry) ------------------------------------------------------------


_PINHOLE_ROWS, _PINHOLE_COLS = [0, 0, 0, 1, 1], [0, 1, 2, 1, 2]


def pinhole_entries(intrinsics: torch.Tensor, dtype=torch.float32) -> np.ndarray:
    """``(B, 5)`` ``(fx, skew, cx, fy, cy)`` of upper-triangular CPU ``(B, 3, 3)`` matrices, a
    C-contiguous array of ``dtype`` (read by numpy indexing: two torch ops, not seven)."""
    return intrinsics.detach().to(dtype).numpy()[:, _PINHOLE_ROWS, _PINHOLE_COLS]


def stencil_normals(depth: torch.Tensor, k: torch.Tensor, step: int):
    """:func:`.kernels.geometry.stencil_normals_` on CPU float32 ``depth`` (B, 1, H, W) and ``k`` (B, 3, 3):
    ``(normals (B, 3, R, C), valid (B, 1, R, C))``, or None if the kernel failed."""
    b, _, h, w = depth.shape
    rows, cols = -(-(h - (step - 1) // 2) // step), -(-(w - (step - 1) // 2) // step)
    normals = torch.empty(b, 3, rows, cols)
    valid = torch.empty(b, 1, rows, cols, dtype=torch.bool)
    done = run(geometry_kernels.stencil_normals_, depth[:, 0].contiguous().numpy(), pinhole_entries(k), step, normals.numpy(), valid[:, 0].numpy())
    return (normals, valid) if done else None


def fit_ground(depth, k, step: int, allowed, normals, has_normal, cos_max: float, tolerances, final: float):
    """:func:`.kernels.geometry.fit_ground_` on CPU tensors: ``depth`` (B, 1, H, W), ``k`` (B, 3, 3),
    ``allowed`` (B, 1, R, C) bool or a 0-dim True, ``normals`` (B, 3, R, C) and ``has_normal``
    (B, 1, R, C). Returns ``(n (B, 3), estimate (B,), inlier count (B,), candidate count (B,))``
    (float64, int64), or None if the kernel failed."""
    b, _, rows, cols = normals.shape
    entries = pinhole_entries(k, torch.float64)
    allowed, has_normal = allowed.expand(b, 1, rows, cols), has_normal.expand(b, 1, rows, cols)
    out_n, out_estimate = torch.empty(b, 3, dtype=torch.float64), torch.empty(b, dtype=torch.float64)
    out_count, out_candidates = torch.empty(b, dtype=torch.int64), torch.empty(b, dtype=torch.int64)
    done = run(
        geometry_kernels.fit_ground_, depth[:, 0].contiguous().numpy(), entries, int(step), allowed[:, 0].contiguous().numpy(),
        normals.contiguous().numpy(), has_normal[:, 0].contiguous().numpy(), float(cos_max),
        np.asarray(tolerances, np.float64), float(final),
        out_n.numpy(), out_estimate.numpy(), out_count.numpy(), out_candidates.numpy(),
    )
    return (out_n, out_estimate, out_count, out_candidates) if done else None


# -- shading (functional.shading) --------------------------------------------------------------


def nearest_index(size: int, new_size: int) -> np.ndarray:
    """The source index (int64) of each of ``new_size`` outputs in ``F.interpolate(mode="nearest")``."""
    grid = torch.arange(size, dtype=torch.float32).view(1, 1, size)
    return torch.nn.functional.interpolate(grid, size=new_size, mode="nearest").view(new_size).long().numpy()


def reflections(
    image, metric_depth, intrinsics, size, gamma, light_position, light_rgb, light_intensity,
    shininess: float, specular_f0: float, min_distance: float, add_to=None,
) -> torch.Tensor | None:
    """:func:`.kernels.shading.reflections_kernel` (physical lighting, exact normals) on CPU
    float32 tensors: ``image`` (B, 3, H, W) sRGB, ``metric_depth`` (B, 1, H, W) metres,
    ``intrinsics`` (B, 3, 3) in pixels of the ``size`` = (h, w) shading grid, ``gamma`` (B,),
    ``light_position``, ``light_rgb`` (B, N, 3), ``light_intensity`` (B, N). Returns (B, 3, H, W)
    in ``torch.channels_last`` memory format (the placed lights' format), or ``add_to`` (a
    channels_last (B, 3, H, W) float32 tensor) with the reflections added in place; None if the
    kernel failed, which happens as it compiles or allocates its buffers, before any write:
    ``add_to`` is then unchanged."""
    height, width = image.shape[-2:]
    out = torch.zeros_like(image, memory_format=torch.channels_last) if add_to is None else add_to
    done = run(
        shading_kernels.reflections_kernel, float32_array(image), float32_array(metric_depth[:, 0]), nearest_index(height, size[0]),
        nearest_index(width, size[1]), pinhole_entries(intrinsics), float32_array(gamma), float32_array(light_position),
        float32_array(light_rgb), float32_array(light_intensity), np.float32(shininess), np.float32(specular_f0), np.float32(min_distance),
        out.permute(0, 2, 3, 1).numpy(),
    )
    return out if done else None
