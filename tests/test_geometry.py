"""Scene geometry: back-projection, exact and paper normals, camera-height scale, light positions."""

import functools
import math

import kornia
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from daynight_aug.functional import cpu
from daynight_aug.functional import ground as ground_fit
from daynight_aug.functional.geometry import (
    backproject,
    depth_to_normals,
    depth_to_normals_and_mask,
    light_depth_limit,
    light_positions,
)
from daynight_aug.functional.ground import ground_plane, ground_scale
from daynight_aug.functional.kernels import geometry as geometry_kernel

F64 = torch.float64


# ----------------------------------------------------------------------------------------------
# synthetic scenes (float64, analytic)
# ----------------------------------------------------------------------------------------------


def camera(f, height, width, dtype=F64):
    """Pinhole K with the principal point at the image centre ((W-1)/2, (H-1)/2), (1, 3, 3)."""
    return torch.tensor([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], dtype=dtype)[None]


def rays(k, height, width):
    """K^-1 [u, v, 1] of every pixel centre, (3, H, W); u = column, v = row."""
    k = k[0].to(F64)
    v, u = torch.meshgrid(torch.arange(height, dtype=F64), torch.arange(width, dtype=F64), indexing="ij")
    y = (v - k[1, 2]) / k[1, 1]
    return torch.stack([(u - k[0, 2] - k[0, 1] * y) / k[0, 0], y, torch.ones_like(u)])


def plane_depth(normal, distance, k, height, width, max_depth=math.inf):
    """Depth of the plane n . P = -distance (n faces the camera); +inf where the ray misses it."""
    n = torch.as_tensor(normal, dtype=F64)
    n = n / n.norm()
    dot = (n[:, None, None] * rays(k, height, width)).sum(0)
    z = torch.where(dot < 0, -distance / dot, torch.full_like(dot, math.inf))
    z = torch.where(z <= max_depth, z, torch.full_like(z, math.inf))
    return z[None, None], n


def rotation(pitch_deg=0.0, roll_deg=0.0, yaw_deg=0.0):
    p, r, y = (math.radians(a) for a in (pitch_deg, roll_deg, yaw_deg))
    rx = torch.tensor([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]], dtype=F64)
    ry = torch.tensor([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]], dtype=F64)
    rz = torch.tensor([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]], dtype=F64)
    return rz @ rx @ ry


def ground(k, height, width, camera_height=1.65, pitch_deg=0.0, roll_deg=0.0, max_depth=80.0):
    """A road under a camera pitched down by ``pitch_deg`` and rolled by ``roll_deg``; sky = +inf."""
    up = rotation(pitch_deg, roll_deg) @ torch.tensor([0.0, -1.0, 0.0], dtype=F64)
    return plane_depth(up, camera_height, k, height, width, max_depth)


def box_scene(k, height, width):
    """A box rotated 35 deg about y (and tilted 10 deg about x) in front of a wall at z = 12 m.

    Returns depth (1, 1, H, W), analytic normals facing the camera (3, H, W), face labels (H, W).
    """
    r = rays(k, height, width)
    rot = rotation(pitch_deg=10.0, yaw_deg=35.0)  # box axes in the camera frame (columns)
    centre = torch.tensor([0.3, 0.2, 6.0], dtype=F64)
    half = torch.tensor([1.0, 0.8, 1.2], dtype=F64)
    origin = rot.T @ -centre  # camera centre in the box frame
    direction = torch.einsum("ij,jhw->ihw", rot.T, r)
    safe = torch.where(direction.abs() < 1e-12, torch.full_like(direction, 1e-12), direction)
    t1, t2 = (-half[:, None, None] - origin[:, None, None]) / safe, (half[:, None, None] - origin[:, None, None]) / safe
    near, far = torch.minimum(t1, t2), torch.maximum(t1, t2)
    t_near, axis = near.max(0)
    hit = (t_near <= far.min(0).values) & (t_near > 0)
    face_normal_box = -torch.sign(direction.gather(0, axis[None]))[0]
    normal_box = torch.zeros_like(r)
    normal_box.scatter_(0, axis[None], face_normal_box[None])
    normal_box_cam = torch.einsum("ij,jhw->ihw", rot, normal_box)
    wall = 12.0
    box_hit = hit & (t_near < wall)
    depth = torch.where(box_hit, t_near, torch.full_like(t_near, wall))
    wall_normal = torch.tensor([0.0, 0.0, -1.0], dtype=F64)[:, None, None].expand_as(r)
    normals = torch.where(box_hit[None], normal_box_cam, wall_normal)
    labels = torch.where(box_hit, axis * 2 + (face_normal_box > 0).long(), torch.full_like(axis, 6))
    return depth[None, None], normals, labels


def interior(labels, radius=2):
    """Pixels whose (2 radius + 1)^2 window holds one label and lies inside the image."""
    lab = labels.to(F64)[None, None]
    hi = torch.nn.functional.max_pool2d(lab, 2 * radius + 1, 1, radius)
    lo = -torch.nn.functional.max_pool2d(-lab, 2 * radius + 1, 1, radius)
    same = (hi == lo)[0, 0]
    same[:radius], same[-radius:], same[:, :radius], same[:, -radius:] = False, False, False, False
    return same


def angle_deg(a, b):
    """Angle between (.., 3, H, W) unit vector fields, degrees."""
    return torch.rad2deg(torch.acos((a * b).sum(-3).clamp(-1, 1)))


@functools.lru_cache(maxsize=1)
def motorcycle():
    """Middlebury motorcycle: depth = f B / (d + doffs) (m), invalid (+inf) disparity -> 0."""
    skdata = pytest.importorskip("skimage.data")
    _, _, disparity = skdata.stereo_motorcycle()
    f, baseline, doffs = 994.978, 0.193001, 31.086
    d = torch.from_numpy(np.ascontiguousarray(disparity)).to(F64)
    depth = torch.where(torch.isfinite(d), f * baseline / (d + doffs), torch.zeros_like(d))[None, None]
    h, w = depth.shape[-2:]
    return depth, camera(f, h, w)  # principal point assumed at the image centre


# ----------------------------------------------------------------------------------------------
# back-projection
# ----------------------------------------------------------------------------------------------


def test_backproject_pixel_centre_convention_and_kornia():
    k = torch.tensor([[[500.0, 2.0, 30.0], [0.0, 480.0, 20.0], [0.0, 0.0, 1.0]]], dtype=F64)
    depth = 1.0 + torch.rand(1, 1, 40, 64, dtype=F64, generator=torch.Generator().manual_seed(0))
    points = backproject(depth, k)
    assert points.shape == (1, 3, 40, 64) and points.dtype == F64
    assert torch.equal(points[:, 2:], depth)
    # principal point: column 30, row 20 -> on the optical axis
    assert points[0, 0, 20, 30] == 0 and points[0, 1, 20, 30] == 0
    # K P / Z = (u, v, 1) at every pixel
    proj = torch.einsum("ij,jhw->ihw", k[0], points[0]) / points[0, 2]
    v, u = torch.meshgrid(torch.arange(40, dtype=F64), torch.arange(64, dtype=F64), indexing="ij")
    assert torch.allclose(proj[0], u, atol=1e-9) and torch.allclose(proj[1], v, atol=1e-9)
    k0 = k.clone()
    k0[0, 0, 1] = 0
    assert torch.allclose(backproject(depth, k0), kornia.geometry.depth.depth_to_3d(depth, k0), atol=1e-12)


def test_backproject_invalid_depth_gives_nan_only_there():
    depth = torch.full((1, 1, 4, 5), 3.0)
    depth[0, 0, 0, 0], depth[0, 0, 1, 1], depth[0, 0, 2, 2], depth[0, 0, 3, 3] = 0.0, math.inf, math.nan, -2.0
    before = depth.clone()
    points = backproject(depth, camera(10.0, 4, 5, torch.float32)[0])
    bad = ~(torch.isfinite(depth) & (depth > 0))
    assert torch.isnan(points[:, :, bad[0, 0]]).all()
    assert torch.isfinite(points[:, :, ~bad[0, 0]]).all()
    assert torch.equal(depth.nan_to_num(-9), before.nan_to_num(-9))  # input untouched


# ----------------------------------------------------------------------------------------------
# exact normals on planes and a box
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_exact_normals_of_a_ground_plane_with_pitch_and_roll(dtype):
    k = camera(360.0, 128, 384)
    depth, up = ground(k, 128, 384, pitch_deg=5.0, roll_deg=3.0)
    normals, valid = depth_to_normals_and_mask(depth.to(dtype), k.to(dtype))
    assert normals.dtype == dtype and valid.dtype == torch.bool
    sky = ~torch.isfinite(depth)
    assert not valid[sky].any() and (normals[:, :, sky[0, 0]] == 0).all()
    assert valid[~sky].float().mean() > 0.99  # only the last row before the sky may be isolated
    n = normals[0][:, valid[0, 0]].to(F64)
    assert (n - up[:, None]).abs().max() < 1e-3 * (1 if dtype == torch.float32 else 1e-6)  # borders included
    assert ((n * n).sum(0) - 1).abs().max() < 1e-5
    points = backproject(depth, k)[0][:, valid[0, 0]]
    assert ((n * -points).sum(0) >= 0).all()


def test_exact_normals_of_a_fronto_parallel_wall():
    k = camera(200.0, 30, 40, torch.float32)
    normals, valid = depth_to_normals_and_mask(torch.full((2, 1, 30, 40), 4.5), k.expand(2, 3, 3))
    assert valid.all()
    expected = torch.tensor([0.0, 0.0, -1.0])[None, :, None, None]
    assert (normals - expected).abs().max() < 1e-6


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    theta=st.floats(0.0, 65.0),
    phi=st.floats(0.0, 360.0),
    distance=st.floats(0.2, 50.0),
    focal=st.floats(50.0, 1000.0),
    shift=st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)),
)
def test_exact_normals_of_tilted_planes(theta, phi, distance, focal, shift):
    """Any plane facing the camera (normal within 65 deg of -z), float32, to 1e-3."""
    t, p = math.radians(theta), math.radians(phi)
    normal = (math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), -math.cos(t))
    k = camera(focal, 24, 32)
    k[0, 0, 2] += shift[0]
    k[0, 1, 2] += shift[1]
    depth, n = plane_depth(normal, distance, k, 24, 32, max_depth=40 * distance)
    normals, valid = depth_to_normals_and_mask(depth.float(), k.float())
    finite = torch.isfinite(depth)
    assert torch.equal(valid, finite & valid) and torch.isfinite(normals).all()
    got = normals[0][:, valid[0, 0]].to(F64)
    assert (got - n[:, None]).abs().max() < 1e-3
    assert ((got * got).sum(0) - 1).abs().max() < 1e-5


def test_exact_normals_of_a_box_away_from_its_edges():
    k = camera(300.0, 120, 160)
    depth, expected, labels = box_scene(k, 120, 160)
    assert len(labels.unique()) >= 4  # wall + three faces of the box seen
    normals, valid = depth_to_normals_and_mask(depth.float(), k.float())
    assert valid.all()
    inside = interior(labels, radius=1)
    assert inside.float().mean() > 0.8
    err = (normals[0].to(F64) - expected)[:, inside].abs().max()
    assert err < 1e-3
    # on the edges the 3-point stencil mixes faces: still unit, finite, facing the camera
    points = backproject(depth, k)[0]
    assert ((normals[0].to(F64) * -points).sum(0) >= 0).all()
    assert ((normals.norm(dim=1) - 1).abs() < 1e-5).all()


# ----------------------------------------------------------------------------------------------
# the paper's formula
# ----------------------------------------------------------------------------------------------


def test_paper_formula_is_reproduced_exactly():
    gen = torch.Generator().manual_seed(3)
    k = camera(120.0, 20, 30)
    yy, xx = torch.meshgrid(torch.arange(20, dtype=F64), torch.arange(30, dtype=F64), indexing="ij")
    depth = (4 + torch.sin(xx / 5) + 0.3 * torch.cos(yy / 3) + 0.01 * torch.rand(20, 30, generator=gen, dtype=F64))
    for s in (1.0, 0.37, torch.tensor([2.5], dtype=F64), 0.5 + torch.rand(1, 1, 20, 30, generator=gen, dtype=F64)):
        got = depth_to_normals(depth[None, None], k, method="paper", scale=s)
        s_np = np.asarray(s if not isinstance(s, torch.Tensor) else (s.reshape(-1)[0] if s.numel() == 1 else s[0, 0]))
        # numpy: central differences inside, one-sided at the borders, exactly our scheme
        gy, gx = np.gradient(depth.numpy())
        paper = np.stack([-s_np * gx, -s_np * gy, np.ones_like(gx)])
        paper /= np.linalg.norm(paper, axis=0, keepdims=True)
        # returned as -N_paper: the same vector, pointing toward the camera
        assert np.abs(got[0].numpy() + paper).max() < 1e-12


def test_paper_formula_tilts_a_flat_road():
    """KITTI-like camera (f = 721 px, 1.65 m high, level, 375 rows): measured tilts.

    A level camera sees the road's depth change along rows only, so a 64-column strip around
    the principal point gives the same normals as the full 1242-column frame.
    """
    f, h = 721.0, 1.65
    k = camera(f, 375, 64)
    depth, _ = ground(k, 375, 64, camera_height=h)
    depth32, k32 = depth.float(), k.float()
    exact = depth_to_normals(depth32, k32)
    cy = (375 - 1) / 2
    row = round(cy + f * h / 10.0)  # the pixel row where the road is 10 m ahead
    z = depth[0, 0, row, 32].item()
    assert abs(z - 10.0) < 0.1

    def tilt(normals, r):
        return math.degrees(math.acos(-normals[0, 1, r, 32].item()))

    assert tilt(exact, row) < 0.05
    # literal formula on metric depth (s = 1): the per-pixel depth step Z^2 / (f h) is tiny next
    # to the "1" of the z component, the normal almost faces the camera like a wall's
    paper = depth_to_normals(depth32, k32, method="paper")
    step = (depth[0, 0, row + 1, 32] - depth[0, 0, row - 1, 32]).item() / 2  # central difference
    assert abs(tilt(paper, row) - math.degrees(math.atan(1 / abs(step)))) < 1e-3
    assert abs(tilt(paper, row) - math.degrees(math.atan(f * h / z**2))) < 0.01
    assert 85.0 < tilt(paper, row) < 85.4
    # units made consistent (s = f / Z): the orthographic error atan(h / Z) = atan((v - cy) / f)
    ortho = depth_to_normals(depth32, k32, method="paper", scale=(f / depth32).nan_to_num(1.0, 1.0, 1.0).clamp(min=1.0))
    assert abs(tilt(ortho, row) - math.degrees(math.atan(h / z))) < 0.01  # 9.4 deg at 10 m
    bottom = 373  # last row with a central difference; (v - cy) = 186 px, 6.4 m ahead
    assert abs(tilt(ortho, bottom) - math.degrees(math.atan((bottom - cy) / f))) < 0.01
    assert 14.3 < tilt(ortho, bottom) < 14.6  # the design's ~18 deg would need v - cy = 234 px (5.1 m)


def test_paper_scale_argument_errors():
    depth, k = torch.ones(2, 1, 5, 6), camera(10.0, 5, 6, torch.float32).expand(2, 3, 3)
    with pytest.raises(ValueError, match="scale"):
        depth_to_normals(depth, k, method="paper", scale=torch.ones(3))
    with pytest.raises(ValueError, match="scale"):
        depth_to_normals(depth, k, method="paper", scale=-1.0)
    with pytest.raises(TypeError, match="scale"):
        depth_to_normals(depth, k, method="paper", scale="big")
    with pytest.raises(ValueError, match="method"):
        depth_to_normals(depth, k, method="sobel")


# ----------------------------------------------------------------------------------------------
# kornia cross-check
# ----------------------------------------------------------------------------------------------


def test_exact_normals_agree_with_kornia_after_flipping_its_sign():
    """kornia differentiates P with a Sobel kernel and returns normals pointing *away* from the
    camera (a wall gets (0, 0, +1)); ours face the camera: compare ours with -kornia."""
    k = camera(200.0, 60, 80)
    depth, _ = plane_depth((0.3, -0.5, -0.8), 3.0, k, 60, 80)
    assert torch.isfinite(depth).all()
    theirs = -kornia.geometry.depth.depth_to_normals(depth, k)
    ours = depth_to_normals(depth, k)
    assert (ours - theirs).abs().max() < 1e-9  # planes: both exact, borders included
    # a sphere (radius 3 m, 5 m away): both approximate, differently (3x3 Sobel vs 3-point)
    h, w = 120, 160
    k = camera(150.0, h, w)
    r = rays(k, h, w)
    centre, radius = torch.tensor([0.0, 0.0, 5.0], dtype=F64), 3.0
    b = -2 * (r * centre[:, None, None]).sum(0)
    a = (r * r).sum(0)
    disc = b * b - 4 * a * ((centre * centre).sum() - radius**2)
    t = (-b - torch.sqrt(disc.clamp(min=0))) / (2 * a)
    hit = disc > 0
    depth = torch.where(hit, t, torch.full_like(t, 10.0))[None, None]  # a wall behind
    true = (t * r - centre[:, None, None]) / radius
    core = interior(hit.long(), radius=2) & hit
    ours = depth_to_normals(depth, k)[0]
    theirs = -kornia.geometry.depth.depth_to_normals(depth, k)[0]
    assert angle_deg(ours, true)[core].max() < 0.4 and angle_deg(theirs, true)[core].max() < 0.4
    diff = angle_deg(ours, theirs)[core]
    assert diff.median() < 0.005 and diff.max() < 0.15


def test_kornia_agreement_on_the_motorcycle():
    depth, k = motorcycle()
    ours, valid = depth_to_normals_and_mask(depth, k)
    theirs = -kornia.geometry.depth.depth_to_normals(depth, k)  # invalid pixels are 0 there
    good = interior((depth[0, 0] > 0).long(), radius=1)[None, None] & (depth > 0)
    diff = angle_deg(ours, theirs)[good[:, 0]]
    # real, quantised disparity: Sobel smooths across 3 rows/columns, central differences do not
    assert diff.median() < 1.5 and (diff < 5).float().mean() > 0.9


# ----------------------------------------------------------------------------------------------
# invalid pixels and real data
# ----------------------------------------------------------------------------------------------


def test_invalid_pixels_do_not_leak():
    k = camera(200.0, 64, 96)
    depth, up = ground(k, 64, 96, pitch_deg=4.0)
    depth = depth.float()
    gen = torch.Generator().manual_seed(5)
    holes = (torch.rand(depth.shape, generator=gen) < 0.1) & torch.isfinite(depth)
    fills = [0.0, math.inf, math.nan, -1.0, -math.inf]
    outputs = []
    for fill in fills:
        d = torch.where(holes, torch.full_like(depth, fill), depth)
        normals, valid = depth_to_normals_and_mask(d, k.float())
        assert torch.isfinite(normals).all() and not valid[holes].any()
        assert (normals[:, :, holes[0, 0]] == 0).all()
        outputs.append((normals, valid))
        paper = depth_to_normals(d, k.float(), method="paper")
        assert torch.isfinite(paper).all()
        scale, fallback, est = ground_scale(d, k.float(), camera_height=1.65)
        assert not fallback.item() and abs(scale.item() - 1.0) < 1e-3
    for normals, valid in outputs[1:]:  # the value marking a hole never matters
        assert torch.equal(normals, outputs[0][0]) and torch.equal(valid, outputs[0][1])
    normals, valid = outputs[0]
    # valid pixels next to holes use one-sided differences: still the plane's normal
    assert (normals[0][:, valid[0, 0]].to(F64) - up[:, None]).abs().max() < 1e-3


def test_motorcycle_normals_are_unit_and_finite_where_depth_is_valid():
    depth, k = motorcycle()
    depth32 = depth.float()
    normals, valid = depth_to_normals_and_mask(depth32, k.float())
    ok = depth32 > 0
    assert torch.isfinite(normals).all()
    norms = normals.norm(dim=1, keepdim=True)
    assert ((norms[valid] - 1).abs() < 1e-5).all() and (norms[~valid] == 0).all()
    # defined wherever depth and a neighbour along each axis are valid
    okf = ok.float()
    horiz = torch.nn.functional.pad(okf[..., 1:], (0, 1)) + torch.nn.functional.pad(okf[..., :-1], (1, 0))
    vert = torch.nn.functional.pad(okf[..., 1:, :], (0, 0, 0, 1)) + torch.nn.functional.pad(okf[..., :-1, :], (0, 0, 1, 0))
    assert torch.equal(valid, ok & (horiz > 0) & (vert > 0))
    assert valid.float().mean() > 0.9
    points = backproject(depth32, k.float())
    assert ((normals * -points).sum(1, keepdim=True)[valid] >= 0).all()
    # no leakage: invalid disparity marked inf instead of 0 changes nothing
    assert torch.equal(depth_to_normals(torch.where(ok, depth32, torch.full_like(depth32, math.inf)), k.float()), normals)
    scale, fallback, _ = ground_scale(depth32, k.float())
    assert torch.isfinite(scale).all() and (scale > 0).all()


# ----------------------------------------------------------------------------------------------
# metric scale from the camera height
# ----------------------------------------------------------------------------------------------


def noisy_ground(seed=0, height=128, width=384, pitch=5.0, roll=2.0, noise=0.01, unknown=0.37):
    k = camera(360.0 * width / 384, height, width)
    depth, _ = ground(k, height, width, pitch_deg=pitch, roll_deg=roll)
    gen = torch.Generator().manual_seed(seed)
    metric = depth * (1 + noise * torch.randn(depth.shape, generator=gen, dtype=F64))
    return (metric * unknown).float(), metric.float(), k.float()


def height_standard_error(metric, k, up, noise=0.01, max_angle_deg=10.0):
    """Relative standard error of the fitted camera height of ``noisy_ground``. Depth noise
    along the ray moves every ground point off the plane by ``noise * H``; the estimate is the
    fitted plane's offset at the camera, the least-squares intercept over the fitted pixels'
    in-plane coordinates (leverage ``c00``), plus the median-minus-mean of the residuals
    (variance ``(pi / 2 - 1) / N``). Fitted pixels: the stride's grid, valid depth, normal
    (from the noisy depth) within ``max_angle_deg`` of ``up`` (~3,560 of 8,410 here)."""
    h, w = metric.shape[-2:]
    step = ground_fit._fit_step(h, w, ground_fit.GROUND_FIT_PIXELS)
    normals, valid = depth_to_normals_and_mask(metric, k)
    facing = (normals[0].double() * up[:, None, None]).sum(0) >= math.cos(math.radians(max_angle_deg))
    fitted = torch.zeros(h, w, dtype=torch.bool)
    fitted[(step - 1) // 2 :: step, (step - 1) // 2 :: step] = True
    fitted &= facing & valid[0, 0] & torch.isfinite(metric[0, 0])
    points = rays(k, h, w)[:, fitted] * metric[0, 0][fitted].double()
    e1 = torch.linalg.cross(up, torch.tensor([0.0, 0.0, 1.0], dtype=F64))
    e1 = e1 / e1.norm()
    design = torch.stack([torch.ones(points.shape[1], dtype=F64), e1 @ points, torch.linalg.cross(up, e1) @ points], 1)
    c00 = torch.linalg.inv(design.T @ design)[0, 0].item()
    return noise * math.sqrt(c00 + (math.pi / 2 - 1) / points.shape[1])


def test_camera_height_recovered_to_five_standard_errors():
    up = rotation(5.0, 2.0) @ torch.tensor([0.0, -1.0, 0.0], dtype=F64)  # noisy_ground's defaults
    for seed in range(3):
        relative, metric, k = noisy_ground(seed)
        scale, fallback, est = ground_scale(relative, k, camera_height=1.65)
        assert not fallback.item()
        # Z = 5 standard errors: 5 * 3.2e-4 = 1.6e-3 (measured sd 2.8e-4 over 30 seeds, no bias:
        # 4e-8 without noise); float32 depth adds ~1e-7
        tolerance = 5 * height_standard_error(metric, k, up)
        assert abs(est.item() / (1.65 * 0.37) - 1) < tolerance
        assert abs(scale.item() * 0.37 - 1) < tolerance


def test_scale_is_equivariant_and_camera_height_is_per_sample():
    relative, _, k = noisy_ground(1)
    s1, _, e1 = ground_scale(relative, k, camera_height=1.65)
    s2, _, e2 = ground_scale(relative * 8.0, k, camera_height=torch.tensor([3.3]))
    assert abs(e2.item() / (8 * e1.item()) - 1) < 1e-5
    assert abs(s2.item() * 8 / (2 * s1.item()) - 1) < 1e-5


def test_ground_under_objects_and_a_user_mask():
    """Road + a box standing on it + a far wall: the box's top and the wall are not the ground."""
    h, w = 120, 320
    k = camera(300.0, h, w)
    road, _ = ground(k, h, w, pitch_deg=3.0, max_depth=60.0)
    box, _, labels = box_scene(k, h, w)
    depth = torch.minimum(road, box)  # the box in front wherever it is nearer
    depth = torch.where(torch.isfinite(depth), depth, torch.full_like(depth, 12.0))
    scale, fallback, est = ground_scale((depth * 2.0).float(), k.float())
    assert not fallback.item() and abs(scale.item() * 2.0 - 1) < 0.005
    mask = torch.zeros(1, 1, h, w, dtype=torch.bool)
    mask[..., h - 20 :, : w // 2] = True  # lower-left corner only
    scale_m, fallback_m, _ = ground_scale((depth * 2.0).float(), k.float(), mask=mask)
    assert not fallback_m.item() and abs(scale_m.item() * 2.0 - 1) < 0.005
    scale_n, fallback_n, est_n = ground_scale(depth.float(), k.float(), mask=torch.zeros_like(mask))
    assert fallback_n.item() and scale_n.item() == 1.0 and est_n.item() == pytest.approx(1.65)


def test_fallback_without_ground():
    k = camera(200.0, 48, 64, torch.float32)
    gen = torch.Generator().manual_seed(2)
    wall = torch.full((1, 1, 48, 64), 6.0) * (1 + 0.01 * torch.randn(1, 1, 48, 64, generator=gen))
    slanted, _ = plane_depth((0.0, -0.6, -0.8), 2.0, camera(200.0, 48, 64), 48, 64)  # 37 deg: a ramp/wall
    empty = torch.full((1, 1, 48, 64), math.nan)
    tiny = torch.ones(1, 1, 1, 1)
    for depth, kk in [(wall, k), (torch.full((1, 1, 48, 64), 6.0), k), (slanted.float(), k), (empty, k), (tiny, camera(2.0, 1, 1, torch.float32))]:
        scale, fallback, est = ground_scale(depth, kk, camera_height=1.65)
        assert fallback.item() and scale.item() == 1.0 and est.item() == pytest.approx(1.65)
        assert torch.isfinite(scale).all() and torch.isfinite(est).all()
    scale, fallback, est = ground_scale(wall, k, default_scale=0.5)
    assert scale.item() == 0.5 and est.item() == pytest.approx(3.3)


def test_ground_scale_with_given_normals_and_too_few_pixels():
    relative, _, k = noisy_ground(0, noise=0.0)
    normals = depth_to_normals(relative, k)
    scale, fallback, _ = ground_scale(relative, k, normals=normals)
    assert not fallback.item() and abs(scale.item() * 0.37 - 1) < 1e-4
    _, fallback, _ = ground_scale(relative, k, min_pixels=10**6)
    assert fallback.item()
    with pytest.raises(ValueError, match="normals"):
        ground_scale(relative, k, normals=normals[:, :2])


def test_subsampled_ground_fit_agrees_with_the_full_resolution_one():
    """The default fit (every 4th row and column at 768x256) against every pixel."""
    for seed, pitch, roll, noise in ((0, 5.0, 2.0, 0.0), (1, 5.0, 2.0, 0.01), (2, -3.0, 6.0, 0.01)):
        relative, _, k = noisy_ground(seed, height=256, width=768, pitch=pitch, roll=roll, noise=noise)
        n_full, h_full, ok_full = ground_plane(relative, k, max_pixels=None)
        n_fast, h_fast, ok_fast = ground_plane(relative, k)
        assert ok_full.item() and ok_fast.item()
        angle = math.degrees(math.acos(min(1.0, float((n_full * n_fast).sum()))))
        tolerance = (1e-6, 1e-6) if noise == 0 else (0.01, 2e-3)  # degrees, relative height
        assert angle < tolerance[0] and abs(h_fast.item() / h_full.item() - 1) < tolerance[1]
        if noise == 0:  # and both find the true plane (the camera 1.65 * 0.37 above it)
            assert abs(h_fast.item() / (1.65 * 0.37) - 1) < 1e-6


def test_subsampled_fit_uses_the_full_resolution_normals():
    """At the fitted pixels the normals are the full-resolution ones, bit for bit, invalid
    disparity and borders included (real data), and the subsample never exceeds max_pixels."""
    depth, k = motorcycle()
    depth, k = torch.cat([depth, depth.flip(-1) * 2]).float(), k.float().expand(2, 3, 3)
    full, full_valid = depth_to_normals_and_mask(depth, k)
    for step in (2, 3, 4, 7):
        with pytest.MonkeyPatch.context() as m:  # the torch path: bit for bit
            m.setenv(cpu.ENV_SWITCH, "0")
            normals, valid = ground_fit._sampled_normals(depth, k, step)
        assert torch.equal(normals, ground_fit._subsample(full, step)) and torch.equal(valid, ground_fit._subsample(full_valid, step))
        fused, fused_valid = ground_fit._sampled_normals(depth, k, step)  # the CPU kernel: to 1 ulp
        assert torch.equal(fused_valid, valid) and (fused - normals).abs().max() <= 2.5e-7
    for h, w, most in ((256, 768, 2**14), (500, 741, 2**14), (7, 5, 6), (3, 3, 1), (64, 64, 4096)):
        step = ground_fit._fit_step(h, w, most)
        kept = ground_fit._subsample(torch.zeros(1, 1, h, w), step).numel()
        assert kept <= most and (step == 1 or ground_fit._subsample(torch.zeros(1, 1, h, w), step - 1).numel() > most)
    assert ground_fit._fit_step(256, 768, 2**14) == 4 and ground_fit._fit_step(256, 768, None) == 1
    with pytest.raises(ValueError, match="max_pixels"):
        ground_plane(depth, k, max_pixels=0)


def test_the_ground_fit_kernel_gives_the_torch_path_plane_with_every_option(monkeypatch):
    """A mask, given normals, float64 depth and a sample without any valid depth: the kernel
    and the torch path agree (found flags exactly, plane to rounding, NaN where not found)."""
    relative, _, k = noisy_ground(1, height=128, width=384)
    mask = torch.zeros_like(relative, dtype=torch.bool)
    mask[..., 64:, :] = True
    normals, _ = depth_to_normals_and_mask(relative, k)
    cases = [
        ((relative, k), {"mask": mask}),
        ((relative, k), {"normals": normals}),
        ((relative.double(), k.double()), {}),
        ((torch.cat([relative, torch.zeros_like(relative)]), k.expand(2, 3, 3)), {}),
    ]
    for args, kwargs in cases:
        fused = ground_plane(*args, **kwargs)
        with monkeypatch.context() as m:
            m.setenv(cpu.ENV_SWITCH, "0")
            reference = ground_plane(*args, **kwargs)
        assert torch.equal(fused[2], reference[2]) and fused[2][0]
        assert torch.allclose(fused[0], reference[0], atol=1e-12, equal_nan=True)
        assert torch.allclose(fused[1], reference[1], rtol=1e-12, equal_nan=True)
    assert not fused[2][1] and fused[1][1].isnan()


def test_the_ground_fit_kernel_gives_the_torch_path_plane(monkeypatch):
    """The ground fit's CPU kernels (stencil normals, the fit from them) and the torch path fit
    the same plane (real and synthetic depth, a batch); a kernel that fails falls back to torch."""
    relative, _, k = noisy_ground(1, height=256, width=768)
    real, k_real = motorcycle()
    cases = [(torch.cat([relative, relative * 3]), k.expand(2, 3, 3)), (real.float() * 0.01, k_real.float())]
    calls = []
    for name in ("stencil_normals_", "fit_ground_"):
        real_kernel = getattr(geometry_kernel, name)
        monkeypatch.setattr(geometry_kernel, name, lambda *a, real=real_kernel, name=name: calls.append(name) or real(*a))
    for depth, kk in cases:
        fused = ground_plane(depth, kk)
        with monkeypatch.context() as m:
            m.setenv(cpu.ENV_SWITCH, "0")
            reference = ground_plane(depth, kk)
        assert torch.equal(fused[2], reference[2])
        assert torch.allclose(fused[0], reference[0], atol=1e-9) and torch.allclose(fused[1], reference[1], rtol=1e-9)
    assert sorted(calls) == ["fit_ground_"] * 2 + ["stencil_normals_"] * 2
    monkeypatch.setattr(cpu, "_failures", [])

    def broken(*args):
        raise RuntimeError("no LLVM here")

    monkeypatch.setattr(geometry_kernel, "stencil_normals_", broken)
    with pytest.warns(RuntimeWarning, match="CPU kernel broken failed"):
        fallback = ground_plane(*cases[1])
    # the stencil falls back to torch; the fit kernel still runs (nothing is switched off)
    assert torch.allclose(fallback[1], reference[1], rtol=1e-9) and cpu.enabled()


def test_ground_fit_stays_differentiable():
    """With autograd through the depth the torch path runs (kernels give no gradient)."""
    relative, _, k = noisy_ground(2, height=256, width=768)
    depth = relative.clone().requires_grad_()
    scale, _, estimate = ground_scale(depth, k)
    estimate.sum().backward()
    assert torch.isfinite(depth.grad).all() and depth.grad.abs().sum() > 0
    assert torch.allclose(estimate.detach(), ground_scale(relative, k)[2], rtol=1e-6)


def test_masked_median_kernel_selects_the_element_nanmedian_selects():
    g = torch.Generator().manual_seed(3)
    values = torch.randn(6, 501, generator=g, dtype=F64).round(decimals=1)  # many ties
    values[1, ::3] = math.nan  # NaN inside the mask is ignored, as by nanmedian
    mask = torch.rand(6, 501, generator=g) < 0.5
    mask[2] = False  # empty: NaN
    mask[3] = False
    mask[3, :4] = True  # even count: the lower middle element
    for dtype in (F64, torch.float32):
        v = values.to(dtype)
        expected = torch.nanmedian(torch.where(mask, v, torch.full_like(v, math.nan)), dim=-1).values
        got = torch.empty(6, dtype=dtype)
        geometry_kernel.masked_median_(v.numpy(), mask.numpy(), got.numpy())
        assert torch.equal(got.nan_to_num(-9.0), expected.nan_to_num(-9.0))
        assert torch.equal(ground_fit._masked_median(v, mask).nan_to_num(-9.0), expected.nan_to_num(-9.0))


def test_min_pixels_counts_depth_map_pixels_when_subsampled():
    """Each fitted pixel stands for step**2 map pixels: the same ground is found or not either way."""
    relative, _, k = noisy_ground(0, height=256, width=768, noise=0.0)
    ground_pixels = int(torch.isfinite(relative).sum())  # everything below the horizon is road
    for most in (None, 2**14):
        assert ground_plane(relative, k, min_pixels=ground_pixels // 2, max_pixels=most)[2].item()
        assert not ground_plane(relative, k, min_pixels=2 * ground_pixels, max_pixels=most)[2].item()


# ----------------------------------------------------------------------------------------------
# light sources
# ----------------------------------------------------------------------------------------------


def test_light_depth_limit_and_positions():
    depth = torch.tensor([[[[4.0, 30.0, 0.0], [math.inf, 2.0, math.nan]]]]).expand(2, 1, 2, 3).clone()
    xy = torch.tensor([[[0.0, 0.0], [1.4, 0.49], [2.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.2, 0.6], [-5.0, 9.0], [0.5, 0.5]]])
    xy = xy.expand(2, -1, -1)
    limit = light_depth_limit(xy, depth, max_depth=torch.tensor([25.0, 3.0]))
    assert limit.shape == (2, 8)
    assert limit[0].tolist() == [4.0, 25.0, 25.0, 25.0, 2.0, 25.0, 25.0, 2.0]  # (0.5, 0.5) rounds half up
    assert limit[1].tolist() == [3.0, 3.0, 3.0, 3.0, 2.0, 3.0, 3.0, 2.0]
    assert light_depth_limit(xy, depth).max() == 25.0
    k = torch.tensor([[[700.0, 0.0, 600.0], [0.0, 710.0, 180.0], [0.0, 0.0, 1.0]]])
    p = torch.tensor([[[600.0, 180.0], [10.5, 300.25], [1241.0, 0.0]]])
    z = torch.tensor([[5.0, 12.0, 25.0]])
    pos = light_positions(p, z, k)
    assert pos.shape == (1, 3, 3) and torch.equal(pos[..., 2], z)
    assert pos[0, 0].tolist() == [0.0, 0.0, 5.0]
    back = torch.einsum("ij,nj->ni", k[0], pos[0])
    assert torch.allclose(back[:, :2] / back[:, 2:], p[0], atol=1e-4)
    with pytest.raises(ValueError, match="z"):
        light_positions(p, torch.tensor([[5.0, 0.0, 1.0]]), k)
    with pytest.raises(ValueError, match="z"):
        light_positions(p, z[:, :2], k)
    with pytest.raises(ValueError, match="pixel_xy"):
        light_depth_limit(xy[:1], depth)
    with pytest.raises(ValueError, match="max_depth"):
        light_depth_limit(xy, depth, max_depth=0.0)


# ----------------------------------------------------------------------------------------------
# batching, determinism, dtypes, errors, devices
# ----------------------------------------------------------------------------------------------


def test_a_batch_equals_its_samples_bit_exactly():
    h, w = 64, 192
    k0 = camera(180.0, h, w).float()
    relative, _, _ = noisy_ground(0, height=h, width=w)
    box, _, _ = box_scene(camera(180.0, h, w), h, w)
    wall = torch.full((1, 1, h, w), 5.0)
    depth = torch.cat([relative, box.float(), wall, noisy_ground(4, h, w, pitch=-2.0, roll=-4.0)[0]])
    k = torch.cat([k0, k0 * torch.tensor([[1.1], [1.1], [1.0]]), k0, k0])
    outputs = [
        lambda d, kk: backproject(d, kk),
        lambda d, kk: depth_to_normals_and_mask(d, kk),
        lambda d, kk: depth_to_normals(d, kk, method="paper", scale=0.37),
        lambda d, kk: ground_scale(d, kk),
    ]
    for fn in outputs:
        batched = fn(depth, k)
        single = [fn(depth[i : i + 1], k[i : i + 1]) for i in range(4)]
        batched = batched if isinstance(batched, tuple) else (batched,)
        single = [s if isinstance(s, tuple) else (s,) for s in single]
        for j, part in enumerate(batched):
            joined = torch.cat([s[j] for s in single])
            assert torch.equal(part.nan_to_num(-7.0), joined.nan_to_num(-7.0))
            # determinism
            again = fn(depth, k)
            again = again if isinstance(again, tuple) else (again,)
            assert torch.equal(part.nan_to_num(-7.0), again[j].nan_to_num(-7.0))
    scale, fallback, _ = ground_scale(depth, k)
    assert fallback.tolist() == [False, True, True, False]


def test_dtypes():
    k = camera(50.0, 8, 10)
    depth, _ = plane_depth((0.1, -0.2, -1.0), 3.0, k, 8, 10)
    assert depth_to_normals(depth, k).dtype == F64
    assert depth_to_normals(depth.float(), k).dtype == torch.float32  # K follows depth
    half = depth_to_normals(depth.half(), k.half())
    assert half.dtype == torch.float32 and torch.isfinite(half).all()
    scale, fallback, est = ground_scale(depth.half(), k)
    assert scale.dtype == torch.float32 and fallback.dtype == torch.bool


def test_input_errors_name_the_argument():
    depth, k = torch.ones(2, 1, 5, 6), camera(10.0, 5, 6, torch.float32)
    with pytest.raises(ValueError, match=r"intrinsics.*\(2, 3, 3\).*\(3, 3, 3\)"):
        backproject(depth, k.expand(3, 3, 3))
    with pytest.raises(ValueError, match=r"depth: expected shape \(B, 1, H, W\), got \(2, 3, 5, 6\)"):
        depth_to_normals(torch.ones(2, 3, 5, 6), k)
    with pytest.raises(ValueError, match="depth"):
        backproject(torch.ones(5, 6), k)
    with pytest.raises(TypeError, match="depth"):
        backproject(np.ones((1, 1, 5, 6)), k)
    with pytest.raises(TypeError, match="depth"):
        backproject(torch.ones(1, 1, 5, 6, dtype=torch.int64), k)
    with pytest.raises(ValueError, match="intrinsics"):
        backproject(depth, torch.ones(2, 4, 4))
    bad = k.clone()
    bad[0, 0, 0] = -1.0
    with pytest.raises(ValueError, match="focal"):
        backproject(depth, bad)
    bad = k.clone()
    bad[0, 2, 2] = 2.0
    with pytest.raises(ValueError, match=r"last row \[0, 0, 1\]"):
        backproject(depth, bad)
    with pytest.raises(ValueError, match="finite"):
        backproject(depth, k * math.nan)
    with pytest.raises(ValueError, match="camera_height"):
        ground_scale(depth, k, camera_height=-1.65)
    with pytest.raises(ValueError, match="camera_height"):
        ground_scale(depth, k, camera_height=torch.tensor([1.0, 2.0, 3.0]))
    with pytest.raises(TypeError, match="mask"):
        ground_scale(depth, k, mask=torch.ones(2, 1, 5, 6))
    with pytest.raises(ValueError, match="mask"):
        ground_scale(depth, k, mask=torch.ones(2, 1, 5, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="max_angle_deg"):
        ground_scale(depth, k, max_angle_deg=90.0)
    with pytest.raises(ValueError, match="min_pixels"):
        ground_scale(depth, k, min_pixels=2)


def test_single_pixel_wide_maps_have_no_normals():
    k = camera(10.0, 1, 7, torch.float32)
    normals, valid = depth_to_normals_and_mask(torch.ones(1, 1, 1, 7), k)
    assert not valid.any() and (normals == 0).all()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    relative, _, k = noisy_ground(0)
    cpu = depth_to_normals(relative, k)
    gpu = depth_to_normals(relative.cuda(), k.cuda())
    assert gpu.device.type == "cuda" and (gpu.cpu() - cpu).abs().max() < 1e-4
    s_cpu, f_cpu, _ = ground_scale(relative, k)
    s_gpu, f_gpu, _ = ground_scale(relative.cuda(), k.cuda())
    assert torch.equal(f_gpu.cpu(), f_cpu) and abs(s_gpu.item() / s_cpu.item() - 1) < 1e-4
    xy = torch.tensor([[[10.0, 100.0]]])
    assert light_depth_limit(xy.cuda(), (relative / 0.37).cuda()).device.type == "cuda"
    assert light_positions(xy.cuda(), torch.tensor([[3.0]]).cuda(), k.cuda()).device.type == "cuda"


def test_normals_are_differentiable_without_nan():
    k = camera(200.0, 30, 40)
    depth, _ = ground(k, 30, 40, pitch_deg=3.0)
    depth = torch.where(torch.isfinite(depth), depth, torch.zeros_like(depth)).requires_grad_()
    for method in ("exact", "paper"):
        depth.grad = None
        depth_to_normals(depth, k, method=method).sum().backward()
        assert torch.isfinite(depth.grad).all()
