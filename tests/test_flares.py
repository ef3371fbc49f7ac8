"""Light-source banks: Flare7K folders, the cached procedural bank, in-memory tensors."""

import json
import multiprocessing
import os
import time
import warnings

import cv2
import numpy as np
import pytest
import torch

from daynight_aug import flares
from daynight_aug import io as io_module
from daynight_aug.flares import (
    Flare7KBank,
    LightSourceBank,
    ProceduralBank,
    TensorBank,
    from_description,
)
from daynight_aug.flares import procedural as procedural_module
from daynight_aug.optics import render_light_source

COMPOUND = "Flare7K/Scattering_Flare/Compound_Flare"
# Tiny, fast procedural banks: 64 px, 5 wavelengths (~10 ms per image).
TINY = dict(size=64, wavelengths=5)


def linear(code):
    return (np.asarray(code, dtype=np.float64) / 255.0) ** 2.2


def write_rgb(path, rgb):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


# -- Flare7K ---------------------------------------------------------------------------------

SQUARE_BG = (10, 20, 30)
SQUARE_CORE = (255, 200, 128)
WIDE_BG = (5, 5, 5)
WIDE_CORE = (250, 90, 40)


def square_image():
    """16 x 16: background SQUARE_BG, a 4 x 4 core, one black outlier pixel."""
    rgb = np.empty((16, 16, 3), np.uint8)
    rgb[:] = SQUARE_BG
    rgb[6:10, 6:10] = SQUARE_CORE
    rgb[0, 0] = 0
    return rgb


def wide_image():
    """12 high x 20 wide: background WIDE_BG, a bright stripe in rows 5-6."""
    rgb = np.empty((12, 20, 3), np.uint8)
    rgb[:] = WIDE_BG
    rgb[5:7, 2:18] = WIDE_CORE
    return rgb


@pytest.fixture
def flare_root(tmp_path):
    root = tmp_path / "flares"
    folder = root / COMPOUND
    write_rgb(folder / "a_square.png", square_image())
    write_rgb(folder / "b_wide.png", wide_image())
    ok, encoded = cv2.imencode(".png", square_image())
    data = encoded.tobytes()
    (folder / "c_truncated.png").write_bytes(data[: len(data) // 2])  # valid header, cut short
    (folder / "d_not_an_image.png").write_bytes(b"this is a text file, not a PNG\n")
    (folder / "notes.txt").write_text("ignored: not an image suffix")
    write_rgb(root / "Flare-R/Compound_Flare/r0.png", square_image())
    return root


def load_bank(root, **kwargs):
    with pytest.warns(RuntimeWarning, match=r"skipped 1 unreadable file.*d_not_an_image\.png"):
        return Flare7KBank(root, **kwargs)


def test_flare7k_linearises_and_subtracts_background(flare_root):
    bank = load_bank(flare_root)
    assert len(bank) == 3  # a, b, c: the non-image is skipped at construction
    image = bank[0]
    assert image.shape == (3, 16, 16) and image.dtype == torch.float32
    # 1st percentile of 256 pixels is the 3rd darkest: the background, not the black outlier.
    expected_core = linear(SQUARE_CORE) - linear(SQUARE_BG)
    np.testing.assert_allclose(image[:, 8, 8].numpy(), expected_core, rtol=1e-5)
    assert float(image[0, 8, 8]) == pytest.approx(1.0 - linear(10), rel=1e-6)
    assert float(image[:, 1:5, 1:5].abs().max()) == 0.0  # background -> 0
    assert float(image[:, 0, 0].max()) == 0.0  # the outlier is clipped at 0, not negative
    assert float(image.min()) >= 0.0


def test_flare7k_minimum_background(flare_root):
    bank = load_bank(flare_root, background_percentile=0)
    image = bank[0]
    # The minimum of each channel is the black outlier: nothing is subtracted.
    np.testing.assert_allclose(image[:, 8, 8].numpy(), linear(SQUARE_CORE), rtol=1e-5)
    np.testing.assert_allclose(image[:, 2, 2].numpy(), linear(SQUARE_BG), rtol=1e-5)


def test_flare7k_pads_non_square_to_centred_square(flare_root):
    image = load_bank(flare_root)[1]
    assert image.shape == (3, 20, 20)
    # 12 rows centred in 20: rows 4..15 hold the image, 4 zero rows above and below.
    assert float(image[:, :4].abs().max()) == 0.0
    assert float(image[:, 16:].abs().max()) == 0.0
    np.testing.assert_allclose(
        image[:, 4 + 5, 10].numpy(), linear(WIDE_CORE) - linear(WIDE_BG), rtol=1e-5
    )
    assert float(image[:, 4 + 1, 10].abs().max()) == 0.0  # background inside the image


def test_flare7k_resizes(flare_root):
    native = load_bank(flare_root)
    bank = load_bank(flare_root, size=8)
    for i in range(len(bank)):
        item = bank[i] if i != 2 else None
        if item is not None:
            assert item.shape == (3, 8, 8) and float(item.min()) >= 0
    # 16 -> 8 with INTER_AREA is a 2 x 2 box average in linear light.
    expected = native[0].reshape(3, 8, 2, 8, 2).mean(dim=(2, 4))
    torch.testing.assert_close(bank[0], expected, rtol=1e-5, atol=1e-6)
    assert bank[1].shape == (3, 8, 8)
    assert load_bank(flare_root, size=40)[0].shape == (3, 40, 40)  # enlarging works too


def test_flare7k_skips_unreadable_files_with_one_counted_warning(flare_root):
    bank = load_bank(flare_root)
    assert [p.name for p in bank.skipped] == ["d_not_an_image.png"]
    # The truncated PNG passes the header check and fails to decode on first use: it is
    # replaced by the next decodable image (cyclically: item 0), with one counted warning.
    with pytest.warns(RuntimeWarning, match=r"skipped 2 unreadable file.*d_not_an_image\.png"):
        substitute = bank[2]
    torch.testing.assert_close(substitute, bank[0])
    assert len(bank) == 3
    assert sorted(p.name for p in bank.skipped) == ["c_truncated.png", "d_not_an_image.png"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no second warning, same substitute
        torch.testing.assert_close(bank[-1], bank[0])
        assert [tuple(x.shape) for x in bank] == [(3, 16, 16), (3, 20, 20), (3, 16, 16)]


def test_flare7k_several_subsets(flare_root):
    bank = load_bank(flare_root, subsets=[COMPOUND, "Flare-R/Compound_Flare"])
    assert len(bank) == 4
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        torch.testing.assert_close(bank[3], bank[0])
    assert len(Flare7KBank(flare_root, subsets="Flare-R/Compound_Flare")) == 1


def test_flare7k_sixteen_bit_and_jpeg(tmp_path):
    folder = tmp_path / COMPOUND
    folder.mkdir(parents=True)
    codes = np.full((8, 8, 3), 1000, np.uint16)
    codes[4, 4] = (65535, 30000, 2000)
    assert cv2.imwrite(str(folder / "deep.png"), codes[..., ::-1])
    write_rgb(folder / "photo.JPG", np.full((8, 8, 3), 128, np.uint8))
    bank = Flare7KBank(tmp_path)
    assert len(bank) == 2 and [p.name for p in bank.files] == ["deep.png", "photo.JPG"]
    expected = (np.array([65535, 30000, 2000]) / 65535) ** 2.2 - (1000 / 65535) ** 2.2
    np.testing.assert_allclose(bank[0][:, 4, 4].numpy(), expected, rtol=1e-5)
    assert float(bank[1].abs().max()) < 0.02  # a flat JPEG is all background


def test_flare7k_missing_and_empty_folders(tmp_path, flare_root):
    with pytest.raises(FileNotFoundError, match="nowhere.*Compound_Flare/\\*\\.png"):
        Flare7KBank(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError) as error:
        Flare7KBank(tmp_path)  # root exists, subset folder does not
    assert str(tmp_path / COMPOUND) in str(error.value)
    assert "<root>/Flare7K/Scattering_Flare/Compound_Flare/*.png" in str(error.value)
    empty = tmp_path / "empty"
    (empty / COMPOUND).mkdir(parents=True)
    with pytest.raises(ValueError, match="Flare7KBank.*at least one image") as error:
        Flare7KBank(empty)
    assert str(empty / COMPOUND) in str(error.value)
    bad = tmp_path / "bad"
    (bad / COMPOUND).mkdir(parents=True)
    (bad / COMPOUND / "x.png").write_bytes(b"nope")
    with pytest.raises(ValueError, match="1 image file.*unreadable"):
        Flare7KBank(bad)
    with pytest.raises(ValueError, match="size"):
        Flare7KBank(flare_root, size=0)


def test_flare7k_describe_round_trip(flare_root):
    bank = load_bank(flare_root, subsets=[COMPOUND], size=8)
    description = json.loads(json.dumps(bank.describe()))
    assert description["type"] == "flare7k" and description["root"] == str(flare_root)
    with pytest.warns(RuntimeWarning, match="skipped 1"):
        rebuilt = from_description(description)
    assert isinstance(rebuilt, Flare7KBank) and len(rebuilt) == len(bank)
    torch.testing.assert_close(rebuilt[1], bank[1])
    assert rebuilt.describe() == bank.describe()


# -- ProceduralBank --------------------------------------------------------------------------


def reference(seed, index, size=64, **kwargs):
    """What item ``index`` must hold: the renderer's output, stored as float16."""
    image = render_light_source(np.random.default_rng([seed, index]), size, **kwargs)
    return torch.from_numpy(image.astype(np.float16)).float()


def refuse_to_render(*args, **kwargs):
    raise AssertionError("render_light_source called, but the bank should come from the cache")


def cache_files(folder):
    return sorted(os.listdir(folder))


def test_procedural_bank_deterministic(tmp_path):
    bank = ProceduralBank(count=3, seed=0, cache_dir=tmp_path / "a", progress=False, **TINY)
    same = ProceduralBank(count=3, seed=0, cache_dir=tmp_path / "b", progress=False, **TINY)
    other = ProceduralBank(count=3, seed=1, cache_dir=tmp_path / "a", progress=False, **TINY)
    assert len(bank) == 3 and isinstance(bank, LightSourceBank)
    for i in range(3):
        item = bank[i]
        assert item.shape == (3, 64, 64) and item.dtype == torch.float32
        assert float(item.min()) >= 0 and float(item.max()) == pytest.approx(1.0, abs=1e-3)
        assert torch.equal(item, same[i])
        assert torch.equal(item, reference(0, i, wavelengths=5))
        assert not torch.equal(item, other[i])
    assert not torch.equal(bank[0], bank[1])
    assert torch.equal(bank[-1], bank[2])
    with pytest.raises(IndexError):
        bank[3]
    with pytest.raises(IndexError):
        bank[-4]
    with pytest.raises(TypeError):
        bank[1.0]
    assert torch.equal(bank[np.int64(1)], bank[1])
    bank[0].mul_(0)  # callers get their own tensor
    assert float(bank[0].max()) > 0


def test_procedural_bank_loads_from_cache(tmp_path, monkeypatch, capsys):
    bank = ProceduralBank(count=3, cache_dir=tmp_path, progress=False, **TINY)
    first = [bank[i] for i in range(3)]
    files = cache_files(bank.folder)
    assert files == ["00000.npz", "00001.npz", "00002.npz", "meta.json"]
    meta = json.loads((bank.folder / "meta.json").read_text())
    assert meta["count"] == 3 and meta["render_kwargs"] == {"wavelengths": 5}
    monkeypatch.setattr(procedural_module, "render_light_source", refuse_to_render)
    capsys.readouterr()
    warm = ProceduralBank(count=3, cache_dir=tmp_path, progress=True, **TINY)
    assert capsys.readouterr().err == ""  # no progress bar when nothing is missing
    assert warm.folder == bank.folder
    for i in range(3):
        assert torch.equal(warm[i], first[i])
    # Another count, seed or render option is another cache folder.
    with pytest.raises(AssertionError, match="should come from the cache"):
        ProceduralBank(count=3, cache_dir=tmp_path, progress=False, size=64, wavelengths=6)


def test_procedural_bank_env_var_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path / "env"))
    assert flares.default_cache_dir() == tmp_path / "env" / "light_sources"
    bank = ProceduralBank(count=1, progress=False, **TINY)
    assert bank.folder.parent == tmp_path / "env" / "light_sources"
    assert (bank.folder / "00000.npz").is_file()
    assert bank.describe()["cache_dir"] is None
    # An explicit cache_dir wins over the variable.
    explicit = ProceduralBank(count=1, cache_dir=tmp_path / "mine", progress=False, **TINY)
    assert explicit.folder.parent == tmp_path / "mine"
    monkeypatch.delenv("DAYNIGHT_AUG_CACHE")
    assert flares.default_cache_dir().name == "light_sources"


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "deleted"])
def test_procedural_bank_regenerates_corrupt_file(tmp_path, damage):
    bank = ProceduralBank(count=2, cache_dir=tmp_path, progress=False, **TINY)
    good = bank[1]
    path = bank.path(1)
    data = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"\x00garbage" * 100)
    elif damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    fresh = ProceduralBank(count=2, cache_dir=tmp_path, progress=False, **TINY)
    if damage == "deleted":  # a file removed after construction
        path.unlink()
    with pytest.warns(RuntimeWarning, match=r"light source 1 .*unreadable.*regenerating"):
        item = fresh[1]
    assert torch.equal(item, good)
    assert path.read_bytes() == data  # rewritten, identical
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = ProceduralBank(count=2, cache_dir=tmp_path, progress=False, **TINY)
        assert torch.equal(again[1], good)
    assert not [f for f in cache_files(bank.folder) if f.endswith(".tmp")]


def test_procedural_bank_wrong_content_regenerated(tmp_path):
    bank = ProceduralBank(count=1, cache_dir=tmp_path, progress=False, **TINY)
    good = bank[0]
    item = np.array(bank._item_id(0))
    np.savez_compressed(bank.path(0), image=np.zeros((3, 8, 8), np.float16), item=item)  # wrong shape
    fresh = ProceduralBank(count=1, cache_dir=tmp_path, progress=False, **TINY)
    with pytest.warns(RuntimeWarning, match="expected float16"):
        assert torch.equal(fresh[0], good)


def test_procedural_bank_file_of_another_item_is_regenerated(tmp_path):
    """A file holding a different item (another index, another bank, or written before items
    recorded themselves) is never taken for the one its name says."""
    bank = ProceduralBank(count=2, cache_dir=tmp_path, progress=False, **TINY)
    other = ProceduralBank(count=2, seed=5, cache_dir=tmp_path, progress=False, **TINY)
    good = [bank[0], bank[1]]
    bank.path(0).write_bytes(bank.path(1).read_bytes())  # item 1 under item 0's name
    bank.path(1).write_bytes(other.path(1).read_bytes())  # the same index of another bank
    fresh = ProceduralBank(count=2, cache_dir=tmp_path, progress=False, **TINY)
    for i in range(2):
        with pytest.warns(RuntimeWarning, match=rf"light source {i} .*it records item .*expected .*\"index\":{i}"):
            assert torch.equal(fresh[i], good[i])
    with np.load(bank.path(0)) as data:
        assert json.loads(str(data["item"])) == {
            "format_version": procedural_module.FORMAT_VERSION, "count": 2, "size": 64, "seed": 0,
            "render_kwargs": {"wavelengths": 5}, "index": 0,
        }
    np.savez_compressed(bank.path(0), image=good[0].numpy().astype(np.float16))  # no item recorded
    with pytest.warns(RuntimeWarning, match="it records no item"):
        assert torch.equal(ProceduralBank(count=2, cache_dir=tmp_path, progress=False, **TINY)[0], good[0])


def read_only(monkeypatch):
    """Make the procedural cache unwritable as a read-only folder would: creating a folder or a
    file raises PermissionError. (chmod alone does not stop root, who runs these tests in CI.)"""

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied (read-only cache, simulated)")

    def mkdir(path, *args, **kwargs):  # Path.mkdir(parents=True, exist_ok=True) as in a read-only folder
        if not path.is_dir():
            refuse()

    monkeypatch.setattr(io_module, "_create", refuse)  # the one atomic writer's file creation
    monkeypatch.setattr(procedural_module.Path, "mkdir", mkdir)


def test_procedural_cache_files_follow_the_umask_and_pupil_typos_fail_at_once(tmp_path):
    # mkstemp's 0o600 left a cache built by one user (e.g. root in an image) unreadable to others
    old = os.umask(0o022)
    try:
        bank = ProceduralBank(count=1, cache_dir=tmp_path, progress=False, **TINY)
        bank[0]
    finally:
        os.umask(old)
    assert (bank.path(0).stat().st_mode & 0o777) == 0o644
    with pytest.raises(TypeError, match=r"pupil_kwargs must be a dict of random_pupil keywords.*got \{'defocus_sd': 5\}"):
        ProceduralBank(count=1, cache_dir=tmp_path, progress=False, lazy=True, pupil_kwargs={"defocus_sd": 5})


@pytest.mark.parametrize("damage", ["corrupt", "missing"])
def test_procedural_bank_read_only_cache_falls_back_to_memory(tmp_path, monkeypatch, damage):
    bank = ProceduralBank(count=3, cache_dir=tmp_path, progress=False, **TINY)
    good = [bank[i] for i in range(3)]
    if damage == "corrupt":
        bank.path(1).write_bytes(b"garbage")
    else:
        bank.path(1).unlink()
    before = {name: (bank.folder / name).read_bytes() for name in cache_files(bank.folder)}
    read_only(monkeypatch)
    os.chmod(bank.folder, 0o555)  # read-only for real where the tests do not run as root
    try:
        with pytest.warns(RuntimeWarning) as caught:
            fresh = ProceduralBank(count=3, cache_dir=tmp_path, progress=False, **TINY)
            items = [fresh[i] for i in range(3)]
    finally:
        os.chmod(bank.folder, 0o755)
    messages = [str(w.message) for w in caught]
    assert len(messages) == (2 if damage == "corrupt" else 1)
    assert damage == "missing" or "light source 1" in messages[0] and "unreadable" in messages[0]
    assert "cannot write the light-source cache" in messages[-1] and "PermissionError" in messages[-1]
    assert "rendered into memory only" in messages[-1]
    assert all(torch.equal(a, b) for a, b in zip(items, good))
    assert {name: (bank.folder / name).read_bytes() for name in cache_files(bank.folder)} == before
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one warning per bank: item 1 now comes from memory
        assert torch.equal(fresh[1], good[1])


def test_procedural_bank_unwritable_new_cache_folder_renders_into_memory(tmp_path, monkeypatch):
    read_only(monkeypatch)
    with pytest.warns(RuntimeWarning, match="cannot write the light-source cache") as caught:
        bank = ProceduralBank(count=2, cache_dir=tmp_path / "ro", progress=False, lazy=True, **TINY)
        item = bank[1]
    assert len(caught) == 1 and not (tmp_path / "ro").exists()
    assert torch.equal(item, reference(0, 1, wavelengths=5))


def test_procedural_bank_failed_write_leaves_nothing(tmp_path, monkeypatch):
    def explode(file, **arrays):
        file.write(b"partial")
        raise KeyboardInterrupt  # as if the process were interrupted mid-write

    monkeypatch.setattr(procedural_module.np, "savez_compressed", explode)
    with pytest.raises(KeyboardInterrupt):
        ProceduralBank(count=2, cache_dir=tmp_path, progress=False, **TINY)
    (folder,) = tmp_path.iterdir()
    assert cache_files(folder) == ["meta.json"]
    monkeypatch.undo()
    bank = ProceduralBank(count=2, cache_dir=tmp_path, progress=False, **TINY)
    assert cache_files(folder) == ["00000.npz", "00001.npz", "meta.json"]
    assert torch.equal(bank[1], reference(0, 1, wavelengths=5))


def test_procedural_bank_removes_stale_temp_files(tmp_path):
    bank = ProceduralBank(count=1, cache_dir=tmp_path, progress=False, **TINY)
    stale = bank.folder / ".00000.npz.dead.tmp"
    recent = bank.folder / ".00000.npz.busy.tmp"
    stale.write_bytes(b"left by a killed process")
    recent.write_bytes(b"being written by another process")
    old = time.time() - 7200
    os.utime(stale, (old, old))
    ProceduralBank(count=1, cache_dir=tmp_path, progress=False, **TINY)
    assert not stale.exists() and recent.exists()


def build_in_child(cache_dir, barrier, queue):
    """Spawned process: build the bank at the same moment as its sibling, report checksums."""
    barrier.wait()
    bank = ProceduralBank(count=6, cache_dir=cache_dir, progress=False, **TINY)
    queue.put([float(bank[i].double().sum()) for i in range(len(bank))])


def test_procedural_bank_parallel_construction(tmp_path, monkeypatch):
    context = multiprocessing.get_context("spawn")
    barrier, queue = context.Barrier(2), context.Queue()
    children = [
        context.Process(target=build_in_child, args=(str(tmp_path), barrier, queue))
        for _ in range(2)
    ]
    for child in children:
        child.start()
    sums = [queue.get(timeout=120) for _ in children]
    for child in children:
        child.join(timeout=60)
        assert child.exitcode == 0
    (folder,) = tmp_path.iterdir()
    assert cache_files(folder) == [f"{i:05d}.npz" for i in range(6)] + ["meta.json"]
    monkeypatch.setattr(procedural_module, "render_light_source", refuse_to_render)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every file is whole: nothing to regenerate
        bank = ProceduralBank(count=6, cache_dir=tmp_path, progress=False, **TINY)
        items = [bank[i] for i in range(6)]
    assert sums[0] == sums[1] == [float(x.double().sum()) for x in items]
    monkeypatch.undo()
    assert torch.equal(items[5], reference(0, 5, wavelengths=5))


def test_procedural_bank_describe_round_trip(tmp_path, monkeypatch):
    bank = ProceduralBank(
        count=2, seed=7, cache_dir=tmp_path, progress=False, pupil_kwargs={"defocus_std": 2.0},
        compression=np.float64(0.5), **TINY,
    )
    description = json.loads(json.dumps(bank.describe()))
    assert description == {
        "type": "procedural", "count": 2, "size": 64, "seed": 7, "cache_dir": str(tmp_path),
        "compression": 0.5, "pupil_kwargs": {"defocus_std": 2.0}, "wavelengths": 5,
    }
    monkeypatch.setattr(procedural_module, "render_light_source", refuse_to_render)
    rebuilt = from_description(description)
    assert isinstance(rebuilt, ProceduralBank) and rebuilt.folder == bank.folder
    assert all(torch.equal(rebuilt[i], bank[i]) for i in range(2))
    assert from_description(json.dumps(description)).folder == bank.folder


def test_procedural_bank_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="ProceduralBank.*at least one"):
        ProceduralBank(count=0, cache_dir=tmp_path)
    with pytest.raises(ValueError, match="size"):
        ProceduralBank(count=1, size=4, cache_dir=tmp_path)
    with pytest.raises(ValueError, match="seed"):
        ProceduralBank(count=1, seed=-1, cache_dir=tmp_path)
    with pytest.raises(TypeError, match="unknown render_light_source keyword.*colour"):
        ProceduralBank(count=1, cache_dir=tmp_path, colour=3)
    with pytest.raises(TypeError, match="plain data"):
        ProceduralBank(count=1, cache_dir=tmp_path, pupil=object())
    assert not list(tmp_path.iterdir())  # nothing written for a rejected bank


# -- TensorBank and the protocol ------------------------------------------------------------


def test_tensor_bank():
    images = torch.rand(4, 3, 8, 8)
    bank = TensorBank(images)
    assert len(bank) == 4 and torch.equal(bank[-1], images[3])
    bank[0].zero_()
    assert torch.equal(bank[0], images[0])
    mixed = TensorBank([torch.rand(3, 8, 8, dtype=torch.float64), torch.rand(3, 5, 5)])
    assert mixed[0].dtype == torch.float32 and mixed[1].shape == (3, 5, 5)
    with pytest.raises(IndexError):
        mixed[2]
    with pytest.raises(TypeError, match="cannot be described"):
        bank.describe()


@pytest.mark.parametrize(
    "images, error, match",
    [
        ([], ValueError, "TensorBank.*at least one image"),
        (torch.rand(0, 3, 8, 8), ValueError, "TensorBank.*at least one image"),
        (torch.rand(3, 8, 8), ValueError, r"images: expected a \(N, 3, S, S\)"),
        ("light.png", TypeError, "images: expected"),
        (torch.zeros(2, 3, 8, 8, dtype=torch.uint8), TypeError, r"images\[0\].*floating"),
        (torch.rand(2, 4, 8, 8), ValueError, r"images\[0\].*\(3, S, S\)"),
        (torch.rand(2, 3, 8, 6), ValueError, r"images\[0\].*square"),
        ([torch.rand(3, 8, 8), torch.rand(3, 8, 7)], ValueError, r"images\[1\].*square"),
        ([torch.rand(3, 8, 8), np.ones((3, 8, 8))], TypeError, r"images\[1\].*torch.Tensor"),
        (torch.rand(3, 3, 8, 8).index_put_((torch.tensor([2]),), torch.tensor(float("nan"))),
         ValueError, r"images\[2\].*finite"),
        ([torch.rand(3, 8, 8), torch.full((3, 8, 8), -0.5)], ValueError, r"images\[1\].*>= 0"),
        (torch.rand(2, 3, 8, 8) - torch.tensor([0.0, 2.0]).view(2, 1, 1, 1), ValueError,
         r"images\[1\].*>= 0"),
    ],
)
def test_tensor_bank_validation(images, error, match):
    with pytest.raises(error, match=match):
        TensorBank(images)


def test_from_description_errors():
    with pytest.raises(ValueError, match="'type'"):
        from_description({"count": 3})
    with pytest.raises(ValueError, match="one of"):
        from_description({"type": "lens-flare-zoo"})
    with pytest.raises(TypeError, match="dict"):
        from_description(3)


def test_lazy_procedural_bank_renders_on_first_use(tmp_path):
    bank = ProceduralBank(count=3, cache_dir=tmp_path, progress=False, lazy=True, **TINY)
    assert len(bank) == 3 and not bank.path(0).exists()
    eager = ProceduralBank(count=3, cache_dir=tmp_path / "eager", progress=False, **TINY)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "unreadable" warning for a not-yet-rendered item
        assert torch.equal(bank[2], eager[2])
    assert bank.path(2).exists() and not bank.path(0).exists()


def test_lazy_procedural_bank_is_rebuilt_lazy(tmp_path, monkeypatch):
    """A lazy bank's description keeps it lazy: a worker or a replay rebuilding it from the
    description (as ``daynight-aug render --preset ing_only`` does) renders nothing up front."""
    lazy = ProceduralBank(count=3, cache_dir=tmp_path, progress=False, lazy=True, **TINY)
    assert lazy.describe()["lazy"] is True
    assert "lazy" not in ProceduralBank(count=1, cache_dir=tmp_path, progress=False, **TINY).describe()
    monkeypatch.setattr(procedural_module, "render_light_source", refuse_to_render)
    rebuilt = from_description(json.loads(json.dumps(lazy.describe())))
    assert rebuilt.lazy and rebuilt.describe() == lazy.describe() and not rebuilt.path(0).exists()
