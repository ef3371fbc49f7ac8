"""kornia adapter: AugmentationSequential with masks and boxes, replay, seeding, keys, depth, meta."""

import warnings

import kornia.augmentation as K
import pytest
import torch

from daynight_aug import BrightnessPeak, DayToNight as CoreDayToNight, ImagingNoise
from daynight_aug.integrations.kornia import DayToNight
from synthetic import blob_bank

H, W = 32, 48
INTRINSICS = torch.tensor([[40.0, 0.0, (W - 1) / 2], [0.0, 40.0, (H - 1) / 2], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def bank():
    return blob_bank()


def core(bank, bpg_probability=0.5, ing_probability=0.5, seed=0):
    return CoreDayToNight(BrightnessPeak(bank), ImagingNoise(), bpg_probability, ing_probability, seed=seed)


def same_images(b=4, seed=0):
    """``b`` copies of one day image, (b, 3, H, W) in [0.2, 0.8]."""
    one = torch.rand(1, 3, H, W, generator=torch.Generator().manual_seed(seed)) * 0.6 + 0.2
    return one.expand(b, -1, -1, -1).contiguous()


def wall_depth(b=4):
    """A wall 6 m away with a floor-like ramp below the middle row, metres, (b, 1, H, W)."""
    rows = torch.arange(H, dtype=torch.float32)[:, None].expand(H, W)
    depth = torch.where(rows > H / 2, 1.65 * 40.0 / (rows - H / 2 + 0.5), torch.full((H, W), 6.0)).clamp(max=6.0)
    return depth.expand(b, 1, H, W).contiguous()


def test_sequential_gives_a_night_per_sample_flips_only_the_mask_and_replays(bank):
    """The issue's check: identical images, a flip and DayToNight(p=1.0, seed=0)."""
    images = same_images()
    mask = (torch.rand(4, 1, H, W, generator=torch.Generator().manual_seed(1)) > 0.5).float()
    aug = K.AugmentationSequential(K.RandomHorizontalFlip(p=1.0), DayToNight(core(bank), p=1.0), data_keys=["input", "mask"])
    torch.manual_seed(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no kornia warning about unknown arguments
        night, out_mask = aug(images, mask)
    assert night.shape == images.shape and night.dtype == images.dtype
    assert all(not torch.equal(night[i], night[j]) for i in range(4) for j in range(i))
    assert torch.equal(out_mask, mask.flip(-1))
    replayed, replayed_mask = aug(images, mask, params=aug._params)
    assert torch.equal(replayed, night) and torch.equal(replayed_mask, out_mask)


def test_boxes_and_keypoints_pass_through(bank):
    images = same_images(2)
    boxes = torch.tensor([[[2.0, 3.0, 20.0, 25.0]], [[5.0, 1.0, 40.0, 30.0]]])
    points = torch.tensor([[[4.0, 5.0]], [[30.0, 20.0]]])
    aug = K.AugmentationSequential(DayToNight(core(bank, 1.0, 1.0)), data_keys=["input", "bbox_xyxy", "keypoints"])
    night, out_boxes, out_points = aug(images, boxes, points)
    assert not torch.equal(night, images)
    assert torch.equal(out_boxes, boxes) and torch.equal(out_points, points)


def test_global_seed_repeats_a_run_and_the_pipeline_seed_changes_it(bank):
    images = same_images(3)
    aug = DayToNight(core(bank, 1.0, 1.0))
    torch.manual_seed(5)
    first = aug(images)
    torch.manual_seed(5)
    assert torch.equal(aug(images), first)
    assert not torch.equal(aug(images), first)  # the global stream moved on
    torch.manual_seed(5)
    assert not torch.equal(DayToNight(core(bank, 1.0, 1.0, seed=1))(images), first)


def test_keys_give_the_core_pipelines_keyed_nights(bank):
    images = same_images(3)
    keys = torch.tensor([[0, 7], [0, 8], [2, 7]])
    aug = DayToNight(core(bank))
    night = aug(images, key=keys)
    assert torch.equal(night, core(bank)(images, key=keys))
    assert torch.equal(aug(images[1:2], key=keys[1:2]), night[1:2])  # batch-independent
    with pytest.raises(ValueError, match="key"):
        aug(images, key=keys[:2])


def test_depth_and_intrinsics_render_reflections_and_replay(bank):
    images, depth = same_images(2), wall_depth(2)
    aug = DayToNight(core(bank, 1.0, 0.0), camera_height=None)
    torch.manual_seed(2)
    plain, drawn = aug(images), aug._params["daynight"]
    torch.manual_seed(2)
    lit = aug(images, depth=depth, intrinsics=INTRINSICS)
    assert torch.equal(aug._params["daynight"].bpg.light_xy, drawn.bpg.light_xy)
    assert (lit - plain).abs().amax() > 0.02  # the same lights, now with their reflections
    assert torch.equal(aug(images, params=aug._params, depth=depth, intrinsics=INTRINSICS.expand(2, 3, 3)), lit)
    with pytest.raises(TypeError, match="intrinsics"):
        aug(images, depth=depth, intrinsics="K")
    with pytest.raises(TypeError, match="depth"):
        aug(images, depth=depth.numpy(), intrinsics=INTRINSICS)


def test_the_gate_p_is_folded_into_the_record(bank):
    images = same_images(8)
    aug = DayToNight(core(bank, 1.0, 1.0), p=0.5)
    torch.manual_seed(0)
    night = aug(images)
    gate = aug._params["batch_prob"] > 0.5
    record = aug._params["daynight"]
    assert 0 < int(gate.sum()) < 8  # seed 0 gives a mixed batch
    assert torch.equal(record.bpg_fired, gate) and torch.equal(record.ing_fired, gate)
    for i in range(8):
        assert torch.equal(night[i], images[i]) != bool(gate[i])
    assert torch.equal(DayToNight(core(bank, 1.0, 1.0), p=0.0)(images), images)


def test_same_on_batch_gives_one_record(bank):
    night = DayToNight(core(bank, 1.0, 1.0), same_on_batch=True)(same_images(3))
    assert torch.equal(night[0], night[1]) and torch.equal(night[0], night[2])


@pytest.mark.parametrize("dtype", [torch.float16, torch.float64])
def test_dtype_in_is_dtype_out(bank, dtype):
    night = DayToNight(core(bank, 1.0, 1.0))(same_images(2).to(dtype))
    assert night.dtype == dtype and bool(torch.isfinite(night).all())


def test_meta_device_gives_shapes_and_records(bank):
    """On ``meta`` (no data): the output's shape, dtype and device, and the CPU record; with
    depth and intrinsics too. Nothing is read back from the device."""
    aug = DayToNight(core(bank, 1.0, 1.0))
    images = torch.empty(3, 3, H, W, device="meta")
    night = aug(images)
    assert night.device.type == "meta" and night.shape == images.shape
    assert aug._params["daynight"].batch_size == 3 and aug._params["daynight"].bpg_fired.device.type == "cpu"
    night = aug(images, depth=torch.empty(3, 1, H, W, device="meta"), intrinsics=INTRINSICS.to("meta"))
    assert night.device.type == "meta" and night.shape == images.shape


def test_a_foreign_params_dict_is_refused(bank):
    aug = DayToNight(core(bank))
    with pytest.raises(ValueError, match="daynight"):
        aug(same_images(1), params={"batch_prob": torch.ones(1)})
