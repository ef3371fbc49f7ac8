"""The torch path (what CUDA runs) needs no host sync per call (issue 9, item 3).

A tensor on the ``meta`` device has a shape and no data: reading a value from it (``.item()``,
``bool()``, ``.tolist()``, ``float()``, a data-dependent shape such as ``nonzero``) raises. A
transform that runs end to end on a meta image therefore never waits on the device. The record
is sampled on the CPU, as ``__call__`` does, and validated there.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from daynight_aug._checks import check_image, require
from daynight_aug.functional import cpu, geometry, ground
from daynight_aug.pipeline import NIGHT_EXPOSURE
from synthetic import blob_bank


@pytest.fixture
def torch_path(monkeypatch):
    monkeypatch.setenv(cpu.ENV_SWITCH, "0")


def meta_image(batch: int = 2) -> torch.Tensor:
    return torch.empty(batch, 3, 24, 40, device="meta")


@pytest.mark.parametrize("noise", ["P+TL", "P+N", "N", "P"])
@pytest.mark.parametrize("options", [{}, {"row": True, "quantize": True}, {"isp": "unprocess"}])
def test_imaging_noise_runs_without_reading_the_device(noise, options, torch_path):
    out = ImagingNoise(noise=noise, **options)(meta_image(), generator=torch.Generator().manual_seed(0))
    assert out.device.type == "meta" and out.shape == (2, 3, 24, 40)


def test_a_read_from_the_device_would_fail_this_test():
    # the premise of the tests above: a host read of a meta tensor raises
    with pytest.raises((RuntimeError, NotImplementedError)):
        bool(meta_image().sum() > 0)


def test_image_check_off_the_cpu_asserts_on_the_device_and_clamps(monkeypatch):
    asserted = []
    monkeypatch.setattr(torch, "_assert_async", lambda condition, message: asserted.append((condition.device.type, message)))
    image = meta_image()[0]
    batched, unbatched = check_image(image)
    assert batched.shape == (1, 3, 24, 40) and unbatched
    assert batched is not image and batched.device.type == "meta"  # the clamped copy
    assert asserted == [("meta", "daynight_aug: image: expected finite values in [0, 1]")]
    # on the CPU the same values still fail with a ValueError at once
    with pytest.raises(ValueError, match="image: expected values in"):
        check_image(torch.full((3, 4, 4), 2.0))


def test_imaging_noise_still_refuses_a_bad_unprocessing_record_before_applying():
    t = ImagingNoise(isp="unprocess")
    p = t.sample_params(1, torch.Generator().manual_seed(0))
    bad = dataclasses.replace(p, isp=dataclasses.replace(p.isp, red_gain=-p.isp.red_gain))
    with pytest.raises(ValueError, match=r"params.isp.red_gain: expected finite values in \(0, inf\)"):
        t.apply(torch.rand(3, 8, 8), bad)


def test_require_raises_on_the_cpu_and_asserts_on_another_device():
    with pytest.raises(ValueError, match="x: expected > 0, got -1"):
        require(torch.tensor(-1.0) > 0, "x: expected > 0", lambda: ", got -1")
    require(torch.tensor(True), "never raised")
    require(torch.empty((), dtype=torch.bool, device="meta"), "no host read")  # no data, no raise


def test_the_re_rendering_geometry_runs_without_reading_the_device(torch_path):
    depth, k = torch.empty(2, 1, 32, 64, device="meta"), torch.empty(2, 3, 3, device="meta")
    xy, z = torch.empty(2, 3, 2, device="meta"), torch.empty(2, 3, device="meta")
    normal, height, found = ground.ground_plane(depth, k)
    assert normal.shape == (2, 3) and height.shape == found.shape == (2,)
    assert geometry.light_positions(xy, z, k).shape == (2, 3, 3)
    assert geometry.light_depth_limit(xy, depth, 60.0).shape == (2, 3)
    assert geometry.depth_to_normals_and_mask(depth, k)[0].shape == (2, 3, 32, 64)


@pytest.mark.parametrize(
    "options", [{}, {"lighting": "paper"}, {"cct_probability": 1.0}, {"exposure_target_range": NIGHT_EXPOSURE}],
)
def test_brightness_peak_without_depth_runs_without_reading_the_device(options, torch_path):
    # the light indices, flags and light slots are read from the record as sampled (the CPU)
    out = BrightnessPeak(blob_bank(), **options)(meta_image(), generator=torch.Generator().manual_seed(0))
    assert out.device.type == "meta" and out.shape == (2, 3, 24, 40)


@pytest.mark.parametrize("probabilities", [(1.0, 1.0), (0.5, 0.5)])
def test_day_to_night_without_depth_runs_without_reading_the_device(probabilities, torch_path):
    pipeline = DayToNight(BrightnessPeak(blob_bank()), ImagingNoise(), *probabilities, seed=0)
    assert pipeline(meta_image(), generator=torch.Generator().manual_seed(0)).device.type == "meta"


def test_brightness_peak_with_depth_runs_without_reading_the_device(torch_path):
    """Re-rendering from depth on a device: resolve keeps the sampled fields on the CPU and puts
    the depth-derived ones on the device, where apply asserts them instead of reading them."""
    bp = BrightnessPeak(blob_bank())
    depth, k = torch.empty(2, 1, 24, 40, device="meta"), torch.empty(2, 3, 3, device="meta")
    params = bp.resolve(bp.sample_params(2, torch.Generator().manual_seed(0)), meta_image(), depth=depth, intrinsics=k)
    assert params.light_index.device.type == "cpu" and params.metric_scale.device.type == "meta"
    for lighting in ("physical", "paper"):
        out = BrightnessPeak(blob_bank(), lighting=lighting)(meta_image(), generator=torch.Generator().manual_seed(0), depth=depth, intrinsics=k)
        assert out.device.type == "meta" and out.shape == (2, 3, 24, 40)
    pipeline = DayToNight(bp, ImagingNoise(), 1.0, 1.0, seed=0)
    assert pipeline(meta_image(), generator=torch.Generator().manual_seed(0), depth=depth, intrinsics=k).device.type == "meta"


def test_on_the_cpu_apply_still_resolves_an_unresolved_record():
    bp = BrightnessPeak(blob_bank())
    image = torch.rand(1, 3, 24, 40, generator=torch.Generator().manual_seed(2))
    depth = torch.linspace(2.0, 30.0, 24).reshape(1, 1, 24, 1).expand(1, 1, 24, 40).contiguous()
    k = torch.tensor([[40.0, 0.0, 20.0], [0.0, 40.0, 12.0], [0.0, 0.0, 1.0]])
    aux = {"depth": depth, "intrinsics": k, "camera_height": None}
    params = bp.sample_params(1, torch.Generator().manual_seed(4))
    assert not params.resolved
    resolved = bp.resolve(params, image, **aux)
    assert resolved.resolved and torch.equal(bp.apply(image, params, **aux), bp.apply(image, resolved, **aux))
