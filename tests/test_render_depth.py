"""``daynight-aug render`` with depth (issue 18 item 5): a depth model, intrinsics per image size
or per image, the images that had depth but got no reflections, and the default pipeline."""

import json

import numpy as np
import pytest
import torch

from daynight_aug import BrightnessPeak, DayToNight
from daynight_aug.cli import main
from daynight_aug.flares import ProceduralBank
from daynight_aug.io import save_image
from daynight_aug.render import read_params, render_folder, rerender, summarise
from daynight_aug.render.summary import NO_GROUND, NO_LIGHTS, NOT_FIRED, no_reflection_reason
from test_render import SMALL_BANK, H, W, _private_cache, cache_dir, day_image, pipeline, read_rgb, road  # noqa: F401 (fixtures)

SMALL = (H // 2, W // 2)


def road_depth(image):
    """A depth model for the tests: the up-to-scale road of ``test_render.road`` for any image of
    the tests' size, as ``(1, H, W)``."""
    assert image.shape == (3, H, W) and image.dtype == torch.float32
    return torch.from_numpy(road()[0] * 0.4)[None]


def wrong_shape_depth(image):
    return torch.ones(2, 3)


def folder(root, sizes):
    """Images ``{name: (H, W)}`` under ``root``."""
    for i, (name, (h, w)) in enumerate(sizes.items()):
        save_image(root / name, day_image(i)[:h, :w])
    return root


def files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*.png"))}


def test_a_depth_model_gives_the_same_nights_as_its_depth_maps_in_every_worker(tmp_path):
    src = folder(tmp_path / "in", {"a.png": (H, W), "b.png": (H, W)})
    (tmp_path / "depth").mkdir()
    for name in ("a", "b"):
        np.save(tmp_path / "depth" / f"{name}.npy", road()[0] * 0.4)
    k = road()[1].tolist()
    maps = render_folder(src, tmp_path / "maps", pipeline("bpg_only"), depth_dir=tmp_path / "depth", intrinsics=k, progress=False)
    (tmp_path / "k.json").write_text(json.dumps(k))
    argv = ["render", str(src), str(tmp_path / "model"), "--preset", "bpg_only", "--seed", "3", *SMALL_BANK, "--no-progress"]
    assert main([*argv, "--depth-model", "test_render_depth:road_depth", "--intrinsics", str(tmp_path / "k.json"), "--workers", "2"]) == 0
    assert maps.rendered == 2 and not maps.no_reflections
    assert files(tmp_path / "model") == files(tmp_path / "maps")  # the model's depth, used as a map's
    recorded = read_params(tmp_path / "model")
    assert {r["depth"] for r in recorded.values()} == {None} and {r["depth_model"] for r in recorded.values()} == {"test_render_depth:road_depth"}
    assert np.array_equal(rerender(tmp_path / "model", "a.png"), read_rgb(tmp_path / "model" / "a.png"))  # the model runs again
    plain = render_folder(src, tmp_path / "plain", pipeline("bpg_only"), progress=False)
    assert plain.rendered == 2 and files(tmp_path / "plain") != files(tmp_path / "maps")  # the depth adds reflections


def test_a_depth_model_that_returns_another_shape_fails_the_image_and_a_bad_name_is_a_usage_error(tmp_path, capsys):
    src = folder(tmp_path / "in", {"a.png": (H, W)})
    k = road()[1].tolist()
    summary = render_folder(src, tmp_path / "out", pipeline("bpg_only"), intrinsics=k, depth_model=wrong_shape_depth, progress=False, log=open(tmp_path / "log", "w"))
    assert summary.rendered == 0 and summary.failed == [("a.png", f"ValueError: depth_model: test_render_depth:wrong_shape_depth returned shape (2, 3) for a {W}x{H} px image, expected (1, {H}, {W}) or ({H}, {W})")]
    (tmp_path / "k.json").write_text(json.dumps(k))
    argv = ["render", str(src), str(tmp_path / "cli"), "--intrinsics", str(tmp_path / "k.json"), "--no-progress", "--bank-count", "1000"]
    assert main([*argv, "--depth-model", "test_render_depth:no_such_model"]) == 2  # before rendering a bank
    assert "--depth-model: 'test_render_depth' has no 'no_such_model'" in capsys.readouterr().err
    assert main([*argv[:3], "--depth-model", "test_render_depth:road_depth"]) == 2
    assert "--depth-model needs --intrinsics FILE" in capsys.readouterr().err
    with pytest.raises(ValueError, match="depth_model: expected 'module:function' or a callable importable by that name"):
        render_folder(src, tmp_path / "x", pipeline("bpg_only"), intrinsics=k, depth_model=lambda image: image[:1])
    assert not (tmp_path / "cli").exists() and not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    "intrinsics",
    [
        [["500", 0, 320], [0, 500, 240], [0, 0, 1]],
        {"fx": "500", "fy": 500, "cx": 320, "cy": 240},
        {"fx": 500, "fy": 500, "cx": 320, "cy": 240, "width": "640", "height": 480},
        {"images": {"a.png": [[500, 0, 320], [0, True, 240], [0, 0, 1]]}},
    ],
)
def test_intrinsics_with_strings_or_bools_for_numbers_are_a_usage_error(tmp_path, capsys, intrinsics):
    src = folder(tmp_path / "in", {"a.png": (H, W)})
    (tmp_path / "depth").mkdir()
    np.save(tmp_path / "depth" / "a.npy", road()[0])
    (tmp_path / "k.json").write_text(json.dumps(intrinsics))
    argv = ["render", str(src), str(tmp_path / "out"), "--depth-dir", str(tmp_path / "depth"), "--intrinsics", str(tmp_path / "k.json")]
    assert main([*argv, "--preset", "ing_only", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"daynight-aug: error: --intrinsics ({tmp_path / 'k.json'})" in err and "Traceback" not in err
    assert "expected a 3x3 matrix of numbers" in err or "width: expected an int, got str '640'" in err
    assert not (tmp_path / "out").exists()


def test_an_image_of_another_size_than_the_first_is_refused_without_a_size_and_scaled_with_one(tmp_path):
    src = folder(tmp_path / "in", {"a.png": (H, W), "b.png": SMALL})
    (tmp_path / "depth").mkdir()
    depth, k = road()
    np.save(tmp_path / "depth" / "a.npy", depth)
    np.save(tmp_path / "depth" / "b.npy", depth[::2, ::2])
    run = dict(depth_dir=tmp_path / "depth", camera_height=None, progress=False, log=open(tmp_path / "log", "w"))
    bare = render_folder(src, tmp_path / "bare", pipeline("bpg_only"), intrinsics=k.tolist(), **run)
    assert bare.rendered == 1 and [path for path, _ in bare.failed] == ["b.png"]
    assert f"b.png is {W // 2}x{H // 2} px, but the camera matrix is for {W}x{H} px images (the first image's size)" in bare.failed[0][1]
    assert json.loads((tmp_path / "bare" / "pipeline.json").read_text())["intrinsics_size"] == [H, W]

    sized = {"matrix": k.tolist(), "width": W, "height": H}
    scaled = render_folder(src, tmp_path / "scaled", pipeline("bpg_only"), intrinsics=sized, **run)
    assert scaled.rendered == 2 and not scaled.failed
    lines = read_params(tmp_path / "scaled")
    (fx, _, cx), (_, fy, cy), _ = k.tolist()
    expected = [[fx / 2, 0.0, (cx + 0.5) / 2 - 0.5], [0.0, fy / 2, (cy + 0.5) / 2 - 0.5], [0.0, 0.0, 1.0]]  # the resize rule
    assert np.allclose(lines["b.png"]["intrinsics"], expected, rtol=0, atol=1e-9) and np.allclose(lines["a.png"]["intrinsics"], k.numpy(), atol=1e-4)
    # the same night as b alone under its own matrix; a as under the shared matrix
    per_image = {"images": {"a.png": k.tolist(), "b.png": expected}}
    mapped = render_folder(src, tmp_path / "mapped", pipeline("bpg_only"), intrinsics=per_image, **run)
    assert mapped.rendered == 2 and files(tmp_path / "mapped") == files(tmp_path / "scaled")
    assert files(tmp_path / "mapped")["a.png"] == files(tmp_path / "bare")["a.png"]
    assert np.array_equal(rerender(tmp_path / "scaled", "b.png"), read_rgb(tmp_path / "scaled" / "b.png"))
    missing = render_folder(src, tmp_path / "missing", pipeline("bpg_only"), intrinsics={"images": {"a.png": k.tolist()}}, **run)
    assert [path for path, _ in missing.failed] == ["b.png"] and "no camera matrix for 'b.png'" in missing.failed[0][1]


def test_the_summary_counts_images_with_depth_but_no_reflections_and_why(tmp_path, capsys):
    src = folder(tmp_path / "in", {"road.png": (H, W), "wall.png": (H, W), "none.png": (H, W)})
    (tmp_path / "depth").mkdir()
    depth, k = road()
    np.save(tmp_path / "depth" / "road.npy", depth * 0.4)  # up to scale, with a ground to scale it by
    np.save(tmp_path / "depth" / "wall.npy", np.full((H, W), 5.0, np.float32))  # no ground: no metric scale
    (tmp_path / "k.json").write_text(json.dumps(k.tolist()))
    argv = ["render", str(src), str(tmp_path / "out"), "--depth-dir", str(tmp_path / "depth"), "--intrinsics", str(tmp_path / "k.json")]
    assert main([*argv, "--preset", "bpg_only", *SMALL_BANK, "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "rendered 3 (1 without a depth map: no reflections; 1 with depth but no reflections: 1 no ground plane for the metric scale)" in out
    lines = read_params(tmp_path / "out")
    assert lines["wall.png"]["params"]["bpg"]["scale_fallback"] == [True] and lines["road.png"]["params"]["bpg"]["scale_fallback"] == [False]
    report = summarise(tmp_path / "out")
    assert (report.total, report.rendered, report.without_depth, report.no_reflections) == (3, 3, ["none.png"], {NO_GROUND: ["wall.png"]})
    # the wall's night is indeed the night without depth (same key, same record: lights only)
    plain = render_folder(src, tmp_path / "plain", DayToNight.preset("bpg_only", seed=0, bank=ProceduralBank(count=2, size=32, progress=False)), progress=False)
    assert plain.rendered == 3 and files(tmp_path / "plain")["wall.png"] == files(tmp_path / "out")["wall.png"]
    assert files(tmp_path / "plain")["road.png"] != files(tmp_path / "out")["road.png"]

    never = DayToNight(BrightnessPeak(ProceduralBank(count=2, size=32, progress=False)), bpg_probability=0.0, seed=1)
    quiet = render_folder(src, tmp_path / "quiet", never, depth_dir=tmp_path / "depth", intrinsics=k, progress=False, log=open(tmp_path / "log", "w"))
    assert quiet.no_reflections == {NOT_FIRED: ["road.png", "wall.png"]} and "2 with depth but no reflections: 2 light stage did not fire" in str(quiet)
    line = lines["road.png"]
    assert no_reflection_reason(line) is None
    unlit = {**line, "params": {**line["params"], "bpg": {**line["params"]["bpg"], "light_mask": [[False] * len(line["params"]["bpg"]["light_mask"][0])]}}}
    assert no_reflection_reason(unlit) == NO_LIGHTS and no_reflection_reason(lines["none.png"]) is None


def test_the_default_pipeline_is_day_to_nights_defaults_not_the_paper_preset(tmp_path):
    folder(tmp_path / "in", {"a.png": (H, W)})
    assert main(["render", str(tmp_path / "in"), str(tmp_path / "out"), "--seed", "5", *SMALL_BANK, "--no-progress"]) == 0
    recorded = json.loads((tmp_path / "out" / "pipeline.json").read_text())["pipeline"]
    bank = ProceduralBank(count=2, size=32, progress=False)
    assert recorded == json.loads(json.dumps(DayToNight(BrightnessPeak(bank), seed=5).to_dict()))
    assert recorded == json.loads(json.dumps(DayToNight.preset("physical", seed=5, bank=bank).to_dict()))
    assert recorded != json.loads(json.dumps(DayToNight.preset("paper", seed=5, bank=bank).to_dict()))
