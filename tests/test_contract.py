"""One contract, run for every transform (issue 19, item 2): BrightnessPeak (physical and paper
lighting, with depth), ImagingNoise (gamma and unprocessing ISP) and every DayToNight preset.

Each must replay bit-exactly from its record (as sampled and through JSON), give a batch equal
to its samples run one by one, keep the input's dtype and shape, rebuild from its configuration,
survive pickling, agree with the torch path when the CPU kernels are switched off (to the
kernels' stated tolerance, ``test_kernels.assert_close``), and never return the input's storage.
"""

import json
import pickle

import pytest
import torch

from daynight_aug import BrightnessPeak, DayToNight, DayToNightParams, ImagingNoise
from daynight_aug.functional import cpu
from daynight_aug.pipeline import PRESETS
from daynight_aug.transforms import BrightnessPeakParams, ImagingNoiseParams
from synthetic import blob_bank
from daynight_aug.functional.camera import default_intrinsics, flat_ground_depth
from test_kernels import assert_close

BANK = blob_bank(n=2, size=32)
H, W = 16, 32


def gen(seed):
    return torch.Generator().manual_seed(seed)


def stage(name, bank):
    return {
        "bpg_physical": lambda: BrightnessPeak(bank, light_resolution=32),
        "bpg_paper": lambda: BrightnessPeak(bank, light_resolution=32, lighting="paper"),
        "ing_gamma": lambda: ImagingNoise(),
        "ing_unprocess": lambda: ImagingNoise(isp="unprocess", row=True, quantize=True),
    }[name]()


STAGES = ("bpg_physical", "bpg_paper", "ing_gamma", "ing_unprocess")
CASES = [*STAGES, *(f"preset:{p}" for p in PRESETS)]


def build(case, bank=BANK):
    if case.startswith("preset:"):
        return DayToNight.preset(case.split(":")[1], seed=3, bank=bank)
    return stage(case, bank)


def aux_for(t, depth, k):
    """Depth for what re-renders (BrightnessPeak, DayToNight), nothing for ImagingNoise."""
    return {} if isinstance(t, ImagingNoise) else {"depth": depth, "intrinsics": k, "camera_height": None}


def run(t, x, aux, seed=1):
    """``(night, record)`` of one call, keyed for DayToNight, seeded otherwise."""
    if isinstance(t, DayToNight):
        return t(x, key=torch.tensor([[0, i] for i in range(x.shape[0])]), return_params=True, **aux)
    return t(x, generator=gen(seed), return_params=True, **aux)


def record_type(t):
    return DayToNightParams if isinstance(t, DayToNight) else BrightnessPeakParams if isinstance(t, BrightnessPeak) else ImagingNoiseParams


@pytest.fixture(scope="module")
def data():
    """Two day images, metric depth of a level road 1.65 m below the camera (a wall at 30 m above
    the horizon) and the camera matrix."""
    k = default_intrinsics(H, W, 2).clone()
    depth = flat_ground_depth(k, 1.65, 2, (H, W)).clamp(max=30.0)
    return torch.rand(2, 3, H, W, generator=gen(0)) * 0.6 + 0.2, depth, k


@pytest.mark.parametrize("case", CASES)
def test_replays_from_its_record_as_sampled_and_through_json(case, data):
    t = build(case)
    x, depth, k = data
    aux = aux_for(t, depth, k)
    night, params = run(t, x, aux)
    assert torch.equal(t.apply(x, params, **aux), night)
    replayed = record_type(t).from_dict(json.loads(json.dumps(params.to_dict())))
    assert torch.equal(t.apply(x, replayed, **aux), night)


@pytest.mark.parametrize("case", CASES)
def test_a_batch_equals_its_samples_one_by_one(case, data):
    t = build(case)
    x, depth, k = data
    aux = aux_for(t, depth, k)
    night, params = run(t, x, aux)
    for i in range(x.shape[0]):
        one = {key: v[i : i + 1] if isinstance(v, torch.Tensor) else v for key, v in aux.items()}
        assert torch.equal(t.apply(x[i : i + 1], params.select(i), **one), night[i : i + 1]), i


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("dtype", [torch.float64, torch.bfloat16])
def test_keeps_the_dtype_and_shape_unbatched_too(case, dtype, data):
    t = build(case)
    x, depth, k = data
    aux = aux_for(t, depth, k)
    batch = t(x.to(dtype), generator=gen(2), **aux)
    single = t(x[0].to(dtype), generator=gen(2), **{key: v[:1] if isinstance(v, torch.Tensor) else v for key, v in aux.items()})
    for out, like in ((batch, x), (single, x[0])):
        assert out.dtype == dtype and out.shape == like.shape
        assert torch.isfinite(out).all() and out.min() >= 0 and out.max() <= 1


@pytest.fixture(scope="module")
def described_bank(tmp_path_factory):
    """A bank that ``config()`` can describe (an in-memory one cannot), cached in a temporary folder."""
    from daynight_aug.flares import ProceduralBank

    with pytest.MonkeyPatch.context() as m:
        m.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield ProceduralBank(count=2, size=32)


@pytest.mark.parametrize("case", CASES)
def test_rebuilds_from_its_configuration_and_from_a_pickle(case, data, described_bank):
    from daynight_aug.flares import from_description

    t = build(case, described_bank)
    x, depth, k = data
    aux = aux_for(t, depth, k)
    if isinstance(t, DayToNight):
        rebuilt = DayToNight.from_dict(json.loads(json.dumps(t.to_dict())))
        assert rebuilt.to_dict() == t.to_dict()
    else:
        config = json.loads(json.dumps(t.config()))
        bank = {"bank": from_description(config.pop("bank"))} if "bank" in config else {}
        rebuilt = type(t)(**bank, **config)
        assert rebuilt.config() == t.config()
    assert repr(rebuilt) == repr(t)
    night, _ = run(t, x, aux)
    assert torch.equal(run(rebuilt, x, aux)[0], night)
    assert torch.equal(run(pickle.loads(pickle.dumps(t)), x, aux)[0], night)


@pytest.mark.parametrize("case", CASES)
def test_the_cpu_kernels_agree_with_the_torch_path(case, data, monkeypatch):
    t = build(case)
    x, depth, k = data
    aux = aux_for(t, depth, k)
    night, params = run(t, x, aux)
    monkeypatch.setenv(cpu.ENV_SWITCH, "0")
    assert_close(t.apply(x, params, **aux), night)


@pytest.mark.parametrize("case", CASES)
def test_never_returns_the_input_storage(case, data):
    t = build(case)
    x, depth, k = data
    aux = aux_for(t, depth, k)
    night, params = run(t, x, aux)
    for out in (night, t.apply(x, params, **aux), t.apply(x[0], params.select(0), **{key: v[:1] if isinstance(v, torch.Tensor) else v for key, v in aux.items()})):
        assert out.untyped_storage().data_ptr() != x.untyped_storage().data_ptr()


def test_a_pipeline_where_no_stage_fires_returns_a_copy():
    """The case that returned the day tensor itself: an in-place edit of the night would change
    the loss target."""
    x = torch.rand(2, 3, 8, 8, generator=gen(0))
    day = x.clone()
    d = DayToNight(BrightnessPeak(BANK), ImagingNoise(), 0.0, 0.0, seed=0)
    night, params = d(x, return_params=True)
    assert not params.bpg_fired.any() and not params.ing_fired.any()
    assert torch.equal(night, x) and night.untyped_storage().data_ptr() != x.untyped_storage().data_ptr()
    night.mul_(0.0)
    assert torch.equal(x, day)
    assert d.apply(x[0], params.select(0)).untyped_storage().data_ptr() != x.untyped_storage().data_ptr()
