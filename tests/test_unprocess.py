"""Tests for daynight_aug.functional.unprocess (Brooks et al. 2019 unprocessing and its ISP)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from daynight_aug.functional.unprocess import (
    SRGB_TO_XYZ_D65,
    XYZ_TO_CAM_MATRICES,
    apply_ccm,
    apply_gains,
    demosaic,
    gamma_compression,
    gamma_expansion,
    inverse_smoothstep,
    mosaic,
    process,
    safe_invert_gains,
    smoothstep,
    unprocess,
)
from daynight_aug.transforms.unprocessing import BRIGHTNESS_NORMAL_CLAMP, UnprocessParams, sample_unprocess_params

# Fixed example sequence (no flaky runs), no per-example deadline (first calls warm up torch).
FAST = settings(max_examples=30, deadline=None, derandomize=True)

seeds = st.integers(min_value=0, max_value=2**31 - 1)
sizes = st.integers(min_value=1, max_value=9)


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def rand_image(b, h, w, lo, hi, seed, dtype=torch.float32):
    return lo + (hi - lo) * torch.rand(b, 3, h, w, generator=gen(seed), dtype=dtype)


def take(p: UnprocessParams, i: int) -> UnprocessParams:
    return UnprocessParams(
        p.rgb_to_cam[i : i + 1], p.red_gain[i : i + 1], p.blue_gain[i : i + 1],
        p.brightness_gain[i : i + 1],
    )


def inverse_gains(p: UnprocessParams) -> torch.Tensor:
    """(B, 3, 1, 1) plain inverse gains [1/r, 1, 1/b] / brightness."""
    g = torch.stack([1 / p.red_gain, torch.ones_like(p.red_gain), 1 / p.blue_gain], dim=1)
    return (g / p.brightness_gain[:, None]).reshape(-1, 3, 1, 1)


# --------------------------------------------------------------------------------------------------
# building blocks


@FAST
@given(seed=seeds)
def test_tone_curve_inverse(seed):
    x = torch.rand(4096, generator=gen(seed), dtype=torch.float64)
    x[:3] = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)
    assert torch.allclose(smoothstep(inverse_smoothstep(x)), x, atol=1e-12, rtol=0)
    # the other direction is ill-conditioned only where smoothstep is flat (near 0 and 1)
    u = 0.01 + 0.98 * x
    assert torch.allclose(inverse_smoothstep(smoothstep(u)), u, atol=1e-9, rtol=0)
    # float32 both ways, the precision the pipeline runs at
    xf = x.float()
    assert (smoothstep(inverse_smoothstep(xf)) - xf).abs().max() < 1e-6


def test_tone_curve_values_and_monotonic():
    x = torch.linspace(0, 1, 1001, dtype=torch.float64)
    inv = inverse_smoothstep(x)
    assert abs(inv[0]) < 1e-15 and abs(inv[500] - 0.5) < 1e-15 and abs(inv[-1] - 1) < 1e-15
    assert (inv.diff() > 0).all()
    assert torch.allclose(smoothstep(x), 3 * x**2 - 2 * x**3, atol=1e-15, rtol=0)
    # inputs outside [0, 1] are clipped first
    assert smoothstep(torch.tensor([-0.5, 1.5])).tolist() == [0.0, 1.0]
    assert inverse_smoothstep(torch.tensor([-0.5, 1.5])).tolist() == [0.0, 1.0]


@FAST
@given(seed=seeds)
def test_gamma_inverse(seed):
    x = torch.rand(4096, generator=gen(seed), dtype=torch.float64)
    x[0] = 0.0
    x[1] = 1.0
    back = gamma_compression(gamma_expansion(x))
    # the 1e-8 floor of gamma_compression bounds the error near 0 by 1e-8^(1/2.2)
    floor = 1e-8 ** (1 / 2.2)
    assert (back - x).abs().max() <= floor + 1e-12
    big = x > floor
    assert torch.allclose(back[big], x[big], atol=1e-12, rtol=0)
    assert torch.allclose(gamma_expansion(gamma_compression(x[big])), x[big], atol=1e-12, rtol=0)
    assert torch.allclose(gamma_expansion(x), x.clamp(min=1e-8) ** 2.2, rtol=1e-12, atol=0)


def test_mosaic_layout_rggb():
    img = torch.arange(3 * 4 * 6, dtype=torch.float32).reshape(1, 3, 4, 6)
    raw = mosaic(img)
    assert raw.shape == (1, 4, 2, 3)
    assert torch.equal(raw[0, 0], img[0, 0, 0::2, 0::2])  # R: even row, even col
    assert torch.equal(raw[0, 1], img[0, 1, 0::2, 1::2])  # Gr: even row, odd col
    assert torch.equal(raw[0, 2], img[0, 1, 1::2, 0::2])  # Gb: odd row, even col
    assert torch.equal(raw[0, 3], img[0, 2, 1::2, 1::2])  # B: odd row, odd col


def _reference_demosaic(raw: torch.Tensor) -> torch.Tensor:
    """Textbook bilinear demosaic: sparse planes of the full mosaic, reflect pad, 3x3 kernels."""
    b, _, h, w = raw.shape
    planes = raw.new_zeros(b, 3, 2 * h, 2 * w)
    planes[:, 0, 0::2, 0::2] = raw[:, 0]
    planes[:, 1, 0::2, 1::2] = raw[:, 1]
    planes[:, 1, 1::2, 0::2] = raw[:, 2]
    planes[:, 2, 1::2, 1::2] = raw[:, 3]
    planes = torch.nn.functional.pad(planes, (1, 1, 1, 1), mode="reflect")
    rb = torch.tensor([[1.0, 2, 1], [2, 4, 2], [1, 2, 1]]) / 4
    g = torch.tensor([[0.0, 1, 0], [1, 4, 1], [0, 1, 0]]) / 4
    k = torch.stack([rb, g, rb]).unsqueeze(1).to(raw.dtype)
    return torch.nn.functional.conv2d(planes, k, groups=3)


@FAST
@given(seed=seeds, h=st.integers(1, 6), w=st.integers(1, 6), b=st.integers(1, 3))
def test_demosaic_matches_bilinear_reference_and_keeps_samples(seed, h, w, b):
    raw = torch.rand(b, 4, h, w, generator=gen(seed), dtype=torch.float64)
    out = demosaic(raw)
    assert out.shape == (b, 3, 2 * h, 2 * w)
    assert torch.allclose(out, _reference_demosaic(raw), atol=1e-12, rtol=0)
    assert torch.equal(mosaic(out), raw)  # known samples are kept exactly


def _linear_field(b, h, w, seed, dtype=torch.float64):
    """(B, 3, H, W) field a + b*y + c*x per channel, values in [0.1, 0.9]."""
    g = gen(seed)
    coef = torch.rand(b, 3, 3, generator=g, dtype=dtype)
    y = torch.linspace(0, 1, h, dtype=dtype).reshape(1, 1, h, 1)
    x = torch.linspace(0, 1, w, dtype=dtype).reshape(1, 1, 1, w)
    f = coef[..., 0, None, None] + coef[..., 1, None, None] * y + coef[..., 2, None, None] * x
    return 0.1 + 0.8 * f / 3


@FAST
@given(seed=seeds, h=st.integers(2, 6), w=st.integers(2, 6))
def test_demosaic_exact_on_constant_and_linear_fields(seed, h, w):
    const = torch.rand(2, 3, 1, 1, generator=gen(seed), dtype=torch.float64).expand(2, 3, 2 * h,
                                                                                   2 * w)
    assert torch.allclose(demosaic(mosaic(const)), const, atol=1e-12, rtol=0)
    lin = _linear_field(2, 2 * h, 2 * w, seed)
    out = demosaic(mosaic(lin))
    assert torch.allclose(out[..., 1:-1, 1:-1], lin[..., 1:-1, 1:-1], atol=1e-12, rtol=0)


def test_apply_ccm_matches_einsum():
    g = gen(3)
    img = torch.rand(2, 3, 4, 5, generator=g, dtype=torch.float64)
    ccm = torch.randn(2, 3, 3, generator=g, dtype=torch.float64)
    ref = torch.einsum("bij,bjhw->bihw", ccm, img)
    assert torch.allclose(apply_ccm(img, ccm), ref, atol=1e-12)
    assert torch.allclose(apply_ccm(img, ccm[0]), torch.einsum("ij,bjhw->bihw", ccm[0], img))


def test_safe_invert_gains_highlights():
    p = UnprocessParams(
        torch.eye(3).expand(1, 3, 3), torch.tensor([2.0]), torch.tensor([1.6]),
        torch.tensor([0.8]),  # brightness < 1: green inverse gain 1.25 > 1
    )
    g = inverse_gains(p).reshape(3)
    grays = torch.tensor([0.5, 0.9, 0.95, 1.0])
    img = grays.reshape(1, 1, 1, 4).expand(1, 3, 1, 4)
    out = safe_invert_gains(img, p.red_gain, p.blue_gain, p.brightness_gain)[0, :, 0]
    # at or below the 0.9 threshold: plain inversion
    assert torch.allclose(out[:, :2], g[:, None] * grays[:2], atol=1e-7)
    # above: red/blue (inverse gain < 1) are lifted towards 1 by mask = ((gray - .9)/.1)^2 ...
    mask = ((0.95 - 0.9) / 0.1) ** 2
    for c in (0, 2):
        assert out[c, 2] == pytest.approx(0.95 * (mask + (1 - mask) * g[c].item()), abs=1e-6)
        assert out[c, 3] == pytest.approx(1.0, abs=1e-6)  # saturated stays saturated
    # ... while an inverse gain > 1 (green here) is never reduced by the blend
    assert torch.allclose(out[1], g[1] * grays, atol=1e-6)


def test_saturated_white_stays_saturated_in_raw():
    p = sample_unprocess_params(4, gen(11))
    raw = unprocess(torch.ones(4, 3, 4, 4), p)
    assert (raw > 1 - 1e-5).all()


def test_apply_gains_inverts_plain_inverse_gains():
    p = sample_unprocess_params(3, gen(5))
    cam = torch.rand(3, 3, 4, 4, generator=gen(6), dtype=torch.float64) * 0.8
    inv = cam * inverse_gains(p).double()
    back = apply_gains(inv, p.red_gain, p.blue_gain, p.brightness_gain)
    assert torch.allclose(back, cam, atol=1e-6)
    packed = apply_gains(mosaic(inv), p.red_gain, p.blue_gain, p.brightness_gain)
    assert torch.allclose(packed, mosaic(cam), atol=1e-6)


# --------------------------------------------------------------------------------------------------
# parameters


def _normalised_basis() -> torch.Tensor:
    m = torch.tensor(XYZ_TO_CAM_MATRICES, dtype=torch.float64) @ torch.tensor(
        SRGB_TO_XYZ_D65, dtype=torch.float64
    )
    return m / m.sum(-1, keepdim=True)


def test_ccm_rows_sum_to_one_and_inverse():
    p = sample_unprocess_params(256, gen(0))
    m = p.rgb_to_cam.double()
    assert p.rgb_to_cam.shape == (256, 3, 3) and p.rgb_to_cam.dtype == torch.float32
    assert torch.allclose(m.sum(-1), torch.ones(256, 3, dtype=torch.float64), atol=1e-6)
    inv = p.cam_to_rgb.double()
    eye = torch.eye(3, dtype=torch.float64).expand(256, 3, 3)
    assert torch.allclose(inv @ m, eye, atol=1e-5)
    assert torch.allclose(inv.sum(-1), torch.ones(256, 3, dtype=torch.float64), atol=1e-5)
    # each row is a convex combination of the rows of the four normalised reference matrices
    basis = _normalised_basis()
    lo, hi = basis.min(0).values, basis.max(0).values
    assert ((m >= lo - 1e-6) & (m <= hi + 1e-6)).all()


def test_gains_ranges_and_distribution():
    p = sample_unprocess_params(20000, gen(1))
    assert ((p.red_gain >= 1.9) & (p.red_gain <= 2.4)).all()
    assert ((p.blue_gain >= 1.5) & (p.blue_gain <= 1.9)).all()
    lo, hi = BRIGHTNESS_NORMAL_CLAMP
    assert ((p.brightness_gain >= 1 / hi - 1e-6) & (p.brightness_gain <= 1 / lo + 1e-6)).all()
    n = 1 / p.brightness_gain.double()
    # Z = 5 standard errors at size 20000 (the clamp at 5 and 7 sd changes neither statistic):
    # N(0.8, 0.1): mean 5 * 0.1 / sqrt(20000) = 0.0035, std 5 * 0.1 / sqrt(2 * 20000) = 0.0025;
    # U(a, b) mean: 5 * (b - a) / sqrt(12 * 20000): red 5 * 0.5 / 490 = 0.0051, blue 5 * 0.4 / 490 = 0.0041
    z, size = 5.0, 20000
    assert n.mean().item() == pytest.approx(0.8, abs=z * 0.1 / math.sqrt(size))
    assert n.std().item() == pytest.approx(0.1, abs=z * 0.1 / math.sqrt(2 * size))
    assert p.red_gain.mean().item() == pytest.approx(2.15, abs=z * 0.5 / math.sqrt(12 * size))
    assert p.blue_gain.mean().item() == pytest.approx(1.7, abs=z * 0.4 / math.sqrt(12 * size))


def test_sampler_determinism_and_no_global_rng():
    state = torch.get_rng_state()
    a = sample_unprocess_params(5, gen(42))
    b = sample_unprocess_params(5, gen(42))
    c = sample_unprocess_params(5, gen(43))
    sample_unprocess_params(5)  # private generator
    assert torch.equal(torch.get_rng_state(), state)
    for k in ("rgb_to_cam", "red_gain", "blue_gain", "brightness_gain"):
        assert torch.equal(getattr(a, k), getattr(b, k))
        assert not torch.equal(getattr(a, k), getattr(c, k))


def test_params_dict_roundtrip_json():
    p = sample_unprocess_params(3, gen(7))
    d = json.loads(json.dumps(p.to_dict()))
    q = UnprocessParams.from_dict(d)
    for k in ("rgb_to_cam", "red_gain", "blue_gain", "brightness_gain"):
        assert torch.equal(getattr(p, k), getattr(q, k))
    assert np.asarray(d["rgb_to_cam"]).shape == (3, 3, 3)


# --------------------------------------------------------------------------------------------------
# round trips


@FAST
@given(seed=seeds, b=st.integers(1, 3), h=sizes, w=sizes)
def test_roundtrip_without_mosaic_exact(seed, b, h, w):
    """sRGB in [0.2, 0.7]: nothing clips for any sampled params, so the round trip is exact."""
    p = sample_unprocess_params(b, gen(seed + 1))
    x = rand_image(b, h, w, 0.2, 0.7, seed)
    raw = unprocess(x, p, mosaic=False)
    assert raw.shape == (b, 3, h, w)
    assert (raw > 0).all() and (raw < 0.9).all()  # no clipping, highlight blend inactive
    y = process(raw, p, (h, w))
    assert (y - x).abs().max() <= 1e-4


@FAST
@given(seed=seeds, b=st.integers(1, 3), h=st.integers(2, 9), w=st.integers(2, 9))
def test_roundtrip_without_mosaic_full_range_where_unclipped(seed, b, h, w):
    """Any sRGB image: exact wherever no channel clipped and the highlight blend was off.

    A third of the pixels are near-binary colours (white, black, saturated primaries and
    secondaries), which exercise both the clipping of negative camera values and the highlight blend.
    """
    p = sample_unprocess_params(b, gen(seed + 1))
    g = gen(seed)
    u = torch.rand(b, 3, h, w, generator=g)
    extreme = torch.rand(b, 1, h, w, generator=g) < 1 / 3
    x = torch.where(extreme, 0.005 + 0.99 * (u > 0.5).float(), u)
    raw = unprocess(x, p, mosaic=False)
    y = process(raw, p, (h, w))
    assert torch.isfinite(y).all() and y.min() >= 0 and y.max() <= 1
    cam = apply_ccm(gamma_expansion(inverse_smoothstep(x)), p.rgb_to_cam)
    plain = cam * inverse_gains(p)
    ok = (cam.mean(1) <= 0.9) & (plain > 0).all(1) & (plain <= 1).all(1)
    ok = ok[:, None].expand_as(x)
    assert torch.allclose(raw[ok], plain[ok], atol=1e-6)
    if ok.any():
        assert (y - x)[ok].abs().max() <= 1e-4


@pytest.mark.parametrize("size", [(6, 8), (3, 5), (5, 7), (1, 1), (1, 4), (4, 1), (2, 2)])
def test_roundtrip_with_mosaic_constant_colour(size):
    h, w = size
    b = 3
    p = sample_unprocess_params(b, gen(21))
    colour = 0.05 + 0.65 * torch.rand(b, 3, 1, 1, generator=gen(22))
    x = colour.expand(b, 3, h, w).contiguous()
    raw = unprocess(x, p)
    assert raw.shape == (b, 4, math.ceil(h / 2), math.ceil(w / 2))
    y = process(raw, p, size)
    assert y.shape == x.shape
    assert (y - x).abs().max() <= 1e-4


def _srgb_with_linear_camera_field(p: UnprocessParams, h: int, w: int, seed: int):
    """An sRGB image whose white-balanced camera-linear field is linear in space, and that field.

    The field is a(y, x) * (1 + d_c): a linear ramp a in [0.1, 0.7] times a near-grey colour
    (|d_c| <= 0.1), so no step of the pipeline clips and the highlight blend stays off.
    """
    g = gen(seed)
    b = p.batch_size
    coef = torch.rand(b, 3, generator=g, dtype=torch.float64)
    yy = torch.linspace(0, 1, h, dtype=torch.float64).reshape(1, h, 1)
    xx = torch.linspace(0, 1, w, dtype=torch.float64).reshape(1, 1, w)
    a = coef[:, 0, None, None] + coef[:, 1, None, None] * yy + coef[:, 2, None, None] * xx
    a = 0.1 + 0.6 * a / 3
    d = 0.2 * torch.rand(b, 3, 1, 1, generator=g, dtype=torch.float64) - 0.1
    balanced = a[:, None] * (1 + d)
    raw = (balanced * inverse_gains(p).double()).float()
    return process(raw, p, (h, w)), raw


@pytest.mark.parametrize("size", [(8, 12), (16, 9), (5, 7), (7, 3)])
def test_roundtrip_with_mosaic_linear_ramp_interior(size):
    h, w = size
    p = sample_unprocess_params(2, gen(31))
    x, field = _srgb_with_linear_camera_field(p, h, w, seed=32)
    # the sRGB image maps back to the linear camera field, which the mosaic samples
    assert torch.allclose(unprocess(x, p, mosaic=False), field, atol=1e-5)
    y = process(unprocess(x, p), p, size)
    # exact away from the one-pixel border (where the reflection breaks linearity)
    assert (y - x)[..., 1:-1, 1:-1].abs().max() <= 1e-4


def test_roundtrip_with_mosaic_smooth_gradient():
    h, w = 32, 48
    p = sample_unprocess_params(2, gen(41))
    yy = torch.linspace(0, 1, h).reshape(1, 1, h, 1)
    xx = torch.linspace(0, 1, w).reshape(1, 1, 1, w)
    x = 0.25 + 0.2 * yy + 0.15 * xx + torch.tensor([0.05, 0.0, -0.05]).reshape(1, 3, 1, 1)
    x = x.expand(2, 3, h, w).contiguous()
    y = process(unprocess(x, p), p, (h, w))
    assert (y - x)[..., 1:-1, 1:-1].abs().max() <= 1e-3


# --------------------------------------------------------------------------------------------------
# odd sizes, batches, dtypes, purity


@pytest.mark.parametrize("size", [(3, 5), (5, 7), (1, 1), (1, 6), (7, 1)])
def test_odd_sizes_shapes_and_reflect_padding(size):
    h, w = size
    p = sample_unprocess_params(2, gen(51))
    x = rand_image(2, h, w, 0.0, 1.0, 52)
    raw = unprocess(x, p)
    assert raw.shape == (2, 4, math.ceil(h / 2), math.ceil(w / 2))
    y = process(raw, p, size)
    assert y.shape == (2, 3, h, w)
    assert torch.isfinite(y).all() and y.min() >= 0 and y.max() <= 1
    full = unprocess(x, p, mosaic=False)
    # the mosaic of the reflect-padded camera image (replicate where a size is 1)
    hh = list(range(h)) + ([h - 2 if h > 1 else 0] if h % 2 else [])
    ww = list(range(w)) + ([w - 2 if w > 1 else 0] if w % 2 else [])
    padded = full[:, :, hh][:, :, :, ww]
    assert torch.equal(raw, mosaic(padded))


@pytest.mark.parametrize("use_mosaic", [True, False])
def test_batch_equals_samples_one_by_one(use_mosaic):
    b, h, w = 4, 6, 7
    p = sample_unprocess_params(b, gen(61))
    x = rand_image(b, h, w, 0.0, 1.0, 62)
    raw = unprocess(x, p, mosaic=use_mosaic)
    y = process(raw, p, (h, w))
    for i in range(b):
        raw_i = unprocess(x[i : i + 1], take(p, i), mosaic=use_mosaic)
        assert torch.allclose(raw[i : i + 1], raw_i, atol=1e-6, rtol=0)
        assert torch.allclose(y[i : i + 1], process(raw_i, take(p, i), (h, w)), atol=1e-6, rtol=0)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.float64])
def test_dtype_in_equals_dtype_out(dtype):
    p = sample_unprocess_params(2, gen(71))
    x32 = rand_image(2, 5, 6, 0.05, 0.95, 72)
    x = x32.to(dtype)
    for use_mosaic in (True, False):
        raw = unprocess(x, p, mosaic=use_mosaic)
        assert raw.dtype == dtype
        y = process(raw, p, (5, 6))
        assert y.dtype == dtype and y.shape == x.shape
        ref = process(unprocess(x.float(), p, mosaic=use_mosaic), p, (5, 6))
        tol = 1e-6 if dtype == torch.float64 else 2e-2
        assert (y.float() - ref).abs().max() <= tol
    for fn in (smoothstep, inverse_smoothstep, gamma_compression, gamma_expansion):
        assert fn(x).dtype == dtype
    assert mosaic(x).dtype == dtype and demosaic(mosaic(x)).dtype == dtype


def test_inputs_not_modified_and_unbatched():
    p = sample_unprocess_params(1, gen(81))
    x = rand_image(1, 4, 5, 0.0, 1.0, 82)
    x0 = x.clone()
    raw = unprocess(x[0], p)
    assert raw.shape == (4, 2, 3)
    raw0 = raw.clone()
    y = process(raw, p, (4, 5))
    assert y.shape == (3, 4, 5)
    assert torch.equal(x, x0) and torch.equal(raw, raw0)
    assert torch.allclose(y, process(unprocess(x, p), p, (4, 5))[0])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    p = sample_unprocess_params(2, gen(91))
    x = rand_image(2, 9, 10, 0.0, 1.0, 92)
    y = process(unprocess(x, p), p, (9, 10))
    pc = sample_unprocess_params(2, gen(91), device="cuda")
    yc = process(unprocess(x.cuda(), pc), pc, (9, 10))
    assert yc.device.type == "cuda"
    assert torch.allclose(yc.cpu(), y, atol=1e-5)


# --------------------------------------------------------------------------------------------------
# validation


def _params(b=1):
    return sample_unprocess_params(b, gen(0))


@pytest.mark.parametrize(
    "image, exc, words",
    [
        (np.zeros((1, 3, 4, 4), np.float32), TypeError, ["image", "torch.Tensor", "ndarray"]),
        (torch.zeros(1, 3, 4, 4, dtype=torch.int64), TypeError, ["image", "floating", "int64"]),
        (torch.zeros(1, 4, 4, 4), ValueError, ["image", "3 colour channels", "(1, 4, 4, 4)"]),
        (torch.zeros(4, 4), ValueError, ["image", "(B, 3, H, W)", "(4, 4)"]),
        (torch.full((1, 3, 4, 4), 1.6), ValueError, ["image", "[0, 1]", "1.6"]),  # beyond resampling overshoot
        (torch.full((1, 3, 4, 4), float("nan")), ValueError, ["image", "NaN"]),
    ],
)
def test_unprocess_rejects_bad_images(image, exc, words):
    with pytest.raises(exc) as err:
        unprocess(image, _params())
    for word in words:
        assert word in str(err.value)


def test_unprocess_rejects_bad_params():
    x = torch.rand(2, 3, 4, 4)
    with pytest.raises(TypeError, match=r"params: expected an unprocessing record \(rgb_to_cam, .*\), got dict"):
        unprocess(x, _params(2).to_dict())
    with pytest.raises(ValueError, match=r"params: expected batch size 2 .*got 3"):
        unprocess(x, _params(3))
    p = _params(2)
    bad = UnprocessParams(p.rgb_to_cam, p.red_gain, -p.blue_gain, p.brightness_gain)
    with pytest.raises(ValueError, match="params: expected .*positive gains"):
        unprocess(x, bad)


def test_params_validation():
    m = torch.eye(3).expand(2, 3, 3)
    g = torch.ones(2)
    with pytest.raises(ValueError, match=r"rgb_to_cam: expected shape \(B, 3, 3\), got \(2, 3, 4\)"):
        UnprocessParams(torch.ones(2, 3, 4), g, g, g)
    with pytest.raises(ValueError, match=r"red_gain: expected shape \(2,\), got \(2, 1\)"):
        UnprocessParams(m, torch.ones(2, 1), g, g)
    with pytest.raises(TypeError, match="blue_gain: expected a torch.Tensor, got list"):
        UnprocessParams(m, g, [1.0, 1.0], g)
    with pytest.raises(ValueError, match="from_dict: missing field"):
        UnprocessParams.from_dict({"rgb_to_cam": [[[1, 0, 0], [0, 1, 0], [0, 0, 1]]]})


def test_process_rejects_bad_raw_and_size():
    p = _params(1)
    raw = torch.rand(1, 4, 3, 4)
    with pytest.raises(ValueError, match=r"raw: expected shape .*got \(1, 5, 3, 4\)"):
        process(torch.rand(1, 5, 3, 4), p, (6, 8))
    with pytest.raises(TypeError, match="raw: expected a torch.Tensor"):
        process(raw.numpy(), p, (6, 8))
    with pytest.raises(ValueError, match=r"size: expected H in \(5, 6\), W in \(7, 8\).*got \(4, 8\)"):
        process(raw, p, (4, 8))
    with pytest.raises(TypeError, match="size: expected a pair of ints"):
        process(raw, p, (6.0, 8))
    with pytest.raises(ValueError, match=r"size: expected \(3, 4\)"):
        process(torch.rand(1, 3, 3, 4), p, (6, 8))
    with pytest.raises(ValueError, match="raw: expected finite values"):
        process(torch.full((1, 4, 3, 4), float("inf")), p, (6, 8))
    assert process(raw, p).shape == (1, 3, 6, 8)  # size defaults to the even size


def test_sampler_and_block_validation():
    with pytest.raises(ValueError, match="batch_size: expected an int >= 1, got 0"):
        sample_unprocess_params(0)
    with pytest.raises(TypeError, match="batch_size: expected an int, got float"):
        sample_unprocess_params(2.5)
    with pytest.raises(TypeError, match="generator: expected a torch.Generator or None, got int"):
        sample_unprocess_params(2, generator=0)
    with pytest.raises(ValueError, match=r"raw: expected shape \(B, C, H, W\) with C = 4"):
        demosaic(torch.rand(1, 3, 2, 2))
    with pytest.raises(ValueError, match=r"ccm: expected shape \(3, 3\) or \(1, 3, 3\)"):
        apply_ccm(torch.rand(1, 3, 2, 2), torch.eye(4))
    with pytest.raises(ValueError, match=r"image: expected shape \(B, C, H, W\) with C = 3"):
        mosaic(torch.rand(3, 2, 2))
