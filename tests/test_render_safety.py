"""``daynight-aug render`` writes only inside OUTPUT_DIR, never into its inputs, one run at a time
(issue 10, items 6 and 11)."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from daynight_aug.cli import main
from daynight_aug.flares import ProceduralBank
from daynight_aug.io import save_image
from daynight_aug import render
from daynight_aug.render import PARAMS_FILE, PIPELINE_FILE, read_params, render_folder

H, W = 16, 24
NAMES = ["a.png", "sub/deeper/chelsea.png", "sub/top.png"]
CLI = ["--preset", "ing_only", "--no-progress"]


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path_factory.mktemp("cache")))  # outside tmp_path


def noise_only():
    bank = ProceduralBank(count=1, size=16, progress=False, lazy=True)
    return DayToNight(BrightnessPeak(bank), ImagingNoise(), 0.0, 1.0, seed=2)


def tree(root, names=NAMES):
    for i, name in enumerate(names):
        save_image(root / name, np.random.default_rng(i).integers(30, 220, (H, W, 3)).astype(np.uint8))
    return root


def snapshot(root):
    """Every entry under ``root`` (links not followed): its kind and content or target."""
    entries = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = os.path.join(folder, name)
            if os.path.islink(path):
                entries[os.path.relpath(path, root)] = ("link", os.readlink(path))
            elif os.path.isfile(path):
                entries[os.path.relpath(path, root)] = ("file", hashlib.sha256(open(path, "rb").read()).hexdigest())
            else:
                entries[os.path.relpath(path, root)] = ("folder", None)
    return entries


def test_a_symlinked_subfolder_in_the_output_is_not_written_through(tmp_path, capsys):
    """The issue's reproduction: ``ln -s "$PWD/in/sub" out/sub`` made render overwrite the input."""
    src, out, elsewhere = tree(tmp_path / "in"), tmp_path / "out", tmp_path / "elsewhere"
    elsewhere.mkdir()
    out.mkdir()
    (out / "sub").symlink_to(src / "sub")
    before, outside = snapshot(src), snapshot(elsewhere)
    assert main(["render", str(src), str(out), *CLI]) == 0
    captured = capsys.readouterr()
    assert "rendered 1, skipped 0 (already done), failed 2 of 3" in captured.out
    assert captured.err.count("is a symbolic link") == 2 and "never writes through or over links" in captured.err
    assert snapshot(src) == before  # the input is untouched, nothing added next to it
    assert (out / "a.png").is_file() and (out / "sub").is_symlink()
    # a link to a third folder is refused the same way: nothing is written outside OUTPUT_DIR
    (out / "sub").unlink()
    (out / "sub").symlink_to(elsewhere)
    assert main(["render", str(src), str(out), *CLI]) == 0
    assert "failed 2 of 3" in capsys.readouterr().out
    assert snapshot(elsewhere) == outside and snapshot(src) == before


def test_a_symlinked_output_file_is_neither_written_through_nor_replaced(tmp_path):
    src, out = tree(tmp_path / "in"), tmp_path / "out"
    (out / "sub").mkdir(parents=True)
    (out / "a.png").symlink_to(src / "a.png")
    (out / "sub" / "top.png").symlink_to(os.path.relpath(src / "sub" / "top.png", out / "sub"))
    before = snapshot(src)
    summary = render_folder(src, out, noise_only(), progress=False)
    assert summary.rendered == 1 and sorted(p for p, _ in summary.failed) == ["a.png", "sub/top.png"]
    assert all("is a symbolic link" in message for _, message in summary.failed)
    assert snapshot(src) == before
    assert (out / "a.png").is_symlink() and (out / "sub" / "top.png").is_symlink()
    assert (out / "sub" / "deeper" / "chelsea.png").is_file()


@pytest.mark.parametrize("record", [PARAMS_FILE, PIPELINE_FILE])
def test_symlinked_run_records_stop_the_run(tmp_path, record):
    src, out = tree(tmp_path / "in"), tmp_path / "out"
    out.mkdir()
    (out / record).symlink_to(src / "a.png")
    before = snapshot(src)
    with pytest.raises(ValueError, match=rf"{record}' is a symbolic link"):
        render_folder(src, out, noise_only(), progress=False)
    assert snapshot(src) == before and snapshot(out) == {record: ("link", str(src / "a.png"))}


def test_a_hard_linked_params_jsonl_is_not_appended_to(tmp_path):
    src, out = tree(tmp_path / "in"), tmp_path / "out"
    out.mkdir()
    (src / "notes.jsonl").write_text("{}\n")
    os.link(src / "notes.jsonl", out / PARAMS_FILE)
    before = snapshot(src)
    with pytest.raises(ValueError, match="has 1 other hard link"):
        render_folder(src, out, noise_only(), progress=False)
    assert snapshot(src) == before and not (out / PIPELINE_FILE).exists()


@pytest.mark.parametrize("where", ["same", "inside", "holds", "link to it"])
@pytest.mark.parametrize("folder", ["input", "depth"])
def test_the_output_may_not_be_an_input_folder_nor_inside_one(tmp_path, capsys, where, folder):
    src, depth = tree(tmp_path / "a" / "in"), tmp_path / "b" / "depth"
    np.save(tree(depth, ["x.png"]) / "a.npy", np.ones((H, W), np.float32))
    (tmp_path / "k.json").write_text(json.dumps({"fx": 20.0, "fy": 20.0, "cx": 12.0, "cy": 8.0}))
    target = src if folder == "input" else depth
    out = {"same": target, "inside": target / "night", "holds": target.parent, "link to it": tmp_path / "link"}[where]
    if where == "link to it":
        out.symlink_to(target)
    before = snapshot(tmp_path)
    argv = ["render", str(src), str(out), *CLI, "--depth-dir", str(depth), "--intrinsics", str(tmp_path / "k.json")]
    assert main(argv) == 2
    assert f"must not be the {folder} folder, nor inside it or hold it" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


@pytest.mark.skipif(render.record.fcntl is None, reason="no advisory file locks on this platform")
def test_a_second_render_into_the_same_folder_stops_before_writing(tmp_path):
    src, out = tree(tmp_path / "in"), tmp_path / "out"
    out.mkdir()
    with open(out / PARAMS_FILE, "a") as held:  # as a render running in another process holds it
        render.record.fcntl.flock(held.fileno(), render.record.fcntl.LOCK_EX)
        with pytest.raises(ValueError, match="another daynight-aug render is writing into"):
            render_folder(src, out, noise_only(), progress=False)
    assert snapshot(out) == {PARAMS_FILE: ("file", hashlib.sha256(b"").hexdigest())}
    assert render_folder(src, out, noise_only(), progress=False).rendered == 3  # once it is done


def test_a_corrupt_or_missing_pipeline_json_on_resume_names_the_file(tmp_path, capsys):
    src, out = tree(tmp_path / "in"), tmp_path / "out"
    argv = ["render", str(src), str(out), *CLI]
    assert main(argv) == 0
    header = out / PIPELINE_FILE
    header.write_text('{"format": "daynight-aug render 1", "seed": ')  # cut short
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{str(header)!r} is not a 'daynight-aug render 1' pipeline.json" in err and "Expecting value" in err
    header.write_text("[1, 2]")
    assert main(argv) == 2 and str(header) in capsys.readouterr().err
    header.unlink()  # the settings of the recorded renders are gone: refuse rather than guess
    assert main(argv) == 2
    assert f"{PARAMS_FILE}' has lines but {PIPELINE_FILE} is missing" in capsys.readouterr().err
    header.write_text("{}")
    with pytest.raises(ValueError, match="is not a 'daynight-aug render 1' pipeline.json"):
        render.rerender(out, "a.png")


KILLED_RUN = """
import sys
from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from daynight_aug.flares import ProceduralBank
from daynight_aug.render import render_folder
bank = ProceduralBank(count=1, size=16, progress=False, lazy=True)
render_folder(sys.argv[1], sys.argv[2], DayToNight(BrightnessPeak(bank), ImagingNoise(), 0.0, 1.0, seed=2), progress=False)
"""


def test_a_run_killed_mid_render_resumes_to_the_same_bytes(tmp_path):
    """SIGKILL a render once its first image is recorded; the resumed folder equals a clean run's,
    and exactly the images with a complete line are skipped."""
    names = [f"f{i // 4}/{i}.png" for i in range(10)]
    src = tmp_path / "in"
    for i, name in enumerate(names):
        save_image(src / name, np.random.default_rng(i).integers(0, 256, (96, 128, 3)).astype(np.uint8))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    killed = tmp_path / "killed"
    child = subprocess.Popen([sys.executable, "-c", KILLED_RUN, str(src), str(killed)], env=env)
    try:
        deadline = time.monotonic() + 120
        while not (killed / PARAMS_FILE).is_file() or not (killed / PARAMS_FILE).stat().st_size:
            assert child.poll() is None and time.monotonic() < deadline, "the child ended before its first image"
            time.sleep(0.002)
        child.send_signal(signal.SIGKILL)
    finally:
        child.wait()
    complete = len(read_params(killed))  # lines written whole before the kill
    resumed = render_folder(src, killed, noise_only(), progress=False)
    assert (resumed.skipped, resumed.rendered, resumed.failed) == (complete, 10 - complete, [])
    clean = tmp_path / "clean"
    render_folder(src, clean, noise_only(), progress=False)
    assert {n: (killed / n).read_bytes() for n in names} == {n: (clean / n).read_bytes() for n in names}
    assert sorted(json.loads(t)["path"] for t in (killed / PARAMS_FILE).read_text().splitlines()) == sorted(names)
