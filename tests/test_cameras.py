"""Camera profiles: package data, lookup errors, user files, and the ELD sampler."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from daynight_aug.cameras import NoiseProfile, get_camera, list_cameras, load_profile, resolve_camera
from daynight_aug.cameras.profile import ProfileTable

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "eld_camera_params.json"
ELD_FIVE = ["CanonEOS5D4", "CanonEOS700D", "CanonEOS70D", "NikonD850", "SonyA7S2"]


def test_list_and_sanity_values_from_the_reference():
    assert list_cameras() == ELD_FIVE
    # Gaussian sigma at K = 1 is exp(bias) (reference/README.md "Sanity")
    expected = {"CanonEOS5D4": 4.54, "CanonEOS70D": 7.38, "CanonEOS700D": 8.00, "NikonD850": 2.22, "SonyA7S2": 3.38}
    for name, sigma in expected.items():
        profile = get_camera(name)
        assert profile.gaussian_read.mean_sigma(1.0) == pytest.approx(sigma, abs=0.005)
        assert profile.white_level == 16383 and profile.bit_depth == 14
        assert profile.gain_range[0] < profile.gain_range[1]


@pytest.mark.skipif(not REFERENCE.exists(), reason="shared/reference not beside the checkout")
def test_package_data_equals_the_eld_release():
    ref = json.loads(REFERENCE.read_text())
    for name in ELD_FIVE:
        for profile_name in [k for k in ref[name] if k.startswith("Profile-")]:
            p = get_camera(name, profile_name)
            fits = ref[name][profile_name]
            for ours, theirs in [(p.gaussian_read, "g_scale"), (p.tukey_read, "G_scale"), (p.row, "R_scale")]:
                assert (ours.slope, ours.bias, ours.sigma) == (fits[theirs]["slope"], fits[theirs]["bias"], fits[theirs]["sigma"])
        assert p.gain_range == (ref[name]["Kmin"], ref[name]["Kmax"])
        assert list(p.tukey_lambdas) == ref[name]["G_shape_tukey_lambda"]
        assert [list(r) for r in p.color_bias_dn] == ref[name]["color_bias_DN"]


def test_unknown_camera_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown camera 'iPhone'.*SonyA7S2"):
        get_camera("iPhone")
    with pytest.raises(ValueError, match="profiles"):
        get_camera("SonyA7S2", profile="Profile-9")
    assert get_camera("NikonD850", "Profile-2").row.slope != get_camera("NikonD850").row.slope


@pytest.mark.parametrize("name", ELD_FIVE)
def test_sampler_reproduces_slope_bias_and_residual_sigma(name):
    """Regress log(sigma) on log(K) over many draws; compare with the profile's fit.

    OLS standard errors for n points with residual std s and log K spread sd_x:
    se(slope) = s / (sd_x sqrt(n)), se(bias at mean x) = s / sqrt(n); se(s) ~ s / sqrt(2n).
    """
    profile = get_camera(name)
    n = 40_000
    g = torch.Generator().manual_seed(42)
    lo, hi = profile.gain_range
    log_k = torch.empty(n, dtype=torch.float64).uniform_(math.log(lo), math.log(hi), generator=g)
    draw = profile.sample_noise_params(torch.exp(log_k), generator=g)
    x = log_k.numpy()
    for fit, values in [(profile.gaussian_read, draw.gaussian_scale), (profile.tukey_read, draw.tukey_scale), (profile.row, draw.row_scale)]:
        y = np.log(values.double().numpy())
        slope, bias = np.polyfit(x, y, 1)
        resid = (y - (slope * x + bias)).std(ddof=2)
        se_slope = fit.sigma / (x.std() * math.sqrt(n))
        se_bias = fit.sigma * math.sqrt(1 / n + x.mean() ** 2 / (n * x.var()))
        assert abs(slope - fit.slope) < 5 * se_slope
        assert abs(bias - fit.bias) < 5 * se_bias
        assert abs(resid - fit.sigma) < 5 * fit.sigma / math.sqrt(2 * n)
    # lambdas are drawn uniformly from the profile's list
    values, counts = np.unique(draw.tukey_lambda.numpy(), return_counts=True)
    listed, listed_counts = np.unique(np.float32(profile.tukey_lambdas), return_counts=True)
    assert np.array_equal(values, listed)
    p = listed_counts / listed_counts.sum()
    assert np.all(np.abs(counts / n - p) < 5 * np.sqrt(p * (1 - p) / n))


def _profile_dict():
    return get_camera("SonyA7S2").to_dict() | {"name": "MyCam"}


def test_user_profile_from_json_and_toml(tmp_path):
    data = _profile_dict()
    path = tmp_path / "mycam.json"
    path.write_text(json.dumps(data))
    assert load_profile(path) == NoiseProfile.from_dict(data)
    assert resolve_camera(str(path)).name == "MyCam"
    fit = lambda f: f"slope = {f['slope']!r}\nbias = {f['bias']!r}\nsigma = {f['sigma']!r}\n"
    toml = (
        f'name = "TomlCam"\ngain_range = {data["gain_range"]!r}\ntukey_lambdas = {data["tukey_lambdas"]!r}\n'
        f"[gaussian_read]\n{fit(data['gaussian_read'])}[tukey_read]\n{fit(data['tukey_read'])}[row]\n{fit(data['row'])}"
    )
    (tmp_path / "cam.toml").write_text(toml)
    profile = load_profile(tmp_path / "cam.toml")
    assert profile.name == "TomlCam" and profile.tukey_read == get_camera("SonyA7S2").tukey_read


@pytest.mark.parametrize(
    "change, message",
    [
        ({"gain_range": [1.0, 0.5]}, r"mycam.json.gain_range: expected \[K_min, K_max\]"),
        ({"row": {"slope": 1.0, "bias": 0.0}}, r"mycam.json.row.sigma: expected a number, got None"),
        ({"tukey_lambdas": []}, "mycam.json.tukey_lambdas: expected a non-empty list"),
        ({"bit_depth": 40}, "mycam.json.bit_depth"),
        ({"gaussian_read": "4.0"}, "mycam.json.gaussian_read: expected dict, got str"),
    ],
)
def test_user_profile_errors_name_the_bad_field(tmp_path, change, message):
    path = tmp_path / "mycam.json"
    path.write_text(json.dumps(_profile_dict() | change))
    with pytest.raises(ValueError, match=message):
        load_profile(path)


def test_missing_field_and_bad_suffix(tmp_path):
    data = _profile_dict()
    del data["row"]
    with pytest.raises(ValueError, match="profile.row: missing required field"):
        NoiseProfile.from_dict(data)
    with pytest.raises(ValueError, match=r"expected a .json or .toml file"):
        load_profile(tmp_path / "cam.yaml")
    assert resolve_camera(get_camera("SonyA7S2").to_dict()) == get_camera("SonyA7S2")
    with pytest.raises(TypeError, match="camera: expected a NoiseProfile"):
        resolve_camera(3)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"tukey_lambdas": [-50.0]}, r"mycam.json.tukey_lambdas: expected shapes in \[-0.5, 0.5\]"),
        ({"tukey_lambdas": [0.1, 0.9]}, "mycam.json.tukey_lambdas"),
        ({"exposure": 1.0}, "mycam.json: unknown field 'exposure'; known: name, gain_range"),
        ({"row": {"slope": 0.5, "bias": -0.6, "sigma": 0.3, "offset": 1}}, "mycam.json.row: unknown field 'offset'"),
        ({"row": {"slope": 0.5, "bias": 12.0, "sigma": 0.3}}, r"mycam.json.row: expected a fitted sigma of at most the white level \(16383 DN\)"),
        ({"tukey_read": {"slope": 0.5, "bias": 0.5, "sigma": 3.0}}, r"mycam.json.tukey_read.sigma: expected a residual std .* in \[0, 1\]"),
        ({"bit_depth": True}, "mycam.json.bit_depth: expected an integer"),
        ({"color_bias_dn": [["a"]]}, "mycam.json.color_bias_dn: expected a list of rows of numbers"),
        ({"color_bias_gains": [1.0]}, r"mycam.json.color_bias_gains: expected one gain > 0 \(DN/e-\) per colour-bias row \(18\)"),
    ],
)
def test_profile_values_are_bounded_and_unknown_fields_refused(tmp_path, change, message):
    path = tmp_path / "mycam.json"
    path.write_text(json.dumps(_profile_dict() | change))
    with pytest.raises(ValueError, match=message):
        load_profile(path)


def test_colour_bias_rows_at_their_own_gains_are_looked_up_by_the_nearest():
    # a calibration's rows sit at its ISOs' gains, however spaced; without gains, rows are taken
    # as evenly spaced in log K over gain_range (ELD's bins)
    rows = [[1.0] * 4, [2.0] * 4, [3.0] * 4]
    base = _profile_dict() | {"gain_range": [0.25, 4.0], "color_bias_dn": rows}
    at_gains = ProfileTable([NoiseProfile.from_dict(base | {"color_bias_gains": [0.25, 3.5, 4.0]})])
    evenly = ProfileTable([NoiseProfile.from_dict(base)])
    gain = torch.tensor([0.3, 1.0, 3.4, 3.9])
    camera = torch.zeros(4, dtype=torch.long)
    assert at_gains.color_bias(camera, gain)[:, 0].tolist() == [1.0, 2.0, 2.0, 3.0]
    assert evenly.color_bias(camera, gain)[:, 0].tolist() == [1.0, 2.0, 3.0, 3.0]
    assert NoiseProfile.from_dict(base | {"color_bias_gains": [0.25, 3.5, 4.0]}).to_dict()["color_bias_gains"] == [0.25, 3.5, 4.0]
    built = dataclasses.replace(NoiseProfile.from_dict(base), color_bias_gains=(1.0, 0.0))  # not through from_dict
    with pytest.raises(ValueError, match=r"profile 'MyCam' has colour-bias gains \[1.0, 0.0\], expected one gain > 0 \(DN/e-\) per row \(3\)"):
        ProfileTable([built]).color_bias(camera[:1], gain[:1])


def test_every_built_in_profile_lies_within_the_bounds():
    from daynight_aug.cameras import TUKEY_LAMBDA_RANGE

    for name in list_cameras():
        p = get_camera(name)
        assert all(TUKEY_LAMBDA_RANGE[0] <= v <= TUKEY_LAMBDA_RANGE[1] for v in p.tukey_lambdas)
    assert get_camera("NikonD850", "Profile-2").profile == "Profile-2"


@pytest.mark.parametrize("suffix, text", [(".json", '{"name": "x",'), (".toml", 'name = "x"\ngain_range = [0.1,')])
def test_profile_syntax_errors_name_the_file(tmp_path, suffix, text):
    path = tmp_path / f"broken{suffix}"
    path.write_text(text)
    with pytest.raises(ValueError, match=rf"broken\{suffix}: not a valid {suffix[1:].upper()} camera profile \("):
        load_profile(path)
    with pytest.raises(ValueError, match=rf"broken\{suffix}"):
        resolve_camera(path)  # a pathlib.Path is a path too
