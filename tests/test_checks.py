"""Input validation at the faces a user calls: resampled images, records, seeds and keys, argument
types, reprs (issue 10, items 1, 10, 11, 12 and 15)."""

import json
import math

import numpy as np
import pytest
import torch

from daynight_aug import BrightnessPeak, DayToNight, DayToNightParams, ImagingNoise, ImagingNoiseParams, sample_seed
from daynight_aug._checks import FINITE, HOST_CHECK_MAX, RESAMPLING_TOLERANCE, UNIT, Interval, check_image, check_values, value_range
from daynight_aug.transforms import BrightnessPeakParams
from synthetic import blob_bank
from test_rerender import scene


def gen(seed):
    return torch.Generator().manual_seed(seed)


def pipeline(seed=0, p_bpg=1.0, p_ing=1.0):
    return DayToNight(BrightnessPeak(blob_bank()), ImagingNoise(), p_bpg, p_ing, seed=seed)


def squares(size=48, cell=3):
    """uint8 HWC black-and-white squares: sharp edges everywhere, so cubic resampling rings."""
    yy, xx = np.indices((size, size)) // cell
    return np.repeat((((yy + xx) % 2) * 255).astype(np.uint8)[..., None], 3, axis=2)


# -- item 1: resampling overshoot --------------------------------------------------------------


def test_overshoot_within_the_tolerance_is_clamped_into_a_copy():
    x = torch.rand(2, 3, 8, 8, generator=gen(0))
    x[0, 0, 0, 0], x[1, 2, 3, 4] = 1.0000002, -1e-6
    before = x.clone()
    batched, unbatched = check_image(x)
    assert not unbatched and batched.min() == 0 and batched.max() == 1
    assert torch.equal(x, before)  # the input is never changed
    inside = x.clamp(0, 1)
    assert check_image(inside)[0].data_ptr() == inside.data_ptr()  # no copy when in range


@pytest.mark.parametrize("value", [1 + RESAMPLING_TOLERANCE + 1e-6, -RESAMPLING_TOLERANCE - 1e-6, 255.0])
def test_values_beyond_the_tolerance_are_refused_with_enough_digits(value):
    x = torch.full((1, 3, 4, 4), 0.5, dtype=torch.float64)
    x[0, 0, 0, 0] = value
    with pytest.raises(ValueError, match=r"image: expected values in \[0, 1\].*got range") as info:
        ImagingNoise()(x)
    assert f"{value:.9g}" in str(info.value)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nan_and_inf_stay_errors_even_near_the_range(bad):
    x = torch.full((1, 3, 4, 4), 0.5)
    x[0, 1, 2, 3] = bad
    with pytest.raises(ValueError, match="image: expected finite values"):
        pipeline()(x)


def _assert_overshoots(x: torch.Tensor) -> None:
    """The test is only meaningful if the resampled input leaves [0, 1]."""
    assert x.min() < 0 or x.max() > 1, (float(x.min()), float(x.max()))


def test_torchvision_bicubic_random_resized_crop_feeds_daynight():
    v2 = pytest.importorskip("torchvision.transforms.v2")
    torch.manual_seed(0)  # v2 draws its crop from the global generator
    resample = v2.Compose([
        v2.ToImage(), v2.ToDtype(torch.float32, scale=True),
        v2.RandomResizedCrop((24, 40), interpolation=v2.InterpolationMode.BICUBIC, antialias=False),
    ])
    x = torch.stack([resample(squares()) for _ in range(2)])
    _assert_overshoots(x)
    for transform in (pipeline(), ImagingNoise()):
        out = transform(x, generator=gen(1)) if isinstance(transform, ImagingNoise) else transform(x, key=torch.tensor([[0, 0], [0, 1]]))
        assert out.shape == x.shape and out.dtype == x.dtype
        assert torch.isfinite(out).all() and out.min() >= 0 and out.max() <= 1


def test_albumentations_cubic_random_resized_crop_feeds_daynight():
    A = pytest.importorskip("albumentations")
    import cv2

    crop = A.Compose([A.RandomResizedCrop(size=(24, 40), interpolation=cv2.INTER_CUBIC, p=1.0)], seed=0)
    x = torch.from_numpy(crop(image=squares().astype(np.float32) / 255)["image"]).permute(2, 0, 1)
    _assert_overshoots(x)
    for out in (pipeline()(x, key=(0, 0)), ImagingNoise()(x, generator=gen(2))):
        assert out.shape == x.shape and torch.isfinite(out).all() and out.min() >= 0 and out.max() <= 1


def test_tolerance_covers_worst_case_bicubic():
    """Keys bicubic (a = -0.75) attains its bound [-57/128, 1 + 57/128] at phase 1/2 (a 2x
    downscale) on the pattern that is 1 where both taps' weights have the same sign; it is
    accepted and clamped."""
    a = torch.tensor([1.0, 0.0, 0.0, 1.0]).repeat(8).roll(1)
    worst = (a[:, None] == a[None, :]).float().expand(1, 3, 32, 32)
    y = torch.nn.functional.interpolate(worst, size=(16, 16), mode="bicubic", align_corners=False)
    assert y.min().item() == pytest.approx(-57 / 128) and y.max().item() == pytest.approx(1 + 57 / 128)
    assert 57 / 128 < RESAMPLING_TOLERANCE
    clamped = check_image(y)[0]
    assert torch.equal(clamped, y.clamp(0, 1))


# -- item 10: records --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("ratio", 0.0, r"params.ratio: expected finite values in \(0, inf\), got 0 at index \[1\]"),
        ("ratio", math.nan, "params.ratio: .* got nan"),
        ("gain", math.nan, "params.gain: .* got nan"),
        ("gain", -0.5, "params.gain"),
        ("tukey_lambda", -50.0, r"params.tukey_lambda: expected finite values in \[-0.5, 0.5\]"),
        ("tukey_scale", math.inf, "params.tukey_scale"),
    ],
)
def test_imaging_noise_apply_refuses_bad_record_values(field, value, message):
    t = ImagingNoise()
    p = t.sample_params(2, gen(3))
    getattr(p, field)[1] = value
    with pytest.raises(ValueError, match=message):
        t.apply(torch.rand(2, 3, 8, 8), p)


@pytest.mark.parametrize("index", [7, -1])
def test_imaging_noise_with_colour_bias_refuses_a_camera_index_outside_its_table(index):
    t = ImagingNoise(color_bias=True)
    p = t.sample_params(2, gen(3))
    p.camera_index[1] = index
    with pytest.raises(ValueError, match=r"params.camera_index: expected finite values in \[0, 4\]"):
        t.apply(torch.rand(2, 3, 8, 8), p)


@pytest.mark.parametrize(
    "field, value",
    [("cct", math.nan), ("blur_sigma", -1.0), ("darken", math.nan), ("gamma", math.nan), ("scale", math.nan),
     ("angle", math.nan), ("light_index", 7), ("exposure_target", -1.0), ("exposure_target", 0.0),
     ("background_darken", 1.5), ("light_intensity", -1.0)],
)
def test_brightness_peak_record_errors_name_the_field(field, value):
    d = pipeline()
    x = torch.rand(2, 3, 16, 16, generator=gen(4))
    p = d.sample_params(2, gen(5))
    getattr(p.bpg, field)[0] = value
    with pytest.raises(ValueError, match=rf"params\.bpg\.{field}: expected finite values in .* got"):
        d.apply(x, p)
    with pytest.raises(ValueError, match=rf"^params\.{field}: "):
        d.bpg.apply(x, p.bpg)


def test_pipeline_record_flags_and_types_are_checked():
    d = pipeline()
    p = d.sample_params(2, gen(6))
    x = torch.rand(2, 3, 8, 8)
    with pytest.raises(ValueError, match="params.ing_fired: expected a bool tensor"):
        d.apply(x, DayToNightParams(p.bpg_fired, p.ing_fired.long(), p.bpg, p.ing))
    with pytest.raises(TypeError, match="params: expected a DayToNightParams record, got ImagingNoiseParams"):
        d.apply(x, p.ing)


def test_records_refuse_inconsistent_batch_sizes():
    t = ImagingNoise()
    data = t.sample_params(3, gen(7)).to_dict()
    data["gain"] = data["gain"][:2]
    with pytest.raises(ValueError, match="ImagingNoiseParams: expected every field to have the same batch size.*gain: 2"):
        ImagingNoiseParams.from_dict(data)
    p = pipeline().sample_params(2, gen(8))
    nested = p.to_dict() | {"ing": t.sample_params(3, gen(9)).to_dict()}
    with pytest.raises(ValueError, match="DayToNightParams: expected every field .* ing: 3"):
        DayToNightParams.from_dict(nested)


def test_from_dict_errors_name_the_field():
    p = pipeline().sample_params(1, gen(10)).to_dict()
    with pytest.raises(ValueError, match=r"params.ing: unknown fields \['gian'\]"):
        DayToNightParams.from_dict(p | {"ing": p["ing"] | {"gian": [1.0]}}, "params")
    ing = dict(p["ing"])
    del ing["ratio"]
    with pytest.raises(ValueError, match="DayToNightParams.ing.from_dict: missing field 'ratio'"):
        DayToNightParams.from_dict(p | {"ing": ing})
    with pytest.raises(ValueError, match="DayToNightParams.bpg.cct: expected a rectangular"):
        DayToNightParams.from_dict(p | {"bpg": p["bpg"] | {"cct": [[1.0], [2.0, 3.0]]}})
    with pytest.raises(ValueError, match="DayToNightParams.format: expected record format 1 to 5"):
        DayToNightParams.from_dict(p | {"format": 9})


def test_float64_records_replay_bit_exactly_through_json():
    d = pipeline(seed=3)
    image, depth, k = scene(batch=2)
    image, depth, k = image.double(), depth.double(), k.double()
    out, p = d(image, key=torch.tensor([[0, 0], [0, 1]]), return_params=True, depth=depth, intrinsics=k)
    assert p.bpg.metric_scale.dtype == torch.float64 and p.bpg.light_position.dtype == torch.float64
    data = json.loads(json.dumps(p.to_dict(), allow_nan=False))
    assert data["format"] == 5 and data["bpg"]["dtypes"] == {"metric_scale": "float64", "light_position": "float64"}
    q = DayToNightParams.from_dict(data)
    assert q.bpg.light_position.dtype == torch.float64
    assert torch.equal(d.apply(image, q, depth=depth, intrinsics=k), out)


class _AnyFormatBrightnessPeakParams(BrightnessPeakParams):
    oldest_format = 1


def test_format_1_records_still_load():
    p = BrightnessPeak(blob_bank()).sample_params(2, gen(11))
    old = {k: v for k, v in p.to_dict().items() if k not in ("format", "dtypes")}
    q = _AnyFormatBrightnessPeakParams.from_dict(old)  # the format-1 reader (dtypes implied)
    assert torch.equal(q.scale, p.scale) and q.light_mask.dtype == torch.bool
    # BrightnessPeak records before format 5 replay within float32 rounding only: refused
    for version in (1, 4):
        with pytest.raises(ValueError, match=f"format-{version} BrightnessPeakParams record would replay differently"):
            BrightnessPeakParams.from_dict(old if version == 1 else p.to_dict() | {"format": version})
    # an ImagingNoise record of format 4 replays bit for bit (its apply is unchanged)
    ing = ImagingNoise().sample_params(1, gen(13))
    assert torch.equal(ImagingNoiseParams.from_dict(ing.to_dict() | {"format": 4}).gain, ing.gain)
    # ImagingNoise records before format 4 replay as other noise: refused (tests/test_kernels.py)
    with pytest.raises(ValueError, match="format-1 ImagingNoiseParams record would replay differently"):
        ImagingNoiseParams.from_dict({k: v for k, v in ImagingNoise().sample_params(1).to_dict().items() if k != "format"})


def test_empty_per_light_tensors_keep_their_dtype():
    p = BrightnessPeak(blob_bank()).sample_params(1, gen(12))
    empty = p.map(lambda t: t[:, :0] if t.ndim >= 2 else t)
    q = BrightnessPeakParams.from_dict(json.loads(json.dumps(empty.to_dict())))
    assert q.light_mask.dtype == torch.bool and q.light_mask.shape == (1, 0)


# -- item 11 and 12: arguments -------------------------------------------------------------------


def test_a_single_camera_may_be_named_alone():
    assert ImagingNoise(cameras="SonyA7S2").cameras == ("SonyA7S2",)
    with pytest.raises(ValueError, match="unknown camera 'Sony'"):
        ImagingNoise(cameras="Sony")


@pytest.mark.parametrize(
    "seed, error, message",
    [
        (2**64, ValueError, r"seed: expected an int in \[0, 2\*\*64 - 1\], got 18446744073709551616"),
        (-1, ValueError, r"seed: expected an int in \[0, 2\*\*64 - 1\]"),
        (1.5, TypeError, "seed: expected an int, got float 1.5"),
        (1e30, TypeError, "seed: expected an int, got float"),
        ("3", TypeError, "seed: expected an int, got str"),
    ],
)
def test_seeds_are_ints_in_the_stated_range(seed, error, message):
    with pytest.raises(error, match=message):
        DayToNight(BrightnessPeak(blob_bank()), seed=seed)


def test_the_largest_seed_and_numpy_ints_work():
    d = DayToNight(BrightnessPeak(blob_bank()), seed=2**64 - 1)
    assert d(torch.rand(3, 8, 8), key=(np.int64(1), 2**63 - 1)).shape == (3, 8, 8)
    assert sample_seed(np.uint64(5), 0, 1) == sample_seed(5, 0, 1)


@pytest.mark.parametrize(
    "key, error, message",
    [
        ((0, 2**63), ValueError, r"key\[0\]\[1\]: expected an int in \[0, 2\*\*63 - 1\]"),
        ((0, 0.5), TypeError, r"key\[0\]\[1\]: expected an int, got float 0.5"),
        ((1.7, 0), TypeError, r"key\[0\]\[0\]: expected an int, got float 1.7"),
        (torch.tensor([[0.0, 1.0]]), TypeError, r"key\[0\]\[0\]: expected an int, got float"),
        ((0, -1), ValueError, r"key\[0\]\[1\]: expected an int in \[0, "),
        ([], ValueError, "key: expected at least one"),
    ],
)
def test_keys_are_never_truncated_or_overflowed(key, error, message):
    with pytest.raises(error, match=message):
        pipeline()(torch.rand(3, 8, 8), key=key)


def test_sample_seed_refuses_floats():
    with pytest.raises(TypeError, match="index: expected an int, got float"):
        sample_seed(0, 0, 0.5)


@pytest.mark.parametrize("bad", [2, -0.1, math.nan])
def test_stage_probabilities_are_validated_properties(bad):
    d = pipeline()
    d.bpg_probability = 0.25  # the documented way to schedule them
    assert d.bpg_probability == 0.25
    with pytest.raises(ValueError, match="bpg_probability: expected a probability in"):
        d.bpg_probability = bad
    with pytest.raises(ValueError, match="ing_probability: expected a probability in"):
        d.ing_probability = bad
    assert d.bpg_probability == 0.25


@pytest.mark.parametrize(
    "build, error, message",
    [
        (lambda: DayToNight(BrightnessPeak(blob_bank()), bpg_probability="0.5"), TypeError, "bpg_probability: expected a probability"),
        (lambda: DayToNight(BrightnessPeak(blob_bank()), ing_probability=None), TypeError, "ing_probability: expected a probability"),
        (lambda: BrightnessPeak(blob_bank(), cct_probability=[0.5]), TypeError, "cct_probability: expected a probability"),
        (lambda: BrightnessPeak(blob_bank(), light_resolution="256"), TypeError, "light_resolution: expected an int, got str"),
        (lambda: BrightnessPeak(blob_bank(), light_resolution=64.5), TypeError, "light_resolution: expected an int, got float"),
        (lambda: BrightnessPeak(blob_bank(), light_resolution=4), ValueError, r"light_resolution: expected an int in \[8, inf\]"),
        (lambda: BrightnessPeak(5), TypeError, r"bank: expected a light-source bank \(len\(bank\)"),
        (lambda: BrightnessPeak("/data/Flare7K"), TypeError, "bank: .* got the path '/data/Flare7K'; .*Flare7KBank"),
        (lambda: BrightnessPeak(torch.rand(2, 3, 8, 8)), TypeError, "bank: .* got a tensor .*TensorBank"),
        (lambda: ImagingNoise(bit_depth="14"), TypeError, "bit_depth: expected an int, got str '14'"),
        (lambda: ImagingNoise(bit_depth=14.0), TypeError, "bit_depth: expected an int, got float"),
        (lambda: ImagingNoise(exact_poisson_below=4096), ValueError, r"exact_poisson_below: expected .*in \(0, 256\]"),
        (lambda: ImagingNoise(exact_poisson_below="64"), TypeError, "exact_poisson_below: expected a number"),
    ],
)
def test_bad_argument_types_and_values_give_named_errors(build, error, message):
    with pytest.raises(error, match=message):
        build()


@pytest.mark.parametrize("transform", [lambda: ImagingNoise(), lambda: BrightnessPeak(blob_bank()), pipeline])
def test_a_zero_batch_is_refused_clearly(transform):
    with pytest.raises(ValueError, match=r"image: expected a batch of at least one image, got shape \(0, 3, 8, 8\)"):
        transform()(torch.rand(0, 3, 8, 8))


@pytest.mark.parametrize("shape", [(2, 3), (4, 4), (2, 2, 3, 3), (3,)])
def test_intrinsics_of_the_wrong_shape_are_refused_with_their_shape(shape):
    image, depth, _ = scene(batch=2)
    with pytest.raises(ValueError, match=rf"intrinsics: expected shape \(2, 3, 3\), \(1, 3, 3\) or \(3, 3\) for the batch of .*, got {re_shape(shape)}"):
        BrightnessPeak(blob_bank())(image, depth=depth, intrinsics=torch.ones(shape))


def re_shape(shape) -> str:
    return str(tuple(shape)).replace("(", r"\(").replace(")", r"\)")


# -- item 15: reprs and depth shapes -----------------------------------------------------------


def test_depth_errors_report_the_shape_the_user_passed():
    image, depth, k = scene(batch=2)
    bad = depth[:, 0, :, :-1]  # (B, H, W - 1)
    with pytest.raises(ValueError, match=rf"depth: expected shape .* got {re_shape(bad.shape)}"):
        BrightnessPeak(blob_bank())(image, depth=bad, intrinsics=k)


def test_a_b_h_w_depth_is_the_b_1_h_w_depth():
    image, depth, k = scene(batch=2)
    t = BrightnessPeak(blob_bank())
    p = t.sample_params(2, gen(13))
    assert torch.equal(t.apply(image, p, depth=depth[:, 0], intrinsics=k), t.apply(image, p, depth=depth, intrinsics=k))


def test_reprs_show_the_configuration():
    bank = blob_bank()
    bpg = BrightnessPeak(bank, colour="cct", light_resolution=64)
    assert repr(bpg) == f"BrightnessPeak(bank={bank!r}, colour='cct', light_resolution=64)"
    d = DayToNight(bpg, ImagingNoise(cameras="SonyA7S2"), 0.3, 0.6, seed=5)
    text = repr(d)
    assert text.startswith("DayToNight(bpg=BrightnessPeak(bank=") and "colour='cct'" in text
    assert "ing=ImagingNoise(" in text and "bpg_probability=0.3, ing_probability=0.6, seed=5" in text


def test_brightness_peak_repr_describes_a_describable_bank(tmp_path, monkeypatch):
    from daynight_aug.flares import ProceduralBank

    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path))
    bank = ProceduralBank(count=2, size=32, lazy=True)
    assert repr(BrightnessPeak(bank)) == f"BrightnessPeak(bank={bank.describe()!r})"


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda f: f.cct_to_rgb(torch.tensor([3000.0, math.nan])), r"kelvin: expected finite values in \(0, inf\), got nan at index \[1\]"),
        (lambda f: f.cct_to_rgb(torch.tensor([-5.0])), "kelvin: .* got -5"),
        (lambda f: f.blur_light_source(torch.ones(2, 3, 8, 8), torch.tensor([1.0, -1.0])), "sigma: .* got -1"),
        (lambda f: f.blur_light_source(torch.ones(1, 3, 8, 8), math.inf), "sigma: .* got inf"),
    ],
)
def test_light_source_ops_refuse_nan_and_negative_parameters(call, message):
    from daynight_aug.functional import flare

    with pytest.raises(ValueError, match=message):
        call(flare)


# -- record checks on the host ------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("interval", [Interval(0.0, 0.1), Interval(0.1, 1.0, open_low=True), Interval(-1.0, 0.3, open_high=True), FINITE])
def test_host_check_of_small_cpu_tensors_agrees_with_torch_ops(interval, dtype):
    """``Interval.holds_all`` (Python numbers) decides as ``holds`` (torch ops) does, bounds that
    float32 rounds (0.1, 0.3) included, and NaN, Inf and the bounds themselves."""
    values = [0.0, 0.1, 0.3, 1.0, -1.0, 0.05, math.nan, math.inf, -math.inf, float(np.nextafter(np.float32(0.1), 1))]
    for value in values:
        t = torch.tensor([0.05, value], dtype=dtype)
        assert interval.holds_all(t) == bool(interval.holds(t).all()), (interval, value, dtype)


def test_check_values_names_the_first_bad_field_on_cpu_and_large_tensors():
    """The host path (small CPU tensors) and the torch path (a large tensor) raise the same error
    for the same bad value, and pass good values without raising."""
    good, large = torch.tensor([0.5, 1.0]), torch.rand(HOST_CHECK_MAX + 1, generator=gen(0))
    check_values({"a": (good, UNIT), "b": (large, UNIT)})
    for name, bad in (("a", torch.tensor([0.5, 1.5])), ("b", torch.cat([large[:-1], torch.tensor([1.5])]))):
        checks = {"a": (good, UNIT), "b": (large, UNIT), name: (bad, UNIT)}
        with pytest.raises(ValueError, match=rf"^{name}: expected finite values in \[0, 1\], got 1.5 at index \[{bad.numel() - 1}\]$"):
            check_values(checks)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.float32, torch.float64, torch.int32])
def test_value_range_is_torch_aminmax_and_lets_nan_through_from_anywhere(dtype):
    # numpy's reductions on the CPU floats, torch.aminmax for the rest (bfloat16, integers):
    # the same exact values, a transposed view included, and NaN in either end wherever it is
    x = (torch.rand(9, 7, generator=torch.Generator().manual_seed(3)) * 50).to(dtype).t()
    lo, hi = torch.aminmax(x)
    assert value_range(x) == (float(lo), float(hi))
    if dtype.is_floating_point:
        for at in [(0, 0), (3, 4), (6, 8)]:
            y = x.clone()
            y[at] = math.nan
            assert all(math.isnan(v) for v in value_range(y))
        y = x.clone()
        y[2, 2] = -math.inf
        assert value_range(y)[0] == -math.inf
