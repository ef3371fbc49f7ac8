"""Statistics of the sensor-noise ops. Fixed seeds; tolerances from the sample size (z = 5)."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from daynight_aug import functional as F
from daynight_aug.functional.noise import EXACT_POISSON_BELOW

Z = 5.0  # tolerance in standard errors: a correct sampler fails with probability < 1e-6
P_MIN = 1e-4  # goodness-of-fit tests: fixed seeds, so this is not a flake rate but a power bar


def gen(seed):
    return torch.Generator().manual_seed(seed)


def chi_square_p(samples: np.ndarray, pmf) -> float:
    """Pearson chi-square p-value of integer samples against ``pmf(k)``, tail bins pooled to >= 5."""
    n = samples.size
    k_max = int(samples.max())
    observed = np.bincount(samples, minlength=k_max + 1).astype(float)
    expected = pmf(np.arange(k_max + 1)) * n
    expected[-1] += n - expected.sum()  # upper tail beyond the largest sample
    obs_bins, exp_bins, o, e = [], [], 0.0, 0.0
    for oi, ei in zip(observed, expected):
        o, e = o + oi, e + ei
        if e >= 5:
            obs_bins.append(o), exp_bins.append(e)
            o = e = 0.0
    if e > 0:
        obs_bins[-1] += o
        exp_bins[-1] += e
    obs_bins, exp_bins = np.array(obs_bins), np.array(exp_bins)
    chi2 = ((obs_bins - exp_bins) ** 2 / exp_bins).sum()
    return float(stats.chi2.sf(chi2, max(len(obs_bins) - 1, 1)))


@pytest.mark.parametrize("lam", [0.0, 0.05, 0.7, 3.3, 17.9, 41.2, 63.9])
def test_poisson_pmf_matches_scipy_below_threshold(lam):
    x = F.poisson(torch.full((200_000,), lam), gen(1)).numpy()
    assert np.all(x == np.round(x)) and x.min() >= 0
    if lam == 0:
        assert x.max() == 0
        return
    assert chi_square_p(x.astype(np.int64), lambda k: stats.poisson.pmf(k, lam)) > P_MIN


def test_poisson_exact_for_continuously_varying_means():
    """Randomised probability integral transform: if X ~ Poisson(lam) then
    V = F(X - 1) + W * p(X), W ~ U(0, 1), is exactly uniform. Exercises every table cell."""
    n = 300_000
    lam = torch.rand(n, generator=gen(2), dtype=torch.float64).mul(EXACT_POISSON_BELOW).float()
    x = F.poisson(lam, gen(3)).double().numpy()
    lam64 = lam.double().numpy()
    w = np.random.default_rng(4).random(n)
    v = stats.poisson.cdf(x - 1, lam64) + w * stats.poisson.pmf(x, lam64)
    assert stats.kstest(v, "uniform").pvalue > P_MIN


def test_poisson_inversion_is_the_exact_inverse_cdf_including_the_extreme_uniforms():
    """X(u, lam) = min{k : F(k; lam) > u} element by element against scipy's float64 CDF at the
    float32 mean, for uniforms spread over (0, 1) and at its two ends (the smallest and largest
    uniform, where the table cells' brackets are widest and the finish takes its second window)."""
    from daynight_aug.functional import noise as fn

    n = 200_000
    lam = torch.rand(n, generator=gen(5)) * EXACT_POISSON_BELOW
    u = torch.rand(n, generator=gen(6)).clamp(min=2.0**-25)  # uniform, as the sampler assumes
    u[:200], u[200:400] = 2.0**-25, 1.0 - 2.0**-24
    x = fn._poisson_from_uniform(lam, u.clone(), EXACT_POISSON_BELOW).numpy()
    cdf = stats.poisson.cdf(np.arange(300)[None, :], lam.double().numpy()[:, None])
    expected = (cdf <= u.double().numpy()[:, None]).sum(1)
    assert np.array_equal(x, expected)


def test_poisson_finish_refuses_rather_than_overflowing_its_buffer(monkeypatch):
    from daynight_aug.functional import noise as fn

    code, cdf, brackets = fn.poisson_table_arrays(EXACT_POISSON_BELOW)
    monkeypatch.setattr(fn, "poisson_table_arrays", lambda threshold: (code, cdf, brackets | {"ambiguous": 0.0}))
    lam = torch.rand(50_000, generator=gen(8)) * EXACT_POISSON_BELOW  # ~2500 ambiguous > 64 slots
    with pytest.raises(RuntimeError, match="more ambiguous Poisson cells"):
        fn._poisson_from_uniform(lam, torch.rand(50_000, generator=gen(9)).clamp(min=2.0**-25), EXACT_POISSON_BELOW)


@pytest.mark.parametrize("lam", [0.5, 10.0, 63.0, 64.0, 150.0, 2000.0])
def test_poisson_mean_equals_variance_both_regimes(lam):
    n = 200_000
    x = F.poisson(torch.full((n,), lam), gen(5)).double()
    mean, var = x.mean().item(), x.var().item()
    # Var(sample mean) = lam / n; Var(sample var) ~ (kappa4 + 2 sigma^4) / n, kappa4 = lam (Poisson)
    kappa4 = lam if lam < EXACT_POISSON_BELOW else 0.0
    assert abs(mean - lam) < Z * math.sqrt(lam / n)
    assert abs(var - lam) < Z * math.sqrt((kappa4 + 2 * lam**2) / n)


def test_poisson_threshold_is_configurable_and_validated():
    lam = torch.full((50_000,), 20.0)
    exact = F.poisson(lam, gen(6), exact_below=64.0)
    gaussian = F.poisson(lam, gen(6), exact_below=10.0)
    assert torch.equal(exact, exact.round())
    assert not torch.equal(gaussian, gaussian.round())  # continuous Gaussian regime
    with pytest.raises(ValueError, match="exact_below"):
        F.poisson(lam, gen(6), exact_below=0.0)


def test_shot_noise_mean_and_variance():
    n, raw, gain = 200_000, 37.0, 0.37
    y = F.shot_noise(torch.full((n,), raw), gain, gen(7)).double()
    assert abs(y.mean().item() - raw) < Z * math.sqrt(gain * raw / n)
    assert abs(y.var().item() - gain * raw) < Z * math.sqrt((gain**3 * raw + 2 * (gain * raw) ** 2) / n)
    with pytest.raises(ValueError, match="gain"):
        F.shot_noise(torch.ones(3), 0.0)


def emva_pair_stats(a: torch.Tensor, b: torch.Tensor) -> tuple[float, float]:
    """EMVA 1288 mean and temporal variance from two flat frames."""
    a, b = a.double(), b.double()
    mean = (a.mean() + b.mean()).item() / 2
    var = ((a - b) ** 2).mean().item() / 2 - (a.mean() - b.mean()).item() ** 2 / 2
    return mean, var


@pytest.mark.parametrize("quantized", [False, True])
def test_photon_transfer_law(quantized):
    """var = K * mean + sigma_read^2 (+ 1/12 DN^2 with quantisation) on flat fields."""
    gain, sigma, n = 0.6, 3.0, 262_144
    extra = 1 / 12 if quantized else 0.0
    means, variances, errors = [], [], []
    for level, raw in enumerate([0.0, 4.0, 30.0, 120.0, 900.0]):
        frames = []
        for rep in range(2):
            g = gen(100 + 10 * level + rep)
            flat = torch.full((1, 1, 512, 512), raw)
            noisy = F.shot_noise(flat, gain, g) + F.read_noise(flat, sigma, None, g)
            frames.append(F.quantize(noisy) if quantized else noisy)
        mean, var = emva_pair_stats(*frames)
        expected = gain * raw + sigma**2 + extra
        # variance of the pair estimator: ~ (kappa4 + 2 var^2) / n with kappa4 = K^4 * lam (shot)
        kappa4 = gain**3 * raw if raw / gain < EXACT_POISSON_BELOW else 0.0
        # rounding biases no mean here: every level has sd >= 3 DN (Sheppard's correction)
        assert abs(mean - raw) < Z * math.sqrt(expected / n)
        error = math.sqrt((kappa4 + 2 * expected**2) / n)
        assert abs(var - expected) < Z * error
        # each point's error off the line: its variance's, and its mean's times the slope
        means.append(mean), variances.append(var), errors.append(math.sqrt(error**2 + gain**2 * expected / n))
    # the line fitted with weights 1 / error: its covariance gives the standard errors
    (slope, intercept), cov = np.polyfit(means, variances, 1, w=1 / np.array(errors), cov="unscaled")
    assert abs(slope - gain) < Z * math.sqrt(cov[0, 0])
    assert abs(intercept - (sigma**2 + extra)) < Z * math.sqrt(cov[1, 1])


@pytest.mark.parametrize("lam", [-0.2428, -0.1, 0.0, 0.0571, 0.2])
def test_tukey_lambda_read_noise_matches_scipy(lam):
    scale = 2.5
    x = F.read_noise(torch.zeros(100_000), scale, lam, gen(8)).double().numpy()
    assert stats.kstest(x, stats.tukeylambda(lam, scale=scale).cdf).pvalue > P_MIN


def test_tukey_lambda_near_zero_is_logistic():
    u = torch.linspace(0.001, 0.999, 999)
    assert torch.allclose(F.tukey_lambda_quantile(u, 1e-8), torch.log(u / (1 - u)), atol=1e-5)
    # a per-sample lambda broadcasts over the trailing dimensions
    per_sample = F.tukey_lambda_quantile(u.expand(2, -1), torch.tensor([0.0, 0.2]))
    expected = (u**0.2 - (1 - u) ** 0.2) / 0.2
    assert torch.allclose(per_sample[1], expected, atol=1e-5)


def test_gaussian_read_noise_moments():
    n, sigma = 200_000, 4.5
    x = F.read_noise(torch.zeros(n), sigma, None, gen(9)).double()
    assert abs(x.mean().item()) < Z * sigma / math.sqrt(n)
    assert abs(x.var().item() - sigma**2) < Z * sigma**2 * math.sqrt(2 / n)


def test_row_noise_is_one_offset_per_sensor_row_with_given_sigma():
    # an RGB frame: every channel samples the same sensor rows, so they share the offset
    like = torch.zeros(2, 3, 4000, 7)
    scale = torch.tensor([0.5, 2.0])
    rows = F.row_noise(like, scale, gen(10))
    assert rows.shape == like.shape
    assert torch.equal(rows, rows[:, :1, :, :1].expand_as(rows))
    n = 4000
    for b in range(2):
        v = rows[b, 0, :, 0].double().var().item()
        assert abs(v - scale[b].item() ** 2) < Z * scale[b].item() ** 2 * math.sqrt(2 / n)


def test_row_noise_of_one_channel_frames_draws_rows_per_frame():
    # (B, H, W): each of the B frames has rows of its own (B = 4 is not a packed mosaic)
    n = 5_000
    rows = F.row_noise(torch.zeros(4, n, 2), torch.tensor([1.0, 1.0, 2.0, 2.0]), [gen(s) for s in range(4)])[..., 0].double()
    assert rows.shape == (4, n)
    correlation = np.corrcoef(rows.numpy())
    assert np.abs(correlation[~np.eye(4, dtype=bool)]).max() < Z / math.sqrt(n)
    assert F.row_noise(torch.zeros(7, 3), 1.0, gen(1)).shape == (7, 3)


def test_row_noise_of_a_packed_mosaic_follows_its_sensor_rows():
    # packed RGGB (unprocess.mosaic): R and Gr lie on sensor row 2y, Gb and B on 2y + 1
    n = 20_000
    rows = F.row_noise(torch.zeros(1, 4, n, 3), 1.0, gen(11))[0, :, :, 0].double()
    assert torch.equal(rows[0], rows[1]) and torch.equal(rows[2], rows[3])
    correlation = np.corrcoef(rows[0].numpy(), rows[2].numpy())[0, 1]
    assert abs(correlation) < Z / math.sqrt(n)  # independent rows: standard error 1 / sqrt(n)
    index, count = F.sensor_rows(4, 3)
    assert count == 6 and index.tolist() == [[0, 2, 4], [0, 2, 4], [1, 3, 5], [1, 3, 5]]
    index, count = F.sensor_rows(3, 2)
    assert count == 2 and index.tolist() == [[0, 1]] * 3


def test_quantize_rounds_to_integer_dn():
    x = torch.tensor([-1.4, 0.49, 0.51, 2.5, 1e4 + 0.3])
    assert torch.equal(F.quantize(x), torch.tensor([-1.0, 0.0, 1.0, 2.0, 1e4]))


def test_per_sample_generators_make_a_batch_equal_its_samples():
    raw = torch.rand(3, 3, 17, 23, generator=gen(11)) * 80
    gain = torch.tensor([0.1, 0.5, 1.0])
    seeds = [21, 22, 23]
    batch = F.shot_noise(raw, gain, [gen(s) for s in seeds])
    for b, s in enumerate(seeds):
        single = F.shot_noise(raw[b : b + 1], gain[b : b + 1], [gen(s)])
        assert torch.equal(batch[b : b + 1], single)
    with pytest.raises(ValueError, match="one generator per sample"):
        F.shot_noise(raw, gain, [gen(1)])


@settings(max_examples=25, deadline=None)
@given(
    shape=st.lists(st.integers(1, 9), min_size=1, max_size=4),
    level=st.floats(0.0, 5000.0),
    gain=st.floats(0.05, 20.0),
    seed=st.integers(0, 2**31),
)
def test_noise_ops_shapes_dtypes_finiteness_determinism(shape, level, gain, seed):
    raw = torch.rand(shape, generator=gen(seed)) * level
    for op in (
        lambda g: F.shot_noise(raw, gain, g),
        lambda g: F.read_noise(raw, 2.0, None, g),
        lambda g: F.read_noise(raw, 2.0, -0.2, g),
        lambda g: F.read_noise(raw, 2.0, 0.0, g),
    ):
        a, b = op(gen(seed)), op(gen(seed))
        assert a.shape == raw.shape and a.dtype == raw.dtype
        assert torch.isfinite(a).all()
        assert torch.equal(a, b)


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda: F.poisson(torch.tensor([math.nan, 1.0])), ValueError, "lam: expected finite values, got NaN"),
        (lambda: F.poisson(torch.tensor([math.inf])), ValueError, "lam: expected finite values, got Inf"),
        (lambda: F.poisson(torch.ones(3), exact_below=4096), ValueError, r"exact_below: expected a threshold in \(0, 256\]"),
        (lambda: F.poisson(torch.ones(3), exact_below=math.nan), ValueError, "exact_below"),
        (lambda: F.poisson([1.0, 2.0]), TypeError, "lam: expected a torch.Tensor"),
        (lambda: F.shot_noise(torch.tensor([math.nan]), 0.5), ValueError, "raw_dn: expected finite values"),
        (lambda: F.shot_noise(torch.ones(2, 3), torch.tensor([0.5, math.nan])), ValueError, r"gain: expected finite values in \(0, inf\), got nan at index \[1\]"),
        (lambda: F.shot_noise(torch.ones(3), -1.0), ValueError, "gain: .* got -1"),
        (lambda: F.read_noise(torch.ones(3), math.nan), ValueError, "scale: expected finite values"),
        (lambda: F.read_noise(torch.ones(3), -2.0, 0.1), ValueError, r"scale: expected finite values in \[0, inf\)"),
        (lambda: F.read_noise(torch.ones(3), 2.0, math.inf), ValueError, "tukey_lambda: expected finite values"),
        (lambda: F.read_noise(torch.ones(3), "2"), TypeError, "scale: expected a number"),
        (lambda: F.row_noise(torch.ones(2, 4, 4), torch.tensor([1.0, math.nan])), ValueError, "scale: .* got nan"),
        (lambda: F.tukey_lambda_quantile(torch.tensor([0.0, 0.5]), 0.1), ValueError, r"u: expected finite values in \(0, 1\)"),
        (lambda: F.tukey_lambda_quantile(torch.tensor([0.5]), math.nan), ValueError, "lam: expected finite values"),
        (lambda: F.rgb_to_dark_raw(torch.full((1, 3, 2, 2), math.nan), 100.0), ValueError, "image: expected finite values"),
        (lambda: F.rgb_to_dark_raw(torch.rand(1, 3, 2, 2), 0.0), ValueError, r"ratio: expected finite values in \(0, inf\)"),
        (lambda: F.dark_raw_to_rgb(torch.full((1, 3, 2, 2), math.inf), 100.0), ValueError, "raw_dn: expected finite values, got Inf"),
        (lambda: F.dark_raw_to_rgb(torch.ones(1, 3, 2, 2), 100.0, g_n=math.nan), ValueError, "g_n: "),
        (lambda: F.white_level("14"), TypeError, "bit_depth: expected an int, got str"),
        (lambda: F.white_level(14.5), TypeError, "bit_depth: expected an int, got float"),
    ],
)
def test_functional_ops_refuse_nan_inf_and_bad_parameters(call, error, message):
    with pytest.raises(error, match=message):
        call()


def test_the_largest_exact_threshold_works():
    from daynight_aug.functional.noise import MAX_EXACT_POISSON_BELOW

    x = F.poisson(torch.full((1000,), 200.0), gen(30), exact_below=MAX_EXACT_POISSON_BELOW)
    assert torch.equal(x, x.round()) and abs(x.mean().item() - 200) < Z * math.sqrt(200 / 1000)
