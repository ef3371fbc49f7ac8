"""Light-source compositing (paper Eq. 4) and the BrightnessPeak transform."""

import json
import math

import numpy as np
import pytest
import torch

from daynight_aug import BrightnessPeak, BrightnessPeakParams
from daynight_aug.functional import flare as fn
from synthetic import blob_bank


def gen(seed):
    return torch.Generator().manual_seed(seed)


def test_composite_without_lights_is_the_darkened_image():
    x = torch.rand(2, 3, 8, 9, generator=gen(0))
    out = fn.composite_gamma(x, torch.zeros_like(x), torch.tensor([1.0, 0.5]), torch.tensor([1.8, 2.2]))
    assert torch.allclose(out[0], x[0], atol=1e-5)
    assert torch.allclose(out[1], 0.5 * x[1], atol=1e-5)


def test_composite_matches_paper_equation_4():
    x = torch.rand(1, 3, 4, 5, generator=gen(1))
    light = torch.rand(1, 3, 4, 5, generator=gen(2)) * 0.3
    s_d, g_f = 0.7, 2.1
    expected = np.clip(((s_d * x.double().numpy()) ** g_f + light.double().numpy() ** g_f) ** (1 / g_f), 0, 1)
    out = fn.composite_gamma(x, fn.safe_pow(light, g_f), torch.tensor([s_d]), torch.tensor([g_f]))
    assert np.allclose(out.numpy(), expected, atol=1e-5)


def test_encode_light_source_is_the_8_bit_image_raised_to_g_f():
    encoded_8bit = torch.rand(1, 3, 6, 6, generator=gen(3))
    linear = encoded_8bit**2.2  # the bank convention
    got = fn.encode_light_source(linear, torch.tensor([1.9]))
    assert torch.allclose(got, encoded_8bit**1.9, atol=1e-5)
    assert torch.equal(fn.encode_light_source(torch.zeros(1, 3, 2, 2), torch.tensor([2.0])), torch.zeros(1, 3, 2, 2))


def _marked_light(size=32):
    light = torch.zeros(1, 3, size, size)
    light[:, :, : size // 2, size // 2 :] = 1.0  # top-right quadrant lit
    return light


def _place(light, center, side, angle=0.0, flip=False, hw=(64, 96)):
    return fn.place_light_sources(
        light, torch.tensor([0]), torch.tensor([center], dtype=torch.float32), torch.tensor([side]),
        torch.tensor([angle]), torch.tensor([flip]), 1, hw,
    )[0, 0]


def test_placement_scales_centres_rotates_and_flips():
    light = _marked_light()
    placed = _place(light, (40.0, 30.0), 20.0)
    ys, xs = torch.nonzero(placed > 0.5, as_tuple=True)
    # top-right quadrant of a 20 px square centred at (40, 30): x in [40, 50), y in [20, 30)
    assert xs.min() >= 40 and xs.max() <= 49 and ys.min() >= 20 and ys.max() <= 29
    assert abs(float((placed > 0.5).sum()) - 100) <= 20  # 10 x 10 px, give or take edge pixels
    flipped = _place(light, (40.0, 30.0), 20.0, flip=True)
    ys, xs = torch.nonzero(flipped > 0.5, as_tuple=True)
    assert xs.max() <= 39 and ys.max() <= 29  # mirrored to the top-left
    turned = _place(light, (40.0, 30.0), 20.0, angle=math.pi)
    ys, xs = torch.nonzero(turned > 0.5, as_tuple=True)
    assert xs.max() <= 39 and ys.min() >= 30  # half a turn: bottom-left


def test_placement_is_cropped_to_the_frame():
    light = torch.ones(1, 3, 16, 16)
    corner = _place(light, (0.0, 0.0), 40.0)
    assert corner[:18, :18].min() > 0.99 and corner[21:, :].max() == 0 and corner[:, 21:].max() == 0
    outside = _place(light, (-100.0, -100.0), 40.0)
    assert outside.max() == 0


def test_light_source_adjustments():
    light = blob_bank()[0][None]
    assert torch.allclose(fn.adjust_light_source(light, 2.0, 1.0, 1.0), 2 * light)
    gray = fn.adjust_light_source(light, 1.0, 1.0, 0.0)
    assert torch.allclose(gray[:, 0], gray[:, 1], atol=1e-6) and torch.allclose(gray[:, 1], gray[:, 2], atol=1e-6)
    assert fn.adjust_light_source(light, 1.0, 1.2, 1.2).min() >= 0


def test_tint_keeps_luminance_and_takes_the_cct_colour():
    light = blob_bank()[1][None]
    rgb = fn.cct_to_rgb(torch.tensor([2000.0]))
    tinted = fn.tint_light_source(light, rgb)
    luma = lambda t: 0.2126 * t[:, 0] + 0.7152 * t[:, 1] + 0.0722 * t[:, 2]
    assert torch.allclose(luma(tinted), luma(light), atol=1e-6)
    peak = tinted[0, :, 32, 32]
    assert torch.allclose(peak / peak.max(), rgb[0], atol=1e-5)


def test_cct_colours_from_colour_science():
    import colour

    for kelvin in (1900.0, 3000.0, 5600.0):
        xy = colour.temperature.CCT_to_xy_Kang2002(kelvin)
        ref = np.clip(colour.XYZ_to_sRGB(colour.xy_to_XYZ(xy), apply_cctf_encoding=False), 0, None)
        got = fn.cct_to_rgb(torch.tensor([kelvin]))[0].numpy()
        assert np.allclose(got, ref / ref.max(), atol=2e-3)
    sodium = fn.cct_to_rgb(torch.tensor([2000.0]))[0]
    assert sodium[0] == 1 and 0.2 < sodium[1] < 0.3 and sodium[2] < 0.05  # reference: ~(1, 0.25, 0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])  # the CPU (OpenCV) and kornia paths
def test_blur_preserves_energy_and_respects_sigma(dtype):
    light = blob_bank(size=64)[0][None].repeat(2, 1, 1, 1).to(dtype)
    out = fn.blur_light_source(light, torch.tensor([0.1, 3.0]), max_sigma=3.0)
    assert torch.allclose(out.sum((1, 2, 3)), light.sum((1, 2, 3)), rtol=1e-3)
    assert torch.allclose(out[0], light[0], atol=1e-4)  # sigma 0.1 px is (numerically) no blur
    assert out[1].max() < light[1].max()
    # a centred impulse blurs into the kernel itself: its second moment per axis is the variance
    # of the discrete taps (2.25 at sigma 1.5; 8.85, not 9, at sigma 3: cut at 3 sigma)
    sigma, side, taps = (1.5, 3.0), 33, 2 * math.ceil(3 * 3.0) + 1
    impulse = torch.zeros(2, 3, side, side, dtype=dtype)
    impulse[:, :, side // 2, side // 2] = 1
    out = fn.blur_light_source(impulse, torch.tensor(sigma), max_sigma=3.0).double()
    x = torch.arange(side, dtype=torch.float64) - side // 2
    for i, s in enumerate(sigma):
        kernel = torch.from_numpy(fn.gaussian_taps(s, taps).astype(np.float64))
        offsets = torch.arange(len(kernel), dtype=torch.float64) - len(kernel) // 2
        expected = float((kernel * offsets**2).sum() / kernel.sum())
        mass = out[i].sum()
        var_y = float((out[i].sum((0, 2)) * x**2).sum() / mass)
        var_x = float((out[i].sum((0, 1)) * x**2).sum() / mass)
        # float32 taps and sums: measured within 1e-8 of the taps' variance
        assert var_y == pytest.approx(expected, rel=1e-4) and var_x == pytest.approx(expected, rel=1e-4), s


def test_sampled_params_follow_the_paper():
    bp = BrightnessPeak(blob_bank())
    p = bp.sample_params(20_000, gen(4))
    n = 20_000
    log_s = torch.log(p.scale.double())
    sd = (math.log(4)) / math.sqrt(12)
    assert abs(log_s.mean().item()) < 5 * sd / math.sqrt(n)  # log U(log .5, log 2) has mean 0
    assert p.scale.min() >= 0.5 and p.scale.max() <= 2 and p.intensity.min() >= 0.5 and p.intensity.max() <= 2
    expected_count = torch.clamp(torch.floor(p.intensity / p.scale + 0.5), min=1).long()
    assert torch.equal(p.light_count, expected_count)  # paper Eq. 3
    assert p.light_count.max() == bp.max_lights == 4
    assert p.darken.min() >= 0.4 and p.darken.max() <= 1 and p.gamma.min() >= 1.8 and p.gamma.max() <= 2.2
    assert p.brightness.min() >= 1 and p.brightness.max() <= 3 and p.blur_sigma.min() >= 0.1 and p.blur_sigma.max() <= 3
    # sample means within Z = 5 standard errors sd / sqrt(n) of the distributions drawn:
    # log U on [a, b]: mean (b - a) / ln(b / a), E[x^2] = (b^2 - a^2) / (2 ln(b / a));
    # U(a, b): mean (a + b) / 2, sd (b - a) / sqrt(12)
    a, b = 0.5, 2.0
    mean = (b - a) / math.log(b / a)  # 1.082
    sd = math.sqrt((b * b - a * a) / (2 * math.log(b / a)) - mean**2)  # 0.426
    assert abs(p.intensity.double().mean().item() - mean) < 5 * sd / math.sqrt(n)
    for field, (a, b) in {"darken": (0.4, 1.0), "gamma": (1.8, 2.2), "brightness": (1.0, 3.0), "blur_sigma": (0.1, 3.0)}.items():
        sample_mean = getattr(p, field).double().mean().item()
        assert abs(sample_mean - (a + b) / 2) < 5 * (b - a) / math.sqrt(12 * n), field
    assert p.light_xy.min() >= 0 and p.light_xy.max() < 1
    assert abs(p.flip.double().mean().item() - 0.5) < 5 * math.sqrt(0.25 / n)
    assert not p.tinted.any()  # colour="image" keeps the light's own colour


def test_brightness_peak_output_deterministic_finite_and_in_range():
    bp = BrightnessPeak(blob_bank(), colour="cct")
    x = torch.rand(3, 3, 40, 60, generator=gen(5))
    out, p = bp(x, generator=gen(6), return_params=True)
    assert out.shape == x.shape and torch.isfinite(out).all() and out.min() >= 0 and out.max() <= 1
    assert torch.equal(out, bp.apply(x, p))
    assert p.tinted.all()
    # where lights are, the image got brighter than the darkened day image
    darkened = fn.composite_gamma(x, torch.zeros_like(x), p.darken, p.gamma)
    assert (out >= darkened - 1e-6).all() and (out > darkened + 0.05).any()


def test_batch_equals_samples_one_by_one():
    bp = BrightnessPeak(blob_bank())
    x = torch.rand(4, 3, 33, 47, generator=gen(7))
    out, p = bp(x, generator=gen(8), return_params=True)
    for i in range(4):
        single = bp.apply(x[i : i + 1], p.select(i))
        assert torch.equal(single, out[i : i + 1]), i
    assert torch.equal(bp.apply(x[2], p.select(2)), out[2])


def test_params_json_round_trip_replays():
    bp = BrightnessPeak(blob_bank())
    x = torch.rand(2, 3, 20, 30, generator=gen(9))
    out, p = bp(x, generator=gen(10), return_params=True)
    q = BrightnessPeakParams.from_dict(json.loads(json.dumps(p.to_dict(), allow_nan=False)))
    assert q.light_mask.dtype == torch.bool and q.light_index.dtype == torch.int64
    assert torch.equal(bp.apply(x, q), out)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.float64])
def test_dtypes(dtype):
    x = torch.rand(2, 3, 16, 16, generator=gen(12)).to(dtype)
    out = BrightnessPeak(blob_bank())(x, generator=gen(11))
    assert out.dtype == dtype and out.shape == x.shape
    assert torch.isfinite(out).all() and out.min() >= 0 and out.max() <= 1


def test_errors():
    with pytest.raises(ValueError, match="bank: expected a light-source bank with at least one image"):
        BrightnessPeak([])
    with pytest.raises(ValueError, match="scale_range"):
        BrightnessPeak(blob_bank(), scale_range=(2.0, 0.5))
    with pytest.raises(ValueError, match="darken_range"):
        BrightnessPeak(blob_bank(), darken_range=(0.5, 1.5))
    with pytest.raises(ValueError, match="colour: expected one of"):
        BrightnessPeak(blob_bank(), colour="rainbow")
    with pytest.raises(ValueError, match="image: expected 3 colour channels"):
        BrightnessPeak(blob_bank())(torch.rand(1, 1, 8, 8))


def test_prepare_builds_every_working_copy_and_changes_no_image():
    from daynight_aug import DayToNight, ImagingNoise

    image = torch.rand(2, 3, 32, 48, generator=torch.Generator().manual_seed(1))
    lazy = BrightnessPeak(blob_bank())
    eager = BrightnessPeak(blob_bank())
    pipeline = DayToNight(eager, ImagingNoise(), seed=0)
    assert pipeline.prepare() is pipeline
    assert set(eager._working) == {(i, "cpu") for i in range(len(eager.bank))}
    before = dict(eager._working)
    for _ in range(3):
        a = lazy(image, generator=torch.Generator().manual_seed(7))
        b = eager(image, generator=torch.Generator().manual_seed(7))
        assert torch.equal(a, b)
    assert all(eager._working[key] is value for key, value in before.items())  # nothing rebuilt
