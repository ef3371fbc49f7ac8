"""The night exposure (functional.night, daynight_aug.night) and preset("night") on real photos.

The preset test measures as a user would (examples/night_gallery.py, issue 18) on small photos;
on the preset before the night exposure it failed (correlation 0.08 without depth).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from daynight_aug import DayToNight
from daynight_aug.functional import night as fn
from daynight_aug.night import NightExposure
from daynight_aug.pipeline import DayToNightParams

ROOT = Path(__file__).resolve().parents[1]


def _gallery():
    spec = importlib.util.spec_from_file_location("night_gallery", ROOT / "examples" / "night_gallery.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_exposure_splits_light_and_gain():
    # m_day 0.2, target 0.01: X = 0.05 / a
    level, ratio = fn.exposure(torch.tensor([0.2, 0.2, 0.2]), torch.tensor([1e-2, 1e-4, 1e-7]), torch.tensor([0.01] * 3), 64.0, 64.0)
    assert ratio[0] == 1 and level[0] == pytest.approx(0.05)  # X = 5: light alone, at the target
    assert ratio[1] == pytest.approx(500 / 64) and level[1] == pytest.approx(0.05)  # gain makes up the rest
    assert ratio[2] == 64 and level[2] == pytest.approx(1e-7 * 64 * 64)  # out of headroom: darker


def test_ambient_multiplier_colour():
    m = fn.ambient_multiplier(torch.tensor([2000.0, 6000.0]), torch.tensor([2.2, 2.2]))
    assert m.shape == (2, 3, 1, 1) and float(m.max()) == pytest.approx(1.0) and float(m.min()) > 0
    assert m[0, 0] > m[0, 2]  # sodium: red over blue
    assert m[1, 2] > m[0, 2]  # a cooler source is bluer
    rgb, luminance = fn.ambient_colour(torch.tensor([2000.0, 6000.0]))
    assert torch.allclose(m[:, :, 0, 0] ** 2.2, rgb, rtol=1e-5)  # Eq. 4's linear space
    assert torch.all(luminance > 0) and torch.all(luminance <= 1)


def test_prior_depth_ground_then_backdrop():
    night = NightExposure().sample_params(2, torch.Generator().manual_seed(0))
    image = torch.zeros(2, 3, 40, 60)
    depth, k = NightExposure().prior_depth(image, night, None, 1.5)
    assert depth.shape == (2, 1, 40, 60) and k.shape == (2, 3, 3)
    distance = night.backdrop_distance
    assert torch.all(depth <= distance.reshape(-1, 1, 1, 1) + 1e-5)
    assert torch.all(depth[:, :, :20] == distance.reshape(-1, 1, 1, 1))  # above the horizon: the backdrop
    bottom = k[0, 1, 1] * 1.5 / (39 - k[0, 1, 2])  # the last row sees the ground
    assert float(depth[0, 0, 39, 0]) == pytest.approx(float(bottom), rel=1e-5)


def test_night_record_replays_and_batches():
    pipeline = DayToNight.preset("night", seed=3)
    images = torch.rand(2, 3, 24, 32)
    out, record = pipeline(images, key=torch.tensor([[0, 0], [0, 1]]), return_params=True)
    assert torch.equal(pipeline.apply(images, record), out)
    again = DayToNightParams.from_dict(record.to_dict())
    assert torch.equal(pipeline.apply(images, again), out)
    one = pipeline(images[1], key=(0, 1))
    assert torch.equal(one, out[1])
    assert torch.all(record.ing.ratio >= 1) and torch.all(record.ing.ratio <= 64)
    assert "night" not in DayToNight.preset("physical", seed=0).sample_params(1).to_dict()  # other records as before
    rebuilt = DayToNight.from_dict(pipeline.to_dict())
    assert torch.equal(rebuilt(images, key=torch.tensor([[0, 0], [0, 1]])), out)


def test_sky_mask_darkens_only_the_sky():
    pipeline = DayToNight.preset("night", seed=1)
    pipeline.ing_probability = 0.0
    image = torch.full((3, 32, 48), 0.6)
    sky = torch.zeros(1, 32, 48, dtype=torch.bool)
    sky[:, :8] = True
    plain, record = pipeline(image, key=(0, 0), return_params=True)
    masked = pipeline(image, key=(0, 0), sky=sky)
    # the ground keeps its light (lights seen in the sky move out to 25 m, so its reflections
    # change a little; the meter sees a darker frame), the unlit sky loses
    assert float(masked[:, 8:].median()) >= 0.9 * float(plain[:, 8:].median())
    assert float(masked[:, :8].min()) < 0.8 * float(plain[:, :8].min())  # the unlit sky: x 0.2-0.5 in linear light
    with pytest.raises(ValueError, match="sky"):
        DayToNight.preset("physical", seed=0)(image, sky=sky)
    with pytest.raises(TypeError, match="sky"):
        pipeline(image, key=(0, 0), sky=sky.float())
    with pytest.raises(ValueError, match="sky"):
        pipeline(image, key=(0, 0), sky=sky, flat_ground=True)


def test_depth_estimator_stands_in_for_depth():
    calls = []

    def estimator(image):
        calls.append(image.shape)
        return torch.linspace(2.0, 20.0, image.shape[-2]).reshape(1, 1, -1, 1).expand(image.shape[0], 1, -1, image.shape[-1])

    image = torch.rand(3, 30, 40)
    with_estimator = DayToNight.preset("night", seed=0, depth_estimator=estimator)
    out = with_estimator(image, key=(0, 0), camera_height=None)
    assert calls == [(1, 3, 30, 40)]
    from daynight_aug.functional.camera import default_intrinsics

    given = DayToNight.preset("night", seed=0)(image, key=(0, 0), depth=estimator(image[None]), intrinsics=default_intrinsics(30, 40), camera_height=None)
    assert torch.equal(out, given)
    with pytest.raises(TypeError, match="depth_estimator"):
        DayToNight(depth_estimator="midas")
    with pytest.raises(ValueError, match="depth_estimator"):
        DayToNight.preset("night", seed=0, depth_estimator=lambda x: torch.ones(1, 5, 5))(image, key=(0, 0))


def test_adapters_pass_the_estimator_through():
    pytest.importorskip("albumentations")
    from daynight_aug.integrations.albumentations import DayToNight as ADayToNight

    estimator = lambda image: torch.full((image.shape[0], 1, *image.shape[-2:]), 5.0)  # noqa: E731
    adapter = ADayToNight(DayToNight.preset("night", seed=0), depth_estimator=estimator)
    assert adapter.pipeline.depth_estimator is estimator
    tv = pytest.importorskip("daynight_aug.integrations.torchvision")
    assert tv.DayToNight(DayToNight.preset("night", seed=0), depth_estimator=estimator).pipeline.depth_estimator is estimator


def test_night_preset_keeps_the_scene():
    """Issue 18's targets on 128 px photos, 12 keys: structure correlation >= 0.6 without and with
    depth, mean encoded luminance <= 0.2, lights visible in most nights, <= 5 % newly clipped
    with depth. The preset before the night exposure measured 0.23 / 0.53 correlation here and
    lights visible in 8 % of its nights."""
    m = _gallery().measure("night", side=128, keys=12)
    assert m["correlation"] >= 0.6, m
    assert m["depth_correlation"] >= 0.6, m
    assert m["luminance"] <= 0.2, m
    assert m["lights_visible"] >= 0.9, m
    assert m["depth_newly_clipped"] <= 0.05, m
