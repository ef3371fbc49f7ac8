"""The two lighting models of the re-rendering, light placement, roll-off and the night preset."""

import dataclasses
import math

import pytest
import torch

from daynight_aug import BrightnessPeak, DayToNight
from daynight_aug.functional import geometry, ground, shading
from daynight_aug.functional.flare import LUMA, composite_gamma, soft_add
from daynight_aug.io import default_depth, default_photo, to_tensor
from daynight_aug.functional.camera import default_intrinsics, flat_ground_depth

from conftest import generator as gen
from synthetic import blob_bank

WHITE = 254.5 / 255


def luminance(image):
    return float(sum(w * image[..., c, :, :].mean() for c, w in enumerate(LUMA)))


@pytest.fixture(scope="module")
def motorcycle_half():
    """The Middlebury motorcycle at half size with its metric depth and intrinsics."""
    image, (depth, k) = default_photo()[None], default_depth()
    full = tuple(image.shape[-2:])
    image = torch.nn.functional.interpolate(image, scale_factor=0.5, mode="area")
    depth = torch.nn.functional.interpolate(depth[None], size=image.shape[-2:], mode="nearest")
    return image, depth, geometry.resize_intrinsics(k, full, tuple(image.shape[-2:]))


def test_physical_lighting_on_a_real_photo_does_not_flood(motorcycle_half):
    image, depth, k = motorcycle_half
    bp = BrightnessPeak(blob_bank())
    paper = BrightnessPeak(blob_bank(), lighting="paper")
    was_white = (image >= WHITE).any(1)
    points = geometry.backproject(depth, k)
    valid = depth[0, 0] > 0
    clipped, clipped_paper, near, far = [], [], [], []
    for key in range(10):
        aux = dict(depth=depth, intrinsics=k, camera_height=None)
        params = bp.resolve(bp.sample_params(1, gen(key)), image, **aux)
        out = bp.apply(image, params, **aux)
        assert torch.isfinite(out).all() and 0 <= out.min() and out.max() <= 1
        clipped.append(float(((out >= WHITE).any(1) & ~was_white).float().mean()))
        reflected = bp.reflections(image, params, bp.light_sources(params, "cpu"), depth, k[None]).sum(1)[0]
        distance = (points[0][None] - params.light_position[0, :, :, None, None]).norm(dim=1).min(0).values
        near.append(reflected[valid & (distance < 1)].mean().nan_to_num(0.0))
        far.append(reflected[valid & (distance > 3)].mean().nan_to_num(0.0))
        if key < 5:
            out_paper = paper(image, generator=gen(key), **aux)
            clipped_paper.append(float(((out_paper >= WHITE).any(1) & ~was_white).float().mean()))
    assert float(torch.tensor(clipped).median()) <= 0.05
    assert float(torch.tensor(clipped_paper).median()) > 0.1  # the paper's model floods this scene
    assert torch.stack(near).mean() >= 10 * torch.stack(far).mean()


def test_physical_reflections_replay_and_batched_keys_equal_per_sample(motorcycle_half):
    """With per-pixel albedo: on the real photo and depth, where reflections do fire, a batch
    with keys gives each sample's night bit for bit, and its record replays bit-identically."""
    image, depth, k = motorcycle_half
    batch, depths = torch.cat([image, image.flip(-1)]), torch.cat([depth, depth.flip(-1)])
    d = DayToNight.preset("physical", seed=5, bank=blob_bank())
    aux = dict(intrinsics=k, camera_height=None)
    keys = torch.tensor([[0, 3], [0, 4]])
    night, params = d(batch, key=keys, depth=depths, return_params=True, **aux)
    lights = d.bpg.light_sources(params.bpg, "cpu")
    reflected = d.bpg.reflections(batch, params.bpg, lights, depths, k.expand(2, 3, 3))
    assert (reflected.amax((1, 2, 3)) > 0.01).all()  # both samples are re-rendered
    for i in range(2):
        one = d(batch[i], key=tuple(keys[i].tolist()), depth=depths[i], **aux)
        assert torch.equal(one, night[i])
    assert torch.equal(d.apply(batch, params, depth=depths, **aux), night)


def checkerboard(h=64, w=128, square=8):
    """sRGB-encoded checkerboard of 0.03 and 0.7 squares, and the masks of the dark and bright
    squares' interiors (2 px in from their edges; all of each square below 8 px)."""
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    dark = ((yy // square + xx // square) % 2 == 0)
    margin = 2 if square >= 8 else 0
    inner = ((yy % square) >= margin) & ((yy % square) < square - margin) & ((xx % square) >= margin) & ((xx % square) < square - margin)
    image = torch.where(dark, 0.03, 0.7).expand(1, 3, h, w).contiguous()
    return image, dark & inner, ~dark & inner


def reflected_on(images, lighting, shading_scale, h, w):
    """The reflections (B, 3, H, W) of one light 2 m up and 6 m ahead on a level ground 1.65 m
    below the camera, on each of ``images`` (list of (1, 3, H, W))."""
    k = default_intrinsics(h, w)
    depth = flat_ground_depth(k, 1.65, 1, (h, w))
    bp = BrightnessPeak(blob_bank(), lighting=lighting, shading_scale=shading_scale, k_s=0.0)
    params = bp.resolve(bp.sample_params(1, gen(3)), images[0], flat_ground=True)
    params = dataclasses.replace(params, light_position=torch.tensor([[[0.0, -2.0, 6.0]]]).expand_as(params.light_position).contiguous())
    lights = bp.light_sources(params, "cpu")
    return [bp.reflections(image, params, lights, depth, k) for image in images], params


@pytest.mark.parametrize("square, shading_scale", [(4, 0.5), (4, 1.0), (64, 0.5), (64, 1.0)])
def test_physical_checkerboard_albedo_is_per_pixel(square, shading_scale):
    """Issue 18: the dark squares of a 4-px checkerboard got 0.84 of the bright squares'
    reflected light at the default shading scale (0.36 at 1.0; 64-px squares: 0.02) when the
    albedo was box-filtered at the shading resolution. Now 0.0015 at each: the albedo ratio
    (0.03 / 0.7) ** g_f plus the dielectric specular, which no albedo weights."""
    h, w = 128, 256
    image, dark, bright = checkerboard(h, w, square)
    black, white = torch.zeros_like(image), torch.ones_like(image)
    (added, specular, irradiance), params = reflected_on([image, black, white], "physical", shading_scale, h, w)
    lit = irradiance.sum(1)[0] > 1e-3 * irradiance.sum(1).max()
    total = added.sum(1)[0]
    ratio = total[dark & lit].mean() / total[bright & lit].mean()
    assert ratio <= 0.25  # the bound (measured: 0.0015)
    # per pixel, at every square edge too: the diffuse part is the pixel's own albedo times the
    # irradiance (a white image's diffuse part), the specular part is the black image's
    rho = image[0, 0] ** params.gamma[0]
    diffuse, unit = (added - specular)[0], (irradiance - specular)[0]
    on = lit & (unit.sum(0) > 1e-6)
    assert torch.allclose(diffuse[:, on], rho[on] * unit[:, on], rtol=1e-4, atol=1e-7)


def test_paper_checkerboard_keeps_the_paper_material():
    # the paper's K_d = k_d I_p / max_c I_p: every grey is the same reflector; compare the
    # per-pixel ratio to a uniform grey image's, so the falloff cancels
    image, dark, bright = checkerboard()
    (added, uniform), _ = reflected_on([image, torch.full_like(image, 0.5)], "paper", 1.0, *image.shape[-2:])
    added, uniform = added.sum(1)[0], uniform.sum(1)[0]
    lit = added > 1e-3 * added.max()
    ratio = added[(dark | bright) & lit] / uniform[(dark | bright) & lit]
    assert torch.allclose(ratio, torch.ones(()), atol=1e-4)


def test_street_lamp_pool_falls_off_as_cos3_over_h2():
    h, w, height, lamp = 96, 160, 1.65, 6.0
    k = default_intrinsics(h, w)
    depth = flat_ground_depth(k, height, 1, (h, w))
    points = geometry.backproject(depth, k)
    normals, valid = geometry.depth_to_normals_and_mask(depth, k)
    points = torch.where(valid, points, math.nan)
    foot = torch.tensor([0.5, height, 8.0])
    light = (foot - torch.tensor([0.0, lamp, 0.0]))[None, None]
    albedo = torch.full((1, 3, h, w), 0.5)
    j = 20.0
    def shade(rho):
        return shading.physical_reflections(points, normals, rho, light, torch.ones(1, 1, 3), torch.tensor([[j]]), specular_f0=0.0)

    out = shade(albedo) - shade(torch.zeros_like(albedo))  # the Lambertian part (Schlick's F > 0 at grazing even for F0 = 0)
    r = (points - light[0, 0, :, None, None]).norm(dim=1)[0]
    cos = lamp / r
    expected = 0.5 * j * cos**3 / lamp**2
    ok = valid[0, 0]
    assert torch.allclose(out[0, 0][ok], expected[ok], rtol=1e-4, atol=1e-7)
    # the pool peaks at the pixel nearest the foot of the lamp
    peak = out[0, 0].nan_to_num(0).argmax()
    nearest = (points[0] - foot[:, None, None]).norm(dim=0).nan_to_num(1e9).argmin()
    assert peak == nearest


def test_physical_specular_is_energy_conserving_and_fresnel_weighted():
    # a surface facing a light head-on, viewed head-on: F = F0 and the lobe peak (n + 8) / 8
    points = torch.tensor([0.0, 0.0, 2.0]).reshape(1, 3, 1, 1)
    normals = torch.tensor([0.0, 0.0, -1.0]).reshape(1, 3, 1, 1)
    light = torch.tensor([[[0.0, 0.0, 0.0]]])
    out = shading.physical_reflections(points, normals, torch.zeros(1, 3, 1, 1), light, torch.ones(1, 1, 3), torch.tensor([[4.0]]), shininess=16)
    assert torch.allclose(out, torch.full_like(out, 0.04 * 24 / 8 * 4.0 / 4.0), rtol=1e-5)
    white = shading.physical_reflections(points, normals, torch.ones(1, 3, 1, 1), light, torch.ones(1, 1, 3), torch.tensor([[4.0]]), specular_f0=0.0)
    assert torch.allclose(white, torch.ones_like(white))  # white Lambertian at 2 m of J = 4


def test_rolloff_keeps_unlit_pixels_and_approaches_white_smoothly():
    base = torch.linspace(0, 0.99, 100)
    assert torch.equal(soft_add(base, torch.zeros(100)), base)
    assert (soft_add(base, torch.full((100,), 1e3)) <= 1).all()
    big = soft_add(base, torch.full((100,), 2.0))
    assert (big > base).all() and (big <= 1).all() and (big[:50] < 0.99).all()
    assert (big.diff() >= 0).all()  # monotone in the base
    small = soft_add(torch.tensor([0.1]), torch.tensor([1e-4]))
    assert torch.allclose(small, torch.tensor([0.1001]), atol=1e-7)  # slope 1 at small additions
    image = torch.rand(2, 3, 8, 8, generator=gen(1))
    lit = composite_gamma(image, torch.full_like(image, 5.0), torch.ones(2), torch.full((2,), 2.0), rolloff=True)
    assert lit.max() <= 1 and (lit > 0.9).all()


def test_paper_lighting_adds_reflections_after_eq4(motorcycle_half):
    image, depth, k = motorcycle_half
    bp = BrightnessPeak(blob_bank(), lighting="paper")
    assert bp.placement == "paper" and not bp.rolloff and bp.shininess == 8
    aux = dict(depth=depth, intrinsics=k, camera_height=None)
    params = bp.resolve(bp.sample_params(1, gen(5)), image, **aux)
    out = bp.apply(image, params, **aux)
    without = bp.apply(image, params)
    reflected = bp.reflections(image, params, bp.light_sources(params, "cpu"), depth, k[None])
    assert torch.allclose(out, (without + reflected).clamp(0, 1), atol=1e-6)


def test_height_placement_puts_street_lamps_up_and_headlights_low():
    h, w = 64, 192
    bp = BrightnessPeak(blob_bank(), scale_range=(0.5, 0.5), intensity_range=(2.0, 2.0))
    image = torch.full((8, 3, h, w), 0.5)
    params = bp.resolve(bp.sample_params(8, gen(2)), image, flat_ground=True, camera_height=1.65)
    xy, pos, mask = params.light_xy, params.light_position, params.light_mask
    k = default_intrinsics(h, w)
    above = (xy[..., 1] * h - 0.5) < k[0, 1, 2]
    height = 1.65 - pos[..., 1]  # metres above the road (y down)
    lamps, heads = mask & above, mask & ~above
    assert lamps.any() and heads.any()
    z_ok = pos[..., 2] >= 1.0 - 1e-6
    assert z_ok[mask].all()
    # lamps below 25 m reach their sampled height in [4, 10] m unless capped at max_light_depth
    capped = pos[..., 2] >= 24.5 - 1e-3  # 25 m less the minimum distance to the sky behind
    assert ((height >= 4 - 1e-4) & (height <= 10 + 1e-4))[lamps & ~capped].all()
    # headlights reach theirs unless held at 1 m from the camera or 0.5 m before the road
    road = geometry.light_depth_limit(xy * torch.tensor([w, h]) - 0.5, flat_ground_depth(k, 1.65, 8, (h, w)), 25.0)
    held = (pos[..., 2] <= 1.0 + 1e-4) | (pos[..., 2] >= road - 0.5 - 1e-4)
    assert (~held & heads).any()
    assert ((height >= 0.5 - 1e-4) & (height <= 1.2 + 1e-4))[heads & ~held].all()


def test_lights_keep_the_minimum_distance_to_the_surface_behind_them(motorcycle_half):
    image, depth, k = motorcycle_half
    for placement in ("height", "paper"):
        bp = BrightnessPeak(blob_bank(), placement=placement)
        params = bp.resolve(bp.sample_params(12, gen(8)), image.expand(12, -1, -1, -1), depth=depth.expand(12, -1, -1, -1), intrinsics=k, camera_height=None)
        pixel = params.light_xy * torch.tensor([image.shape[-1], image.shape[-2]]) - 0.5
        limit = geometry.light_depth_limit(pixel, depth.expand(12, -1, -1, -1), 25.0)
        gap = limit - params.light_position[..., 2]
        required = torch.minimum(torch.full_like(limit, 0.5), limit / 2)
        assert (gap >= required - 1e-5)[params.light_mask].all()


def wall_depth(b, h=48, w=64):
    return torch.full((b, 1, h, w), 3.0)  # a fronto-parallel wall: no ground


def test_up_to_scale_depth_without_ground_skips_reflections_or_raises():
    image = torch.full((1, 3, 48, 64), 0.5)
    k = default_intrinsics(48, 64)
    bp = BrightnessPeak(blob_bank())
    out, params = bp(image, generator=gen(0), depth=wall_depth(1), intrinsics=k, return_params=True)
    assert bool(params.scale_fallback.all())
    assert torch.equal(out, bp.apply(image, params))  # no reflection added
    metric = bp(image, generator=gen(0), depth=wall_depth(1), intrinsics=k, camera_height=None)
    assert not torch.equal(metric, out)  # metric depth (camera_height=None) does get them
    with pytest.raises(ValueError, match="no ground plane"):
        BrightnessPeak(blob_bank(), on_scale_failure="raise")(image, generator=gen(0), depth=wall_depth(1), intrinsics=k)


def scene_depth(b, h=48, w=96):
    """A road with a box on it, metric, as depth up to scale (x 0.37)."""
    k = default_intrinsics(h, w)
    depth = flat_ground_depth(k, 1.65, 1, (h, w)).clone()
    depth[..., 30:40, 40:60] = depth[..., 30:40, 40:60].clamp(max=6.0)
    return (depth * 0.37).expand(b, -1, -1, -1).contiguous(), k


@pytest.mark.parametrize("mode", ["depth", "flat_ground"])
def test_batched_keys_equal_their_samples(mode):
    depth, k = scene_depth(12)
    image = torch.rand(12, 3, *depth.shape[-2:], generator=gen(4))
    pipeline = DayToNight(BrightnessPeak(blob_bank()), None, 1.0, 0.0, seed=3)
    aux = dict(depth=depth, intrinsics=k) if mode == "depth" else dict(flat_ground=True)
    keys = [(0, 30 + i) for i in range(12)]

    def aux_of(sl):
        return {name: (v[sl] if name == "depth" else v) for name, v in aux.items()}

    singles = [pipeline(image[i : i + 1], key=[keys[i]], **aux_of(slice(i, i + 1))) for i in range(12)]
    assert not torch.equal(singles[0], singles[1])
    for b in range(2, 13):
        batch = pipeline(image[:b], key=keys[:b], **aux_of(slice(0, b)))
        assert torch.equal(batch, torch.cat(singles[:b]))


def test_default_intrinsics_scale_kitti_per_axis():
    k = default_intrinsics(256, 768)
    assert k[0, 0, 0] == pytest.approx(768 * 721.5377 / 1242)
    assert k[0, 1, 1] == pytest.approx(256 * 721.5377 / 375)  # 492.6 px


@pytest.mark.parametrize(
    "kwargs",
    [dict(k_d=math.nan), dict(k_s=math.inf), dict(shininess=-8), dict(reflection_gain=math.inf),
     dict(specular_f0=1.5), dict(min_light_distance=0), dict(lighting="pbr"), dict(placement="random"),
     dict(light_intensity_range=(0, 1)), dict(exposure_target_range=(0.5, 2)), dict(background_darken_range=(0.5, 1.5))],
)
def test_bad_lighting_constants_are_refused(kwargs):
    name = next(iter(kwargs)).replace("_range", "")
    with pytest.raises(ValueError, match=name):
        BrightnessPeak(blob_bank(), **kwargs)


@pytest.mark.parametrize("height", [0.0, -1.0, math.nan, math.inf])
def test_bad_camera_height_is_refused_on_every_path(height):
    image = torch.full((1, 3, 32, 48), 0.5)
    bp = BrightnessPeak(blob_bank())
    with pytest.raises(ValueError, match="camera_height"):
        bp(image, generator=gen(0), flat_ground=True, camera_height=height)
    with pytest.raises(ValueError, match="camera_height"):
        bp(image, generator=gen(0), depth=torch.ones(1, 1, 32, 48), intrinsics=default_intrinsics(32, 48), camera_height=height)


def test_night_preset_is_dark_finite_and_replayable(motorcycle_half):
    from skimage import data

    image, depth, k = motorcycle_half
    night = DayToNight.preset("night", seed=0, bank=blob_bank())
    aux = dict(depth=depth, intrinsics=k, camera_height=None)
    values = []
    for key in range(6):
        out, params = night(image, key=(0, key), return_params=True, **aux)
        assert torch.isfinite(out).all() and 0 <= out.min() and out.max() <= 1
        assert torch.equal(night.apply(image, params, **aux), out)
        values.append(luminance(out))
    assert luminance(image) > 0.4 and sum(values) / len(values) <= 0.15
    for name in ("astronaut", "chelsea", "coffee"):
        photo = torch.nn.functional.interpolate(to_tensor(getattr(data, name)())[None], scale_factor=0.5, mode="area")
        outs = [luminance(night(photo, key=(0, key))) for key in range(4)]
        assert sum(outs) / len(outs) <= 0.15


def test_auto_exposure_only_darkens():
    from daynight_aug.functional.flare import auto_exposure

    image = torch.full((2, 3, 4, 4), 0.5)
    lights = torch.zeros_like(image)
    lights[1] = 4.0
    e = auto_exposure(image, lights, torch.ones(2), torch.full((2,), 2.0), torch.tensor([0.5, 0.5]))
    assert e[0] == 1 and e[1] == pytest.approx(0.5)  # mean 0.25 stays; a white-clipped frame halves


def test_up_to_scale_depth_fits_the_ground_once(monkeypatch):
    """The scale fit's plane serves the height placement too (the fit is most of resolve's time)."""
    depth, k = scene_depth(2)
    calls = []
    fit = ground.ground_plane
    monkeypatch.setattr(ground, "ground_plane", lambda *a, **kw: calls.append(1) or fit(*a, **kw))
    bp = BrightnessPeak(blob_bank())
    image = torch.full((2, 3, *depth.shape[-2:]), 0.5)
    params = bp.resolve(bp.sample_params(2, gen(1)), image, depth=depth, intrinsics=k)
    assert len(calls) == 1 and not params.scale_fallback.any()
    scale, fallback, _ = ground.ground_scale(depth, k, 1.65)
    assert torch.equal(params.metric_scale, scale) and torch.equal(params.scale_fallback, fallback)
