"""The fused CPU kernel of the physical reflections (functional.kernels.shading, picked by
functional.shading.reflections) against the torch path it replaces on CPU: the same images to max |diff| <= 1e-4 and >= 99.9 % identical 8-bit
values, where it applies, and the fallbacks."""

import concurrent.futures
import dataclasses
import math
import warnings

import pytest
import torch

from daynight_aug import BrightnessPeak
from daynight_aug.functional import cpu, geometry, shading
from daynight_aug.functional.kernels import shading as shading_kernel
from daynight_aug.io import default_depth, default_photo
from daynight_aug.functional.camera import default_intrinsics, flat_ground_depth

from conftest import generator as gen
from synthetic import blob_bank


@pytest.fixture(scope="module")
def motorcycle_small():
    """The Middlebury motorcycle at a third of its size (odd sizes: 2x area windows vary),
    metric depth with invalid disparity and object outlines."""
    image, (depth, k) = default_photo()[None], default_depth()
    size = (image.shape[-2] // 3, image.shape[-1] // 3)
    small = torch.nn.functional.interpolate(image, size=size, mode="area")
    depth = torch.nn.functional.interpolate(depth[None], size=size, mode="nearest")
    return small, depth, geometry.resize_intrinsics(k, tuple(image.shape[-2:]), size)


def road(b=2, h=48, w=144, holes=True):
    """A level road 1.65 m below the camera up to a wall at 30 m, random colours, and holes
    marked each way the library accepts (0, -1, inf, NaN)."""
    k = default_intrinsics(h, w, b)
    depth = flat_ground_depth(k, 1.65, b, (h, w)).clamp(max=30.0)
    if holes:
        g = gen(11)
        hole = torch.rand(depth.shape, generator=g) < 0.05
        fill = torch.tensor([0.0, -1.0, math.inf, math.nan])[torch.randint(4, depth.shape, generator=g)]
        depth = torch.where(hole, fill, depth)
    return torch.rand(b, 3, h, w, generator=gen(12)), depth, k


def torch_path(monkeypatch, function, *args, **kwargs):
    with monkeypatch.context() as m:
        m.setenv(cpu.ENV_SWITCH, "0")
        return function(*args, **kwargs)


def assert_close(a, b):
    assert (a - b).abs().max() <= 1e-4
    assert ((a * 255).round() == (b * 255).round()).double().mean() >= 0.999


def calls_to_kernel(monkeypatch):
    calls = []
    real = shading_kernel.reflections_kernel
    monkeypatch.setattr(shading_kernel, "reflections_kernel", lambda *a: calls.append(1) or real(*a))
    return calls


@pytest.mark.parametrize("shading_scale", [0.5, 0.37, 1.0])
def test_kernel_equals_the_torch_path_on_a_real_photo(motorcycle_small, shading_scale, monkeypatch):
    image, depth, k = motorcycle_small
    bp = BrightnessPeak(blob_bank(), shading_scale=shading_scale, light_intensity_range=(10.0, 30.0))
    aux = dict(depth=depth, intrinsics=k, camera_height=None)
    calls = calls_to_kernel(monkeypatch)
    for key in range(3):
        params = bp.resolve(bp.sample_params(1, gen(key)), image, **aux)
        out = bp.apply(image, params, **aux)
        assert_close(out, torch_path(monkeypatch, bp.apply, image, params, **aux))
        # the reflections themselves (linear radiance, up to tens of white levels): relative
        # 1e-4 (the torch path upsamples with OpenCV, which places samples in float64; the
        # kernel's float32 bilinear weights differ by ~1e-7, times a highlight's edge of up to
        # ~40 white levels: measured at most 5.3e-5 over these keys and scales)
        lights = bp.light_sources(params, "cpu")
        fused = bp.reflections(image, params, lights, depth, k[None])
        reference = torch_path(monkeypatch, bp.reflections, image, params, lights, depth, k[None])
        assert fused.max() > 0.01 and ((fused - reference).abs() <= 1e-4 * (1 + reference.abs())).all()
    assert len(calls) == 6


def test_kernel_equals_the_torch_path_with_holes_a_batch_and_a_skipped_sample(monkeypatch):
    image, depth, k = road()
    bp = BrightnessPeak(blob_bank(), light_intensity_range=(10.0, 30.0))
    aux = dict(depth=depth * 0.4, intrinsics=k)  # up to scale: made metric from the ground
    params = bp.resolve(bp.sample_params(2, gen(3)), image, **aux)
    params = dataclasses.replace(params, scale_fallback=torch.tensor([False, True]))  # no reflections in 1
    assert not (params.metric_scale - 1 / 0.4).abs().gt(1e-3).any()
    calls = calls_to_kernel(monkeypatch)
    out = bp.apply(image, params, **aux)
    assert calls == [1]
    assert_close(out, torch_path(monkeypatch, bp.apply, image, params, **aux))
    lights = bp.light_sources(params, "cpu")
    metric = depth * params.metric_scale.reshape(-1, 1, 1, 1)
    fused = bp.reflections(image, params, lights, metric, k)
    assert fused[0].max() > 0.01 and torch.equal(fused[1], torch.zeros_like(fused[1]))
    invalid = ~(torch.isfinite(depth) & (depth > 0)).expand_as(fused)
    assert torch.equal(fused[invalid], torch.zeros_like(fused[invalid]))
    reference = torch_path(monkeypatch, bp.reflections, image, params, lights, metric, k)
    assert ((fused - reference).abs() <= 5e-5 * (1 + reference.abs())).all()


def test_a_batch_gives_its_samples_and_two_threads_give_the_same(monkeypatch):
    image, depth, k = road(b=3, holes=False)
    bp = BrightnessPeak(blob_bank())
    aux = dict(depth=depth, intrinsics=k, camera_height=None)
    params = bp.resolve(bp.sample_params(3, gen(4)), image, **aux)
    lights = bp.light_sources(params, "cpu")
    batched = bp.reflections(image, params, lights, depth, k)
    for i in range(3):
        one = params.select([i])
        assert torch.equal(bp.reflections(image[i : i + 1], one, lights[i : i + 1], depth[i : i + 1], k[i : i + 1]), batched[i : i + 1])
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        threaded = list(pool.map(lambda _: bp.reflections(image, params, lights, depth, k), range(4)))
    assert all(torch.equal(t, batched) for t in threaded)


@pytest.mark.parametrize("case", ["paper lighting", "paper normals", "float64", "autograd", "disabled"])
def test_torch_path_where_the_kernel_does_not_apply(case, monkeypatch):
    image, depth, k = road(b=1, holes=False)
    options = {"paper lighting": {"lighting": "paper"}, "paper normals": {"normals": "paper"}}.get(case, {})
    bp = BrightnessPeak(blob_bank(), **options)
    if case == "float64":
        image, depth, k = image.double(), depth.double(), k.double()
    if case == "autograd":
        image = image.requires_grad_()
    if case == "disabled":
        monkeypatch.setenv(cpu.ENV_SWITCH, "0")
    aux = dict(depth=depth, intrinsics=k, camera_height=None)
    params = bp.resolve(bp.sample_params(1, gen(5)), image.detach(), **aux)
    calls = calls_to_kernel(monkeypatch)
    out = bp.apply(image, params, **aux)
    assert calls == [] and torch.isfinite(out).all()
    if case == "autograd":
        out.sum().backward()
        assert torch.isfinite(image.grad).all() and image.grad.abs().sum() > 0


def test_fallback_without_numba_and_after_a_failing_kernel(monkeypatch):
    image, depth, k = road(b=1)
    bp = BrightnessPeak(blob_bank())
    aux = dict(depth=depth, intrinsics=k, camera_height=None)
    params = bp.resolve(bp.sample_params(1, gen(6)), image, **aux)
    reference = torch_path(monkeypatch, bp.apply, image, params, **aux)
    with monkeypatch.context() as m:
        m.setattr(cpu, "numba", None)
        assert torch.equal(bp.apply(image, params, **aux), reference)
    monkeypatch.setattr(cpu, "_failures", [])

    def broken(*args):
        raise RuntimeError("no LLVM here")

    monkeypatch.setattr(shading_kernel, "reflections_kernel", broken)
    with pytest.warns(RuntimeWarning, match="CPU kernel broken failed .*no LLVM here.*torch path"):
        out = bp.apply(image, params, **aux)
    # the light sources of this call were prepared by the (working) flare kernels before the
    # shading kernel failed: equal to the torch path within the kernels' tolerance
    assert_close(out, reference)
    assert cpu.enabled()  # a failing kernel switches nothing off
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one warning per kernel
        assert torch.equal(bp.apply(image, params, **aux), out)


def physical_inputs(b=2, h=40, w=96):
    """A road with holes under a high-contrast image (4-px squares of 0.03 and 0.7 with noise:
    per-pixel albedo matters) and two lights per image, one slot empty in the second."""
    _, depth, k = road(b, h, w)
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    board = torch.where((yy // 4 + xx // 4) % 2 == 0, 0.03, 0.7)
    image = (board + 0.05 * torch.rand(b, 3, h, w, generator=gen(13))).clamp(0, 1)
    position = torch.tensor([[[0.0, -1.0, 6.0], [2.0, 1.0, 9.0]], [[-1.0, 0.5, 5.0], [0.0, 0.0, 1.0]]])[:b]
    rgb = torch.tensor([[1.0, 0.8, 0.5], [0.6, 0.7, 1.0]]).expand(b, 2, 3).contiguous()
    intensity = torch.tensor([[12.0, 30.0], [20.0, 0.0]])[:b]
    return image, depth, k, position, rgb, intensity, torch.tensor([2.2, 1.8])[:b]


@pytest.mark.parametrize("shading_scale", [0.5, 0.37, 1.0])
def test_functional_reflections_kernel_equals_torch_path_with_per_pixel_albedo(shading_scale, monkeypatch):
    image, depth, k, position, rgb, intensity, gamma = physical_inputs()
    options = dict(shading_scale=shading_scale, shininess=16.0)
    calls = calls_to_kernel(monkeypatch)
    fused = shading.reflections(image, depth, k, position, rgb, intensity, gamma, **options)
    reference = torch_path(monkeypatch, shading.reflections, image, depth, k, position, rgb, intensity, gamma, **options)
    assert calls == [1] and fused.is_contiguous(memory_format=torch.channels_last)
    assert fused.max() > 0.01 and ((fused - reference).abs() <= 5e-5 * (1 + reference.abs())).all()
    # added in place into a channels_last tensor; a contiguous one gets a new sum (torch path)
    base = torch.rand(image.shape, generator=gen(14)).contiguous(memory_format=torch.channels_last)
    into = base.clone(memory_format=torch.channels_last)
    assert shading.reflections(image, depth, k, position, rgb, intensity, gamma, add_to=into, **options) is into
    assert ((into - (base + reference)).abs() <= 5e-5 * (1 + reference.abs())).all()
    plain = base.contiguous()
    summed = shading.reflections(image, depth, k, position, rgb, intensity, gamma, add_to=plain, **options)
    assert torch.equal(plain, base) and ((summed - (base + reference)).abs() <= 5e-5 * (1 + reference.abs())).all()
