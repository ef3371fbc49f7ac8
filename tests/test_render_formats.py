"""``daynight-aug render`` keeps each input's format: bit depth, grey, alpha (issue 10, item 13)."""

import cv2
import numpy as np
import pytest
import torch
from PIL import Image

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise
from daynight_aug.flares import ProceduralBank
from daynight_aug.io import check_writable, load_image, read_image, save_image
from daynight_aug.render import render_folder, rerender

H, W = 24, 32


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path / "cache"))


def bank():
    return ProceduralBank(count=1, size=16, progress=False, lazy=True)


def identity():
    """A pipeline whose stages never fire: the night image is the day image."""
    return DayToNight(BrightnessPeak(bank()), ImagingNoise(), 0.0, 0.0, seed=1)


def noise_only():
    return DayToNight(BrightnessPeak(bank()), ImagingNoise(), 0.0, 1.0, seed=1)


def random_pixels(dtype, channels, seed=0):
    rng = np.random.default_rng(seed)
    shape = (H, W) if channels == 1 else (H, W, channels)
    if dtype == np.float32:
        return rng.random(shape, dtype=np.float32)
    high = np.iinfo(dtype).max
    return rng.integers(high // 8, high - high // 8, shape, endpoint=True).astype(dtype)


def decoded(path):
    """The file's samples as stored, in RGB(A) order."""
    array = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if array.ndim == 3:
        array = cv2.cvtColor(array, cv2.COLOR_BGR2RGB if array.shape[2] == 3 else cv2.COLOR_BGRA2RGBA)
    return array


# name -> (dtype, channels) of lossless inputs
LOSSLESS = {
    "rgb16.png": (np.uint16, 3),
    "rgba8.png": (np.uint8, 4),
    "rgba16.png": (np.uint16, 4),
    "grey8.png": (np.uint8, 1),
    "grey16.png": (np.uint16, 1),
    "rgb16.tif": (np.uint16, 3),
    "float.tiff": (np.float32, 3),
    "rgba8.bmp": (np.uint8, 4),
    "rgb8.png": (np.uint8, 3),
}


@pytest.fixture
def day(tmp_path):
    root = tmp_path / "day"
    for seed, (name, (dtype, channels)) in enumerate(LOSSLESS.items()):
        save_image(root / name, random_pixels(dtype, channels, seed))
    return root


def test_every_layout_passes_through_an_identity_render_unchanged(day, tmp_path):
    summary = render_folder(day, tmp_path / "night", identity(), progress=False)
    assert summary.rendered == len(LOSSLESS) and not summary.failed
    for name, (dtype, channels) in LOSSLESS.items():
        source, out = decoded(day / name), decoded(tmp_path / "night" / name)
        assert out.dtype == dtype and out.shape == source.shape, name
        assert np.array_equal(out, source), name  # 16-bit, grey, alpha and float kept exactly
    assert np.any(decoded(tmp_path / "night" / "rgb16.png") % 257)  # not 8-bit values scaled up


@pytest.mark.parametrize("name", ["rgba16.png", "grey16.png", "grey8.png", "float.tiff"])
def test_a_night_render_keeps_the_layout_and_the_alpha_and_replays_exactly(day, tmp_path, name):
    out = tmp_path / "night"
    render_folder(day, out, noise_only(), progress=False)
    source, night = decoded(day / name), decoded(out / name)
    assert night.dtype == source.dtype and night.shape == source.shape
    if source.ndim == 3 and source.shape[2] == 4:
        assert np.array_equal(night[..., 3], source[..., 3])  # alpha copied unchanged
        assert not np.array_equal(night[..., :3], source[..., :3])  # the colour was rendered
    else:
        assert not np.array_equal(night, source)
    if source.dtype == np.uint16:
        assert np.any(night % 257)  # rendered at 16 bits, not through 8
    assert np.array_equal(rerender(out, name), night)


def test_grey_is_rendered_as_rgb_and_written_as_its_luma(tmp_path):
    grey = random_pixels(np.uint16, 1)
    save_image(tmp_path / "day" / "g.png", grey)
    pipeline = noise_only()
    render_folder(tmp_path / "day", tmp_path / "night", pipeline, progress=False)
    rgb = torch.from_numpy(np.repeat(grey[None].astype(np.float32) / 65535, 3, axis=0))
    night = pipeline(rgb, key=(0, 0))
    luma = 0.299 * night[0] + 0.587 * night[1] + 0.114 * night[2]
    expected = (luma.clamp(0, 1) * 65535).round().numpy().astype(np.uint16)
    assert np.abs(decoded(tmp_path / "night" / "g.png").astype(int) - expected).max() <= 1
    assert not torch.equal(night[0], night[1])  # the RGB night differs per channel


def test_grey_with_alpha_comes_back_as_rgba(tmp_path):
    """OpenCV writes no grey + alpha files: documented as RGBA, alpha kept."""
    la = np.stack([random_pixels(np.uint8, 1, 1), random_pixels(np.uint8, 1, 2)], axis=-1)
    (tmp_path / "day").mkdir()
    Image.fromarray(la, "LA").save(tmp_path / "day" / "la.png")
    render_folder(tmp_path / "day", tmp_path / "night", identity(), progress=False)
    out = decoded(tmp_path / "night" / "la.png")
    assert out.shape == (H, W, 4) and np.array_equal(out[..., 3], la[..., 1])
    assert all(np.array_equal(out[..., c], la[..., 0]) for c in range(3))


def test_read_image_layouts_and_exif_orientation(tmp_path):
    grey = random_pixels(np.uint16, 1)
    stored = read_image(save_image(tmp_path / "g.png", grey))
    assert stored.dtype == np.uint16 and stored.grey and stored.alpha is None
    assert stored.rgb.shape == (3, H, W) and torch.equal(stored.rgb[0], stored.rgb[2])
    assert torch.equal(stored.rgb[0], torch.from_numpy(grey.astype(np.float32) / 65535))
    rgba = random_pixels(np.uint8, 4)
    stored = read_image(save_image(tmp_path / "a.png", rgba))
    assert np.array_equal(stored.alpha, rgba[..., 3]) and not stored.grey
    assert np.array_equal(stored.pixels_like(stored.rgb), rgba)
    # a JPEG's EXIF orientation is applied, as before (6: rotate 90 degrees clockwise)
    photo = Image.fromarray(random_pixels(np.uint8, 3))
    exif = photo.getexif()
    exif[0x0112] = 6
    photo.save(tmp_path / "o.jpg", exif=exif)
    assert load_image(tmp_path / "o.jpg").shape == (3, W, H)


def test_read_image_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="image file not found.*missing.png"):
        read_image(tmp_path / "missing.png")
    with pytest.raises(ValueError, match="expected an image file, got the folder"):
        read_image(tmp_path)
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(ValueError, match="cannot read an image"):
        read_image(tmp_path / "empty.png")
    cv2.imwrite(str(tmp_path / "int16.tif"), np.zeros((4, 4), np.int16))
    with pytest.raises(ValueError, match="uint8, uint16 or float32.*got 1 channel.*int16"):
        read_image(tmp_path / "int16.tif")


@pytest.mark.parametrize(
    "name, dtype, channels, message",
    [
        ("x.txt", np.uint8, 3, r"cannot write images as '\.txt'"),
        ("x.jpg", np.uint16, 3, r"'\.jpg' files cannot hold uint16"),
        ("x.bmp", np.uint16, 1, r"'\.bmp' files cannot hold uint16"),
        ("x.png", np.float32, 3, r"'\.png' files cannot hold float32"),
        ("x.jpg", np.uint8, 4, r"'\.jpg' files cannot hold an alpha channel"),
        ("x.png", np.uint8, 2, r"channels: expected 1 .grey., 3 .RGB. or 4 .RGBA., got 2"),
        ("x.png", np.int32, 3, "dtype: expected uint8, uint16 or float32 pixels, got int32"),
    ],
)
def test_save_image_refuses_what_the_format_would_silently_lose(tmp_path, name, dtype, channels, message):
    """OpenCV would write 8 bits for 16, or drop the alpha, without a word."""
    with pytest.raises(ValueError, match=message):
        check_writable(tmp_path / name, dtype, channels)
    with pytest.raises(ValueError, match=message):
        save_image(tmp_path / name, np.zeros((4, 4, channels), dtype))
    assert not list(tmp_path.iterdir())


def test_save_image_refuses_arrays_that_are_not_images(tmp_path):
    with pytest.raises(ValueError, match=r"pixels: expected an \(H, W\), \(H, W, 3\) or \(H, W, 4\) array, got \(4,\)"):
        save_image(tmp_path / "x.png", np.zeros(4, np.uint8))
    with pytest.raises(ValueError, match="got list"):
        save_image(tmp_path / "x.png", [[0, 1]])
