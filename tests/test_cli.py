"""The console script and image I/O."""

import json
import os
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from daynight_aug.cli import main
from daynight_aug.io import default_photo, load_image, save_image, to_tensor, to_uint8


SMALL_BANK = ["--bank-count", "2", "--bank-size", "64"]


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path / "cache"))


def test_demo_on_the_default_photo_writes_a_labelled_sheet(tmp_path, capsys):
    out = tmp_path / "sheet.png"
    assert main(["demo", "--out", str(out), "--seed", "3", *SMALL_BANK]) == 0
    sheet = cv2.imread(str(out))
    # 17 panels (input, 3 pipeline presets, 2 x BPG and BPG + ING, 2 x with and without
    # reflections, 5 x ING) in rows of 3, each a 26 px label over a 324 px image
    assert sheet is not None and sheet.shape == (6 * (26 + 324), 3 * 480, 3)
    assert str(out) in capsys.readouterr().out
    # panels differ from the input panel (noise was added) and between seeds
    first, second = sheet[26:350, :480].astype(int), sheet[26:350, 480:960].astype(int)
    assert np.abs(first - second).mean() > 2


def test_demo_on_a_user_image(tmp_path):
    photo = tmp_path / "day.png"
    save_image(photo, (np.random.default_rng(0).random((40, 60, 3)) * 255).astype(np.uint8))
    out = tmp_path / "night.png"
    assert main(["demo", str(photo), "--out", str(out), *SMALL_BANK]) == 0
    assert cv2.imread(str(out)) is not None


def test_demo_reports_an_unreadable_image(tmp_path, capsys):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not an image")
    assert main(["demo", str(bad), "--out", str(tmp_path / "x.png"), *SMALL_BANK]) == 2
    assert "cannot read an image" in capsys.readouterr().err


def test_demo_reports_a_missing_image_as_not_found(tmp_path, capsys):
    assert main(["demo", str(tmp_path / "missing.png"), "--out", str(tmp_path / "x.png"), *SMALL_BANK]) == 2
    err = capsys.readouterr().err
    assert "image file not found" in err and "missing.png" in err and "cannot read" not in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["demo", "--out", "x.txt"], r"argument --out: cannot write images as '\.txt'; use \.png, \.jpg"),
        (["demo", "--out", "x.png", "--seed", str(2**70)], r"argument --seed: expected an integer in \[0, 2\*\*64\) .64 bits., got 1180591620717411303424"),
        (["demo", "--seed", "-1"], r"argument --seed: expected an integer in \[0, 2\*\*64\)"),
        (["render", "in", "out", "--seed", str(2**64)], r"argument --seed: expected an integer in \[0, 2\*\*64\)"),
        (["render", "in", "out", "--seed", "1.5"], r"argument --seed: expected an integer, got '1\.5'"),
        (["render", "in", "out", "--camera-height", "inf"], r"argument --camera-height: expected finite metres > 0, got inf"),
        (["render", "in", "out", "--camera-height", "0"], r"argument --camera-height: expected finite metres > 0, got 0"),
        (["calibrate", "--dark", "d", "--flat", "f", "-o", "p.toml", "--bit-depth", "0"], r"argument --bit-depth: expected a bit depth in \[1, 24\], got 0"),
    ],
)
def test_bad_arguments_are_usage_errors_before_any_work(tmp_path, monkeypatch, capsys, argv, message):
    """Caught by argparse (exit status 2, no traceback), before a bank is rendered or a file read."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and "Traceback" not in err
    assert not list(tmp_path.iterdir())  # nothing written, not even the cache


def test_an_interrupted_render_says_how_to_resume(tmp_path, monkeypatch, capsys):
    from daynight_aug import render

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(render, "render_folder", interrupted)
    assert main(["render", str(tmp_path / "in"), str(tmp_path / "out"), "--preset", "ing_only"]) == 130
    err = capsys.readouterr().err
    assert "daynight-aug: interrupted; run the same command again to resume" in err and "Traceback" not in err


def test_the_largest_seed_runs_the_demo_and_render(tmp_path):
    top = str(2**64 - 1)
    save_image(tmp_path / "day" / "x.png", (np.random.default_rng(0).random((24, 32, 3)) * 255).astype(np.uint8))
    assert main(["demo", str(tmp_path / "day" / "x.png"), "--out", str(tmp_path / "sheet.jpg"), "--seed", top, *SMALL_BANK]) == 0
    argv = ["render", str(tmp_path / "day"), str(tmp_path / "night"), "--seed", top, "--preset", "ing_only", "--no-progress"]
    assert main(argv) == 0 and (tmp_path / "night" / "x.png").is_file()


@pytest.mark.parametrize("preset", ["paper", "physical", "night", "bpg_only"])
def test_render_bank_options_reach_every_preset_that_places_lights(tmp_path, preset):
    save_image(tmp_path / "day" / "x.png", (np.random.default_rng(0).random((24, 32, 3)) * 255).astype(np.uint8))
    argv = ["render", str(tmp_path / "day"), str(tmp_path / "night"), "--preset", preset, "--no-progress", *SMALL_BANK]
    assert main(argv) == 0
    bank = json.loads((tmp_path / "night" / "pipeline.json").read_text())["pipeline"]["bpg"]["bank"]
    assert bank["count"] == 2 and bank["size"] == 64


def test_demo_reports_a_missing_flare7k_root(tmp_path, capsys):
    assert main(["demo", "--flare7k", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x.png")]) == 2
    assert "Compound_Flare" in capsys.readouterr().err


def test_console_script_entry_point_runs():
    done = subprocess.run([sys.executable, "-m", "daynight_aug.cli", "--version"], capture_output=True, text=True)
    assert done.returncode == 0 and "daynight-aug" in done.stdout


def test_io_round_trip_and_default_photo(tmp_path):
    rgb = (np.random.default_rng(1).random((7, 9, 3)) * 255).astype(np.uint8)
    tensor = to_tensor(rgb)
    assert tensor.shape == (3, 7, 9) and tensor.dtype == torch.float32
    assert np.array_equal(to_uint8(tensor), rgb)
    path = save_image(tmp_path / "a" / "b.png", rgb)
    assert np.array_equal(to_uint8(load_image(path)), rgb)
    assert not list((tmp_path / "a").glob("*.tmp"))  # atomic write left no temporary file
    photo = default_photo()
    assert photo.shape == (3, 500, 741) and 0 <= photo.min() and photo.max() <= 1
    with pytest.raises(ValueError, match=r"expected an \(H, W, 3\) array"):
        to_tensor(rgb[..., 0])


def test_the_atomic_writer_keeps_the_old_file_when_interrupted_and_follows_the_umask(tmp_path, monkeypatch):
    from daynight_aug import io as io_module

    target = tmp_path / "pipeline.json"
    old = os.umask(0o027)
    try:
        io_module.write_atomic(target, b"old")
    finally:
        os.umask(old)
    assert target.read_bytes() == b"old" and (target.stat().st_mode & 0o777) == 0o640

    def interrupted(fd):
        raise KeyboardInterrupt  # killed between writing the bytes and the rename

    monkeypatch.setattr(io_module.os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        io_module.write_atomic(target, b"new")
    assert target.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["pipeline.json"]
