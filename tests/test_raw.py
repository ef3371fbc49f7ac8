"""Raw files: a DNG written here read back exactly through rawpy; errors; day -> night raw."""

import numpy as np
import pytest
import rawpy
import torch

from daynight_aug import ImagingNoise
from daynight_aug.raw import RawFrame, day_to_night_raw, preview, read_raw, write_dng

CAM_TO_SRGB = np.array([[1.8, -0.6, -0.2], [-0.25, 1.5, -0.25], [0.05, -0.45, 1.4]])  # rows sum to 1


def frame(pattern="RGGB", h=32, w=48, seed=0):
    """A black-subtracted integer mosaic (negative values included, like a bias frame)."""
    bayer = np.random.default_rng(seed).integers(-40, 15000, (h, w)).astype(np.float32)
    return RawFrame(bayer, white_level=15871.0, cfa_pattern=pattern, white_balance=(2.0, 1.0, 1.6), cam_to_srgb=CAM_TO_SRGB)


@pytest.mark.parametrize("pattern", ["RGGB", "GBRG", "BGGR"])
def test_dng_written_here_reads_back_exactly_through_rawpy(tmp_path, pattern):
    day = frame(pattern)
    path = write_dng(tmp_path / "frame.dng", day, black_level=512)
    with rawpy.imread(path) as raw:  # LibRaw itself sees the stored values
        assert np.array_equal(raw.raw_image_visible, (day.bayer_dn + 512).astype(np.uint16))
        assert list(raw.black_level_per_channel) == [512] * 4
    back = read_raw(path)
    assert back.bayer_dn.dtype == np.float32
    assert np.array_equal(back.bayer_dn, day.bayer_dn)  # exact, negative values kept
    assert back.white_level == 15871.0 and back.cfa_pattern == pattern and back.path == str(path)
    # AsShotNeutral and ColorMatrix1 are rationals over 10,000
    assert back.white_balance == pytest.approx(day.white_balance, rel=1e-4)
    assert np.allclose(back.cam_to_srgb, CAM_TO_SRGB, atol=1e-3)
    assert back.iso is None  # no EXIF block


def test_unreadable_files_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.dng"):
        read_raw(tmp_path / "missing.dng")
    text = tmp_path / "notes.dng"
    text.write_text("not a raw file\n" * 100)
    with pytest.raises(ValueError, match=r"notes\.dng: not a raw file rawpy can read"):
        read_raw(text)
    good = write_dng(tmp_path / "good.dng", frame())
    corrupt = tmp_path / "corrupt.nef"
    corrupt.write_bytes(open(good, "rb").read()[:64])  # header only: IFD and pixels missing
    with pytest.raises(ValueError, match=r"corrupt\.nef: not a raw file"):
        read_raw(corrupt)
    with pytest.raises(ValueError, match="cfa_pattern"):
        write_dng(tmp_path / "x.dng", RawFrame(np.zeros((32, 32)), 100.0, cfa_pattern="RGBW"))
    with pytest.raises(ValueError, match="black_level"):
        write_dng(tmp_path / "x.dng", frame(), black_level=60000)


def test_day_to_night_raw_follows_the_photon_transfer_law_in_bayer_dn():
    day = RawFrame(np.full((64, 64), 12000.0, dtype=np.float32), white_level=16383.0)
    noise = ImagingNoise(cameras=["SonyA7S2"], ratio_range=(50, 50), gain_range=(2.0, 2.0), noise="P")
    night, params = day_to_night_raw(day, noise, torch.Generator().manual_seed(0))
    assert night.bayer_dn.shape == (64, 64) and night.white_level == 16383.0
    mean = 12000.0 / 50  # DN: the day signal over the light ratio
    # shot noise only: var = K mean; the variance of 4,096 pixels has relative SE 2.2 %
    assert night.bayer_dn.mean() == pytest.approx(mean, rel=0.01)
    assert night.bayer_dn.var() == pytest.approx(2.0 * mean, rel=0.09)
    again = noise.add_noise(torch.full((1, 1, 64, 64), mean), params)
    assert np.array_equal(again[0, 0].numpy(), night.bayer_dn)  # the record reproduces it


@pytest.mark.parametrize("pattern", ["RGGB", "GRBG", "GBRG", "BGGR"])
def test_preview_develops_every_bayer_phase_to_the_same_colour(pattern):
    # a grey card under the white balance: camera R = 0.5 / 2, G = 0.5, B = 0.5 / 1.6 everywhere
    value = {"R": 0.25, "G": 0.5, "B": 0.5 / 1.6}
    tile = np.array([[value[pattern[0]], value[pattern[1]]], [value[pattern[2]], value[pattern[3]]]])
    card = RawFrame(np.tile(tile, (8, 8)).astype(np.float32) * 1000, white_level=1000.0, cfa_pattern=pattern,
                    white_balance=(2.0, 1.0, 1.6), cam_to_srgb=CAM_TO_SRGB)
    image = preview(card)
    assert image.shape[0] == 3 and image.shape[1] >= 14 and image.shape[2] >= 14
    # white balanced grey 0.5 stays grey (rows of cam_to_srgb sum to 1), gamma 2.2
    assert torch.allclose(image, torch.full_like(image, 0.5 ** (1 / 2.2)), atol=1e-5)
