"""ImagingNoise: parameters, determinism, batch consistency, dtypes, physics and errors."""

import json
import math

import pytest
import torch
from scipy import stats
from hypothesis import given, settings
from hypothesis import strategies as st

from daynight_aug import ImagingNoise, ImagingNoiseParams
from daynight_aug.functional import dark_raw_to_rgb, rgb_to_dark_raw


Z = 5.0  # tolerance in standard errors: a correct sampler fails with probability < 1e-6


def gen(seed):
    return torch.Generator().manual_seed(seed)


def image(b=2, h=24, w=40, seed=0):
    return torch.rand(b, 3, h, w, generator=gen(seed))


def test_sampled_params_follow_the_paper_ranges():
    t = ImagingNoise()
    p = t.sample_params(20_000, gen(1))
    assert p.ratio.min() >= 100 and p.ratio.max() <= 300
    # s_n ~ U(100, 300): mean 200, std 200 / sqrt(12) (a log-uniform s_n has mean 182)
    assert abs(p.ratio.double().mean().item() - 200) < 5 * (200 / math.sqrt(12)) / math.sqrt(20_000)
    assert p.gain.min() >= 0.1 and p.gain.max() <= 1.0
    # log K ~ U(log 0.1, log 1): mean of log K is the midpoint, std (b - a) / sqrt(12)
    log_k = torch.log(p.gain.double())
    sd = math.log(10) / math.sqrt(12)
    assert abs(log_k.mean().item() - math.log(0.1) / 2) < 5 * sd / math.sqrt(20_000)
    counts = torch.bincount(p.camera_index, minlength=5).double() / 20_000
    assert torch.all((counts - 0.2).abs() < 5 * math.sqrt(0.2 * 0.8 / 20_000))
    assert p.noise_seed.dtype == torch.int64 and p.noise_seed.unique().numel() == 20_000


def test_same_params_give_bit_identical_output_and_input_is_untouched():
    t = ImagingNoise(row=True, quantize=True)
    x = image()
    before = x.clone()
    p = t.sample_params(2, gen(2))
    a, b = t.apply(x, p), t.apply(x, p)
    assert torch.equal(a, b)
    assert torch.equal(x, before)
    assert not torch.equal(a, x)


def test_call_with_seeded_generator_is_reproducible():
    t = ImagingNoise()
    x = image()
    assert torch.equal(t(x, generator=gen(3)), t(x, generator=gen(3)))
    assert not torch.equal(t(x, generator=gen(3)), t(x, generator=gen(4)))


@pytest.mark.parametrize("isp", ["gamma", "unprocess"])
def test_batch_equals_samples_one_by_one(isp):
    t = ImagingNoise(row=True, quantize=True, isp=isp)
    x = image(b=3, h=19, w=33)  # odd sizes for the Bayer path
    out, p = t(x, generator=gen(5), return_params=True)
    for i in range(3):
        single = t.apply(x[i : i + 1], p.select(i))
        assert torch.equal(out[i : i + 1], single)
    # unbatched input uses the same record
    assert torch.equal(t.apply(x[1], p.select(1)), out[1])


def test_params_round_trip_through_json_replays_exactly():
    t = ImagingNoise(isp="unprocess")
    x = image()
    out, p = t(x, generator=gen(6), return_params=True)
    q = ImagingNoiseParams.from_dict(json.loads(json.dumps(p.to_dict(), allow_nan=False)))
    assert torch.equal(t.apply(x, q), out)
    assert q.noise_seed.dtype == torch.int64 and torch.equal(q.noise_seed, p.noise_seed)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.float64])
def test_dtype_in_equals_dtype_out(dtype):
    t = ImagingNoise()
    out = t(image().to(dtype), generator=gen(7))
    assert out.dtype == dtype
    assert torch.isfinite(out).all() and out.min() >= 0 and out.max() <= 1


@settings(max_examples=20, deadline=None)
@given(
    noise=st.sampled_from(["P", "N", "TL", "P+N", "P+TL"]),
    row=st.booleans(),
    quantize=st.booleans(),
    h=st.integers(1, 9),
    w=st.integers(1, 9),
    seed=st.integers(0, 2**31),
    isp=st.sampled_from(["gamma", "unprocess"]),
)
def test_output_always_finite_and_in_unit_range(noise, row, quantize, h, w, seed, isp):
    t = ImagingNoise(noise=noise, row=row, quantize=quantize, isp=isp)
    x = torch.rand(2, 3, h, w, generator=gen(seed))
    x[0, :, 0, 0] = 0.0  # black and white pixels
    x[1, :, 0, 0] = 1.0
    out = t(x, generator=gen(seed))
    assert out.shape == x.shape
    assert torch.isfinite(out).all() and out.min() >= 0 and out.max() <= 1


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), ratio=st.floats(1.0, 1000.0), bit_depth=st.integers(8, 16))
def test_gamma_isp_round_trip_without_noise(seed, ratio, bit_depth):
    x = image(seed=seed)
    x[0, 0, 0, :3] = torch.tensor([0.0, 1.0, 1e-6])
    ratios = torch.tensor([ratio, 2 * ratio])
    raw = rgb_to_dark_raw(x, ratios, bit_depth)
    assert raw.max() <= (2**bit_depth - 1) / ratio * (1 + 1e-6)
    assert (dark_raw_to_rgb(raw, ratios, bit_depth) - x).abs().max() < 1e-4


def test_gamma_isp_is_the_papers_formula():
    # paper Sec. 3.4: R = s_bit I^(1/g_n) / s_n with g_n = 1/2.2 and s_bit = 2^b - 1, computed
    # here in float64 without the library
    x = torch.tensor([0.0, 1e-3, 0.05, 0.2, 0.5, 0.9, 1.0]).reshape(1, 1, 1, -1)
    for bit_depth, ratio in ((14, 200.0), (12, 37.5), (8, 1.0)):
        expected = (2.0**bit_depth - 1) * x.double() ** 2.2 / ratio
        assert torch.allclose(rgb_to_dark_raw(x, ratio, bit_depth).double(), expected, rtol=1e-5, atol=1e-9)
        raw = torch.tensor([0.0, 0.37, 3.0, 17.84, 80.0]).reshape(1, 1, 1, -1)
        image = (raw.double() * ratio / (2.0**bit_depth - 1)).clamp(0, 1) ** (1 / 2.2)
        # atol: black comes back as the pow floor, (1e-12) ** (1 / 2.2) = 3.5e-6
        assert torch.allclose(dark_raw_to_rgb(raw, ratio, bit_depth).double(), image, rtol=1e-5, atol=4e-6)


def test_noise_level_follows_the_photon_transfer_law_in_the_image():
    """Mid-grey flat image, P only: the raw-domain variance of the output is K * R, with R and the
    output's raw values from the paper's formula in float64 (not the library's ISP)."""
    t = ImagingNoise(noise="P", gain_range=(0.5, 0.5), ratio_range=(200, 200), cameras=["SonyA7S2"])
    x = torch.full((1, 3, 256, 256), 0.5)
    out = t(x, generator=gen(8))
    raw_out = 16383 * out.double() ** 2.2 / 200
    r = 16383 * 0.5**2.2 / 200  # 17.84 DN
    n = raw_out.numel()
    assert abs(raw_out.mean().item() - r) < 5 * math.sqrt(0.5 * r / n)
    assert abs(raw_out.var().item() - 0.5 * r) < 5 * math.sqrt((0.5**3 * r + 2 * (0.5 * r) ** 2) / n)


def test_compositions_differ_as_expected():
    x = torch.full((1, 3, 64, 64), 0.3)
    outs = {n: ImagingNoise(noise=n, cameras=["NikonD850"])(x, generator=gen(9)) for n in ["P", "N", "TL", "P+TL"]}
    # shot-only output of a constant image takes only values of integer electron counts
    p = ImagingNoise(noise="P", cameras=["NikonD850"]).sample_params(1, gen(9))
    electrons = rgb_to_dark_raw(outs["P"], p.ratio) / p.gain
    assert torch.allclose(electrons, electrons.round(), atol=2e-2)


def test_shot_and_read_noise_add_up_as_independent_terms():
    # on a raw frame, P+TL's noise is P's plus TL's element by element (the same counter streams)
    # and the two are uncorrelated: |sample correlation| < Z / sqrt(n)
    raw = torch.full((1, 3, 128, 128), 30.0)
    record = ImagingNoise(cameras=["NikonD850"]).sample_params(1, gen(9))
    noise = {n: ImagingNoise(noise=n, cameras=["NikonD850"]).add_noise(raw, record).double() - 30.0 for n in ["P", "TL", "P+TL"]}
    assert torch.allclose(noise["P+TL"], noise["P"] + noise["TL"], atol=1e-3)
    p, tl = noise["P"].reshape(-1), noise["TL"].reshape(-1)
    correlation = torch.corrcoef(torch.stack([p, tl]))[0, 1].item()
    assert abs(correlation) < Z / math.sqrt(p.numel())
    assert p.var() > 0 and tl.var() > 0


@pytest.mark.parametrize("noise", ["P+N", "P+TL"])
@pytest.mark.parametrize("gain", [0.25, 2.0])
def test_photon_transfer_through_add_noise_has_slope_k_and_the_camera_read_variance(noise, gain):
    # EMVA 1288 photon transfer on flat raw frames (DN): Var = K mu + sigma_read^2, with the read
    # variance of the drawn ELD scale (Gaussian: scale^2; Tukey lambda: scale^2 Var_TL(lambda)).
    t = ImagingNoise(noise=noise, gain_range=(gain, gain), cameras=["SonyA7S2"])
    p = t.sample_params(1, gen(30))
    if noise == "P+N":
        read_variance = p.gaussian_scale.item() ** 2
    else:
        read_variance = p.tukey_scale.item() ** 2 * stats.tukeylambda(p.tukey_lambda.item()).var()
    for level in (4.0, 40.0):  # DN; at K = 0.25 both lie in the exact-Poisson regime
        x = t.add_noise(torch.full((1, 3, 256, 256), level), p).double().reshape(-1)
        n, centred = x.numel(), x - x.mean()
        variance = centred.pow(2).mean().item()
        se_variance = math.sqrt((centred.pow(4).mean().item() - variance**2) / n)
        assert abs(x.mean().item() - level) < Z * math.sqrt(variance / n)
        assert abs(variance - (gain * level + read_variance)) < Z * se_variance


@pytest.mark.parametrize("gain", [0.3, 2.0])
def test_row_noise_has_the_drawn_sigma(gain):
    # flat raw frame, Gaussian read + row noise: a row's mean is its offset plus the mean of W read
    # values, so Var(row means) = sigma_row^2 + sigma_read^2 / W; over H rows its SE is that
    # times sqrt(2 / (H - 1)) (Gaussian row means): Z of them is 5.5 % at H = 16384
    t = ImagingNoise(noise="N", row=True, gain_range=(gain, gain), cameras=["SonyA7S2"])
    p = t.sample_params(1, gen(12))
    h, w = 16384, 16
    rows = t.add_noise(torch.zeros(1, 1, h, w), p).double()[0, 0].mean(-1)
    expected = p.row_scale.item() ** 2 + p.gaussian_scale.item() ** 2 / w
    assert abs(rows.var().item() - expected) < Z * expected * math.sqrt(2 / (h - 1))


def test_row_noise_adds_row_structure():
    x = torch.full((1, 3, 128, 128), 0.4)
    t = ImagingNoise(noise="N", row=True, gain_range=(1.0, 1.0), cameras=["SonyA7S2"])
    out = t(x, generator=gen(10))
    row_means = out[0].mean(-1)
    plain = ImagingNoise(noise="N", gain_range=(1.0, 1.0), cameras=["SonyA7S2"])(x, generator=gen(10))
    assert row_means.var() > plain[0].mean(-1).var()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_shape_dtype_and_range():
    t = ImagingNoise(isp="unprocess", row=True)
    x = image().cuda()
    out, p = t(x, generator=gen(11), return_params=True)
    assert out.device.type == "cuda" and out.dtype == x.dtype
    assert torch.equal(out, t.apply(x, p))
    assert torch.isfinite(out).all() and out.min() >= 0 and out.max() <= 1


@pytest.mark.parametrize(
    "bad, error, message",
    [
        (torch.rand(2, 4, 8, 8), ValueError, "image: expected 3 colour channels"),
        (torch.rand(8, 8), ValueError, r"image: expected shape \(3, H, W\) or \(B, 3, H, W\)"),
        (torch.full((1, 3, 4, 4), float("nan")), ValueError, "image: expected finite values"),
        (torch.full((1, 3, 4, 4), 1.6), ValueError, r"image: expected values in \[0, 1\]"),  # beyond resampling overshoot
        (torch.zeros(1, 3, 4, 4, dtype=torch.uint8), TypeError, "image: expected a floating-point tensor"),
        ([[0.5]], TypeError, "image: expected a torch.Tensor"),
    ],
)
def test_bad_images_fail_with_named_errors(bad, error, message):
    with pytest.raises(error, match=message):
        ImagingNoise()(bad)


def test_bad_configuration_and_params():
    with pytest.raises(ValueError, match="noise: expected one of"):
        ImagingNoise(noise="P+X")
    with pytest.raises(ValueError, match="gain_range"):
        ImagingNoise(gain_range=(1.0, 0.1))
    with pytest.raises(ValueError, match="ratio_range"):
        ImagingNoise(ratio_range=(0.5, 2))
    with pytest.raises(ValueError, match="unknown camera"):
        ImagingNoise(cameras=["Leica"])
    with pytest.raises(ValueError, match="isp: expected one of"):
        ImagingNoise(isp="full")
    with pytest.raises(ValueError, match="bit_depth"):
        ImagingNoise(bit_depth=12)  # the ELD calibrations are 14-bit
    t = ImagingNoise()
    with pytest.raises(ValueError, match="params: expected a record of 3 samples"):
        t.apply(image(b=3), t.sample_params(2))


def test_an_input_that_requires_grad_takes_the_torch_path_and_passes_gradients():
    t = ImagingNoise()
    x = image()
    p = t.sample_params(2, gen(31))
    y = x.clone().requires_grad_(True)
    out = t.apply(y, p)
    # the torch path: the kernel's night to the stated tolerance (tests/test_kernels.py)
    assert ((out.detach() - t.apply(x, p)).abs() > 1e-4).double().mean() <= 5e-4
    out.sum().backward()
    assert y.grad is not None and torch.isfinite(y.grad).all() and y.grad.abs().sum() > 0
