"""``daynight-aug render``: a night copy of a folder, resumable, replayable, worker-independent."""

import hashlib
import io
import json

import cv2
import numpy as np
import pytest

from daynight_aug import DayToNight
from daynight_aug.cli import main
from daynight_aug.flares import ProceduralBank
from daynight_aug.io import save_image
from daynight_aug.render import PARAMS_FILE, PIPELINE_FILE, find_images, read_params, render_folder, rerender
from daynight_aug.functional.camera import default_intrinsics, flat_ground_depth

H, W = 48, 96
SMALL_BANK = ["--bank-count", "2", "--bank-size", "32"]
GOOD = ["a.png", "sub/b.jpg", "sub/d.TIF", "sub/deep/c.bmp"]


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(autouse=True)
def _private_cache(cache_dir, monkeypatch):
    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(cache_dir))


def pipeline(preset="paper", seed=3):
    return DayToNight.preset(preset, seed=seed, bank=ProceduralBank(count=2, size=32, progress=False))


def day_image(i):
    rng = np.random.default_rng(i)
    y, x = np.mgrid[0:H, 0:W]
    base = np.stack([x * 2.0, y * 4.0, np.full_like(x, 60.0 * i)], axis=-1) + rng.normal(0, 8, (H, W, 3))
    return np.clip(base + 40, 0, 255).astype(np.uint8)


def make_tree(root, names=GOOD, corrupt=True):
    for i, name in enumerate(names):
        save_image(root / name, day_image(i))
    if corrupt:
        (root / "bad.png").write_bytes(b"not an image at all")
    (root / "notes.txt").write_text("ignored")
    return root


def hashes(root):
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def read_rgb(path):
    return cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def lines(out):
    return [json.loads(t) for t in (out / PARAMS_FILE).read_text().splitlines()]


def road(batch=1):
    """A level road 1.65 m below a KITTI-like camera, a wall at 30 m above the horizon."""
    k = default_intrinsics(H, W, batch)
    depth = flat_ground_depth(k, 1.65, batch, (H, W))[0, 0].numpy()
    return np.where(np.isfinite(depth), depth, 30.0).clip(max=30.0).astype(np.float32), k[0]


def test_cli_renders_a_nested_folder_reports_the_bad_file_and_resumes(tmp_path, capsys):
    src = make_tree(tmp_path / "day")
    out = tmp_path / "night"
    before = hashes(src)
    argv = ["render", str(src), str(out), "--seed", "3", "--no-progress", *SMALL_BANK]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "rendered 4, skipped 0 (already done), failed 1 of 5" in captured.out
    assert "bad.png" in captured.err and "cannot read an image" in captured.err

    assert hashes(src) == before  # inputs untouched, nothing written next to them
    for i, name in enumerate(GOOD):  # same relative paths and extensions, same size
        assert (out / name).is_file() and read_rgb(out / name).shape == (H, W, 3)
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == sorted(
        [*GOOD, PARAMS_FILE, PIPELINE_FILE]
    )  # no temporary files, nothing for the corrupt input
    order = find_images(src)
    assert order == ["a.png", "bad.png", "sub/b.jpg", "sub/d.TIF", "sub/deep/c.bmp"]
    recorded = lines(out)
    assert sorted(r["path"] for r in recorded) == sorted(GOOD)
    assert all(r["key"] == [0, order.index(r["path"])] and r["size"] == [H, W] and r["depth"] is None for r in recorded)
    header = json.loads((out / PIPELINE_FILE).read_text())
    assert header["seed"] == 3 and header["pipeline"]["seed"] == 3
    assert header["pipeline"]["bpg"]["bank"] == {"type": "procedural", "count": 2, "size": 32, "seed": 0, "cache_dir": None}
    assert DayToNight.from_dict(header["pipeline"]).to_dict() == header["pipeline"]

    # a second run renders nothing new
    stamps = {name: (out / name).stat().st_mtime_ns for name in GOOD}
    assert main(argv) == 0
    assert "rendered 0, skipped 4 (already done), failed 1 of 5" in capsys.readouterr().out
    assert len(lines(out)) == 4 and {n: (out / n).stat().st_mtime_ns for n in GOOD} == stamps

    # a run killed after saving an image but before its line (or mid-line) redoes only that image
    expected = (out / "sub/b.jpg").read_bytes()
    kept = [t for t in (out / PARAMS_FILE).read_text().splitlines() if '"sub/b.jpg"' not in t]
    (out / PARAMS_FILE).write_text("\n".join(kept) + '\n{"path": "sub/b.jpg", "ke')
    assert main(argv) == 0
    assert "rendered 1, skipped 3 (already done), failed 1 of 5" in capsys.readouterr().out
    assert len(lines(out)) == 4 and (out / "sub/b.jpg").read_bytes() == expected

    # resuming with other settings is refused
    assert main([*argv[:-4], "--seed", "4", *SMALL_BANK]) == 2
    assert "different settings (seed, pipeline)" in capsys.readouterr().err


def test_two_workers_give_byte_identical_outputs_and_rerender_is_exact(tmp_path):
    src = make_tree(tmp_path / "day", names=[*GOOD, "e.png", "f/g.jpeg"])
    one = render_folder(src, tmp_path / "w1", pipeline(), workers=1, progress=False)
    two = render_folder(src, tmp_path / "w2", pipeline(), workers=2, progress=True)
    assert (one.rendered, len(one.failed), two.rendered, len(two.failed)) == (6, 1, 6, 1)
    h1, h2 = hashes(tmp_path / "w1"), hashes(tmp_path / "w2")
    h1.pop(PIPELINE_FILE), h2.pop(PIPELINE_FILE), h1.pop(PARAMS_FILE), h2.pop(PARAMS_FILE)
    assert h1 == h2 and len(h1) == 6
    assert read_params(tmp_path / "w1") == read_params(tmp_path / "w2")  # same lines, any order
    for name in [*GOOD, "e.png", "f/g.jpeg"]:
        again = rerender(tmp_path / "w2", name)
        path = tmp_path / "w2" / name
        if path.suffix.lower() in (".jpg", ".jpeg"):  # lossy file: the same array encodes to it
            encoded = cv2.imencode(path.suffix, cv2.cvtColor(again, cv2.COLOR_RGB2BGR))[1].tobytes()
            assert encoded == path.read_bytes()
        else:
            assert np.array_equal(again, read_rgb(path))
    with pytest.raises(ValueError, match="has no line"):
        rerender(tmp_path / "w1", "bad.png")


def test_depth_folder_adds_reflections_and_replays(tmp_path):
    src = make_tree(tmp_path / "day", names=["x.png", "y/z.jpg"], corrupt=False)
    depth, k = road()
    (tmp_path / "depth" / "y").mkdir(parents=True)
    np.save(tmp_path / "depth" / "x.npy", depth * 0.4)  # up to scale: made metric from 1.65 m
    cv2.imwrite(str(tmp_path / "depth" / "y" / "z.png"), np.round(depth * 1000).astype(np.uint16))  # mm
    fx, fy, cx, cy = float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
    (tmp_path / "k.json").write_text(json.dumps({"fx": fx, "fy": fy, "cx": cx, "cy": cy}))

    plain = render_folder(src, tmp_path / "plain", pipeline("bpg_only"), progress=False)
    lit = render_folder(
        src, tmp_path / "lit", pipeline("bpg_only"), depth_dir=tmp_path / "depth",
        intrinsics=tmp_path / "k.json", camera_height=1.65, progress=False,
    )
    assert plain.rendered == lit.rendered == 2 and not lit.failed
    for name in ("x.png", "y/z.jpg"):
        a, b = read_rgb(tmp_path / "plain" / name).astype(int), read_rgb(tmp_path / "lit" / name).astype(int)
        assert np.abs(a - b).max() >= 3  # reflections on the road (physical lighting: a few levels)
        again = rerender(tmp_path / "lit", name)
        assert again.shape == (H, W, 3)
    assert np.array_equal(rerender(tmp_path / "lit", "x.png"), read_rgb(tmp_path / "lit" / "x.png"))
    recorded = read_params(tmp_path / "lit")
    assert recorded["x.png"]["depth"] == "x.npy" and recorded["y/z.jpg"]["depth"] == "y/z.png"
    scale = recorded["x.png"]["params"]["bpg"]["metric_scale"][0]
    assert scale == pytest.approx(1 / 0.4, rel=1e-3)  # the ground plane fixed the scale
    header = json.loads((tmp_path / "lit" / PIPELINE_FILE).read_text())
    assert header["intrinsics"] == [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]] and header["camera_height"] == 1.65


def test_cli_depth_options_and_failures(tmp_path, capsys):
    src = make_tree(tmp_path / "day", names=["x.png", "w.png"], corrupt=False)
    (tmp_path / "depth").mkdir()
    depth, k = road()
    np.save(tmp_path / "depth" / "x.npy", depth)  # none for w.png
    (tmp_path / "k.json").write_text(json.dumps(k.tolist()))
    base = ["render", str(src), str(tmp_path / "out"), "--no-progress", *SMALL_BANK]
    assert main([*base, "--depth-dir", str(tmp_path / "depth")]) == 2
    assert "--depth-dir needs --intrinsics" in capsys.readouterr().err
    assert main([*base, "--intrinsics", str(tmp_path / "k.json")]) == 2
    assert "only apply with --depth-dir" in capsys.readouterr().err
    argv = [*base, "--depth-dir", str(tmp_path / "depth"), "--intrinsics", str(tmp_path / "k.json"), "--metric-depth"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    # an image without a depth map is rendered without reflections, with a warning, not failed
    assert "rendered 2 (1 without a depth map: no reflections), skipped 0 (already done), failed 0 of 2" in captured.out
    assert "warning: no depth map w.npy or .png" in captured.err and "rendered w.png without reflections" in captured.err
    header = json.loads((tmp_path / "out" / PIPELINE_FILE).read_text())
    assert header["metric_depth"] is True and header["camera_height"] is None
    recorded = read_params(tmp_path / "out")
    assert recorded["x.png"]["params"]["bpg"]["metric_scale"] == [1.0] and recorded["x.png"]["depth"] == "x.npy"
    assert recorded["w.png"]["depth"] is None
    assert np.array_equal(rerender(tmp_path / "out", "w.png"), read_rgb(tmp_path / "out" / "w.png"))
    # nothing renderable: exit 2
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "only.jpg").write_bytes(b"\xff\xd8 broken")
    assert main(["render", str(bad), str(tmp_path / "out2"), "--no-progress", *SMALL_BANK]) == 2
    assert "failed 1 of 1" in capsys.readouterr().out
    # the output folder may not be inside the input folder
    assert main(["render", str(src), str(src / "night"), "--no-progress", *SMALL_BANK]) == 2
    assert "must not be the input folder" in capsys.readouterr().err
    # no images at all: exit 2, no output folder left behind
    (tmp_path / "empty").mkdir()
    assert main(["render", str(tmp_path / "empty"), str(tmp_path / "out3"), "--no-progress", *SMALL_BANK]) == 2
    assert "no images" in capsys.readouterr().err and not (tmp_path / "out3").exists()


def test_resume_renders_a_changed_input_again_and_gives_added_images_unused_keys(tmp_path):
    src, out = tmp_path / "day", tmp_path / "night"
    for i, name in enumerate(["b.png", "c.png"]):
        save_image(src / name, day_image(i))
    assert render_folder(src, out, pipeline(), progress=False).rendered == 2
    first = (out / "b.png").read_bytes()
    # an input edited in place is rendered again, under its recorded key
    save_image(src / "c.png", day_image(5))
    summary = render_folder(src, out, pipeline(), progress=False)
    assert (summary.rendered, summary.skipped) == (1, 1) and (out / "b.png").read_bytes() == first
    assert read_params(out)["c.png"]["key"] == [0, 1]
    assert read_params(out)["c.png"]["source_sha256"] == hashlib.sha256((src / "c.png").read_bytes()).hexdigest()
    # an image added before the others cannot take a recorded key (0): it gets the next unused one
    save_image(src / "a.png", day_image(7))
    assert render_folder(src, out, pipeline(), progress=False).rendered == 1
    keys = {path: line["key"][1] for path, line in read_params(out).items()}
    assert keys == {"a.png": 3, "b.png": 0, "c.png": 1}
    assert np.array_equal(rerender(out, "a.png"), read_rgb(out / "a.png"))  # its line replays


def test_a_folder_that_is_not_a_renders_is_not_overwritten(tmp_path):
    src, out = make_tree(tmp_path / "day", corrupt=False), tmp_path / "night"
    (out / "sub").mkdir(parents=True)
    (out / "sub" / "b.jpg").write_bytes(b"precious")
    with pytest.raises(ValueError, match=r"is not a render's folder .* holds 1 file\(s\) this run would overwrite \(sub/b.jpg\)"):
        render_folder(src, out, pipeline(), progress=False)
    assert (out / "sub" / "b.jpg").read_bytes() == b"precious" and not (out / PIPELINE_FILE).exists()
    (out / "sub" / "b.jpg").unlink()  # other files are fine
    (out / "notes.md").write_text("mine")
    assert render_folder(src, out, pipeline(), progress=False).rendered == len(GOOD)


def test_relative_folders_reach_the_ray_engine_as_absolute_paths(tmp_path, monkeypatch):
    # Ray workers resolve paths in their own working directory, maybe on another machine
    ray_engine = pytest.importorskip("daynight_aug.integrations.ray")
    seen = {}
    monkeypatch.setattr(ray_engine, "render_todo", lambda todo, header, input_dir, output_dir, depth_dir, *a: seen.update(i=input_dir, o=output_dir))
    make_tree(tmp_path / "day", corrupt=False)
    monkeypatch.chdir(tmp_path)
    render_folder("day", "night", pipeline(), progress=False, engine="ray")
    assert seen["i"] == tmp_path / "day" and seen["o"] == tmp_path / "night"


def test_find_images_skips_hidden_folders_and_names_linked_ones(tmp_path):
    src = make_tree(tmp_path / "day", names=["a.png", ".cache/b.png", "sub/c.png"], corrupt=False)
    (src / "link").symlink_to(src / "sub")
    with pytest.warns(UserWarning, match=r"input_dir: linked folder\(s\) not followed, their images are not rendered: link"):
        assert find_images(src) == ["a.png", "sub/c.png"]


def test_an_input_unreadable_on_resume_is_reported_not_fatal(tmp_path):
    src, out = tmp_path / "day", tmp_path / "night"
    for i, name in enumerate(["a.png", "b.png"]):
        save_image(src / name, day_image(i))
    assert render_folder(src, out, pipeline(), progress=False).rendered == 2
    (src / "a.png").unlink()
    (src / "a.png").symlink_to(src / "gone.png")  # dangling: found, but cannot be read
    summary = render_folder(src, out, pipeline(), progress=False, log=io.StringIO())
    assert (summary.skipped, summary.rendered, [path for path, _ in summary.failed]) == (1, 0, ["a.png"])
