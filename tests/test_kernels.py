"""Counter-based RNG and the fused CPU noise kernel: statistics, bit identity, equality with the
torch path, fallback, threads, record formats. Tolerances from the sample size (z = 5)."""

import concurrent.futures
import math
import warnings

import numpy as np
import pytest
import torch
from scipy import special, stats

from daynight_aug import DayToNight, ImagingNoise, ImagingNoiseParams, _rng
from daynight_aug.functional import cpu
from daynight_aug.functional import noise as fn
from daynight_aug.functional.poisson_tables import largest_count
from daynight_aug.functional.kernels import noise as noise_kernel

numba = pytest.importorskip("numba")
from daynight_aug.functional.kernels import rng as kernel_rng  # noqa: E402
from daynight_aug.functional.kernels.compress import append_where  # noqa: E402

Z = 5.0
N = 1 << 20


def gen(seed):
    return torch.Generator().manual_seed(seed)


@numba.njit
def _kernel_uniforms(key, start, count):
    out = np.empty(count, np.float32)
    for i in range(count):
        out[i] = kernel_rng.uniform(key, start + i)
    return out


def test_torch_and_numba_uniforms_are_bit_identical():
    seeds = torch.tensor([0, 1, 12345, 2**62 - 1, 2**63 - 1])
    for stream in (0, 1, 2):
        keys = _rng.stream_keys(seeds, stream)
        torch_u = _rng.counter_uniform(keys, 70_000)
        for b, key in enumerate(keys.numpy().view(np.uint64)):
            assert np.array_equal(_kernel_uniforms(key, 0, 70_000), torch_u[b].numpy())


def test_uniforms_follow_a_reference_implementation():
    """The documented formula in plain Python integers (module docstring of _rng)."""
    mask = 2**64 - 1

    def mix(x):
        x = (x ^ (x >> 30)) * _rng.MIX_1 & mask
        x = (x ^ (x >> 27)) * _rng.MIX_2 & mask
        return x ^ (x >> 31)

    seed, stream = 987654321, 2
    key = mix((mix(seed) + stream) & mask)
    want = [max((mix((key + (i + 1) * _rng.GAMMA) & mask) >> 40) / 2**24, 2**-25) for i in range(64)]
    got = _rng.counter_uniform(_rng.stream_keys(torch.tensor([seed]), stream), 64)[0]
    assert got.tolist() == want


def test_uniforms_are_uniform_on_the_open_interval():
    u = _rng.counter_uniform(_rng.stream_keys(torch.tensor([7]), 0), N)[0].double()
    assert u.min() > 0 and u.max() < 1
    counts = torch.histc(u, bins=1024, min=0, max=1).numpy()
    assert stats.chisquare(counts).pvalue > 1e-4
    assert stats.kstest(u.numpy(), "uniform").pvalue > 1e-4
    assert abs(u.mean().item() - 0.5) < Z * math.sqrt(1 / 12 / N)
    # every one of the 24 bits is a fair coin
    bits = (u * 2**24).long()
    for bit in range(24):
        share = ((bits >> bit) & 1).double().mean().item()
        assert abs(share - 0.5) < Z * 0.5 / math.sqrt(N), bit


def test_uniforms_are_independent_across_elements_streams_and_seeds():
    """Pearson correlations of neighbours, of the three streams and of adjacent seeds are 0 to
    within Z / sqrt(n); pairs of neighbours fill a 32x32 grid uniformly (chi-square)."""
    seeds = torch.tensor([3, 4])
    streams = [_rng.counter_uniform(_rng.stream_keys(seeds, s), N) for s in range(3)]
    bound = Z / math.sqrt(N)

    def corr(a, b):
        return float(np.corrcoef(a.numpy(), b.numpy())[0, 1])

    u = streams[0][0]
    for lag in (1, 2, 768, 256 * 768):
        assert abs(corr(u[:-lag], u[lag:])) < Z / math.sqrt(N - lag), lag
    assert abs(corr(streams[0][0], streams[1][0])) < bound
    assert abs(corr(streams[1][0], streams[2][0])) < bound
    assert abs(corr(streams[0][0], streams[0][1])) < bound  # seeds 3 and 4
    pairs = (u[0::2] * 32).long() * 32 + (u[1::2] * 32).long()
    assert stats.chisquare(torch.bincount(pairs, minlength=1024).numpy()).pvalue > 1e-4


def test_normal_quantile_matches_scipy_on_the_whole_float32_grid():
    u = torch.cat([torch.tensor([2**-25]), torch.arange(1, 2**24, dtype=torch.float64).mul(2**-24)]).float()
    z = fn._normal_quantile(u).double().numpy()
    assert np.abs(z - special.ndtri(u.double().numpy())).max() < 1e-6


def test_kernel_normal_quantile_matches_scipy_and_the_torch_path_on_the_whole_float32_grid():
    """The kernel's own Phi^-1 (read, row and Gaussian shot noise), tail branch included. The
    image comparisons allow 5e-4 of the elements to differ (rare count flips): a kernel with its
    tail branch dropped (0.34 % of the uniforms, errors up to 55 sigma) passed
    test_cpu_kernel_equals_the_torch_path. Measured on this grid: 9.2e-7 from float64 ndtri (the
    torch path's bound above; the kernel's bits are the same on every CPU), 4.8e-7 from the torch
    path (1 float32 ulp at |z| >= 4)."""
    u = torch.cat([torch.tensor([2**-25]), torch.arange(1, 2**24, dtype=torch.float64).mul(2**-24)]).float()
    z = np.empty(u.numel(), np.float32)
    noise_kernel.normal_quantile_(u.numpy(), z)
    assert np.abs(z - special.ndtri(u.double().numpy())).max() < 1e-6
    assert np.abs(z - fn._normal_quantile(u).numpy()).max() <= 1e-6


def image(b=2, h=37, w=53, seed=0):
    x = torch.rand(b, 3, h, w, generator=gen(seed))
    x[0, :, :2] = 0.0  # black (exact Poisson at 0) and white (Gaussian regime) rows
    x[-1, :, -2:] = 1.0
    return x


def torch_path(t, x, p, monkeypatch):
    with monkeypatch.context() as m:
        m.setenv(cpu.ENV_SWITCH, "0")
        return t.apply(x, p)


# The stated tolerance of the fused kernel against the torch path, on images: |delta| <= 1e-4 on
# all but FLIP_SHARE of the elements, and >= 99.9 % identical 8-bit values. The kernel's gamma
# ISP (fastmath log/exp, within 4e-7 of libm) gives a Poisson mean a few ulps off the torch
# path's; where a uniform lies within that of a CDF step the count differs by one, and with
# quantisation a value at a .5 tie rounds the other way. Measured over 40 seeds of 2 x 3 x 64 x 96
# per configuration (noise P, TL, P+TL; with and without row noise and quantisation): at most
# 41 of 1,474,560 elements (2.8e-5) beyond 1e-4, at least 99.992 % identical 8-bit values. On
# raw frames the counts are equal (test_kernel_poisson_counts_equal_the_torch_tables_in_both_regimes).
FLIP_SHARE = 5e-4  # 18x the measured share


def assert_close(a, b):
    flipped = ((a - b).abs() > 1e-4).double().mean().item()
    assert flipped <= FLIP_SHARE, f"{flipped:.2e} of the elements differ by more than 1e-4"
    assert ((a * 255).round() == (b * 255).round()).double().mean() >= 0.999


@pytest.mark.parametrize("noise", ["P", "N", "TL", "P+N", "P+TL"])
@pytest.mark.parametrize("row, quantize", [(False, False), (True, True)])
def test_cpu_kernel_equals_the_torch_path(noise, row, quantize, monkeypatch):
    t = ImagingNoise(noise=noise, row=row, quantize=quantize, ratio_range=(1.0, 300.0))
    assert cpu.enabled()
    kernel, reference = [], []
    for seed in range(6):  # one seed would pass or fail by its luck with the rare flips
        x, p = image(seed=seed), t.sample_params(2, gen(seed))
        kernel.append(t.apply(x, p))
        reference.append(torch_path(t, x, p, monkeypatch))
    assert_close(torch.stack(kernel), torch.stack(reference))


def test_cpu_kernel_equals_the_torch_path_on_bayer_raw_and_with_a_bias(monkeypatch):
    t = ImagingNoise(isp="unprocess", row=True, quantize=True)
    x = image()
    p = t.sample_params(2, gen(2))
    assert_close(t.apply(x, p), torch_path(t, x, p, monkeypatch))
    raw = torch.rand(2, 4, 9, 11, generator=gen(3)) * 80
    terms = t._noise_terms(p, raw) | {"bias_dn": torch.tensor([[1.5, -2.0, 0.25, 3.0], [0.0, 1.0, 2.0, 3.0]])}
    fused = cpu.noise_chain(raw, p.noise_seed, p.ratio, False, t.white_level, 1 / 2.2, **terms)
    reference = fn.counter_noise(raw, p.noise_seed, **terms, fused=False)  # the torch ops, not the kernel again
    assert (fused - reference).abs().max() <= 1e-4
    unbiased = fn.counter_noise(raw, p.noise_seed, **(terms | {"bias_dn": None, "quantize": False}))
    biased = fn.counter_noise(raw, p.noise_seed, **(terms | {"quantize": False}))
    assert torch.allclose(biased - unbiased, terms["bias_dn"][:, :, None, None].expand_as(raw), atol=1e-4)


@pytest.mark.parametrize("channels, pairs", [(3, [(0, 1), (1, 2)]), (4, [(0, 1), (2, 3)])])
def test_row_noise_is_shared_by_the_channels_of_a_sensor_row_in_both_paths(channels, pairs):
    raw = torch.zeros(2, channels, 16, 5)
    terms = dict(read=fn.READ_NONE, row_scale=torch.tensor([1.0, 3.0]), bias_dn=None, quantize=False)
    seeds = torch.tensor([5, 6])
    reference = fn.counter_noise(raw, seeds, gain=None, **terms, fused=False)
    fused = cpu.noise_chain(
        raw, seeds, torch.ones(2), False, 1000.0, 1 / 2.2, gain=None, read_scale=None, tukey_lambda=None,
        exact_below=fn.EXACT_POISSON_BELOW, **terms,
    )
    assert (fused - reference).abs().max() <= 1e-5
    for a, b in pairs:
        assert torch.equal(reference[:, a], reference[:, b])
    if channels == 4:  # the even and the odd sensor rows have offsets of their own
        assert not torch.equal(reference[:, 0], reference[:, 2])
    assert torch.equal(reference, reference[..., :1].expand_as(reference))


@pytest.mark.parametrize("exact_below, dtype", [(fn.EXACT_POISSON_BELOW, np.int8), (128.0, np.int16)])
def test_kernel_poisson_counts_equal_the_torch_tables_in_both_regimes(exact_below, dtype):
    # means spread over the exact regime (code table, int8 at 1024 u bins where the counts fit,
    # else int16 at 256; ambiguous cells decided by the bounded three-term series, the rest
    # finished in float64) and across the threshold into the Gaussian one; the counts must agree
    # exactly
    code, _ = cpu.poisson_tables(exact_below)
    assert code.dtype == dtype and code.shape[1] == (cpu.INT8_U_BINS if dtype == np.int8 else cpu.INT16_U_BINS)
    assert -1 - largest_count(exact_below) <= code.min() and code.max() <= largest_count(exact_below)
    gain = torch.tensor([0.5, 2.0])
    lam = torch.rand(2, 1, 256, 256, generator=gen(5)) ** 2 * (exact_below * 1.25)
    lam[:, :, :8] = torch.arange(8.0)[:, None] / 32  # exactly on table rows, 0 included
    lam[:, :, 8:96] = torch.rand(2, 1, 88, 256, generator=gen(6)) * 4  # small means: wide ambiguous cells
    raw = lam * gain[:, None, None, None]
    seeds = torch.tensor([11, -12])
    fused = cpu.noise_chain(
        raw, seeds, torch.ones(2), False, 1000.0, 1 / 2.2, gain=gain, read=fn.READ_NONE, read_scale=None,
        tukey_lambda=None, row_scale=None, bias_dn=None, quantize=False, exact_below=exact_below,
    )
    reference = fn.counter_noise(raw, seeds, gain=gain, exact_below=exact_below, fused=False)  # the torch path's own tables
    exact = lam < exact_below
    assert exact.float().mean() > 0.7
    assert torch.equal(fused[exact], reference[exact])
    assert (fused[~exact] - reference[~exact]).abs().max() <= 1e-4 * raw.max()


@pytest.mark.parametrize("size", [0, 1, 15, 16, 17, 47, 768, 1242])
def test_append_where_gives_the_flagged_indices_in_order(size):
    # 16 lanes at a time by a compress store, the rest by the scalar loop: both must give numpy's
    # indices, and write nothing past out[size - 1] (the sentinel stays)
    rng = np.random.default_rng(size)
    flags = rng.integers(0, 4, size).astype(np.int32)
    flags[: size // 3] = 1  # a run of one kind, as runs of like pixels
    for bit in (1, 2):
        out = np.full(size + 1, -7, np.int32)
        n = append_where(flags, np.int32(bit), out)
        expected = np.flatnonzero(flags & bit)
        assert n == expected.size
        np.testing.assert_array_equal(out[:n], expected)
        assert out[size] == -7


def test_kernel_is_used_on_cpu_and_the_fallback_when_numba_is_missing(monkeypatch):
    t = ImagingNoise(row=True)
    x = image()
    p = t.sample_params(2, gen(4))
    calls = []
    real = noise_kernel.noise_chain
    monkeypatch.setattr(noise_kernel, "noise_chain", lambda *a: calls.append(1) or real(*a))
    fused = t.apply(x, p)
    assert calls == [1]
    monkeypatch.setattr(cpu, "numba", None)
    assert not cpu.enabled()
    assert torch.equal(t.apply(x, p), torch_path(t, x, p, monkeypatch)) and calls == [1]
    assert_close(fused, t.apply(x, p))


def test_a_failing_kernel_warns_once_and_falls_back(monkeypatch):
    monkeypatch.setattr(cpu, "_failures", [])

    def broken(*args):
        raise RuntimeError("no LLVM here")

    monkeypatch.setattr(noise_kernel, "noise_chain", broken)
    t = ImagingNoise()
    x = image()
    p = t.sample_params(2, gen(5))
    with pytest.warns(RuntimeWarning, match="CPU kernel broken failed .*no LLVM here.*torch path"):
        out = t.apply(x, p)
    assert cpu.enabled()  # a failing kernel switches nothing off
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert torch.equal(t.apply(x, p), out)
    assert torch.equal(out, torch_path(t, x, p, monkeypatch))


def test_kernel_gives_the_same_night_from_two_threads():
    t = ImagingNoise(row=True, quantize=True)
    x = image(b=1, h=64, w=96)
    records = [t.sample_params(1, gen(s)) for s in range(6)]
    alone = [t.apply(x, p) for p in records]
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        threaded = list(pool.map(lambda p: t.apply(x, p), records))
    assert all(torch.equal(a, b) for a, b in zip(alone, threaded))


def test_noise_does_not_depend_on_the_batch_it_is_in():
    t = ImagingNoise(row=True)
    x = image(b=3)
    p = t.sample_params(3, gen(6))
    out = t.apply(x, p)
    assert torch.equal(t.apply(x[2:], p.select(2)), out[2:])
    assert torch.equal(t.apply(x[[2, 0]], p.select([2, 0])), out[[2, 0]])


def test_rng_device_is_deprecated_and_changes_nothing():
    x = image()
    p = ImagingNoise().sample_params(2, gen(7))
    with pytest.warns(DeprecationWarning, match="rng_device is deprecated"):
        old = ImagingNoise(rng_device="cpu")
    assert torch.equal(old.apply(x, p), ImagingNoise().apply(x, p))
    assert "rng_device" not in old.config()


def test_records_of_older_noise_formats_are_refused():
    # format 2 keyed torch generator streams, format 3 one row offset per row and channel
    p = ImagingNoise().sample_params(2, gen(8)).to_dict()
    assert p["format"] == 5
    for old in ({**p, "format": 3}, {**p, "format": 2}, {k: v for k, v in p.items() if k not in ("format", "dtypes")}):
        with pytest.raises(ValueError, match=r"ImagingNoiseParams.format: a format-\d ImagingNoiseParams record would replay differently"):
            ImagingNoiseParams.from_dict(old)
    nested = DayToNight(seed=0).sample_params(1, gen(9)).to_dict()
    nested["ing"]["format"] = 2
    with pytest.raises(ValueError, match="DayToNightParams.ing.format: a format-2"):
        type(DayToNight(seed=0).sample_params(1)).from_dict(nested)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_gives_the_cpu_noise_of_a_record():
    for t in (ImagingNoise(row=True, quantize=True), ImagingNoise(isp="unprocess")):
        x = image()
        p = t.sample_params(2, gen(10))
        assert_close(t.apply(x.cuda(), p).cpu(), t.apply(x, p))


def _every_float32_scale():
    """Positive float32 values over every exponent (normal and denormal), 0, 1, the largest
    finite value, the mantissas next to sqrt(2) where the log's reduction switches, and dense
    uniform samples of [0, 1] and [1, 2]."""
    rng = np.random.default_rng(21)
    sqrt2 = np.float32(math.sqrt(2.0))
    edges = np.array([0.0, 1.0, np.finfo(np.float32).max, np.finfo(np.float32).tiny, 1e-45, 1e-40], np.float32)
    around_sqrt2 = np.nextafter(np.full(64, sqrt2), np.float32(2.0)) * np.float32(2.0) ** rng.integers(-30, 30, 64).astype(np.float32)
    return np.concatenate([
        np.logspace(-45, 38.5, 200_001).astype(np.float32), edges, around_sqrt2.astype(np.float32), sqrt2 * edges[[1, 3]],
        rng.random(100_000).astype(np.float32), (rng.random(100_000) + 1.0).astype(np.float32),
    ])


def _numpy_log(x):
    """fastmath.log1's operations transcribed in numpy float32 (each ufunc one IEEE rounding, no
    contraction): the bits every CPU must give."""
    from daynight_aug.functional.kernels import fastmath

    bits = x.view(np.int32)
    upper = ((bits & 0x7FFFFF) > fastmath._SQRT2_MANTISSA).astype(np.int32)
    exponent = ((bits >> 23) - 127 + upper).astype(np.float32)
    t = (((bits & 0x7FFFFF) | 0x3F800000) - (upper << 23)).astype(np.int32).view(np.float32) - np.float32(1.0)
    p = np.full_like(x, fastmath._LOG1P[0])
    for c in fastmath._LOG1P[1:]:
        p = p * t + c
    return p + exponent * fastmath._LN2


def _numpy_exp(x):
    """fastmath.exp1's operations transcribed in numpy float32 (see :func:`_numpy_log`)."""
    from daynight_aug.functional.kernels import fastmath

    v = np.minimum(np.maximum(x, fastmath._EXP_LOW), fastmath._EXP_HIGH)
    n = np.rint(v * fastmath._INV_LN2)
    r = (v - n * fastmath._LN2_HI) - n * fastmath._LN2_LO
    p = np.full_like(x, fastmath._EXP[0])
    for c in fastmath._EXP[1:]:
        p = p * r + c
    return (p.view(np.int32) + (n.astype(np.int32) << 23)).view(np.float32)


def test_vectorised_log_exp_and_power_are_their_numpy_transcription_bit_for_bit():
    """The kernels' log/exp (bit work in LLVM i32 intrinsics, vectorised) are exactly the written
    float32 algorithm, on every float32 exponent, denormals, 0 and the tails: what makes their
    bits the same on any CPU, and what the output digests were recorded with."""
    from daynight_aug.functional.kernels import fastmath

    with np.errstate(all="ignore"):  # log of 0 and denormals: outside the domain, bits still fixed
        x = _every_float32_scale()
        log = np.empty_like(x)
        fastmath.log_(x, log)
        assert np.array_equal(log.view(np.int32), _numpy_log(x).view(np.int32))
        y = np.concatenate([np.linspace(-120, 120, 400_001), [0.0, -0.0, 1e-40, -87.0, 88.0]]).astype(np.float32)
        exp = np.empty_like(y)
        fastmath.exp_(y, exp)
        assert np.array_equal(exp.view(np.int32), _numpy_exp(y).view(np.int32))
        for exponent in (1.8, 2.2, 1 / 1.8, 1 / 2.2, 16.0):
            for floor in (1e-8, 1e-12, 1e-30):
                e, f = np.float32(exponent), np.float32(floor)
                power = np.empty_like(x)
                fastmath.power_(x, e, f, np.empty_like(x), power)
                assert np.array_equal(power.view(np.int32), _numpy_exp(_numpy_log(np.maximum(x, f)) * e).view(np.int32))


def test_vectorised_log_and_exp_match_float64():
    from daynight_aug.functional.kernels import fastmath

    x = _every_float32_scale()
    x = x[(x >= np.finfo(np.float32).tiny) & np.isfinite(x)]  # the log's domain: positive normals
    log = np.empty_like(x)
    fastmath.log_(x, log)
    reference = np.log(x.astype(np.float64))
    assert (np.abs(log - reference) / np.maximum(np.abs(reference), 1.0)).max() < 4e-7
    y = np.linspace(-87, 88, 200_001).astype(np.float32)
    exp = np.empty_like(y)
    fastmath.exp_(y, exp)
    assert np.abs(exp / np.exp(y.astype(np.float64)) - 1).max() < 2e-7


def test_the_written_out_log_and_exp_coefficients_are_the_chebyshev_least_squares_fits():
    from daynight_aug.functional.kernels import fastmath

    def fit(function, low, high, degree):  # highest degree first, as the kernels take them
        nodes = (np.cos(np.linspace(0.0, np.pi, 64 * degree)) + 1.0) / 2.0 * (high - low) + low
        return np.polynomial.polynomial.polyfit(nodes, function(nodes), degree)[::-1]

    for written, fresh in (
        (fastmath._LOG1P, fit(np.log1p, math.sqrt(0.5) - 1.0, math.sqrt(2.0) - 1.0, 7)),
        (fastmath._EXP, fit(np.exp, -math.log(2.0) / 2, math.log(2.0) / 2, 6)),
    ):
        written = np.array(written, dtype=np.float64)  # a refit here may round 1 float32 ulp apart
        assert np.all(np.abs(written - fresh) <= np.spacing(np.abs(fresh).astype(np.float32)))
    assert fastmath._LN2 == np.float32(math.log(2.0)) and fastmath._INV_LN2 == np.float32(1 / math.log(2.0))
    assert fastmath._LN2_LO == np.float32(math.log(2.0) - 0.693359375)


def test_a_kernel_numba_cannot_compile_for_some_arguments_still_runs_for_others(monkeypatch):
    """A kernel that fails to compile for one set of argument types (an int64 record field, say)
    is not tried again for those types, and still runs for valid float32 ones."""
    monkeypatch.setattr(cpu, "_failures", [])
    monkeypatch.setattr(cpu, "_uncompilable", set())
    calls = []

    @numba.njit
    def double_(x, out):
        for i in range(x.size):
            out[i] = x[i] * 2

    def counted(x, out):
        calls.append(x.dtype)
        return double_(x, out)

    counted.__name__ = "double_"
    good = np.ones(3, np.float32)
    with pytest.warns(RuntimeWarning, match=r"(?s)CPU kernel double_ failed .*for arguments of these types from now on"):
        assert not cpu.run(counted, good, "not an array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not cpu.run(counted, good, "not an array")  # not tried again: no second warning
        out = np.zeros(3, np.float32)
        assert cpu.run(counted, good, out) and out.tolist() == [2.0, 2.0, 2.0]
    assert len(calls) == 2 and len(cpu.failures()) == 1
