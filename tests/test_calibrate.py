"""Camera calibration round trip: frames of a known camera, drawn with numpy/scipy, calibrated back.

The simulated camera (14-bit, DN with the black level subtracted) has, at three ISOs, system gain
``K`` = 0.25, 1 and 4 DN/e-; read noise of scale ``exp(0.7 log K + log 3)`` DN, Gaussian or
Tukey-lambda with a different shape per ISO; row noise ``exp(0.5 log K + log 0.6)`` DN; a colour
bias per Bayer site; 1 % PRNU on the flats; integer DN (quantised). None of this library's noise
ops draw the frames, so the check is independent of them.

Sample sizes and the tolerances they give (each stated again where it is asserted):

* dark: 8 frames of 128 x 128 per ISO, n = 131,072 read-noise samples and 1,024 row means;
* flats: 6 pairs of 128 x 128 per ISO, exposures at 5-60 % of the white level.
"""

import dataclasses
import functools
import math

import cv2
import numpy as np
import pytest
import torch
from scipy import stats

from daynight_aug import ImagingNoise
from daynight_aug import raw as raw_module
from daynight_aug.cameras import (
    calibrate_isos,
    calibrate_profile,
    frames_by_iso,
    get_camera,
    load_profile,
    profile_from_isos,
    save_profile,
)
from daynight_aug.cli import main
from daynight_aug.raw import RawFrame, write_dng

BIT_DEPTH = 14
WHITE = 2**BIT_DEPTH - 1
GAINS = {400: 0.25, 1600: 1.0, 6400: 4.0}  # ISO -> K, DN/e-
LAMBDAS = {400: 0.05, 1600: 0.15, 6400: -0.1}  # Tukey shapes of the Tukey-lambda camera
READ_SLOPE, READ_BIAS = 0.7, math.log(3.0)
ROW_SLOPE, ROW_BIAS = 0.5, math.log(0.6)
SITE_BIAS = np.array([[0.8, 0.1], [-0.2, 0.6]])  # DN at (0,0), (0,1) / (1,0), (1,1), times (1 + i / 2)
N_DARK, SIZE = 8, 128
FLAT_LEVELS = np.linspace(0.05, 0.6, 6) * WHITE  # DN


def read_scale(gain):
    return math.exp(READ_SLOPE * math.log(gain) + READ_BIAS)


def row_sigma(gain):
    return math.exp(ROW_SLOPE * math.log(gain) + ROW_BIAS)


def read_sigma(iso, kind):
    """True standard deviation of the read noise, DN."""
    scale = read_scale(GAINS[iso])
    return scale if kind == "gaussian" else scale * math.sqrt(stats.tukeylambda.var(LAMBDAS[iso]))


def simulate(iso, kind, rng):
    """``(dark (N, H, W), flats (P, 2, H, W))`` of the simulated camera at ``iso``, integer DN."""
    gain, index = GAINS[iso], list(GAINS).index(iso)
    bias = np.tile(SITE_BIAS * (1 + index / 2), (SIZE // 2, SIZE // 2))

    def read_and_row(count):
        shape = (count, SIZE, SIZE)
        if kind == "gaussian":
            read = rng.normal(0.0, read_scale(gain), shape)
        else:
            read = read_scale(gain) * stats.tukeylambda.rvs(LAMBDAS[iso], size=shape, random_state=rng)
        return read + row_sigma(gain) * rng.normal(size=(count, SIZE, 1)) + bias

    dark = np.round(read_and_row(N_DARK))
    prnu = 1 + 0.01 * rng.normal(size=(SIZE, SIZE))
    electrons = FLAT_LEVELS[:, None, None, None] / gain * prnu
    shot = gain * rng.poisson(np.broadcast_to(electrons, (len(FLAT_LEVELS), 2, SIZE, SIZE)))
    flats = np.round(shot + read_and_row(2 * len(FLAT_LEVELS)).reshape(shot.shape))
    return dark, list(flats)


@functools.lru_cache(maxsize=2)
def calibrate_camera(kind):
    """``(kind, per-ISO calibrations)`` of the simulated camera with ``kind`` read noise."""
    rng = np.random.default_rng(12)
    frames = {iso: simulate(iso, kind, rng) for iso in GAINS}
    dark = {iso: d for iso, (d, _) in frames.items()}
    flats = {iso: f for iso, (_, f) in frames.items()}
    return kind, calibrate_isos(dark, flats, BIT_DEPTH)


@pytest.fixture(params=["gaussian", "tukey"])
def calibrated(request):
    return calibrate_camera(request.param)


def gain_standard_error(iso):
    """SE of K from the least-squares slope through the origin of ``var - var_dark`` on
    ``mu - mu_dark``: each pair's temporal variance ``y`` of n = 128**2 pixel differences has
    SD ``y sqrt(2 / n)``, so ``SE(K) = sqrt(sum x**2 s**2) / sum x**2``."""
    gain = GAINS[iso]
    x = FLAT_LEVELS
    s = (gain * x + read_scale(gain) ** 2) * math.sqrt(2 / SIZE**2)
    return math.sqrt(np.sum(x**2 * s**2)) / np.sum(x**2)


def test_gain_is_recovered_within_3_percent(calibrated):
    _, isos = calibrated
    for result in isos:
        gain = GAINS[int(result.iso)]
        # SE(K)/K is at most 0.61 % (at K = 0.25): 3 % is at least 4.9 standard errors
        assert 4.9 * gain_standard_error(int(result.iso)) / gain < 0.03
        assert result.gain == pytest.approx(gain, rel=0.03)
        assert result.used.all()


def test_read_noise_sigma_within_5_percent_and_tukey_lambda_within_0_05(calibrated):
    kind, isos = calibrated
    n = N_DARK * SIZE**2
    for result in isos:
        iso = int(result.iso)
        # the sample SD of n values has relative SE sqrt(kurtosis - 1) / (2 sqrt(n)): 0.2-0.3 % here
        excess = 0.0 if kind == "gaussian" else float(stats.tukeylambda.stats(LAMBDAS[iso], moments="k"))
        assert 5 * math.sqrt(excess + 2) / (2 * math.sqrt(n)) < 0.05
        assert result.gaussian_sigma == pytest.approx(read_sigma(iso, kind), rel=0.05)
        # Gaussian noise is Tukey-lambda 0.1349 to within its PPCC (Joiner & Rosenblatt 1971)
        truth = 0.1349 if kind == "gaussian" else LAMBDAS[iso]
        # the PPCC lambda of n samples has SE about 1 / sqrt(n) (measured: 0.0070 at n = 20,000 and
        # 0.0023 at 131,072, 12 replicates each); calibration uses 32,768 samples: SE 0.0055,
        # so 0.05 is 9 standard errors
        assert result.tukey_lambda == pytest.approx(truth, abs=0.05)
        if kind == "tukey":
            # the scale follows the probability plot's slope; 5 % holds with the same margin
            assert result.tukey_scale == pytest.approx(read_scale(GAINS[iso]), rel=0.05)
        assert result.ppcc_lambdas[result.ppcc.argmax()] == pytest.approx(result.tukey_lambda, abs=0.06)


def test_row_noise_and_colour_bias(calibrated):
    _, isos = calibrated
    for index, result in enumerate(isos):
        gain = GAINS[int(result.iso)]
        # var(row means) = sigma_row**2 + sigma_read**2 / W from 1,024 rows: relative SE of sigma_row
        # is about sqrt(2 / 1024) / 2 * (1 + sigma_read**2 / (W sigma_row**2)) <= 2.5 %; 12.5 % = 5 SE
        assert result.row_sigma == pytest.approx(row_sigma(gain), rel=0.125)
        # each site mean averages 32,768 values of SD <= 11 DN: SE < 0.07 DN
        expected = SITE_BIAS * (1 + index / 2)
        assert result.color_bias_dn == pytest.approx([expected[0, 0], expected[0, 1], expected[1, 1], expected[1, 0]], abs=0.3)


def test_log_linear_fits_recover_the_slopes_within_0_05(calibrated):
    kind, isos = calibrated
    profile = profile_from_isos(isos, BIT_DEPTH, "simulated")
    log_k = np.log(list(GAINS.values()))
    gaussian_truth = np.polyfit(log_k, np.log([read_sigma(iso, kind) for iso in GAINS]), 1)[0]
    # log sigma per ISO carries an error of <= 0.3 % (read) and 2.5 % (row); over log K in
    # [-1.39, 1.39] the slope's SE is that / 1.96: <= 0.0015 and 0.013, so 0.05 is >= 3.8 SE
    assert profile.gaussian_read.slope == pytest.approx(gaussian_truth, abs=0.05)
    assert profile.row.slope == pytest.approx(ROW_SLOPE, abs=0.05)
    if kind == "tukey":
        assert profile.tukey_read.slope == pytest.approx(READ_SLOPE, abs=0.05)
    else:
        assert profile.gaussian_read.bias == pytest.approx(READ_BIAS, abs=0.02)
        assert profile.gaussian_read.sigma < 0.02  # the simulated camera is exactly log-linear
    assert profile.gain_range == pytest.approx((0.25, 4.0), rel=0.03)
    assert len(profile.tukey_lambdas) == 3 and len(profile.color_bias_dn) == 3


def test_recovered_profile_drives_imaging_noise_with_the_simulated_photon_transfer(tmp_path):
    _, isos = calibrate_camera("gaussian")
    path = save_profile(profile_from_isos(isos, BIT_DEPTH, "simulated"), tmp_path / "my_camera.toml")
    profile = load_profile(path)
    assert profile == profile_from_isos(isos, BIT_DEPTH, "simulated")  # TOML round trip is exact
    noise = ImagingNoise(cameras=[profile], gain_range=(1.0, 1.0), noise="P+N", quantize=True)
    levels = torch.tensor([20.0, 200.0, 2000.0, 8000.0])  # DN
    raw = levels.reshape(-1, 1, 1, 1).expand(-1, 1, SIZE, SIZE).contiguous()
    params = noise.sample_params(raw.shape, torch.Generator().manual_seed(3))
    noisy = noise.add_noise(raw, params).double()
    variance = noisy.var(dim=(1, 2, 3))
    # the simulated camera at K = 1: var = K mu + sigma_read**2 + 1/12 (quantisation)
    expected = 1.0 * levels.double() + read_scale(1.0) ** 2 + 1 / 12
    # each variance of n = 16,384 pixels has relative SE sqrt(2 / n) = 1.1 %; the drawn read sigma
    # adds exp(sigma_hat z) with sigma_hat < 0.02; 6 % is > 4 SE
    assert torch.allclose(variance, expected, rtol=0.06)
    # the mean of n pixels has SE sqrt(var / n): 0.7 DN at 8000 DN (a fixed 0.5 DN was < 1 SE)
    standard_error = torch.sqrt(expected / raw[0].numel())
    assert torch.all((noisy.mean(dim=(1, 2, 3)) - levels.double()).abs() < 5 * standard_error)


def test_calibrate_profile_returns_a_profile_and_errors_name_the_argument():
    rng = np.random.default_rng(5)
    frames = {iso: simulate(iso, "gaussian", rng) for iso in (400, 1600)}
    dark = {iso: d[:2, :32, :32] for iso, (d, _) in frames.items()}
    flats = {iso: [p[:, :32, :32] for p in f] for iso, (_, f) in frames.items()}
    profile = calibrate_profile(dark, flats, BIT_DEPTH, "two-iso")
    assert profile.name == "two-iso" and profile.gaussian_read.sigma == 0.0  # two ISOs: no residual
    with pytest.raises(ValueError, match="flats: expected the ISOs of dark"):
        calibrate_profile(dark, {400: flats[400]}, BIT_DEPTH, "x")
    with pytest.raises(ValueError, match=r"dark\[400\]: expected at least two dark frames"):
        calibrate_profile({**dark, 400: dark[400][:1]}, flats, BIT_DEPTH, "x")
    with pytest.raises(ValueError, match=r"flats\[400\]: expected flat pairs of shape \(P, 2, 32, 32\)"):
        calibrate_profile(dark, {**flats, 400: [p[:, :16] for p in flats[400]]}, BIT_DEPTH, "x")
    with pytest.raises(ValueError, match="below 70%"):
        calibrate_profile(dark, {**flats, 400: [p * 0 + WHITE for p in flats[400]]}, BIT_DEPTH, "x")
    with pytest.raises(ValueError, match="at least two ISOs"):
        calibrate_profile({400: dark[400]}, {400: flats[400]}, BIT_DEPTH, "x")
    with pytest.raises(ValueError, match="bit_depth"):
        calibrate_profile(dark, flats, 0, "x")
    with pytest.raises(TypeError, match="dark: expected a non-empty mapping"):
        calibrate_profile([], flats, BIT_DEPTH, "x")


def test_color_bias_option_adds_the_calibrated_per_site_offsets_at_the_nearest_gain():
    _, isos = calibrate_camera("gaussian")
    profile = profile_from_isos(isos, BIT_DEPTH, "simulated")
    for index, gain in enumerate(GAINS.values()):
        noise = ImagingNoise(cameras=[profile], gain_range=(gain * 1.1, gain * 1.1), noise="N", color_bias=True)
        zero = torch.zeros(1, 1, SIZE, SIZE)  # a full Bayer mosaic, black-subtracted dark raw
        dark = noise.add_noise(zero, noise.sample_params(zero.shape, torch.Generator().manual_seed(index)))[0, 0]
        expected = SITE_BIAS * (1 + index / 2)
        # each site mean averages 4,096 values of read SD <= 8 DN: SE < 0.13 DN; calibration error < 0.07
        for i in (0, 1):
            for j in (0, 1):
                assert dark[i::2, j::2].mean().item() == pytest.approx(expected[i, j], abs=0.6)
        without = ImagingNoise(cameras=[profile], gain_range=(gain * 1.1, gain * 1.1), noise="N")
        assert abs(without.add_noise(zero, noise.sample_params(zero.shape, torch.Generator().manual_seed(index))).mean()) < 0.2


def test_color_bias_layouts_for_eld_cameras_rgb_and_packed_mosaics():
    sony = get_camera("SonyA7S2")
    rows = np.array(sony.color_bias_dn)
    kmin, kmax = sony.gain_range
    # row i of n sits at K_min (K_max / K_min)**(i / (n - 1)); a gain 0.4 rows past row 5 picks row 5
    near_row_5 = kmin * (kmax / kmin) ** (5.4 / (len(rows) - 1))
    for gain, row in ((kmin, rows[0]), (kmax, rows[-1]), (near_row_5, rows[5]), (kmax * 3, rows[-1])):
        noise = ImagingNoise(cameras=["SonyA7S2"], gain_range=(gain, gain), noise="N", color_bias=True)
        params = noise.sample_params(1, torch.Generator().manual_seed(0))
        params = dataclasses.replace(params, gaussian_scale=torch.zeros(1))  # the bias alone
        rgb = noise.add_noise(torch.zeros(1, 3, 2, 2), params)[0, :, 0, 0]
        assert rgb.tolist() == pytest.approx([row[0], (row[1] + row[3]) / 2, row[2]], abs=1e-6)
        packed = noise.add_noise(torch.zeros(1, 4, 2, 2), params)[0, :, 0, 0]  # R, Gr, Gb, B
        assert packed.tolist() == pytest.approx([row[0], row[1], row[3], row[2]], abs=1e-6)
    assert ImagingNoise(color_bias=True).config()["color_bias"] is True
    assert ImagingNoise(**ImagingNoise(color_bias=True).config()).color_bias


def write_camera_folders(root, isos=(400, 1600, 6400), size=48):
    """DARK/ISO<N>/*.dng and FLAT/ISO<N>/*.dng of the simulated Gaussian camera (black level 512)."""
    rng = np.random.default_rng(8)
    for iso in isos:
        dark, flats = simulate(iso, "gaussian", rng)
        for kind, frames in (("dark", dark[:4]), ("flat", np.concatenate(flats))):
            folder = root / kind / f"ISO{iso}"
            folder.mkdir(parents=True)
            for k, bayer in enumerate(frames):
                write_dng(folder / f"{k:04d}.dng", RawFrame(bayer[:size, :size], white_level=WHITE - 512.0), black_level=512)
    return root / "dark", root / "flat"


def test_cli_calibrate_reads_dngs_by_iso_folder_and_writes_profile_and_plots(tmp_path, capsys):
    dark, flat = write_camera_folders(tmp_path)
    out = tmp_path / "profiles" / "my_camera.toml"
    out.parent.mkdir()
    assert main(["calibrate", "--dark", str(dark), "--flat", str(flat), "-o", str(out), "--no-progress"]) == 0
    profile = load_profile(out)
    assert profile.name == "my_camera" and profile.bit_depth == 14  # white level 16383 - 512 -> 14 bits
    # 48 x 48 flats: SE(K)/K is about 1.6 %; 8 % is 5 SE
    assert profile.gain_range == pytest.approx((0.25, 4.0), rel=0.08)
    # 4 dark frames of 48 x 48, n = 9,216: SE of sigma 0.7 %, of log sigma's slope < 0.01
    assert profile.gaussian_read.slope == pytest.approx(READ_SLOPE, abs=0.05)
    for name in ("my_camera_photon_transfer.png", "my_camera_ppcc.png"):
        image = cv2.imread(str(out.parent / name))
        assert image.shape == (480, 640, 3) and (image < 128).any(axis=2).mean() > 0.01  # something drawn
    assert "my_camera_ppcc.png" in capsys.readouterr().out
    ImagingNoise(cameras=[str(out)])  # the written file drives the transform
    # a bit depth below the files' white level would write a profile of the wrong white level
    assert main(["calibrate", "--dark", str(dark), "--flat", str(flat), "-o", str(out), "--no-progress", "--bit-depth", "8"]) == 2
    assert "--bit-depth: the files hold values of 14 bits, more than --bit-depth 8" in capsys.readouterr().err


def test_cli_calibrate_iso_from_metadata_and_errors_name_the_file(tmp_path, capsys, monkeypatch):
    dark, flat = write_camera_folders(tmp_path, isos=(400, 1600))
    stray = flat / "extra.dng"
    write_dng(stray, RawFrame(np.zeros((48, 48)), white_level=WHITE - 512.0), black_level=512)
    assert main(["calibrate", "--dark", str(dark), "--flat", str(flat), "-o", str(tmp_path / "c.toml"), "--no-progress"]) == 2
    assert f"{stray}: no ISO in the file's metadata or in an ISO<N> folder name" in capsys.readouterr().err
    stray.unlink()
    # metadata wins over the folder name: a reader reporting ISO 3200 for every file merges the folders
    real_read = raw_module.read_raw
    monkeypatch.setattr(raw_module, "read_raw", lambda path: dataclasses.replace(real_read(path), iso=3200.0))
    frames, depth = frames_by_iso(dark)
    assert list(frames) == [3200.0] and frames[3200.0].shape == (8, 48, 48) and depth == 14
    assert main(["calibrate", "--dark", str(tmp_path / "none"), "--flat", str(flat), "-o", str(tmp_path / "c.toml")]) == 2
    assert "none: expected a folder of raw files" in capsys.readouterr().err


def test_calibrate_profile_takes_raw_file_paths_per_iso(tmp_path):
    dark_dir, flat_dir = write_camera_folders(tmp_path, isos=(400, 1600))
    dark = {iso: sorted((dark_dir / f"ISO{iso}").iterdir()) for iso in (400, 1600)}
    flats = {iso: sorted((flat_dir / f"ISO{iso}").iterdir()) for iso in (400, 1600)}
    from_paths = calibrate_profile(dark, flats, BIT_DEPTH, "paths")
    frames = {kind: frames_by_iso(folder)[0] for kind, folder in (("dark", dark_dir), ("flat", flat_dir))}
    pairs = {iso: list(stack.reshape(-1, 2, 48, 48)) for iso, stack in frames["flat"].items()}
    assert from_paths == calibrate_profile(frames["dark"], pairs, BIT_DEPTH, "paths")  # same frames, same profile
    with pytest.raises(ValueError, match=r"flats\[400\]: expected an even number of flat files"):
        calibrate_profile(dark, {**flats, 400: flats[400][:-1]}, BIT_DEPTH, "x")


def test_color_bias_refuses_rows_that_are_not_four_sites():
    profile = dataclasses.replace(get_camera("SonyA7S2"), color_bias_dn=((1.0, 2.0, 3.0),))
    with pytest.raises(ValueError, match="colour-bias rows of \\[3\\] values, expected 4"):
        ImagingNoise(cameras=[profile], color_bias=True)
    ImagingNoise(cameras=[profile])  # unused rows are not refused
