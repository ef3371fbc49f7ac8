"""Physically based sensor noise on raw frames (ELD: Wei et al., CVPR 2020; paper Sec. 3.4).

All ops take raw values in DN (digital numbers, black level subtracted) of any shape ``(B, ...)``;
per-sample parameters are scalars or ``(B,)`` tensors broadcast over the trailing dimensions.
Randomness comes only from ``generator``: ``None``, one ``torch.Generator``, or one generator per
sample (then sample ``b`` depends on generator ``b`` only, so a batch equals its samples).

The noise model (ELD Eq. 1-6, paper Eq. 8-9)::

    R' = K * Poisson(R / K) + N_read + N_row,  then quantised to integer DN

with system gain ``K`` in DN per electron.

Inputs are validated here, at the public functions: NaN/Inf raw values or means, and non-finite
or out-of-range parameters, raise ``ValueError`` naming the argument. The transforms, which
validate their records once, call the private ``_read_noise`` / ``_row_noise`` directly.
"""

from __future__ import annotations

import functools
import math
import numbers

import torch

from .._checks import FINITE, NON_NEGATIVE, POSITIVE, Interval, check_finite, check_parameter, check_tensor, check_values
from .._rng import Generators, counter_uniform, normal, stream_keys, uniform
from ..constants import (  # the read-noise kinds are this module's public names too
    EXACT_POISSON_BELOW, NORMAL_CENTRAL, NORMAL_TAIL, NORMAL_TAIL_FROM, PACKED_CHANNELS, READ_GAUSSIAN, READ_NONE,
    READ_TUKEY, SHIFT_TERMS, STREAM_READ, STREAM_ROW, STREAM_SHOT, TABLE_LAMBDA_STEP,  # noqa: F401
)
from . import cpu
from .color import per_sample
from .poisson_tables import NARROW_SPAN, TABLE_U_BINS, poisson_table_arrays

# Largest supported ``exact_below``: its tables take 2.2 s to build and 63 MiB per process and
# device (64: 0.5 s, 11 MiB; they grow as threshold**1.5). Above it the Gaussian regime's only
# error, the Poisson skewness 1/sqrt(lam), is below 1/16.
MAX_EXACT_POISSON_BELOW = 256.0


@functools.lru_cache(maxsize=8)
def _poisson_tables(threshold: float, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """``(code, cdf)`` of :func:`~.poisson_tables.poisson_table_arrays` as tensors on ``device``."""
    code, cdf, _ = poisson_table_arrays(threshold)
    return torch.from_numpy(code).to(device), torch.from_numpy(cdf).to(device)


def _exact_poisson_finish(h, u, row, start, cdf_table, width: int) -> torch.Tensor:
    """Exact ``X = min{k >= start : F(k; lam) > u}`` for the (few) ambiguous elements, if it is
    at most ``start + width`` (else ``start + width + 1``).

    ``lam = lam_j + h`` with ``0 <= h < 1/32``. Poisson(lam) is Poisson(lam_j) + Poisson(h), so
    ``F(k; lam) = sum_i P(i; h) F(k - i; lam_j)`` exactly; the terms ``i >= 7`` sum to less than
    ``h**7 / 7! < 1e-14`` and are dropped. ``F(k - i; lam_j)`` comes from the float64 table; the
    search then steps up from ``start`` (:func:`_step_up`).
    """
    h, u = h.double(), u.double()
    flat = cdf_table.view(-1)
    # padded column c holds F(c - 7), so F(start - i) sits at column start + 7 - i
    first = row * cdf_table.shape[1] + start + SHIFT_TERMS
    weight = torch.exp(-h)  # P(0; h), then P(i; h) = P(i - 1; h) * h / i
    cdf = weight * flat.index_select(0, first)  # F(start; lam)
    cdf_below = weight * flat.index_select(0, first - 1)  # F(start - 1; lam)
    for i in range(1, SHIFT_TERMS):
        weight = weight * h / i
        cdf += weight * flat.index_select(0, first - i)
        cdf_below += weight * flat.index_select(0, first - i - 1)
    pmf = cdf - cdf_below
    lam = row.double() * TABLE_LAMBDA_STEP + h
    return _step_up(start.double(), pmf, cdf, lam, u, width)


def _step_up(k, pmf, cdf, lam, u, width: int) -> torch.Tensor:
    """Smallest ``k' >= k`` with ``F(k') > u`` if it is at most ``k + width``, else ``k + width + 1``,
    given ``pmf = P(k)`` and ``cdf = F(k)`` (float64): the ``width`` further values are tested at
    once with ``P(k + 1) = P(k) * lam / (k + 1)``."""
    steps = k[:, None] + torch.arange(1, width + 1, device=k.device, dtype=k.dtype)
    pmf_block = pmf[:, None] * torch.cumprod(lam[:, None] / steps, dim=1)
    cdf_block = cdf[:, None] + torch.cumsum(pmf_block, dim=1)
    below = (cdf_block <= u[:, None]).sum(1)
    return k + (below + 1) * (cdf <= u)


def check_exact_below(value, name: str = "exact_below") -> float:
    """The exact-Poisson threshold as a float in ``(0, MAX_EXACT_POISSON_BELOW]`` electrons."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}: expected a number (electrons), got {type(value).__name__} {value!r}")
    if not 0 < value <= MAX_EXACT_POISSON_BELOW:
        raise ValueError(
            f"{name}: expected a threshold in (0, {MAX_EXACT_POISSON_BELOW:g}] electrons (larger ones need "
            f"tables of gigabytes, and the Gaussian regime above it is accurate), got {value!r}"
        )
    return float(value)


def poisson(lam: torch.Tensor, generator: Generators = None, exact_below: float = EXACT_POISSON_BELOW) -> torch.Tensor:
    """Poisson samples with means ``lam`` (counts, e.g. electrons); one uniform per element.

    Two regimes, chosen per element:

    * ``lam < exact_below``: exact in distribution, by inversion ``X = F^{-1}(U)``. The Poisson
      inverse CDF is non-decreasing in both ``U`` and ``lam``, so tabulated values at the corners
      of the cell ``[lam_j, lam_j + 1/32] x [m/2048, (m+1)/2048]`` bracket ``X``; where they agree
      (about 95 elements in 100) the table value is exact, elsewhere the CDF at ``lam`` is computed
      from the tabulated CDF at ``lam_j`` (Poisson(lam) = Poisson(lam_j) + Poisson(lam - lam_j)) in
      float64 and the inversion finishes from the lower bracket. Exact up to the float32 grid of ``U`` (steps of ``2**-24``).
    * ``lam >= exact_below``: ``lam + sqrt(lam) * Phi^{-1}(U)``, a Gaussian whose mean and
      variance are exactly the Poisson's (its skewness ``1/sqrt(lam)`` is not reproduced).

    Negative means are treated as 0; NaN or Inf means raise ``ValueError``. ``exact_below`` is
    at most :data:`MAX_EXACT_POISSON_BELOW`. Output has ``lam``'s shape and floating dtype.
    """
    check_tensor(lam, "lam")
    return _poisson(lam, generator, check_exact_below(exact_below), "lam")


def _poisson(lam: torch.Tensor, generator: Generators, exact_below: float, name: str) -> torch.Tensor:
    """:func:`poisson` with a checked threshold; ``name`` is the argument NaN/Inf errors name."""
    flat = lam.reshape(-1).float()
    _, largest = check_finite(flat, name)
    u = uniform(lam.shape, generator, flat.device).reshape(-1)
    return _poisson_from_uniform(flat, u, exact_below, largest >= exact_below).view(lam.shape).to(lam.dtype)


def _poisson_from_uniform(lam: torch.Tensor, u: torch.Tensor, exact_below: float, any_gaussian: bool = True) -> torch.Tensor:
    """Poisson samples of float32 means ``lam`` by inversion of the float32 uniforms ``u`` (both 1-D).

    The sampler of :func:`poisson` given its uniforms (``functional.kernels`` runs the same
    per element). ``any_gaussian=False`` promises that every mean is below ``exact_below`` and
    skips the Gaussian regime; ``u`` may be overwritten.
    """
    code_table, cdf_table = _poisson_tables(float(exact_below), lam.device)
    width = code_table.shape[1]
    scaled = torch.clamp(lam * (1.0 / TABLE_LAMBDA_STEP), 0.0, exact_below / TABLE_LAMBDA_STEP)
    row = scaled.int()  # floor: scaled >= 0, and multiplying by 1/step = 32 is exact
    cell = (u * TABLE_U_BINS).int().add_(row, alpha=width)
    code = code_table.view(-1).index_select(0, cell)
    out = _finish_ambiguous(code.float(), code, row, scaled, u, cdf_table, float(exact_below))
    if any_gaussian:
        gaussian = _normal_quantile(u).mul_(torch.sqrt(lam)).add_(lam)
        # an arithmetic blend: torch.where with a data-dependent mask is ~4x slower on CPU
        out.add_(gaussian.sub_(out).mul_(lam >= exact_below))
    return out


def _finish_ambiguous(out, code, row, scaled, u, cdf_table, exact_below: float) -> torch.Tensor:
    """``out`` (float32 samples) with every element of an ambiguous table cell (``code < 0``)
    finished exactly (:func:`_exact_poisson_finish`), with no host sync (none on CUDA).

    Elements are gathered into buffers of fixed size (``torch.nonzero_static``) and finished in
    windows of fixed width, so nothing depends on a count read back from the device: first every
    ambiguous element, in a window of ``NARROW_SPAN + 2`` counts; then those still short of
    their value (cells of a wider bracket, about 2 %), from there in a window of the table's
    largest bracket. A buffer holds ``n f + 8 sqrt(n f) + 64`` elements, ``f`` the table's
    largest per-row share of such cells, which bounds the expected share of any image; it
    overflows with probability below 1e-13 (Bernstein's inequality), and an overflow fails a device-side
    assert: never a wrong sample. (The 2 in each width covers float64 rounding at a bracket end.)
    """
    _, _, brackets = poisson_table_arrays(float(exact_below))
    n = out.numel()
    # one extra slot (n) in each: the writes of a buffer's padding entries go there
    value = torch.cat([out, out.new_zeros(1)])
    start = torch.cat([torch.where(code < 0, -1 - code.long(), code.long()), code.new_zeros(1, dtype=torch.long)])
    pending = torch.cat([code < 0, code.new_zeros(1, dtype=torch.bool)])
    for share, width in ((brackets["ambiguous"], NARROW_SPAN + 2), (brackets["wide"], brackets["span"] + 2)):
        capacity = min(n, int(math.ceil(n * share + 8.0 * math.sqrt(n * share) + 64)))
        torch._assert_async(pending.sum() <= capacity, "daynight_aug: more ambiguous Poisson cells than expected")
        index = torch.nonzero_static(pending[:n], size=capacity, fill_value=n).squeeze(1)
        safe = torch.where(index < n, index, torch.zeros_like(index))
        pick = functools.partial(torch.index_select, dim=0, index=safe)
        row_a, begin = pick(row).long(), pick(start)
        h = (pick(scaled).double() - row_a.double()) * TABLE_LAMBDA_STEP
        k = _exact_poisson_finish(h, pick(u), row_a, begin, cdf_table, width)
        done = k <= begin + width  # else the value lies beyond this window, at k or above
        value.index_copy_(0, index, k.float())
        start.index_copy_(0, index, k.long())
        pending.index_copy_(0, index, ~done)
    torch._assert_async(~pending[:n].any(), "daynight_aug: an ambiguous Poisson cell was left unfinished")
    return value[:n]


def _normal_quantile(u: torch.Tensor) -> torch.Tensor:
    """Standard normal inverse CDF ``sqrt(2) erfinv(2u - 1)`` of float32 ``u`` in (0, 1).

    Giles' polynomials (above) with ``w = -log(4 u (1 - u))``, which is ``-log(1 - x**2)``
    for ``x = 2u - 1`` without cancelling near ``u = 0`` or 1; absolute error below 1e-6 for
    every ``u`` on the float32 grid (tested against scipy), the same formula as the numba kernel.
    """
    w = torch.log(u * (1.0 - u)).mul_(-1.0).sub_(math.log(4.0))
    central = _horner(w - 2.5, NORMAL_CENTRAL)
    tail = _horner(torch.sqrt(w).sub_(3.0), NORMAL_TAIL)
    x = u.mul(2.0).sub_(1.0)
    return torch.where(w < NORMAL_TAIL_FROM, central, tail).mul_(x)


def _horner(t: torch.Tensor, coefficients) -> torch.Tensor:
    """The polynomial with ``coefficients`` (highest degree first) at ``t``."""
    out = torch.full_like(t, coefficients[0])
    for c in coefficients[1:]:
        out.mul_(t).add_(c)
    return out


def shot_noise(raw_dn: torch.Tensor, gain, generator: Generators = None, exact_below: float = EXACT_POISSON_BELOW) -> torch.Tensor:
    """Photon shot noise: ``K * Poisson(R / K)`` (ELD Eq. 2; paper Eq. 8).

    Parameters
    ----------
    raw_dn : torch.Tensor
        Noise-free raw signal ``R`` in DN, shape ``(B, ...)``; negative values count as 0.
    gain : float or torch.Tensor
        System gain ``K`` in DN per electron (finite, > 0), scalar or per-sample ``(B,)``.
    generator : torch.Generator, sequence of them, or None
        See the module docstring.
    exact_below : float
        Electron count under which sampling is exact in distribution (see :func:`poisson`).

    Returns
    -------
    torch.Tensor
        Noisy raw in DN with mean ``R`` and variance ``K * R``; same shape and dtype.
    """
    check_tensor(raw_dn, "raw_dn")
    check_parameter(gain, "gain", POSITIVE)
    k = per_sample(gain, raw_dn)
    return _poisson(raw_dn / k, generator, check_exact_below(exact_below), "raw_dn") * k


def tukey_lambda_quantile(u: torch.Tensor, lam) -> torch.Tensor:
    """Standard Tukey-lambda inverse CDF ``Q(u) = (u**lam - (1 - u)**lam) / lam``.

    ``lam = 0`` is the logistic limit ``log(u / (1 - u))``; values with ``|lam| < 1e-6`` use it.
    ``u`` must be in the open interval (0, 1); ``lam`` a finite scalar or per-sample ``(B,)``.
    """
    check_tensor(u, "u")
    check_values({"u": (u, Interval(0.0, 1.0, open_low=True, open_high=True))})
    check_parameter(lam, "lam", FINITE)
    return _tukey_lambda_quantile(u, lam)


def _tukey_lambda_quantile(u: torch.Tensor, lam) -> torch.Tensor:
    lam = per_sample(lam, u)
    log_u, log_1mu = torch.log(u), torch.log1p(-u)
    near_zero = lam.abs() < 1e-6
    if lam.device.type == "cpu" and not bool(near_zero.any()):  # skips a pass; elsewhere no host sync
        return torch.exp(log_u * lam).sub_(torch.exp(log_1mu * lam)).div_(lam)
    safe_lam = torch.where(near_zero, torch.ones_like(lam), lam)
    general = torch.exp(log_u * safe_lam).sub_(torch.exp(log_1mu * safe_lam)).div_(safe_lam)
    return torch.where(near_zero, log_u - log_1mu, general)


def read_noise(like: torch.Tensor, scale, tukey_lambda=None, generator: Generators = None) -> torch.Tensor:
    """Read noise in DN (ELD Eq. 4-5; paper Sec. 3.4).

    Gaussian ``N(0, scale)`` when ``tukey_lambda`` is None, else ``scale`` times a standard
    Tukey-lambda(``tukey_lambda``) variate drawn by inversion (``scipy.stats.tukeylambda`` with
    ``scale``). ``scale`` (DN, finite, >= 0) and ``tukey_lambda`` (finite) are scalars or
    per-sample ``(B,)``. Returns a tensor of ``like``'s shape, dtype and device (only ``like``'s
    form is used, not its values).
    """
    check_tensor(like, "like")
    check_parameter(scale, "scale", NON_NEGATIVE)
    if tukey_lambda is not None:
        check_parameter(tukey_lambda, "tukey_lambda", FINITE)
    return _read_noise(like, scale, tukey_lambda, generator)


def _read_noise(like: torch.Tensor, scale, tukey_lambda, generator: Generators) -> torch.Tensor:
    scale = per_sample(scale, like)
    if tukey_lambda is None:
        return normal(like.shape, generator, like.device, like.dtype) * scale
    u = uniform(like.shape, generator, like.device, torch.float32)
    return _tukey_lambda_quantile(u, tukey_lambda).to(like.dtype).mul_(scale)


def row_noise(like: torch.Tensor, scale, generator: Generators = None) -> torch.Tensor:
    """Row (banding) noise in DN: one ``N(0, scale)`` offset per sensor row (ELD Eq. 6).

    ``like`` has shape ``(B, C, H, W)`` (or ``(..., C, H, W)``): the channels that sample one
    sensor row share its offset (:func:`sensor_rows`), every channel of an RGB frame, and R
    with Gr, Gb with B of a 4-channel packed RGGB mosaic. With fewer dimensions, ``(B, H, W)``
    or ``(H, W)``, every leading index is a one-channel frame with rows of its own. The returned
    tensor has ``like``'s shape, constant along the last dimension. ``scale`` (DN) is finite and
    >= 0.
    """
    check_tensor(like, "like")
    if like.ndim < 2:
        raise ValueError(f"like: expected at least 2 dimensions (..., H, W), got {tuple(like.shape)}")
    check_parameter(scale, "scale", NON_NEGATIVE)
    return _row_noise(like, scale, generator)


def sensor_rows(channels: int, height: int, device=None) -> tuple[torch.Tensor, int]:
    """``(index, count)``: the sensor row ``index[c, y]`` (int64 ``(C, H)``) that row ``y`` of
    channel ``c`` of a raw frame samples, of ``count`` sensor rows.

    A 4-channel frame is an RGGB mosaic packed as ``unprocess.mosaic`` packs it (R and Gr from
    the even sensor rows, Gb and B from the odd ones): ``index = 2 y + c // 2`` of ``2 H``. Any
    other frame (an RGB image, a 1-channel mosaic) has all its channels on the same sensor rows:
    ``index = y`` of ``H``.
    """
    y = torch.arange(height, device=device)
    if channels == PACKED_CHANNELS:
        return 2 * y + torch.arange(channels, device=device)[:, None] // 2, 2 * height
    return y.expand(channels, height), height


def _row_noise(like: torch.Tensor, scale, generator: Generators) -> torch.Tensor:
    if like.ndim >= 4:  # (..., C, H, W): the channels of a frame share its sensor rows
        index, count = sensor_rows(like.shape[-3], like.shape[-2], like.device)
        offsets = normal((*like.shape[:-3], count), generator, like.device, like.dtype)[..., index]
    else:  # (..., H, W): one-channel frames
        offsets = normal(like.shape[:-1], generator, like.device, like.dtype)
    offsets = offsets[..., None]
    return (offsets * per_sample(scale, offsets)).expand(like.shape)


def quantize(raw_dn: torch.Tensor) -> torch.Tensor:
    """Round to integer DN (the ADC); adds variance 1/12 DN^2 to a signal spread over many DN.

    NaN and Inf propagate (rounding cannot hide them), so this op does not scan its input.
    """
    return torch.round(raw_dn)


def counter_uniforms(seeds: torch.Tensor, stream: int, like: torch.Tensor) -> torch.Tensor:
    """Counter-based float32 uniforms of ``like``'s shape ``(B, ...)`` and device.

    Element ``i`` (flat index within sample ``b``) of counter stream ``stream`` of noise seed
    ``seeds[b]`` (:mod:`daynight_aug._rng`): independent of the batch and of the device.
    """
    keys = stream_keys(seeds.to(like.device), stream)
    return counter_uniform(keys, like[0].numel()).view(like.shape)


def counter_noise(
    raw_dn: torch.Tensor,
    seeds: torch.Tensor,
    *,
    gain=None,
    read: int = READ_NONE,
    read_scale=None,
    tukey_lambda=None,
    row_scale=None,
    bias_dn: torch.Tensor | None = None,
    quantize: bool = False,
    exact_below: float = EXACT_POISSON_BELOW,
    fused: bool = True,
) -> torch.Tensor:
    """Sensor noise on raw frames in DN from counter-based uniforms: what ImagingNoise adds.

    ``R' = K Poisson(R / K) + N_read + N_row + bias``, then rounded if ``quantize``. On the CPU
    path (float32, no autograd, a per-channel ``bias_dn``) one fused pass
    (:func:`daynight_aug.functional.cpu.noise_chain`), else torch ops (CUDA, and the reference
    of the kernel's tests; ``fused=False`` forces them): the same per element, to float rounding.
    Trusts its (validated) inputs: ImagingNoise checks its record once.

    Parameters
    ----------
    raw_dn : torch.Tensor
        Noise-free raw ``(B, C, H, W)`` in DN.
    seeds : torch.Tensor
        int64 ``(B,)`` noise seeds; stream :data:`STREAM_SHOT` gives one uniform per element for
        the shot noise, :data:`STREAM_READ` one for the read noise, :data:`STREAM_ROW` one per
        sensor row (:func:`sensor_rows`) for the row noise.
    gain : torch.Tensor, optional
        ``K`` in DN per electron ``(B,)``; None: no shot noise.
    read : int
        :data:`READ_NONE`, :data:`READ_GAUSSIAN` (``read_scale * Phi^-1(U)``) or
        :data:`READ_TUKEY` (``read_scale`` times a Tukey-lambda(``tukey_lambda``) variate).
    read_scale, tukey_lambda, row_scale : torch.Tensor, optional
        ``(B,)``: read-noise scale (DN), Tukey lambda, row-noise sigma (DN; None: no row noise).
    bias_dn : torch.Tensor, optional
        Offset in DN added before rounding (e.g. a colour bias): ``(B, C)`` per channel, or a
        map broadcastable to ``raw_dn`` (``(B, C, H, W)``).
    quantize : bool
        Round to integer DN (half to even).
    exact_below : float
        Exact-Poisson threshold in electrons (see :func:`poisson`).
    fused : bool
        False: always the torch ops.
    """
    if fused and cpu.accepts(raw_dn) and (bias_dn is None or bias_dn.ndim == 2):
        terms = dict(gain=gain, read=read, read_scale=read_scale, tukey_lambda=tukey_lambda, row_scale=row_scale)
        unit = torch.ones(raw_dn.shape[0])  # the ISP's s_n, s_bit and g_n: unused without the ISP
        out = cpu.noise_chain(raw_dn, seeds, unit, False, 1.0, 1.0, **terms, bias_dn=bias_dn, quantize=quantize, exact_below=exact_below)
        if out is not None:
            return out
    noisy = raw_dn
    if gain is not None:
        k = per_sample(gain, raw_dn)
        lam = (raw_dn / k).reshape(-1)
        u = counter_uniforms(seeds, STREAM_SHOT, raw_dn).reshape(-1)
        any_gaussian = bool(lam.max() >= exact_below) if lam.device.type == "cpu" else True
        noisy = _poisson_from_uniform(lam, u, exact_below, any_gaussian).view(raw_dn.shape) * k
    if read != READ_NONE:
        u = counter_uniforms(seeds, STREAM_READ, raw_dn)
        quantile = _normal_quantile(u) if read == READ_GAUSSIAN else _tukey_lambda_quantile(u, tukey_lambda)
        noisy = noisy + quantile * per_sample(read_scale, raw_dn)
    if row_scale is not None:
        index, count = sensor_rows(raw_dn.shape[1], raw_dn.shape[2], raw_dn.device)
        u = counter_uniform(stream_keys(seeds.to(raw_dn.device), STREAM_ROW), count)
        offsets = _normal_quantile(u).mul_(per_sample(row_scale, u))[:, index]
        noisy = noisy + offsets[..., None]
    if bias_dn is not None:
        noisy = noisy + (bias_dn.reshape(*bias_dn.shape, 1, 1) if bias_dn.ndim == 2 else bias_dn)
    return torch.round(noisy) if quantize else noisy
