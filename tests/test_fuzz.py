"""Hypothesis fuzzing of the public API, one test per input class.

For every example the call either raises ``ValueError`` / ``TypeError`` whose message names the
argument (or record field, or file) that is wrong, or returns finite values in [0, 1] with the
input's dtype and shape. Any other exception (``IndexError``, ``RuntimeError``, ``KeyError`` ...)
fails the test.

Deterministic: ``derandomize=True`` and no example database, so every run tries the same examples
(they neither flake nor pass by luck); the counts below are what ``docs/reliability.md`` reports.
Images are tiny and the light-source bank is in memory, so the file runs in seconds.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from daynight_aug import BrightnessPeak, BrightnessPeakParams, DayToNight, DayToNightParams, ImagingNoise, ImagingNoiseParams
from daynight_aug.cameras import get_camera
from daynight_aug.flares import TensorBank
from synthetic import blob_bank

# Examples per input class (docs/reliability.md lists them).
EXAMPLES = {
    "images": 80,
    "depth": 60,
    "constructors": 150,
    "adapters": 40,
    "records": 120,
    "profiles": 40,
    "banks": 60,
    "cli": 20,
}


def fuzz(input_class: str):
    """Hypothesis settings of one input class: fixed examples, derandomized, no database."""
    return settings(
        max_examples=EXAMPLES[input_class], derandomize=True, database=None, deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
    )


BPG = BrightnessPeak(blob_bank(2, 16), light_resolution=8)
ING = ImagingNoise()
PIPELINE = DayToNight(BPG, ING, 1.0, 1.0, seed=0)
BPG_PAPER = BrightnessPeak(blob_bank(2, 16), light_resolution=8, lighting="paper")
TRANSFORMS = {"bpg": BPG, "ing": ING, "pipeline": PIPELINE}


def run(transform, image, **aux):
    """One call of a core transform (the pipeline keyed, the stages with a generator)."""
    if isinstance(transform, DayToNight):
        return transform(image, key=(0, 0), **aux)
    return transform(image, generator=torch.Generator().manual_seed(0), **aux)


def outcome(call, names):
    """``call()``'s result, or None when it raised a ``ValueError``/``TypeError`` naming one of
    ``names``; any other exception, or an error that names none of them, fails."""
    try:
        result = call()
    except (ValueError, TypeError) as error:
        message = str(error)
        assert any(name in message for name in names), f"{type(error).__name__} names none of {names}: {message}"
        event(f"{type(error).__name__} naming {next(name for name in names if name in message)}")
        return None
    event("accepted")
    return result


def assert_valid_image(out, like):
    """Finite values in [0, 1] (integer images: the dtype's range), with ``like``'s dtype and shape."""
    out = torch.as_tensor(out) if isinstance(out, np.ndarray) else out
    like = torch.as_tensor(like) if isinstance(like, np.ndarray) else like
    assert out.dtype == like.dtype and out.shape == like.shape, (out.dtype, tuple(out.shape), like.dtype, tuple(like.shape))
    if out.is_floating_point():
        values = out.double()
        assert torch.isfinite(values).all(), "non-finite output"
        assert values.min() >= 0 and values.max() <= 1, (float(values.min()), float(values.max()))


# -- images -----------------------------------------------------------------------------------------

DTYPES = [torch.float32, torch.float64, torch.float16, torch.bfloat16, torch.uint8, torch.int32, torch.bool]
VALUE_KINDS = ["unit", "overshoot", "beyond", "nan", "inf", "0-255", "constant"]


@st.composite
def images(draw, dtypes=DTYPES):
    """A tiny valid image (float, (3, H, W) or (B, 3, H, W), values in [0, 1]) with, in most
    examples, one thing changed: its dtype, its shape (rank, channels, empty sides) or its values
    (resampling overshoot, beyond it, NaN, Inf, 0-255 floats, constants)."""
    change = draw(st.sampled_from(["none", "dtype", "shape", "values", "values"]))
    batch = draw(st.sampled_from([None, 1, 2]))
    h, w = draw(st.integers(1, 9)), draw(st.integers(1, 9))
    shape = (3, h, w) if batch is None else (batch, 3, h, w)
    if change == "shape":
        shape = draw(st.sampled_from([(h, w), (1, h, w), (4, h, w), (0, 3, h, w), (3, 0, w), (2, 3, h, 0), (1, 1, 3, h, w), (2, 1, h, w)]))
    dtype = draw(st.sampled_from(dtypes)) if change == "dtype" else draw(st.sampled_from([d for d in dtypes if d.is_floating_point] or dtypes))
    kind = draw(st.sampled_from(VALUE_KINDS)) if change == "values" else draw(st.sampled_from(["unit", "constant"]))
    g = torch.Generator().manual_seed(draw(st.integers(0, 2**16)))
    x = torch.rand(shape, generator=g, dtype=torch.float64)
    if kind == "overshoot":  # resampling overshoot: within the tolerance, clamped
        x = x * draw(st.floats(1.0, 1.8)) - draw(st.floats(0.0, 0.4))
    elif kind == "beyond":
        x = x + draw(st.sampled_from([-2.0, 1.6, 1e6]))
    elif kind in ("nan", "inf") and x.numel():
        x.view(-1)[draw(st.integers(0, x.numel() - 1))] = math.nan if kind == "nan" else draw(st.sampled_from([math.inf, -math.inf]))
    elif kind == "0-255":
        x = x * 255
    elif kind == "constant":
        x = torch.full(shape, draw(st.sampled_from([0.0, 1.0])), dtype=torch.float64)
    if dtype == torch.bool:
        return x > 0.5
    if not dtype.is_floating_point:
        return (x.nan_to_num(0, 0, 0).clamp(0, 1) * torch.iinfo(dtype).max).to(dtype)
    return x.to(dtype)


@fuzz("images")
@given(image=images(), stage=st.sampled_from(sorted(TRANSFORMS)))
def test_fuzz_images(image, stage):
    out = outcome(lambda: run(TRANSFORMS[stage], image), ["image"])
    if out is not None:
        assert_valid_image(out, image)


# -- depth and intrinsics -------------------------------------------------------------------------

def _depth(draw, batch, h, w):
    layout = draw(st.sampled_from(["b1hw", "b1hw", "bhw", "hw", "wrong", "list"]))
    shape = {"b1hw": (batch, 1, h, w), "bhw": (batch, h, w), "hw": (h, w), "wrong": (batch, 2, h, w + 1), "list": None}[layout]
    if shape is None:
        return [[12.0] * w] * h
    kind = draw(st.sampled_from(["metric", "zeros", "some_invalid", "negative", "huge", "tiny", "int"]))
    g = torch.Generator().manual_seed(draw(st.integers(0, 2**16)))
    d = 1 + 30 * torch.rand(shape, generator=g)
    if kind == "zeros":
        d = torch.zeros(shape)
    elif kind == "some_invalid" and d.numel():
        d.view(-1)[:: max(1, d.numel() // 3)] = draw(st.sampled_from([0.0, math.nan, math.inf]))
    elif kind == "negative":
        d = -d
    elif kind == "huge":
        d = d * 1e30
    elif kind == "tiny":
        d = d * 1e-30
    elif kind == "int":
        d = d.to(torch.int64)
    return d.to(draw(st.sampled_from([torch.float32, torch.float64]))) if d.is_floating_point() else d


def _intrinsics(draw, batch, h, w):
    shape = draw(st.sampled_from([(3, 3), (3, 3), (batch, 3, 3), (2, 3), (4, 4), (3,)]))
    k = torch.zeros(shape)
    if shape[-2:] == (3, 3):
        f = draw(st.sampled_from([1.0 * w, 0.5, 1e4, 0.0, -5.0, math.nan, math.inf]))
        k[..., 0, 0] = k[..., 1, 1] = f
        k[..., 0, 2], k[..., 1, 2] = draw(st.sampled_from([(w / 2, h / 2), (-1e3, 1e3), (math.nan, 0.0)]))
        k[..., 2, 2] = draw(st.sampled_from([1.0, 1.0, 0.0]))
    return k


@fuzz("depth")
@given(data=st.data(), lighting=st.sampled_from(["physical", "paper"]))
def test_fuzz_depth_and_intrinsics(data, lighting):
    draw = data.draw
    batch, h, w = draw(st.integers(1, 2)), draw(st.integers(2, 8)), draw(st.integers(2, 8))
    image = torch.rand(batch, 3, h, w, generator=torch.Generator().manual_seed(1))
    aux = {
        "depth": 1 + 30 * torch.rand(batch, 1, h, w, generator=torch.Generator().manual_seed(2)),
        "intrinsics": torch.tensor([[float(w), 0.0, w / 2], [0.0, float(w), h / 2], [0.0, 0.0, 1.0]]),
        "camera_height": draw(st.sampled_from([1.65, None])),
        "flat_ground": draw(st.booleans()),
    }
    change = draw(st.sampled_from(["none", "depth", "depth", "intrinsics", "intrinsics", "camera_height"]))
    if change == "depth":
        aux["depth"] = _depth(draw, batch, h, w)
    elif change == "intrinsics":
        aux["intrinsics"] = _intrinsics(draw, batch, h, w)
    elif change == "camera_height":
        aux["camera_height"] = draw(st.sampled_from([0.0, -1.0, math.nan, math.inf, "1.65", [1.65] * batch, torch.tensor(2.0), 1e-6, 1e6]))
    bpg = BPG if lighting == "physical" else BPG_PAPER
    out = outcome(lambda: run(bpg, image, **aux), ["depth", "intrinsics", "camera_height"])
    if out is not None:
        assert_valid_image(out, image)


# -- constructor arguments ------------------------------------------------------------------------

BAD_VALUES = [
    None, math.nan, math.inf, -math.inf, -1, 0, 0.0, 1e-30, 1e30, 2**70, True, "1", "12", "x", [], [1.0], (1.0,),
    (2.0, 1.0), (0.0, 1.0), (math.nan, 1.0), (1.0, math.inf), (-1.0, 1.0), (0.5, 0.5), (1.0, 2.0, 3.0), {"a": 1},
    np.float32(0.5), np.int64(3), torch.tensor(0.5), torch.tensor([1.0, 2.0]), 0.5, 1.0, 2, 8, 24, 64,
    # the outside audit's (issue 19): bytes, sets, bool pairs, finite but huge, option arrays
    b"12", {1.0, 2.0}, (True, True), (1.0, 1e300), 1e300, np.array(["P", "N"]), np.array(["cct"]),
]
ING_ARGS = ["gain_range", "ratio_range", "cameras", "noise", "row", "quantize", "bit_depth", "isp", "exact_poisson_below", "rng_device"]
BPG_ARGS = [
    "bank", "scale_range", "intensity_range", "darken_range", "gamma_range", "brightness_range", "contrast_range",
    "saturation_range", "blur_range", "colour", "cct_probability", "light_resolution", "lighting", "placement",
    "depth_fraction_range", "street_lamp_height", "headlight_height", "max_light_depth", "min_light_depth",
    "light_intensity_range", "min_light_distance", "specular_f0", "rolloff", "k_d", "k_s", "shininess", "normals",
    "reflection_gain", "background_darken_range", "far_depth", "exposure_target_range", "on_scale_failure", "shading_scale",
]
PIPELINE_ARGS = ["bpg", "ing", "bpg_probability", "ing_probability", "seed"]
STRING_VALUES = ["P", "N", "TL", "P+N", "gamma", "unprocess", "cct", "image", "paper", "height", "exact", "raise", "cpu", "SonyA7S2"]


def _build(which: str, arg: str, value):
    if which == "ing":
        return ImagingNoise(**{arg: value})
    if which == "bpg":
        kwargs = {"light_resolution": 8, arg: value}
        if arg != "bank":
            kwargs.setdefault("bank", blob_bank(2, 16))
        return BrightnessPeak(**kwargs)
    kwargs = {"bpg": BPG, "ing": ING, arg: value}
    return DayToNight(**kwargs)


@fuzz("constructors")
@given(
    target=st.sampled_from([("ing", a) for a in ING_ARGS] + [("bpg", a) for a in BPG_ARGS] + [("pipeline", a) for a in PIPELINE_ARGS]),
    value=st.sampled_from(BAD_VALUES + STRING_VALUES),
)
def test_fuzz_constructor_arguments(target, value):
    which, arg = target
    if which == "bpg" and arg == "bank" and value is None:
        return  # the default procedural bank renders onto disk; test_flares.py covers it
    built = outcome(lambda: _build(which, arg, value), [arg])
    if built is None:
        return
    image = torch.rand(1, 3, 6, 8, generator=torch.Generator().manual_seed(2))
    depth = {"depth": torch.full((1, 1, 6, 8), 10.0), "intrinsics": torch.tensor([[8.0, 0, 4], [0, 8.0, 3], [0, 0, 1]])}
    out = outcome(lambda: run(built, image, **({} if which == "ing" else depth)), [arg])
    if out is not None:
        assert_valid_image(out, image)


# -- the adapters ---------------------------------------------------------------------------------

ADAPTER_VALUES = [None, 0.0, 0.5, 1.0, 2.0, -1.0, math.nan, "x", [[8.0, 0, 4], [0, 8.0, 3], [0, 0, 1]], [[1.0, 2.0]], np.eye(4), True, 1.65]


@fuzz("adapters")
@given(
    library=st.sampled_from(["albumentations", "torchvision"]),
    arg=st.sampled_from(["p", "intrinsics", "camera_height", "flat_ground", "pipeline", "generator", "depth_key", "bpg_probability", "seed"]),
    value=st.sampled_from(ADAPTER_VALUES),
    image=images(dtypes=[torch.uint8, torch.float32, torch.float64, torch.int32, torch.int16]),
)
def test_fuzz_adapters(library, arg, value, image):
    if library == "albumentations":
        from daynight_aug.integrations import albumentations as adapter
    else:
        from daynight_aug.integrations import torchvision as adapter
    if library == "albumentations" and arg == "generator" or library == "torchvision" and arg in ("p", "depth_key"):
        return  # not an argument of that adapter
    kwargs = {arg: value} if arg in ("bpg_probability", "seed") else {"pipeline": PIPELINE, arg: value}
    if arg in ("bpg_probability", "seed"):
        kwargs.update(bpg=BPG, ing=ING)
    transform = outcome(lambda: adapter.DayToNight(**kwargs), [arg, "pipeline"])
    if transform is None:
        return
    if library == "albumentations":
        array = image.numpy() if image.ndim != 3 else image.permute(1, 2, 0).numpy()  # HWC
        out = outcome(lambda: transform(image=array)["image"], ["image", "intrinsics", "camera_height"])
        if out is not None:
            assert_valid_image(out, array)
    else:
        out = outcome(lambda: transform(image), ["image", "intrinsics", "camera_height"])
        if out is not None:
            assert_valid_image(out, image)


# -- records --------------------------------------------------------------------------------------

RECORD_VALUES = [math.nan, math.inf, -math.inf, -1, 0, 0.5, 1e30, -(2**63) - 1, 2**63, 2**64, "1", None, True, [], [[]], {}]


def _records():
    g = torch.Generator().manual_seed(3)
    return {
        "ing": (ING, ImagingNoiseParams, ING.sample_params(2, g).to_dict()),
        "bpg": (BPG, BrightnessPeakParams, BPG.sample_params(2, g).to_dict()),
        "pipeline": (PIPELINE, DayToNightParams, PIPELINE.sample_params(2, g).to_dict()),
        "unprocess": (ImagingNoise(isp="unprocess"), ImagingNoiseParams, ImagingNoise(isp="unprocess").sample_params(2, g).to_dict()),
    }


RECORDS = _records()


def _leaf_paths(record, prefix=()):
    """Every (path, value) of a record dict, nested records included (the meta keys too)."""
    for key, value in record.items():
        if isinstance(value, dict) and key != "dtypes":
            yield from _leaf_paths(value, prefix + (key,))
        else:
            yield prefix + (key,), value


@st.composite
def mutated_records(draw):
    which = draw(st.sampled_from(sorted(RECORDS)))
    transform, cls, record = RECORDS[which]
    record = json.loads(json.dumps(record))
    paths = sorted(_leaf_paths(record), key=str)
    path, value = draw(st.sampled_from(paths))
    parent = record
    for key in path[:-1]:
        parent = parent[key]
    how = draw(st.sampled_from(["element", "element", "whole", "drop", "shorten", "extra_field", "dtype"]))
    if how == "element" and isinstance(value, list) and value:
        row = value
        while isinstance(row[0], list) and row[0]:
            row = row[draw(st.integers(0, len(row) - 1))]
        row[draw(st.integers(0, len(row) - 1))] = draw(st.sampled_from(RECORD_VALUES))
    elif how == "whole":
        parent[path[-1]] = draw(st.sampled_from(RECORD_VALUES))
    elif how == "drop":
        del parent[path[-1]]
    elif how == "shorten" and isinstance(value, list) and value:
        parent[path[-1]] = value[:-1]
    elif how == "extra_field":
        parent["surprise"] = 1
    elif how == "dtype":
        parent.setdefault("dtypes", {})[path[-1]] = draw(st.sampled_from(["float64", "int8", "bool", "complex64", "nonsense", 3]))
    return which, transform, cls, record, path


@fuzz("records")
@given(mutated=mutated_records(), through_json=st.booleans())
def test_fuzz_records(mutated, through_json):
    which, transform, cls, record, path = mutated
    if through_json:
        record = json.loads(json.dumps(record))
    names = [key for key in path if key not in ("format", "dtypes")] + ["format", "dtypes", "surprise", "batch size", "params"]
    params = outcome(lambda: cls.from_dict(record), names)
    if params is None:
        return
    image = torch.rand(params.batch_size, 3, 6, 8, generator=torch.Generator().manual_seed(4))
    out = outcome(lambda: transform.apply(image, params), names)
    if out is not None:
        assert_valid_image(out, image)


# -- camera profiles ------------------------------------------------------------------------------

def _toml(data: dict) -> str:
    """A camera-profile dict as TOML (scalars and arrays first, then one table per fit)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if v is None:
            return '""'
        return repr(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += [f"[{k}]"] + [f"{kk} = {value(vv)}" for kk, vv in v.items() if not isinstance(vv, dict)]
    return "\n".join(lines) + "\n"


PROFILE_VALUES = [math.nan, math.inf, -50.0, -1.0, 0.0, 1e-9, 0.2, 1.0, 14, 25, 1e6, "x", True, [], [1.0], [0.5, 0.1], None]


@fuzz("profiles")
@given(data=st.data(), suffix=st.sampled_from([".json", ".toml"]))
def test_fuzz_camera_profiles(data, suffix):
    draw = data.draw
    profile = get_camera("SonyA7S2").to_dict()
    fields = sorted(profile) + ["gaussian_read.slope", "tukey_read.bias", "row.sigma", "unknown_field"]
    field = draw(st.sampled_from(fields))
    how = draw(st.sampled_from(["none", "value", "value", "scale", "drop", "truncate_text"]))
    top, _, sub = field.partition(".")
    holder = profile[top] if sub else profile
    key = sub or top
    if how == "drop" and key in holder:
        del holder[key]
    elif how == "scale" and isinstance(holder.get(key), (int, float)) and not isinstance(holder.get(key), bool):
        holder[key] = holder[key] * draw(st.sampled_from([-1.0, 0.5, 2.0, 100.0]))
    elif how == "value":
        holder[key] = draw(st.sampled_from(PROFILE_VALUES))
    text = json.dumps(profile) if suffix == ".json" else _toml(profile)
    if how == "truncate_text":
        text = text[: draw(st.integers(0, len(text) - 1))]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"camera{suffix}"
        path.write_text(text)
        ing = outcome(lambda: ImagingNoise(cameras=[str(path)]), [path.name, "cameras"])
    if ing is None:
        return
    image = torch.rand(1, 3, 6, 8, generator=torch.Generator().manual_seed(5))
    assert_valid_image(run(ing, image), image)


# -- light-source banks ---------------------------------------------------------------------------

class _ListBank:
    """A duck-typed bank whose items are whatever it was given (bad items included)."""

    def __init__(self, items):
        self.items = items

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


@st.composite
def banks(draw):
    kind = draw(st.sampled_from(["tensor", "list", "duck"]))
    n, s = draw(st.integers(0, 3)), draw(st.sampled_from([0, 1, 4, 16]))
    shape = draw(st.sampled_from([(n, 3, s, s), (n, 3, s, s), (n, 1, s, s), (n, 3, s, s + 1), (n, 3, s)]))
    dtype = draw(st.sampled_from([torch.float32, torch.float32, torch.float16, torch.float64, torch.uint8]))
    g = torch.Generator().manual_seed(draw(st.integers(0, 2**16)))
    x = torch.rand(shape, generator=g, dtype=torch.float64)
    value = draw(st.sampled_from(["unit", "zeros", "bright", "huge", "negative", "nan", "inf"]))
    if value == "zeros":
        x = torch.zeros(shape, dtype=torch.float64)
    elif value == "bright":
        x = x * 50
    elif value == "huge":
        x = x * 1e30
    elif value == "negative":
        x = x - 0.5
    elif value in ("nan", "inf") and x.numel():
        x.view(-1)[draw(st.integers(0, x.numel() - 1))] = math.nan if value == "nan" else math.inf
    x = x.clamp(0, 255).to(dtype) if dtype == torch.uint8 else x.to(dtype)
    if kind == "tensor":
        return lambda: TensorBank(x)
    items = list(x) + draw(st.sampled_from([[], [None], ["item"], [np.ones((3, 4, 4))]]))
    return (lambda: TensorBank(items)) if kind == "list" else (lambda: _ListBank(items))


@fuzz("banks")
@given(make_bank=banks(), lighting=st.sampled_from(["physical", "paper"]))
def test_fuzz_banks(make_bank, lighting):
    bpg = outcome(lambda: BrightnessPeak(make_bank(), light_resolution=8, lighting=lighting), ["bank", "images"])
    if bpg is None:
        return
    image = torch.rand(2, 3, 6, 8, generator=torch.Generator().manual_seed(6))
    out = outcome(lambda: run(bpg, image), ["bank"])
    if out is not None:
        assert_valid_image(out, image)


# -- the command line -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cli_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def _write_inputs(folder: Path, draw) -> None:
    """A few tiny images (and a broken one) under ``folder``, some nested."""
    import cv2

    (folder / "sub").mkdir(parents=True)
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    for name in draw(st.lists(st.sampled_from(["a.png", "sub/b.jpg", "c.tif", "sub/d.bmp", "e.png"]), max_size=3, unique=True)):
        kind = draw(st.sampled_from(["rgb8", "grey8", "rgb16", "rgba8"]))
        if name.endswith((".jpg", ".bmp")) and kind in ("rgb16", "rgba8"):
            kind = "rgb8"
        shape = {"rgb8": (6, 8, 3), "grey8": (6, 8), "rgb16": (6, 8, 3), "rgba8": (6, 8, 4)}[kind]
        dtype = np.uint16 if kind == "rgb16" else np.uint8
        cv2.imwrite(str(folder / name), rng.integers(0, np.iinfo(dtype).max, shape, dtype=dtype))
    if draw(st.booleans()):
        (folder / "broken.png").write_bytes(b"not an image")


@fuzz("cli")
@given(data=st.data())
def test_fuzz_cli(data, cli_cache, capsys):
    from daynight_aug.cli import main

    draw = data.draw
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        _write_inputs(root / "in", draw)
        intrinsics = root / "k.json"
        intrinsics.write_text('{"fx": 8, "fy": 8, "cx": 4, "cy": 3}')
        src, out = root / "in", root / "out"
        options = {"preset": ["--preset", "ing_only"], "seed": [], "workers": [], "depth": []}
        change = draw(st.sampled_from(["none", "none", "output", "input", "preset", "seed", "workers", "depth", "depth"]))
        if change == "output":
            out = draw(st.sampled_from([root / "in" / "out", root / "in", root / "missing" / "deep"]))
        elif change == "input":
            src = root / "nothing"
        elif change == "preset":
            options["preset"] = draw(st.sampled_from([["--preset", "bpg_only"], ["--preset", "paper"], ["--preset", "nope"]]))
        elif change == "seed":
            options["seed"] = ["--seed", draw(st.sampled_from(["3", "-1", str(2**64 - 1), str(2**70), "1.5"]))]
        elif change == "workers":
            options["workers"] = ["--workers", draw(st.sampled_from(["2", "-2", "x"]))]
        elif change == "depth":
            intrinsics.write_text(draw(st.sampled_from(['{"fx": 8, "fy": 8, "cx": 4, "cy": 3}', "[[1, 0], [0, 1]]", "{", '{"fx": 0, "fy": 8, "cx": 4, "cy": 3}'])))
            options["depth"] = draw(st.sampled_from([
                ["--depth-dir", str(root / "in"), "--intrinsics", str(intrinsics)], ["--intrinsics", str(intrinsics)],
                ["--depth-dir", str(root / "in"), "--intrinsics", str(intrinsics), "--camera-height", "nan"],
            ]))
        argv = ["render", str(src), str(out), "--no-progress", "--bank-count", "1", "--bank-size", "16", *sum(options.values(), [])]
        before = {p: p.read_bytes() for p in (root / "in").rglob("*") if p.is_file()}
        os.environ["DAYNIGHT_AUG_CACHE"] = str(cli_cache)
        try:
            code = main(argv)
        except SystemExit as exit_:  # argparse: usage errors exit with status 2
            code = exit_.code
        finally:
            del os.environ["DAYNIGHT_AUG_CACHE"]
        err = capsys.readouterr().err
        event(f"exit status {code}")
        assert code in (0, 2), (argv, code, err)
        assert "Traceback" not in err
        if code == 2:  # a usage error, or nothing could be rendered: said on stderr
            assert "daynight-aug" in err, (argv, err)
        after = {p: p.read_bytes() for p in (root / "in").rglob("*") if p.is_file()}
        assert after == before, "render changed or added files in its input folder"
        if code == 0:
            import cv2

            for path, content in before.items():
                night = out / path.relative_to(root / "in")
                if cv2.imread(str(path), cv2.IMREAD_UNCHANGED) is not None:
                    day, result = cv2.imread(str(path), cv2.IMREAD_UNCHANGED), cv2.imread(str(night), cv2.IMREAD_UNCHANGED)
                    assert result is not None and result.shape == day.shape and result.dtype == day.dtype, night


# -- what the fuzzer found (each failed before its fix) ---------------------------------------------

@pytest.mark.parametrize(
    "build, error, message",
    [
        (lambda: DayToNight(bpg=math.nan, ing=ING), TypeError, "bpg: expected a daynight_aug.BrightnessPeak"),
        (lambda: DayToNight(bpg=BPG, ing=BPG), TypeError, "ing: expected a daynight_aug.ImagingNoise"),
        (lambda: BrightnessPeak(blob_bank(), shading_scale=None), TypeError, "shading_scale: expected a number"),
        (lambda: BrightnessPeak(blob_bank(), shading_scale=torch.tensor([1.0, 2.0])), TypeError, "shading_scale"),
        (lambda: BrightnessPeak(blob_bank(), rolloff="False"), TypeError, "rolloff: expected a bool"),
        (lambda: ImagingNoise(row=torch.tensor([1.0, 2.0])), TypeError, "row: expected a bool"),
        (lambda: ImagingNoise(quantize="no"), TypeError, "quantize: expected a bool"),
        (lambda: ImagingNoise(rng_device=-1), TypeError, "rng_device: expected None or a device name"),
        (lambda: ImagingNoise(rng_device=2**70), TypeError, "rng_device"),
        (lambda: ImagingNoise(rng_device="gpu0"), ValueError, "rng_device: expected a device name"),
        (lambda: ImagingNoise(cameras=[math.nan]), TypeError, r"cameras\[0\]: camera: expected a NoiseProfile"),
        (lambda: ImagingNoise(cameras=["SonyA7S2", "Sony"]), ValueError, r"cameras\[1\]: camera: unknown camera 'Sony'"),
    ],
)
def test_constructor_arguments_found_by_the_fuzzer(build, error, message):
    with pytest.raises(error, match=message):
        build()


def test_flags_and_devices_that_are_valid_still_work():
    assert ImagingNoise(row=np.bool_(True)).row is True
    with pytest.warns(DeprecationWarning, match="rng_device"):  # a valid device is accepted, then ignored
        ImagingNoise(rng_device=torch.device("cpu"))
    assert BrightnessPeak(blob_bank(), rolloff=False, shading_scale=1).shading_scale == 1.0


@pytest.mark.parametrize("item, error, message", [
    (None, TypeError, r"bank\[0\]: expected a torch.Tensor"),
    (torch.full((3, 4, 4), math.nan), ValueError, r"bank\[0\]: expected finite values"),
    (-torch.ones(3, 4, 4), ValueError, r"bank\[0\]: expected linear light >= 0"),
    (torch.ones(3, 4, 4, dtype=torch.uint8), TypeError, r"bank\[0\]: expected a floating-point tensor"),
])
def test_bad_items_of_a_duck_typed_bank_are_named(item, error, message):
    bpg = BrightnessPeak(_ListBank([item]), light_resolution=8)
    with pytest.raises(error, match=message):
        bpg(torch.rand(1, 3, 6, 8), generator=torch.Generator().manual_seed(0))


@pytest.mark.parametrize("library", ["albumentations", "torchvision"])
@pytest.mark.parametrize("kwargs, error, message", [
    ({"camera_height": "x"}, TypeError, "camera_height: expected a number"),
    ({"camera_height": [1.0, 2.0]}, TypeError, "camera_height: expected a number"),
    ({"camera_height": math.nan}, ValueError, "camera_height: expected finite values"),
    ({"flat_ground": np.eye(3)}, TypeError, "flat_ground: expected a bool"),
    ({"flat_ground": "False"}, TypeError, "flat_ground: expected a bool"),
    ({"intrinsics": "x"}, TypeError, "intrinsics: expected a camera matrix of numbers"),
])
def test_adapter_options_found_by_the_fuzzer(library, kwargs, error, message):
    pytest.importorskip(library)
    from importlib import import_module

    adapter = import_module(f"daynight_aug.integrations.{library}")
    with pytest.raises(error, match=message):
        adapter.DayToNight(PIPELINE, **kwargs)


def test_torchvision_adapter_names_the_image_for_an_empty_batch():
    pytest.importorskip("torchvision")
    from daynight_aug.integrations.torchvision import DayToNight as TorchvisionDayToNight

    with pytest.raises(ValueError, match=r"image: expected a batch of at least one image, got shape \(0, 3, 4, 4\)"):
        TorchvisionDayToNight(PIPELINE)(torch.zeros(0, 3, 4, 4))


# -- what the outside audit found (issue 19; each failed before its fix) ------------------------------

def _bpg(**kwargs):
    return BrightnessPeak(blob_bank(2, 16), light_resolution=8, **kwargs)


@pytest.mark.parametrize(
    "build, error, message",
    [
        # check_range read any iterable of float()-able things: bytes, strings, bools, sets, dict keys
        (lambda: ImagingNoise(gain_range=b"12"), TypeError, r"gain_range: expected a \(min, max\) pair of numbers, got bytes"),
        (lambda: _bpg(scale_range="12"), TypeError, r"scale_range: expected a \(min, max\) pair of numbers, got str"),
        (lambda: _bpg(scale_range=(True, True)), TypeError, r"scale_range\[0\]: expected a real number, got bool"),
        (lambda: _bpg(darken_range={0.5, 0.9}), TypeError, "darken_range: expected a .* got a set"),
        (lambda: _bpg(contrast_range={0.8: "a", 1.2: "b"}), TypeError, "contrast_range: expected a .* got a dict"),
        (lambda: ImagingNoise(ratio_range=np.array([True, False])), TypeError, r"ratio_range\[0\]: expected a real number, got bool"),
        # finite but huge: passed construction, then failed in float32 sampling with torch's message
        (lambda: ImagingNoise(ratio_range=(1, 1e300)), ValueError, r"ratio_range: expected magnitudes up to 2\*\*127"),
        (lambda: _bpg(intensity_range=(1, 1e300)), ValueError, "intensity_range: expected magnitudes"),
        (lambda: _bpg(gamma_range=(1, 1e300)), ValueError, "gamma_range: expected magnitudes"),
        (lambda: _bpg(light_intensity_range=(1, 1e39)), ValueError, "light_intensity_range: expected magnitudes"),
        (lambda: _bpg(blur_range=(0.1, 1e300)), ValueError, r"blur_range: expected min and max in \(0, 512\]"),
        (lambda: _bpg(intensity_range=(1, 1e6)), ValueError, "intensity_range: expected at most 1024 lights per image"),
        (lambda: _bpg(min_light_depth=1e300), ValueError, "min_light_depth: expected magnitudes"),
        (lambda: _bpg(max_light_depth=1e300), ValueError, "max_light_depth: expected magnitudes"),
        # string options given numpy arrays: numpy's ambiguity error, or accepted and failing at every call
        (lambda: ImagingNoise(noise=np.array(["P", "N"])), TypeError, "noise: expected one of .* got ndarray"),
        (lambda: _bpg(colour=np.array(["cct"])), TypeError, "colour: expected one of .* got ndarray"),
        (lambda: _bpg(lighting=np.array(["paper"])), TypeError, "lighting: expected one of .* got ndarray"),
        (lambda: _bpg(placement=np.array(["paper"])), TypeError, "placement: expected one of .* got ndarray"),
    ],
)
def test_constructor_arguments_found_by_the_audit(build, error, message):
    with pytest.raises(error, match=message):
        build()


def test_ranges_still_take_numpy_and_tensor_pairs():
    assert ImagingNoise(gain_range=np.array([0.2, 0.5]), ratio_range=torch.tensor([10.0, 20.0])).ratio_range == (10.0, 20.0)
    assert _bpg(scale_range=[np.float32(0.5), 1]).scale_range == (0.5, 1.0)


@pytest.mark.parametrize("field, value, error, message", [
    ("ratio", "x", TypeError, "ImagingNoiseParams.ratio: expected a torch.Tensor, got str"),
    ("gain", [0.5, "x"], TypeError, "ImagingNoiseParams.gain: expected a torch.Tensor, got list"),
    ("ratio", torch.full((2, 2), 100.0), ValueError, r"params.ratio: expected shape \(B\) with B = 2"),
    ("noise_seed", torch.tensor([1.0, 2.0]), ValueError, "params.noise_seed: expected an int64 tensor, got torch.float32"),
    ("tukey_lambda", torch.zeros(3), ValueError, "ImagingNoiseParams: expected every field to have the same batch size"),
])
def test_a_malformed_record_is_refused_before_the_kernel_runs(field, value, error, message):
    """A record with a field replaced gave ``RuntimeError: The size of tensor a...`` and made the
    fused noise kernel fail, which switched the fast path off for the rest of the process."""
    from daynight_aug.functional import cpu

    x = torch.rand(2, 3, 6, 8, generator=torch.Generator().manual_seed(0))
    night, params = ING(x, generator=torch.Generator().manual_seed(1), return_params=True)
    failures = cpu.failures()
    with pytest.raises(error, match=message):
        ING.apply(x, dataclasses.replace(params, **{field: value}))
    assert cpu.failures() == failures  # refused before any kernel ran
    assert torch.equal(ING.apply(x, params), night)


def test_a_shortened_unprocessing_matrix_names_its_field():
    record = ImagingNoise(isp="unprocess").sample_params(2, torch.Generator().manual_seed(0)).to_dict()
    record["isp"]["rgb_to_cam"] = [m[:2] for m in record["isp"]["rgb_to_cam"]]
    with pytest.raises(ValueError, match=r"ImagingNoiseParams.isp.rgb_to_cam: expected shape \(B, 3, 3\)"):
        ImagingNoiseParams.from_dict(record)
    record = PIPELINE.sample_params(2, torch.Generator().manual_seed(0)).to_dict()
    record["bpg"]["light_xy"] = [[xy[:1] for xy in row] for row in record["bpg"]["light_xy"]]  # (B, N, 1)
    with pytest.raises(ValueError, match=r"params.bpg.light_xy: expected shape \(B, N, 2\) with B = 2"):
        PIPELINE.apply(torch.rand(2, 3, 6, 8), DayToNightParams.from_dict(record))


def test_albumentations_adapter_names_a_zero_sized_image_and_a_key_that_is_not_a_string():
    pytest.importorskip("albumentations")
    from daynight_aug.integrations.albumentations import DayToNight as AlbumentationsDayToNight

    with pytest.raises(TypeError, match="depth_key: expected a str"):
        AlbumentationsDayToNight(PIPELINE, depth_key=None)
    with pytest.raises(ValueError, match="intrinsics_key: expected a non-empty key"):
        AlbumentationsDayToNight(PIPELINE, intrinsics_key="")
    with pytest.raises(ValueError, match=r"image: expected a non-empty image, got shape \(0, 8, 3\)"):
        AlbumentationsDayToNight(PIPELINE)(image=np.zeros((0, 8, 3), np.uint8))
