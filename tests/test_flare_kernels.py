"""BrightnessPeak's CPU path (numba Eq. 4, exposure meter and light-source preparation, OpenCV
placement and blur) against the torch path, its reference; and the fallback between them."""

import dataclasses
import math
import warnings

import pytest
import torch

from daynight_aug import BrightnessPeak
from daynight_aug.functional import flare as fn
from daynight_aug.functional import cpu
from synthetic import blob_bank

pytest.importorskip("numba")
from daynight_aug.functional.kernels import flare as flare_kernel  # noqa: E402


def gen(seed):
    return torch.Generator().manual_seed(seed)


def torch_path(monkeypatch, f, *args, **kwargs):
    """``f(*args, **kwargs)`` with the CPU kernels switched off (``DAYNIGHT_AUG_KERNELS=0``)."""
    with monkeypatch.context() as m:
        m.setenv(cpu.ENV_SWITCH, "0")
        assert fn.cpu_kernels(torch.zeros(1)) is None
        return f(*args, **kwargs)


def assert_matches(fast, reference, max_diff=1e-4, same_8bit=0.999):
    assert (fast - reference).abs().max() <= max_diff
    assert ((fast * 255).round() == (reference * 255).round()).double().mean() >= same_8bit


def frame_and_light(seed, shape=(2, 3, 24, 80)):
    """An image with black and white pixels, and a light sum that is zero on some rows, on parts
    of others, tiny in places (the roll-off's series) and large in others (saturation)."""
    image = torch.rand(shape, generator=gen(seed))
    image[:, :, 0, :10], image[:, :, 1, :10] = 0.0, 1.0
    light = torch.rand(shape, generator=gen(seed + 1)) ** 3 * 3
    light[:, :, :4] = 0.0  # rows without light
    light[:, :, 4:8, :30] = 0.0  # rows lit on their right part only
    light[:, :, 8:10] *= 1e-6
    return image, light


@pytest.mark.parametrize("rolloff", [False, True])
@pytest.mark.parametrize("exposure", [None, torch.tensor([0.3, 1.0])])
def test_composite_kernel_equals_the_torch_path(rolloff, exposure, monkeypatch):
    image, light = frame_and_light(0)
    darken, gamma = torch.tensor([0.45, 1.0]), torch.tensor([1.8, 2.2])
    args = (image, light, darken, gamma, rolloff, exposure)
    fast = fn.composite_gamma(*args)
    reference = torch_path(monkeypatch, fn.composite_gamma, *args)
    assert (fast - reference).abs().max() <= 2e-6  # measured 1.3e-7
    unlit = reference[:, :, :4]  # no light: the closed form, black pixels at the pow floor
    assert torch.equal(fast[:, :, :4] > 1e-4, unlit > 1e-4) and (unlit[:, :, 0, :10] > 0).all()


def test_exposure_meter_kernel_equals_the_torch_path(monkeypatch):
    image, light = frame_and_light(2)
    args = (image, light, torch.tensor([0.45, 1.0]), torch.tensor([1.8, 2.2]), torch.tensor([0.05, 0.9]))
    fast = fn.auto_exposure(*args)
    reference = torch_path(monkeypatch, fn.auto_exposure, *args)
    assert fast[0] < 1 and torch.allclose(fast, reference, rtol=1e-6, atol=0)


def test_encode_kernel_equals_the_torch_path(monkeypatch):
    light = torch.rand(2, 3, 40, 50, generator=gen(4)) ** 4
    light[:, :, :5] = 0.0
    light[0, 0, 6, :5] = torch.tensor([1e-30, 1e-13, 1e-12, 1e-11, 1.0])  # around the floor
    gamma = torch.tensor([1.8, 2.2])
    fast = fn.encode_light_source(light, gamma)
    reference = torch_path(monkeypatch, fn.encode_light_source, light, gamma)
    assert torch.equal(fast == 0, light == 0) and (fast - reference).abs().max() <= 1e-6


@pytest.mark.parametrize("tinted", [False, True])
def test_light_preparation_kernel_equals_adjust_and_tint(tinted):
    sources = [blob_bank(n=2, size=32)[i] for i in range(2)]
    luma = torch.stack([fn.mean_luminance(s[None])[0] for s in sources])
    factors = (torch.tensor([1.0, 2.7]), torch.tensor([0.8, 1.2]), torch.tensor([1.2, 0.8]))
    rgb = fn.cct_to_rgb(torch.tensor([2000.0, 6500.0]))
    tint = torch.where(torch.tensor([[True], [False]]), fn.tint_scale(rgb), math.nan) if tinted else None
    fast = cpu.prepare_lights(sources, luma, *factors, tint)
    reference = fn.adjust_light_source(torch.stack(sources), *factors, luma)
    if tinted:
        reference[0] = fn.tint_light_source(reference[:1], rgb[:1])[0]
    assert fast.min() >= 0 and (fast - reference).abs().max() <= 1e-6


def placements(m=6, seed=12):
    """Light sources, owners, centres (some off the frame), sides (smaller and larger than the
    source), angles and flips of ``m`` lights on 3 images of 50 x 100."""
    g = gen(seed)
    lights = torch.stack([blob_bank(n=m, size=48)[i] for i in range(m)])
    owner = torch.tensor([0, 0, 1, 1, 1, 2])[:m]
    centres = torch.rand(m, 2, generator=g) * torch.tensor([130.0, 70.0]) - torch.tensor([15.0, 10.0])
    side = torch.tensor([20.0, 37.5, 48.0, 90.0, 130.0, 11.0])[:m]
    angle = torch.rand(m, generator=g) * 2 * math.pi
    flip = torch.tensor([False, True, False, True, True, False])[:m]
    return lights, owner, centres, side, angle, flip


def test_warp_affine_placement_equals_grid_sample(monkeypatch):
    lights, owner, centres, side, angle, flip = placements()
    args = (owner, centres, side, angle, flip, 4, (50, 100))  # image 3 has no light
    reference = torch_path(monkeypatch, fn.place_light_sources, lights, *args)
    monkeypatch.setattr(fn.F, "grid_sample", None)  # the CPU path must not use it
    fast = fn.place_light_sources(lights, *args)
    assert reference.max() > 0.5 and reference[:, :, :, :20].max() > 0 and torch.equal(fast[3], torch.zeros(3, 50, 100))
    assert (fast - reference).abs().max() <= 2e-5  # OpenCV samples at 1/32 px; measured 3e-7
    # a light source shared by several lights (``source``) places as its copies do
    shared = fn.place_light_sources(lights[:2], *args, source=torch.tensor([0, 1, 1, 0, 1, 0]))
    copies = fn.place_light_sources(lights[[0, 1, 1, 0, 1, 0]], *args)
    assert torch.equal(shared, copies)


def test_placement_boxes_hold_every_lit_pixel(monkeypatch):
    lights, owner, centres, side, angle, flip = placements()
    ones = torch.ones_like(lights[:1])
    boxes = fn.placement_boxes(centres, side, angle, lights.shape[-1], (50, 100))
    for i in range(len(owner)):
        one = (torch.tensor([0]), centres[i : i + 1], side[i : i + 1], angle[i : i + 1], flip[i : i + 1], 1, (50, 100))
        placed = torch_path(monkeypatch, fn.place_light_sources, ones, *one)[0, 0]
        ys, xs = torch.nonzero(placed, as_tuple=True)
        y0, y1, x0, x1 = boxes[i]
        assert len(ys) == 0 or (ys.min() >= y0 and ys.max() < y1 and xs.min() >= x0 and xs.max() < x1), i
        assert (y1 - y0) * (x1 - x0) <= max(len(ys), 1) * 2.5 + 60, i  # and the box is not much larger


def test_cpu_blur_equals_kornia_without_denormal_taps(monkeypatch):
    light = torch.stack([blob_bank(n=4, size=64)[i] for i in range(4)])
    sigma = torch.tensor([0.05, 0.3, 1.0, 1.5])
    monkeypatch.setattr(fn.kornia.filters, "gaussian_blur2d", None)  # the CPU path must not use it
    fast = fn.blur_light_source(light, sigma, max_sigma=1.5)
    monkeypatch.undo()
    reference = torch_path(monkeypatch, fn.blur_light_source, light, sigma, max_sigma=1.5)
    assert (fast - reference).abs().max() <= 1e-6
    for s in sigma.tolist():
        taps = fn.gaussian_taps(s, 11)
        assert taps.min() >= fn.BLUR_TAP_FLOOR and abs(float(taps.sum()) - 1) < 1e-6 and len(taps) % 2 == 1
    assert len(fn.gaussian_taps(0.05, 11)) == 1 and len(fn.gaussian_taps(1.5, 11)) == 11


def with_lights(bp, count, seed):
    """A record of 2 images with exactly ``count`` lights each (positions drawn uniformly)."""
    p = bp.sample_params(2, gen(seed))
    g = gen(seed + 100)
    return dataclasses.replace(
        p, light_xy=torch.rand(2, count, 2, generator=g), light_mask=torch.ones(2, count, dtype=torch.bool),
        light_depth_fraction=torch.rand(2, count, generator=g) * 0.9 + 0.1,
        light_intensity=torch.full((2, count), 3.0), light_position=torch.zeros(2, count, 3),
    )


PRESETS = {
    "physical": {},  # roll-off on
    "paper": {"lighting": "paper"},  # roll-off off
    "physical, no roll-off": {"rolloff": False},
    "paper, roll-off": {"lighting": "paper", "rolloff": True},
    "night exposure, tinted": {"exposure_target_range": (0.01, 0.05), "darken_range": (0.05, 0.25), "colour": "cct"},
}


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("count", [1, 4])
def test_brightness_peak_cpu_path_equals_the_torch_path(preset, count, monkeypatch):
    bp = BrightnessPeak(blob_bank(), light_resolution=48, **PRESETS[preset])
    x = torch.rand(2, 3, 40, 90, generator=gen(15))
    for seed in (16, 17, 18):
        p = with_lights(bp, count, seed)
        ran = []
        with monkeypatch.context() as m:
            m.setattr(cpu, "run", lambda kernel, *a, real=cpu.run: ran.append(kernel.__name__) or real(kernel, *a))
            fast = bp.apply(x, p)
        assert {"composite_", "prepare_light_", "encode_"} <= set(ran)
        assert ("meter_" in ran) == ("exposure_target_range" in PRESETS[preset])
        reference = torch_path(monkeypatch, bp.apply, x, p)
        assert_matches(fast, reference)


def test_brightness_peak_cpu_path_gives_the_same_image_from_two_threads():
    import concurrent.futures

    bp = BrightnessPeak(blob_bank(), light_resolution=48, exposure_target_range=(0.01, 0.05))
    x = torch.rand(2, 3, 40, 90, generator=gen(19))
    records = [with_lights(bp, 4, seed) for seed in (20, 21, 22, 23)]
    alone = [bp.apply(x, p) for p in records]
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        together = list(pool.map(lambda p: bp.apply(x, p), records * 2))
    assert all(torch.equal(a, b) for a, b in zip(alone * 2, together))
    assert cpu.enabled()


def test_a_failing_kernel_warns_once_and_falls_back_to_the_torch_path(monkeypatch):
    bp = BrightnessPeak(blob_bank(), light_resolution=48)
    x = torch.rand(1, 3, 30, 50, generator=gen(20))
    p = bp.sample_params(1, gen(21))
    reference = torch_path(monkeypatch, bp.apply, x, p)
    monkeypatch.setattr(cpu, "_failures", [])

    def broken(*args):
        raise RuntimeError("no such CPU feature")

    monkeypatch.setattr(flare_kernel, "composite_", broken)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = bp.apply(x, p)
        second = bp.apply(x, p)
    failures = [w for w in caught if "CPU kernel" in str(w.message)]
    # one warning; the failure switches nothing off: the other kernels still run, and the broken
    # one is tried again (it raised, it did not fail to compile)
    assert len(failures) == 1 and "broken" in str(failures[0].message) and len(cpu.failures()) == 2
    assert_matches(first, reference)  # its light placement still ran on the CPU path
    assert torch.equal(second, first) and fn.cpu_kernels(x) is not None


def test_the_switch_and_other_devices_and_dtypes_take_the_torch_path(monkeypatch):
    x = torch.rand(1, 3, 8, 8)
    assert fn.cpu_kernels(x) is not None and fn.cpu_kernels(x, x.double()) is None
    monkeypatch.setenv(cpu.ENV_SWITCH, "0")
    assert fn.cpu_kernels(x) is None
    monkeypatch.delenv(cpu.ENV_SWITCH)
    monkeypatch.setattr(cpu, "numba", None)
    assert fn.cpu_kernels(x) is None


# aten ops that do no work: views, allocations, and conversions that return their input
_NO_WORK = {
    "aten::alias", "aten::as_strided", "aten::detach", "aten::detach_", "aten::empty", "aten::empty_like",
    "aten::expand", "aten::lift_fresh", "aten::permute", "aten::reshape", "aten::resolve_conj", "aten::resolve_neg",
    "aten::select", "aten::slice", "aten::squeeze", "aten::transpose", "aten::unbind", "aten::unsqueeze", "aten::view",
}


def working_ops(call) -> list[str]:
    """The top-level aten ops of ``call()`` that do work (a ``to``/``contiguous`` that returns its
    input is none), from ``torch.profiler``."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        call()
    events = [e for e in prof.events() if e.name.startswith("aten::")]
    ids = {id(e) for e in events}
    top = [e for e in events if e.cpu_parent is None or id(e.cpu_parent) not in ids]
    no_op = {"aten::to", "aten::contiguous", "aten::clone"}
    return [e.name for e in top if e.name not in _NO_WORK and not (e.name in no_op and not e.cpu_children)]


def test_a_brightness_peak_call_on_cpu_issues_few_torch_ops():
    """Issue 9: the per-call glue of BrightnessPeak on the CPU path (sampling, record checks,
    kernel wrappers) stays small: the sampled record is checked on the host, the light counts,
    flags and per-light values are not tiny torch ops. 113 working ops before the trim, 46-59
    after (19 of them are the generator draws, which must not change)."""
    if not cpu.enabled():
        pytest.skip("the CPU kernels are switched off: the torch path runs")
    bp = BrightnessPeak(blob_bank())
    image, g = torch.rand(3, 24, 80, generator=gen(0)), gen(1)
    bp(image, generator=g)
    ops = working_ops(lambda: bp(image, generator=g))
    assert len(ops) <= 75, sorted(ops)


@pytest.mark.parametrize("rolloff", [False, True])
def test_composite_kernel_is_within_2e_6_of_float64_eq4(rolloff):
    """Issue 21's bound: Eq. 4 by the kernel differs from the float64 function of the same
    float32 parameters by at most 2e-6 in the encoded output, on a dense grid of image values
    and added light (0, 1, denormals, 1e-8 below the pow floor, tiny light for the roll-off's
    series, light that saturates); measured: 2.9e-7 at most."""
    import numpy as np

    values = np.concatenate([[0.0, 1e-45, 1e-40, 1e-9, 1e-8, 1e-7, 1.0, np.nextafter(np.float32(1), np.float32(0))], np.linspace(0, 1, 253)]).astype(np.float32)
    light = np.concatenate([[0.0, 1e-45, 1e-30, 1e-9, 1e-6, 1e-4, 0.01, 1.0, 3.0, 30.0], np.logspace(-8, 1, 246)]).astype(np.float32)
    width = light.size
    image = np.broadcast_to(values[:, None], (values.size, width)).astype(np.float32)
    lit = np.broadcast_to(light[None, :], (values.size, width)).astype(np.float32)
    for d, g, e in ((0.4, 1.8, 1.0), (1.0, 2.2, 1.0), (0.7, 2.0, 0.07), (0.9, 1.9, 0.5)):
        d, g, e = np.float32(d), np.float32(g), np.float32(e)
        inv_g = np.float32(1 / g)
        img = np.ascontiguousarray(np.broadcast_to(image, (1, 3) + image.shape))
        lights = np.ascontiguousarray(np.broadcast_to(lit[..., None], (1,) + lit.shape + (3,)))
        out = np.empty_like(img)
        flare_kernel.composite_(img, lights, out, np.array([d]), np.array([g]), np.array([inv_g]), np.array([e]), rolloff)
        x = np.maximum(image.astype(np.float64) * np.float64(d), 1e-8)
        base = x ** np.float64(g) * np.float64(e)
        added = lit.astype(np.float64) * np.float64(e)
        if rolloff:
            h = np.maximum(1.0 - base, 1e-6)
            linear = base + h * -np.expm1(-added / h)
        else:
            linear = base + added
        exact = np.clip(np.maximum(linear, 1e-8) ** (1.0 / np.float64(g)), 0.0, 1.0)
        assert np.abs(out[0] - exact).max() <= 2e-6, (d, g, e, np.abs(out[0] - exact).max())
