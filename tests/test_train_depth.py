"""The example depth trainer (examples/train_depth): compensation wiring, metrics, loaders, training.

Tiny images (32x96) and banks, a few steps: the networks run on CPU in seconds.
"""

import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise

from synthetic import blob_bank

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples" / "train_depth"))

import augment  # noqa: E402
import data as datasets  # noqa: E402
import evaluate as evaluation  # noqa: E402
import trainer as trainer_module  # noqa: E402
from metrics import depth_metrics  # noqa: E402
from options import Options  # noqa: E402

SIZE = (32, 96)
Z = 5.0  # tolerance in standard errors


@pytest.fixture(scope="module")
def tiny_sequence():
    return datasets.SyntheticSequence(frames=6, height=SIZE[0], width=SIZE[1])


def tiny_pipeline():
    return DayToNight(BrightnessPeak(blob_bank(), light_resolution=16), ImagingNoise(), 1.0, 1.0, seed=3)


def make_trainer(tmp_path, dataset, pipeline=None, **kw):
    kw = {"augment": False, "compensation_start": 0} | kw  # the spies below compare frames; augmentation has tests of its own
    opts = Options(data="synthetic", out=str(tmp_path), height=SIZE[0], width=SIZE[1], batch_size=2, progress=False, **kw)
    return trainer_module.Trainer(opts, dataset=dataset, pipeline=pipeline or tiny_pipeline())


def first_batch(dataset, indices=(0, 1)):
    return torch.utils.data.default_collate([dataset[i] for i in indices])


# -- metrics ---------------------------------------------------------------------------------------


def test_metrics_equal_hand_computed_values():
    gt, pred = np.array([1.0, 2.0, 4.0]), np.array([1.0, 1.0, 2.0])
    m = depth_metrics(gt, pred, 1e-3, 80, median_scaling=False)
    ln2 = math.log(2)
    expected = {"abs_rel": 1 / 3, "sq_rel": 0.5, "rmse": math.sqrt(5 / 3), "rmse_log": math.sqrt(2 * ln2**2 / 3),
                "a1": 1 / 3, "a2": 1 / 3, "a3": 1 / 3, "scale": 1.0}
    assert m == pytest.approx(expected)
    # median scaling: x2 -> pred (2, 2, 4): only the first pixel is wrong, by 100 %
    scaled = depth_metrics(gt, pred, 1e-3, 80)
    assert scaled["scale"] == 2 and scaled["abs_rel"] == pytest.approx(1 / 3) and scaled["rmse"] == pytest.approx(math.sqrt(1 / 3))
    assert scaled["a1"] == pytest.approx(2 / 3)


def test_metrics_depth_range_and_crop_select_pixels():
    gt = np.array([[1.0, 2.0, 100.0], [0.0, 4.0, 4.0]])
    pred = np.array([[2.0, 2.0, 1.0], [9.0, 4.0, 2.0]])
    # gt 100 is above max_depth, gt 0 below min_depth; the crop keeps column 1 only
    m = depth_metrics(gt, pred, 0.5, 50, crop=(0, 2, 1, 2), median_scaling=False)
    assert m["abs_rel"] == 0 and m["a1"] == 1
    m = depth_metrics(gt, pred, 0.5, 50, median_scaling=False)  # pixels 1, 2, 4, 4
    assert m["abs_rel"] == pytest.approx((1 + 0 + 0 + 0.5) / 4)
    # predictions are clipped to the range after scaling
    assert depth_metrics(np.array([10.0]), np.array([1000.0]), 1, 20, median_scaling=False)["abs_rel"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="pred"):
        depth_metrics(gt, pred[0])


# -- compensation: only the depth network's input -----------------------------------------------


class SpyPipeline:
    """Records its calls; returns 1 - image, so a compensated frame is recognisable anywhere."""

    bpg_probability = ing_probability = 0.5

    def __init__(self):
        self.calls = []

    def __call__(self, image, key=None, **aux):
        self.calls.append({"image": image.clone(), "key": key.clone(), **aux})
        return 1 - image


def test_compensation_touches_only_the_depth_input(tmp_path, tiny_sequence, monkeypatch):
    spy = SpyPipeline()
    trainer = make_trainer(tmp_path, tiny_sequence, spy)
    trainer.compensation.set_step(0)
    seen = {"pose": [], "icn": [], "loss_target": [], "depth_net": []}
    trainer.pose.register_forward_pre_hook(lambda m, args: seen["pose"].append(args))
    trainer.icn.register_forward_pre_hook(lambda m, args: seen["icn"].append(args))
    trainer.depth.register_forward_pre_hook(lambda m, args: seen["depth_net"].append(args[0].clone()))
    real_error = trainer_module.losses.photometric_error
    monkeypatch.setattr(trainer_module.losses, "photometric_error", lambda p, t, *a: seen["loss_target"].append(t) or real_error(p, t, *a))
    batch = first_batch(tiny_sequence, (2, 0))
    _, parts = trainer.process_batch(batch, epoch=5)
    clean, sources = batch["target"], batch["sources"]
    (call,) = spy.calls
    # the pipeline got the clean frame, keys (epoch, index), a detached prediction of the clean frame
    assert torch.equal(call["image"], clean) and call["key"].tolist() == [[5, 2], [5, 0]]
    assert not call["depth"].requires_grad and call["depth"].shape == (2, 1, *SIZE)
    assert torch.equal(call["intrinsics"], batch["K"]) and call["camera_height"] == 1.65
    assert call["intrinsics"][0, 0, 2] == pytest.approx((SIZE[1] - 1) / 2)  # K at the training size
    # the depth net: first on the clean frame (for the reflections), then on the compensated one
    assert torch.equal(seen["depth_net"][0], clean) and torch.equal(seen["depth_net"][1], 1 - clean)
    assert torch.equal(parts["depth_input"], 1 - clean)
    for target, source in seen["pose"] + seen["icn"]:
        assert torch.equal(target, clean) and any(torch.equal(source, sources[:, j]) for j in range(2))
    assert len(seen["pose"]) == len(seen["icn"]) == 2
    assert seen["loss_target"] and all(torch.equal(t, clean) for t in seen["loss_target"])


def test_no_compensation_before_the_start_step(tmp_path, tiny_sequence):
    spy = SpyPipeline()
    trainer = make_trainer(tmp_path, tiny_sequence, spy)
    trainer.compensation.start_step = 20_000
    assert trainer.compensation.set_step(19_999) == 0.0
    batch = first_batch(tiny_sequence)
    _, parts = trainer.process_batch(batch, epoch=0)
    assert not spy.calls and torch.equal(parts["depth_input"], batch["target"])
    assert trainer.compensation.set_step(20_000) == 0.5


def test_keyed_nights_do_not_depend_on_the_batch(tmp_path, tiny_sequence):
    """Key (epoch, index): sample 1's night is the same alone or beside sample 3, and in a
    rebuilt trainer (what a DataLoader worker holds); the next epoch gives another night."""
    def night(trainer, indices, epoch):
        batch = first_batch(tiny_sequence, indices)
        keys = torch.stack([torch.full_like(batch["index"], epoch), batch["index"]], 1)
        return trainer.compensation(batch["target"], keys, batch["K"], trainer.depth)

    runs = []
    for _ in range(2):
        trainer = make_trainer(tmp_path, tiny_sequence)
        trainer.compensation.set_step(0)
        pair, alone, later = night(trainer, (3, 1), 0), night(trainer, (1,), 0), night(trainer, (1,), 1)
        runs.append(pair)
        assert torch.equal(pair[1], alone[0])
        assert not torch.equal(alone, later)
        assert not torch.equal(pair[1], tiny_sequence[1]["target"])
    assert torch.equal(runs[0], runs[1])


# -- training ----------------------------------------------------------------------------------


def test_synthetic_training_lowers_the_loss_and_beats_the_untrained_net(tmp_path):
    train_set = datasets.SyntheticSequence(frames=10, height=SIZE[0], width=SIZE[1])
    # compensation off: this checks that the trainer learns (12 steps are too few to also learn
    # through the nights, whose draws then decide the held-out score; they have tests of their own)
    trainer = make_trainer(tmp_path, train_set, steps=12, lr=3e-4, compensation_start=12)
    test_set, max_depth, median = evaluation.test_set("synthetic", None, *SIZE)
    test_set = test_set[:4]
    before = evaluation.evaluate(trainer.depth, test_set, max_depth, median)["abs_rel"]
    trainer.depth.train()
    trainer.train()
    log = read_log(tmp_path)
    assert [r["step"] for r in log] == list(range(12))
    assert np.mean([r["loss"] for r in log[-3:]]) < np.mean([r["loss"] for r in log[:3]])
    after = evaluation.evaluate(trainer.depth, test_set, max_depth, median)["abs_rel"]
    assert after < before
    state = torch.load(tmp_path / "last.pt", weights_only=True)
    assert state["step"] == 12 and "icn" in state and state["config"]["pipeline"]["seed"] == 3


def read_log(folder) -> list:
    return [json.loads(line) for line in (folder / "log.jsonl").read_text().splitlines()]


def test_a_resumed_run_continues_as_if_never_stopped(tmp_path, tiny_sequence):
    """3 steps, then ``--steps 6 --resume last.pt``, against 6 steps at once (2 batches an
    epoch, so it stops inside epoch 1): the same steps once each, the same losses, learning
    rates and compensation; the default start is half the steps, kept from the checkpoint."""
    common = {"lr_decay": 0.5, "augment": True}
    whole = make_trainer(tmp_path / "whole", tiny_sequence, steps=6, compensation_start=None, **common)
    summary = whole.train()
    make_trainer(tmp_path / "parts", tiny_sequence, steps=3, compensation_start=3, **common).train()
    checkpoint = torch.load(tmp_path / "parts" / "last.pt", weights_only=True)
    assert checkpoint["step"] == 3 and (checkpoint["epoch"], checkpoint["epoch_batches"]) == (1, 1)
    assert len(checkpoint["optimizer"]["state"]) > 0 and checkpoint["scheduler"]["last_epoch"] == 1
    resumed = make_trainer(tmp_path / "parts", tiny_sequence, steps=6, compensation_start=None,
                           resume=str(tmp_path / "parts" / "last.pt"), **common)
    resumed.train()
    expected, got = read_log(tmp_path / "whole"), read_log(tmp_path / "parts")
    assert [r["step"] for r in got] == list(range(6)) == [r["step"] for r in expected]
    for field in ("epoch", "compensation_p", "lr"):
        assert [r[field] for r in got] == [r[field] for r in expected], field
    assert [r["compensation_p"] for r in got] == [0.0] * 3 + [0.5] * 3
    assert [r["lr"] for r in got] == pytest.approx([1e-4, 1e-4, 5e-5, 5e-5, 2.5e-5, 2.5e-5])
    np.testing.assert_allclose([r["loss"] for r in got], [r["loss"] for r in expected], rtol=1e-5)
    assert summary["lr"] == expected[-1]["lr"]  # the rate the epoch used, not the decayed one
    with pytest.raises(ValueError, match="seed"):
        make_trainer(tmp_path / "parts", tiny_sequence, steps=8, seed=1, resume=str(tmp_path / "parts" / "last.pt"))


# -- data --------------------------------------------------------------------------------------


def test_synthetic_depth_is_exact_on_the_road():
    k = datasets.synthetic_intrinsics(SIZE)
    _, depth = datasets.render_synthetic(0, k, SIZE, datasets.synthetic_boxes())
    v, u = SIZE[0] - 1, SIZE[1] // 2  # bottom row, centre: the road, no box (|x| > 2.5 m)
    assert depth[0, v, u].item() == pytest.approx(k[1, 1].item() * datasets.CAMERA_HEIGHT / (v - k[1, 2].item()), rel=1e-5)
    assert math.isinf(depth[0, 0, u].item())  # sky


def _write_png(path, array):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), array)


def test_robotcar_night_reads_the_adds_layout(tmp_path):
    rng = np.random.default_rng(0)
    _write_png(tmp_path / "night_val_411" / "0000029783.png", rng.integers(0, 255, (960, 32, 3), dtype=np.uint8))
    raw = rng.integers(0, 40 * 256, (960, 32), dtype=np.uint16)
    _write_png(tmp_path / "night_val_411_gt" / "0000029783.png", raw)
    (tmp_path / "val_night_files.txt").write_text("night_val_411/0000029783\n")
    ds = datasets.robotcar_night(tmp_path, height=32, width=64)
    sample = ds[0]
    assert ds.max_depth == 40 and sample["image"].shape == (3, 32, 64)
    np.testing.assert_allclose(sample["depth"][0].numpy(), raw[160:800] / 256.0)


def test_nuscenes_night_reads_the_rnw_layout(tmp_path):
    name = "n015-2018-11-21-19-38-26+0800__CAM_FRONT__1542800444912460"
    _write_png(tmp_path / "test" / "color" / f"{name}.jpg", np.full((90, 160, 3), 128, np.uint8))
    gt = np.arange(90 * 160, dtype=np.float32).reshape(90, 160) / 300
    (tmp_path / "test" / "gt").mkdir()
    np.save(tmp_path / "test" / "gt" / f"{name}.npy", gt)
    (tmp_path / "splits").mkdir()
    (tmp_path / "splits" / "night_test_split.txt").write_text(name + "\n")
    ds = datasets.nuscenes_night(tmp_path, height=32, width=96)
    sample = ds[0]
    assert ds.max_depth == 60 and sample["image"].shape == (3, 32, 96)
    # centre crop 1536x768 of 1600x900 (the paper's test-time pre-crop), scaled: 154 x 77 of 160 x 90
    np.testing.assert_array_equal(sample["depth"][0].numpy(), gt[6:83, 3:157])


def test_kitti_raw_reads_split_files_and_scales_intrinsics(tmp_path):
    drive = "2011_09_26/2011_09_26_drive_0001_sync"
    for frame in (4, 5, 6):
        _write_png(tmp_path / drive / "image_02" / "data" / f"{frame:010d}.png", np.zeros((375, 1242, 3), np.uint8))
    (tmp_path / "2011_09_26" / "calib_cam_to_cam.txt").write_text(
        "P_rect_02: 721.5377 0 609.5593 44.85728 0 721.5377 172.854 0.2163791 0 0 1 0.002745884\n")
    split = tmp_path / "train_files.txt"
    split.write_text(f"{drive} 5 l\n")
    sample = datasets.kitti_raw(tmp_path, split, height=64, width=192)[0]
    assert sample["sources"].shape == (2, 3, 64, 192)
    assert sample["K"][0, 0].item() == pytest.approx(721.5377 * 192 / 1242, rel=1e-5)
    split.write_text(f"{drive} 5\n")
    with pytest.raises(ValueError, match="split_file"):
        datasets.kitti_raw(tmp_path, split)


def test_a_synthetic_sequence_needs_three_frames():
    with pytest.raises(ValueError, match=r"frames: expected an integer >= 3 \(a target between two sources\), got 2"):
        datasets.SyntheticSequence(frames=2, height=SIZE[0], width=SIZE[1])
    assert len(datasets.SyntheticSequence(frames=3, height=SIZE[0], width=SIZE[1])) == 1


def test_the_held_out_synthetic_stretch_has_boxes_of_its_own():
    # boxes used to stand only along the first 100 m: frames 400+ (z = 200 m) showed none
    train = datasets.SyntheticSequence(frames=4, height=SIZE[0], width=SIZE[1])
    held_out = datasets.SyntheticSequence(frames=4, height=SIZE[0], width=SIZE[1], first_frame=evaluation.SYNTHETIC_TEST_FIRST_FRAME)
    nowhere = torch.tensor([[1e4, 0.0, 1e6, 1e4 + 1, datasets.CAMERA_HEIGHT, 1e6 + 1]])  # one box out of sight
    road = datasets.render_synthetic(evaluation.SYNTHETIC_TEST_FIRST_FRAME, held_out.K, held_out.size, nowhere)[1]
    on_boxes = (held_out.depths[0] < road - 1e-3).double().mean().item()  # nearer than the bare road: a box
    assert on_boxes > 0.05
    assert not torch.equal(held_out.images[0], train.images[0])


# -- augmentation ------------------------------------------------------------------------------


def test_a_flipped_sample_is_the_mirrored_scene_seen_by_the_mirrored_camera():
    # warping the mirrored source with the mirrored camera, depth and pose gives the mirror of the
    # original warp (the stereo pair: real depth, two cameras, a known pose)
    sample = datasets.StereoPair(64, 96)[0]
    depth = datasets.StereoPair(64, 96).depth.clamp(min=0.1)[None]

    def warp(s, d):
        return trainer_module.losses.warp(s["sources"][0][None], d, s["pose"][0][None], s["K"][None], s["K_source"][0][None])

    mirrored = augment.flip_sample(sample)
    assert torch.allclose(warp(mirrored, depth.flip(-1)), warp(sample, depth).flip(-1), atol=1e-4)  # float rounding: 1.4e-5
    assert torch.equal(mirrored["target"], sample["target"].flip(-1))
    assert mirrored["K"][0, 2] == pytest.approx(95 - sample["K"][0, 2].item())
    # flipping the image alone (camera unchanged) is not the same scene
    wrong = dict(mirrored, K=sample["K"], K_source=sample["K_source"], pose=sample["pose"])
    assert not torch.allclose(warp(wrong, depth.flip(-1)), warp(sample, depth).flip(-1), atol=1e-3)


def test_augmentation_is_drawn_per_key_with_monodepth2s_probabilities_and_ranges():
    n = 4000
    drawn = [augment.draws(0, 0, i) for i in range(n)]
    assert drawn[7] == augment.draws(0, 0, 7) and drawn[7] != augment.draws(0, 1, 7)
    for share in (np.mean([d["flip"] for d in drawn]), np.mean([d["jitter"] is not None for d in drawn])):
        assert abs(share - 0.5) < Z * math.sqrt(0.25 / n)
    jitters = [d["jitter"] for d in drawn if d["jitter"] is not None]
    for key, low, high in (("brightness", 0.8, 1.2), ("contrast", 0.8, 1.2), ("saturation", 0.8, 1.2), ("hue", -0.1, 0.1)):
        values = np.array([j[key] for j in jitters])
        assert values.min() >= low and values.max() <= high
        assert abs(values.mean() - (low + high) / 2) < Z * (high - low) / math.sqrt(12 * len(values))
    assert all(sorted(j["order"]) == [0, 1, 2, 3] for j in jitters)


def test_jitter_reaches_the_networks_and_not_the_loss(tmp_path, tiny_sequence, monkeypatch):
    trainer = make_trainer(tmp_path, tiny_sequence, augment=True, compensation=False)
    seen = {"depth_net": [], "loss_target": [], "icn": []}
    trainer.depth.register_forward_pre_hook(lambda m, args: seen["depth_net"].append(args[0].clone()))
    trainer.icn.register_forward_pre_hook(lambda m, args: seen["icn"].append(args[0].clone()))
    real_error = trainer_module.losses.photometric_error
    monkeypatch.setattr(trainer_module.losses, "photometric_error", lambda p, t, *a: seen["loss_target"].append(t) or real_error(p, t, *a))
    indices = [i for i in range(len(tiny_sequence)) if augment.draws(0, 3, i)["jitter"] is not None][:2]
    assert len(indices) == 2
    batch = first_batch(tiny_sequence, indices)
    trainer.process_batch(batch, epoch=3)
    flipped, target_in, _ = augment.augment_batch(batch, 0, 3)
    assert torch.equal(seen["depth_net"][0], target_in) and not torch.equal(target_in, flipped["target"])
    assert all(torch.equal(t, flipped["target"]) for t in seen["loss_target"] + seen["icn"])
