"""BrightnessPeak with re-rendering from depth."""

import json
import math

import pytest
import torch

from daynight_aug import BrightnessPeak, BrightnessPeakParams
from daynight_aug.functional.camera import default_intrinsics, flat_ground_depth
from synthetic import blob_bank


def gen(seed):
    return torch.Generator().manual_seed(seed)


H, W = 48, 96


def scene(batch=2, scale=1.0):
    """A level road 1.65 m below the camera (rows below the horizon), a wall at 30 m above it."""
    k = default_intrinsics(H, W, batch).clone()
    depth = flat_ground_depth(k, 1.65, batch, (H, W))
    depth = torch.where(torch.isfinite(depth), depth, torch.full((), 30.0)).clamp(max=30.0)
    return torch.rand(batch, 3, H, W, generator=gen(0)) * 0.6 + 0.2, depth * scale, k


def test_reflections_light_the_road_and_params_record_the_geometry():
    bp = BrightnessPeak(blob_bank())
    image, depth, k = scene()
    plain, p = bp(image, generator=gen(1), return_params=True)
    lit, q = bp(image, generator=gen(1), return_params=True, depth=depth, intrinsics=k, camera_height=None)
    assert torch.equal(q.metric_scale, torch.ones(2)) and not q.scale_fallback.any()
    assert torch.isfinite(q.light_position[q.light_mask]).all()
    assert (lit >= plain - 1e-6).all() and (lit - plain).max() > 0.01  # reflections only add light
    # replay of the resolved record, also through JSON
    assert torch.equal(bp.apply(image, q, depth=depth, intrinsics=k, camera_height=None), lit)
    r = BrightnessPeakParams.from_dict(json.loads(json.dumps(q.to_dict(), allow_nan=False)))
    assert torch.equal(bp.apply(image, r, depth=depth, intrinsics=k, camera_height=None), lit)


def test_lights_sit_in_front_of_the_scene_and_within_25_m():
    bp = BrightnessPeak(blob_bank())
    image, depth, k = scene(batch=8)
    _, q = bp(image, generator=gen(2), return_params=True, depth=depth, intrinsics=k, camera_height=None)
    z = q.light_position[..., 2][q.light_mask]
    assert z.max() <= 25.0 and z.min() > 0
    xy = q.light_xy * torch.tensor([W, H]) - 0.5
    col = xy[..., 0].round().clamp(0, W - 1).long()
    row = xy[..., 1].round().clamp(0, H - 1).long()
    scene_z = depth[torch.arange(8)[:, None], 0, row, col]
    assert (q.light_position[..., 2] <= scene_z + 1e-5)[q.light_mask].all()


def test_up_to_scale_depth_is_made_metric_from_the_camera_height():
    bp = BrightnessPeak(blob_bank())
    image, depth, k = scene()
    metric, q_metric = bp(image, generator=gen(3), return_params=True, depth=depth, intrinsics=k, camera_height=None)
    scaled, q = bp(image, generator=gen(3), return_params=True, depth=depth * 0.37, intrinsics=k, camera_height=1.65)
    assert torch.allclose(q.metric_scale, torch.full((2,), 1 / 0.37), rtol=1e-3) and not q.scale_fallback.any()
    assert torch.allclose(q.light_position, q_metric.light_position, rtol=1e-3, atol=1e-3)
    assert (scaled - metric).abs().max() < 0.02


def test_no_ground_falls_back_and_says_so():
    bp = BrightnessPeak(blob_bank())
    image = torch.rand(1, 3, H, W, generator=gen(4))
    wall = torch.full((1, 1, H, W), 6.0)
    out, q = bp(image, generator=gen(5), return_params=True, depth=wall, intrinsics=default_intrinsics(H, W), camera_height=1.65)
    assert q.scale_fallback.all() and torch.equal(q.metric_scale, torch.ones(1))
    assert torch.isfinite(out).all()


def test_invalid_depth_pixels_get_no_reflection():
    bp = BrightnessPeak(blob_bank())
    image, depth, k = scene(batch=1)
    holes = depth.clone()
    holes[..., 30:40, 10:60] = 0.0
    holes[..., 40:44, 10:60] = math.inf
    holes[..., 44:46, 10:60] = math.nan
    plain = bp.apply(image, bp.sample_params(1, gen(6)))
    out, q = bp(image, generator=gen(6), return_params=True, depth=holes, intrinsics=k, camera_height=None)
    assert torch.isfinite(out).all()
    inner = (slice(None), slice(None), slice(31, 45), slice(11, 59))  # away from the holes' rims
    assert torch.equal(out[inner], plain[inner])


def test_batch_equals_samples_with_depth():
    bp = BrightnessPeak(blob_bank())
    image, depth, k = scene(batch=3)
    out, q = bp(image, generator=gen(7), return_params=True, depth=depth, intrinsics=k, camera_height=None)
    for i in range(3):
        single = bp.apply(image[i : i + 1], q.select(i), depth=depth[i : i + 1], intrinsics=k[i : i + 1], camera_height=None)
        assert torch.equal(single, out[i : i + 1])


def test_flat_ground_mode_lights_only_below_the_horizon():
    bp = BrightnessPeak(blob_bank())
    image = torch.rand(1, 3, H, W, generator=gen(8)) * 0.5 + 0.25
    p = bp.sample_params(1, gen(9))
    plain = bp.apply(image, p)
    flat = bp.apply(image, p, flat_ground=True, camera_height=1.65)
    horizon = H // 2
    assert torch.equal(flat[..., : horizon - 1, :], plain[..., : horizon - 1, :])
    assert (flat[..., horizon + 1 :, :] - plain[..., horizon + 1 :, :]).max() > 0


def test_paper_normals_option_runs_and_differs():
    image, depth, k = scene(batch=1)
    exact = BrightnessPeak(blob_bank())(image, generator=gen(10), depth=depth, intrinsics=k, camera_height=None)
    paper = BrightnessPeak(blob_bank(), normals="paper")(image, generator=gen(10), depth=depth, intrinsics=k, camera_height=None)
    assert torch.isfinite(paper).all() and not torch.equal(exact, paper)


def test_depth_and_intrinsics_are_validated():
    bp = BrightnessPeak(blob_bank())
    image, depth, k = scene()
    with pytest.raises(ValueError, match=r"depth: expected shape \(2, 1, 48, 96\)"):
        bp(image, depth=depth[..., :-1], intrinsics=k)
    with pytest.raises(ValueError, match="intrinsics: re-rendering from depth needs"):
        bp(image, depth=depth)
    with pytest.raises(ValueError, match=r"intrinsics: expected shape \(2, 3, 3\), \(1, 3, 3\) or \(3, 3\) for the batch of .*, got \(3, 3, 3\)"):
        bp(image, depth=depth, intrinsics=torch.eye(3).expand(3, 3, 3))
    with pytest.raises(ValueError, match="camera_height"):
        bp(image, depth=depth, intrinsics=k, camera_height=-1.0)
    with pytest.raises(ValueError, match="normals"):
        BrightnessPeak(blob_bank(), normals="smooth")


def test_half_resolution_shading_matches_full_resolution():
    image, depth, k = scene(batch=2)
    outs = {}
    for scale in (1.0, 0.5):
        bp = BrightnessPeak(blob_bank(), shading_scale=scale)
        outs[scale] = bp(image, generator=gen(11), depth=depth, intrinsics=k, camera_height=None)
    diff = (outs[1.0] - outs[0.5]).abs().flatten()
    # smooth shading: small everywhere but at the wall/road depth edge (a few pixels)
    assert diff.mean() < 0.005 and torch.quantile(diff, 0.99) < 0.02
    with pytest.raises(ValueError, match="shading_scale"):
        BrightnessPeak(blob_bank(), shading_scale=0.0)


def test_flat_ground_takes_the_camera_matrix_in_every_accepted_shape():
    # (3, 3), (1, 3, 3) and (B, 3, 3) give the same night; a float64 matrix is cast to the image's
    bp = BrightnessPeak(blob_bank())
    image, _, k = scene()
    p = bp.sample_params(2, gen(7))
    nights = [
        bp.apply(image, bp.resolve(p, image, flat_ground=True, camera_height=1.65, intrinsics=m), flat_ground=True, camera_height=1.65, intrinsics=m)
        for m in (k, k[0], k[:1], k.double())
    ]
    assert all(torch.equal(n, nights[0]) for n in nights[1:])
    assert (nights[0] - bp.apply(image, p)).abs().max() > 1e-3  # the ground was lit
    with pytest.raises(ValueError, match=r"intrinsics: expected shape \(2, 3, 3\), \(1, 3, 3\) or \(3, 3\) for the batch of .*, got \(3, 3, 3\)"):
        bp(image, generator=gen(7), flat_ground=True, camera_height=1.65, intrinsics=k[:1].expand(3, 3, 3))
    with pytest.raises(TypeError, match="intrinsics: expected a floating-point tensor"):
        bp(image, generator=gen(7), flat_ground=True, camera_height=1.65, intrinsics=k.long())


@pytest.mark.parametrize("lighting", ["paper", "physical"])
def test_paper_normals_do_not_depend_on_the_shading_resolution(lighting):
    # the paper formula differentiates depth per image pixel: at shading_scale 0.5 a shading pixel
    # spans two of them (unscaled, the road's normals tilted and its light grew by a quarter)
    image, depth, k = scene(batch=1)
    image = torch.full_like(image, 0.5)
    added = {}
    for scale in (1.0, 0.5):
        bp = BrightnessPeak(blob_bank(), lighting=lighting, normals="paper", shading_scale=scale)
        p = bp.resolve(bp.sample_params(1, gen(3)), image, depth=depth, intrinsics=k, camera_height=None)
        added[scale] = bp.reflections(image, p, bp.light_sources(p, "cpu"), depth, k).sum().item()
    assert added[1.0] > 0 and abs(added[0.5] / added[1.0] - 1) < 0.03
