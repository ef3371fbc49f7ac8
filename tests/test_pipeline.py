"""DayToNight: composition, seeding across DataLoader workers, replay, config, presets."""

import json
import math

import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from daynight_aug import BrightnessPeak, DayToNight, DayToNightParams, ImagingNoise, ramp_probability, sample_seed
from synthetic import blob_bank
from test_rerender import scene


def pipeline(p_bpg=0.5, p_ing=0.5, seed=7):
    return DayToNight(BrightnessPeak(blob_bank()), ImagingNoise(), p_bpg, p_ing, seed=seed)


def images(n=6, seed=0):
    return torch.rand(n, 3, 24, 40, generator=torch.Generator().manual_seed(seed))


def test_stages_fire_independently_with_their_probabilities():
    d = pipeline(0.3, 0.6)
    p = d.sample_params(20_000, torch.Generator().manual_seed(0))
    n = 20_000
    for fired, prob in [(p.bpg_fired, 0.3), (p.ing_fired, 0.6)]:
        assert abs(fired.double().mean().item() - prob) < 5 * math.sqrt(prob * (1 - prob) / n)
    both = (p.bpg_fired & p.ing_fired).double().mean().item()
    assert abs(both - 0.18) < 5 * math.sqrt(0.18 * 0.82 / n)  # independent: P(both) = 0.3 * 0.6


def test_composition_is_bpg_then_ing_on_fired_samples_only():
    d = pipeline()
    x = images()
    out, p = d(x, generator=torch.Generator().manual_seed(1), return_params=True)
    expected = x.clone()
    for i in range(len(x)):
        y = x[i : i + 1]
        if p.bpg_fired[i]:
            y = d.bpg.apply(y, p.bpg.select(i))
        if p.ing_fired[i]:
            y = d.ing.apply(y, p.ing.select(i))
        expected[i] = y[0]
    assert torch.equal(out, expected)
    untouched = ~(p.bpg_fired | p.ing_fired)
    assert torch.equal(out[untouched], x[untouched])


def test_stages_on_every_sample_leave_the_input_and_aux_unchanged_and_equal_the_stages():
    # with every sample fired the stages get the input itself (no copy): they must not change it
    d = pipeline(1.0, 1.0)
    x = images(3)
    k = torch.tensor([[30.0, 0.0, 20.0], [0.0, 30.0, 12.0], [0.0, 0.0, 1.0]])
    depth = 2.0 + torch.rand(3, 1, 24, 40, generator=torch.Generator().manual_seed(2))
    before = (x.clone(), depth.clone(), k.clone())
    out, p = d(x, generator=torch.Generator().manual_seed(3), return_params=True, depth=depth, intrinsics=k, camera_height=None)
    for given, kept in zip((x, depth, k), before):
        assert torch.equal(given, kept)
    expected = d.ing.apply(d.bpg.apply(x, p.bpg, depth=depth, intrinsics=k, camera_height=None), p.ing)
    assert torch.equal(out, expected)


def test_keyed_samples_do_not_depend_on_batch_composition():
    d = pipeline(1.0, 1.0)
    x = images()
    keys = torch.tensor([[3, i] for i in range(6)])
    batch = d(x, key=keys)
    for i in (0, 4):
        assert torch.equal(d(x[i], key=(3, i)), batch[i])
    shuffled = d(x[[5, 1]], key=keys[[5, 1]])
    assert torch.equal(shuffled, batch[[5, 1]])
    assert not torch.equal(d(x[0], key=(4, 0)), batch[0])  # another epoch, another night


def test_sample_seed_mixes_every_part():
    seeds = {sample_seed(s, e, i) for s in range(3) for e in range(3) for i in range(50)}
    assert len(seeds) == 450 and all(0 <= v < 2**62 for v in seeds)


class Frames(Dataset):
    def __init__(self, pipeline, keyed):
        self.pipeline, self.keyed, self.epoch = pipeline, keyed, 0
        self.x = images(8, seed=3)

    def __len__(self):
        return len(self.x)

    def __getitem__(self, i):
        key = (self.epoch, i) if self.keyed else None
        return self.pipeline(self.x[i], key=key)


def run_loader(dataset, workers):
    loader = DataLoader(dataset, batch_size=2, num_workers=workers, shuffle=False)
    return torch.cat(list(loader))


def test_keyed_nights_are_identical_with_0_and_2_workers():
    data = Frames(pipeline(1.0, 1.0), keyed=True)
    serial, parallel = run_loader(data, 0), run_loader(data, 2)
    assert torch.equal(serial, parallel)
    data.epoch = 1
    assert not torch.equal(run_loader(data, 0), serial)


def test_unkeyed_workers_do_not_repeat_each_other_and_epochs_differ():
    torch.manual_seed(0)
    data = Frames(pipeline(1.0, 1.0), keyed=False)
    first = run_loader(data, 2)
    second = run_loader(data, 2)
    # worker 0 renders items 0-1, 4-5; worker 1 items 2-3, 6-7: same images would mean same streams
    assert len({tuple(img.flatten()[:16].tolist()) for img in first}) == 8
    assert not torch.equal(first, second)


def test_replay_and_json_round_trip_of_the_record():
    d = pipeline()
    image, depth, k = scene(batch=2)
    out, p = d(image, generator=torch.Generator().manual_seed(2), return_params=True, depth=depth, intrinsics=k, camera_height=None)
    q = DayToNightParams.from_dict(json.loads(json.dumps(p.to_dict(), allow_nan=False)))
    assert torch.equal(d.apply(image, q, depth=depth, intrinsics=k, camera_height=None), out)


def test_record_to_a_device_is_the_record_itself_when_it_is_there_already():
    p = pipeline().sample_params(3, torch.Generator().manual_seed(4))
    assert p.to("cpu") is p and p.to(torch.device("cpu")) is p
    moved = p.to("meta")  # a device without data: every field, nested ones included, moves
    assert moved is not p and all(t.device.type == "meta" for t in moved._tensors())
    assert moved.bpg.cct.shape == p.bpg.cct.shape and moved.ing.noise_seed.dtype == p.ing.noise_seed.dtype


def test_config_round_trip_rebuilds_the_same_pipeline(tmp_path, monkeypatch):
    from daynight_aug.flares import ProceduralBank

    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path))
    bank = ProceduralBank(count=2, size=32, progress=False)
    d = DayToNight(BrightnessPeak(bank, colour="cct"), ImagingNoise(noise="P+N", row=True), 0.7, 0.2, seed=11)
    e = DayToNight.from_dict(json.loads(json.dumps(d.to_dict())))
    assert e.to_dict() == d.to_dict()
    x = images(3)
    assert torch.equal(d(x, key=torch.tensor([[0, 0], [0, 1], [0, 2]])), e(x, key=torch.tensor([[0, 0], [0, 1], [0, 2]])))


def test_presets(tmp_path, monkeypatch):
    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path))
    paper = DayToNight.preset("paper", bank=blob_bank())
    assert (paper.bpg_probability, paper.ing_probability) == (0.5, 0.5)
    bpg = DayToNight.preset("bpg_only", bank=blob_bank())
    assert (bpg.bpg_probability, bpg.ing_probability) == (1.0, 0.0)
    for name, noise in [("ing_only", "P+TL"), ("P", "P"), ("TL", "TL"), ("P+N", "P+N")]:
        d = DayToNight.preset(name)  # lazy bank: nothing rendered since BPG never fires
        assert d.ing.noise == noise and d.bpg_probability == 0.0 and d.ing_probability == 1.0
        d(images(2))
    assert not list(tmp_path.rglob("*.npz"))
    assert DayToNight.preset("paper", bank=blob_bank()).bpg.lighting == "paper"
    assert DayToNight.preset("physical", bank=blob_bank()).bpg.lighting == "physical"
    night = DayToNight.preset("night", bank=blob_bank())
    assert (night.bpg_probability, night.ing_probability) == (1.0, 1.0) and night.night is not None  # the exposure sets s_d
    with pytest.raises(ValueError, match="name: expected one of"):
        DayToNight.preset("dusk")


def test_ramp_probability_schedule():
    assert ramp_probability(19_999) == 0.0 and ramp_probability(20_000) == 0.5
    assert ramp_probability(25_000, ramp_steps=10_000) == 0.25
    assert ramp_probability(40_000, ramp_steps=10_000, final=0.8) == 0.8


def test_errors():
    d = pipeline()
    with pytest.raises(ValueError, match="bpg_probability"):
        DayToNight(d.bpg, d.ing, bpg_probability=1.5)
    with pytest.raises(ValueError, match="key: expected 6 keys"):
        d(images(), key=(0, 1))
    with pytest.raises(ValueError, match=r"key: expected \(epoch, index\)"):
        d(images(1), key=torch.zeros(1, 3))
    with pytest.raises(ValueError, match="image: expected 3 colour channels"):
        d(torch.rand(1, 4, 8, 8))


def test_per_sample_camera_heights_as_a_list_follow_the_samples_a_stage_fires_on():
    # the stage fires on part of the batch: a list of heights is selected with the samples
    d = DayToNight(BrightnessPeak(blob_bank()), ImagingNoise(), 0.5, 0.0, seed=0)
    x = images(n=6)
    keys = [(0, i) for i in range(6)]
    assert 0 < int(d.sample_params_for_keys(keys).bpg_fired.sum()) < 6
    heights = [1.2, 1.4, 1.5, 1.6, 1.8, 2.0]
    as_list = d(x, key=keys, flat_ground=True, camera_height=heights)
    assert torch.equal(as_list, d(x, key=keys, flat_ground=True, camera_height=torch.tensor(heights, dtype=torch.float64)))
    with pytest.raises(ValueError, match=r"camera_height: expected a number or 6 per-sample heights in metres, got shape \(4,\)"):
        d(x, key=keys, flat_ground=True, camera_height=heights[:4])


def test_apply_names_a_record_given_as_its_dict():
    d = pipeline()
    p = d.sample_params(6, torch.Generator().manual_seed(0))
    with pytest.raises(TypeError, match=r"params: expected a DayToNightParams record, got dict \(DayToNightParams.from_dict"):
        d.apply(images(), p.to_dict())
