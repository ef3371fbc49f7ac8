"""Coarse material and Phong reflections (paper appendix "Details of Re-rendering")."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from daynight_aug.functional import geometry
from daynight_aug.functional.shading import box_mean3, coarse_material, phong_reflections


def one_point(p, n, light, kd=1.0, ks=0.0, rgb=(1.0, 0.5, 0.25), s_f=1.0):
    """Shade a single point ``p`` with normal ``n`` under one light; returns (3,) values."""
    points = torch.tensor(p, dtype=torch.float64).reshape(1, 3, 1, 1)
    normals = torch.tensor(n, dtype=torch.float64).reshape(1, 3, 1, 1)
    normals = normals / normals.norm()
    out = phong_reflections(
        points, normals, torch.full((1, 3, 1, 1), kd, dtype=torch.float64), torch.full((1, 1, 1, 1), ks, dtype=torch.float64),
        torch.tensor([[light]], dtype=torch.float64), torch.tensor([[rgb]], dtype=torch.float64),
        torch.ones(1, 1, dtype=torch.bool), torch.tensor([s_f], dtype=torch.float64),
    )
    return out[0, :, 0, 0]


def test_point_below_a_light_gets_kd_if_sf_over_r_squared():
    # ground point 3 m ahead, normal up (-y), light 2 m above it
    out = one_point([0.0, 1.5, 3.0], [0, -1, 0], [0.0, -0.5, 3.0], kd=2.0, s_f=1.5)
    expected = 1.5 * torch.tensor([1.0, 0.5, 0.25], dtype=torch.float64) * 2.0 / 2.0**2
    assert torch.allclose(out, expected, rtol=1e-12)


def test_inverse_square_falloff():
    near = one_point([0.0, 1.5, 3.0], [0, -1, 0], [0.0, 0.5, 3.0])
    far = one_point([0.0, 1.5, 3.0], [0, -1, 0], [0.0, -0.5, 3.0])
    assert torch.allclose(near / far, torch.full((3,), 4.0, dtype=torch.float64), rtol=1e-12)


def test_no_light_behind_a_surface():
    # light below the ground (behind the surface), diffuse and specular both zero
    out = one_point([0.0, 1.5, 3.0], [0, -1, 0], [0.0, 3.0, 3.0], kd=2.0, ks=5.0)
    assert torch.equal(out, torch.zeros(3, dtype=torch.float64))


def test_specular_peaks_at_the_mirror_direction():
    p = torch.tensor([0.0, 1.5, 4.0], dtype=torch.float64)
    n = torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64)
    view = -p / p.norm()
    mirror = 2 * (view @ n) * n - view  # direction from p toward which the camera's ray reflects
    values = []
    for angle in np.linspace(-0.3, 0.3, 13):  # tilt the light direction away from the mirror one
        c, s = math.cos(angle), math.sin(angle)
        direction = torch.tensor([mirror[0], c * mirror[1] - s * mirror[2], s * mirror[1] + c * mirror[2]])
        light = (p + 2.0 * direction / direction.norm()).tolist()
        values.append(float(one_point(p.tolist(), n.tolist(), light, kd=0.0, ks=1.0, rgb=(1, 1, 1))[0]))
    assert int(np.argmax(values)) == 6  # angle 0: the exact mirror direction
    assert values[6] == pytest.approx(1.0 / 2.0**2, rel=1e-9)  # (R . V)^8 = 1 at r = 2 m


def test_invalid_pixels_get_nothing_and_output_is_finite():
    g = torch.Generator().manual_seed(0)
    points = torch.rand(1, 3, 4, 4, dtype=torch.float64, generator=g) + torch.tensor([0, 0, 2.0], dtype=torch.float64).reshape(1, 3, 1, 1)
    points[0, :, 1, 1] = math.nan
    normals = torch.zeros(1, 3, 4, 4, dtype=torch.float64)
    normals[:, 2] = -1
    normals[0, :, 2, 2] = 0  # undefined normal
    kd, ks = coarse_material(torch.rand(1, 3, 4, 4, dtype=torch.float64, generator=g))
    out = phong_reflections(points, normals, kd, ks, torch.tensor([[[0.0, 0.0, 1.0]]], dtype=torch.float64),
                            torch.ones(1, 1, 3, dtype=torch.float64), torch.ones(1, 1, dtype=torch.bool), 1.0)
    assert torch.isfinite(out).all()
    assert out[0, :, 1, 1].abs().max() == 0 and out[0, :, 2, 2].abs().max() == 0
    assert out[0, :, 0, 0].min() > 0


def test_coarse_material_matches_the_paper():
    image = torch.rand(2, 3, 9, 11, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    kd, ks = coarse_material(image)
    pooled = F.avg_pool2d(image, 3, stride=1, padding=1, count_include_pad=False)
    assert torch.allclose(kd, 2 * pooled / (pooled.amax(1, keepdim=True) + 1e-8), atol=1e-12)
    assert torch.allclose(ks, 5 * pooled.mean(1, keepdim=True), atol=1e-12)
    assert torch.allclose(box_mean3(image), pooled, atol=1e-12)


def motorcycle():
    from skimage.data import stereo_motorcycle

    left, _, disparity = stereo_motorcycle()
    f, baseline, doffs = 994.978, 0.193001, 31.086  # Middlebury 2014 calibration at this size
    depth = np.where(np.isfinite(disparity), f * baseline / (disparity + doffs), 0.0)
    h, w = disparity.shape
    k = torch.tensor([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    image = torch.from_numpy(left.transpose(2, 0, 1).astype(np.float32) / 255)[None]
    return image, torch.from_numpy(depth.astype(np.float32))[None, None], k[None]


def test_real_depth_reflections_fall_off_with_distance_and_skip_invalid_pixels():
    image, depth, k = motorcycle()
    image, depth = image[..., ::2, ::2].contiguous(), depth[..., ::2, ::2].contiguous()  # half size: speed
    k = k.clone()
    k[:, :2] /= 2
    points = geometry.backproject(depth, k)
    normals, valid = geometry.depth_to_normals_and_mask(depth, k)
    assert torch.allclose(normals.norm(dim=1)[valid[:, 0]], torch.ones(()), atol=1e-5)
    light = torch.tensor([[[0.0, -0.5, 2.0]]])
    kd, _ = coarse_material(image)
    out = phong_reflections(torch.where(valid, points, math.nan), normals, kd, torch.zeros_like(kd[:, :1]), light,
                            torch.ones(1, 1, 3), torch.ones(1, 1, dtype=torch.bool), 1.0)
    assert torch.isfinite(out).all()
    assert out[:, :, ~valid[0, 0]].abs().max() == 0  # no reflection where depth is invalid
    r = (points - light[0, 0, :, None, None]).norm(dim=1)[0]
    lit = valid[0, 0] & (out[0].sum(0) > 0)
    near = lit & (r < r[lit].median())
    assert out[0].sum(0)[near].mean() > 2 * out[0].sum(0)[lit & ~near].mean()


@pytest.mark.parametrize("size, new_size", [((128, 384), (256, 768)), ((18, 26), (37, 53)), ((5, 7), (5, 7)), ((1, 1), (3, 4)), ((9, 12), (4, 5))])
def test_upsample_on_cpu_equals_bilinear_interpolation(size, new_size):
    from daynight_aug.functional.shading import upsample

    x = torch.rand(2, 3, *size, generator=torch.Generator().manual_seed(0)) * 4.0
    reference = F.interpolate(x, size=new_size, mode="bilinear", align_corners=False)
    out = upsample(x, new_size)
    assert out.shape == reference.shape and (out - reference).abs().max() <= 1e-5
    grad = x.clone().requires_grad_()
    upsample(grad, new_size).sum().backward()  # autograd: the torch path
    assert torch.isfinite(grad.grad).all()
    assert torch.equal(upsample(x.double(), new_size), F.interpolate(x.double(), size=new_size, mode="bilinear", align_corners=False))


def test_reflections_refuses_bad_inputs_naming_them():
    from daynight_aug.functional.shading import reflections

    image, depth = torch.rand(1, 3, 8, 12), torch.full((1, 1, 8, 12), 5.0)
    k = torch.tensor([[[10.0, 0, 6], [0, 10.0, 4], [0, 0, 1]]])
    lights = (torch.zeros(1, 2, 3), torch.ones(1, 2, 3), torch.ones(1, 2), torch.full((1,), 2.2))
    out = reflections(image, depth, k, *lights)
    assert out.shape == image.shape and torch.isfinite(out).all()
    with pytest.raises(ValueError, match=r"metric_depth: expected shape \(1, 1, 8, 12\).*got \(1, 8, 12\)"):
        reflections(image, depth[0], k, *lights)
    with pytest.raises(ValueError, match=r"light_rgb: expected shape \(1, 2, 3\).*got \(1, 3, 3\)"):
        reflections(image, depth, k, lights[0], torch.ones(1, 3, 3), *lights[2:])
    with pytest.raises(ValueError, match=r"gamma: expected shape \(1,\)"):
        reflections(image, depth, k, *lights[:3], torch.tensor(2.2))
    with pytest.raises(TypeError, match="intrinsics: expected a torch.Tensor, got list"):
        reflections(image, depth, k.tolist(), *lights)
    with pytest.raises(ValueError, match=r"lighting: expected one of \('physical', 'paper'\), got 'phong'"):
        reflections(image, depth, k, *lights, lighting="phong")
    with pytest.raises(ValueError, match="normals: expected one of"):
        reflections(image, depth, k, *lights, normals="sobel")
    with pytest.raises(ValueError, match=r"shading_scale: expected a number in \(0, 1\], got 0"):
        reflections(image, depth, k, *lights, shading_scale=0)
    with pytest.raises(ValueError, match=r"shading_scale: expected a number in \(0, 1\], got '0.5'"):
        reflections(image, depth, k, *lights, shading_scale="0.5")
    with pytest.raises(ValueError, match=r"add_to: expected shape \(1, 3, 8, 12\)"):
        reflections(image, depth, k, *lights, add_to=torch.zeros(1, 3, 8, 8))
