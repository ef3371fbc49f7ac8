"""The typed scene: depth, camera matrix and camera height checked once, at the face."""

import pytest
import torch

from daynight_aug import BrightnessPeak
from daynight_aug.functional.camera import DEFAULT_CAMERA_HEIGHT, default_intrinsics, flat_ground_depth
from daynight_aug.scene import Scene
from synthetic import blob_bank

H, W = 12, 20


def image(b=2):
    return torch.rand(b, 3, H, W, generator=torch.Generator().manual_seed(0))


def test_without_depth_or_flat_ground_there_is_no_scene():
    assert Scene.from_inputs(image()) is None


def test_measured_depth_keeps_its_values_in_the_image_dtype_and_takes_b_h_w_maps():
    depth = torch.rand(2, H, W, dtype=torch.float64) + 1
    scene = Scene.from_inputs(image(), depth, default_intrinsics(H, W)[0].double())
    assert scene.measured and scene.depth.shape == (2, 1, H, W) and scene.depth.dtype == torch.float32
    assert torch.equal(scene.depth[:, 0], depth.float())
    assert scene.intrinsics.shape == (2, 3, 3) and scene.intrinsics.dtype == torch.float32
    assert scene.scale_height == DEFAULT_CAMERA_HEIGHT and scene.flat_height is None


def test_flat_ground_is_metric_and_knows_its_height():
    scene = Scene.from_inputs(image(), flat_ground=True, camera_height=2.0)
    k = default_intrinsics(H, W, 2)
    assert not scene.measured and scene.scale_height is None and scene.flat_height == 2.0
    assert torch.equal(scene.depth, flat_ground_depth(k, 2.0, 2, (H, W)))
    with pytest.raises(ValueError, match="camera_height: flat_ground=True needs"):
        Scene.from_inputs(image(), flat_ground=True, camera_height=None)


@pytest.mark.parametrize(
    "height, error",
    [(True, TypeError), (False, TypeError), ("1.65", TypeError), ([True, 1.0], TypeError), (torch.tensor(True), TypeError),
     (0.0, ValueError), (-1.0, ValueError), (float("nan"), ValueError), ([1.0, 2.0, 3.0], ValueError)],
)
def test_a_camera_height_that_is_not_metres_is_refused_naming_it(height, error):
    with pytest.raises(error, match="camera_height"):
        Scene.from_inputs(image(), torch.ones(2, 1, H, W), default_intrinsics(H, W), camera_height=height)


def test_per_sample_heights_are_taken():
    scene = Scene.from_inputs(image(), torch.ones(2, 1, H, W), default_intrinsics(H, W), camera_height=[1.5, 2.0])
    assert scene.scale_height == [1.5, 2.0]


def test_depth_on_the_meta_device_is_refused_with_a_value_error():
    with pytest.raises(ValueError, match="depth: expected a tensor with values"):
        Scene.from_inputs(image(), torch.ones(2, 1, H, W, device="meta"), default_intrinsics(H, W))


@pytest.mark.parametrize(
    "depth, intrinsics, match",
    [
        (torch.ones(2, 1, H, W + 1), default_intrinsics(H, W), r"depth: expected shape \(2, 1, 12, 20\)"),
        (torch.ones(2, 1, H, W, dtype=torch.int64), default_intrinsics(H, W), "depth: expected a floating-point tensor"),
        (torch.ones(2, 1, H, W), None, "intrinsics: re-rendering from depth needs"),
        (torch.ones(2, 1, H, W), torch.eye(4), "intrinsics: expected shape"),
        (torch.ones(2, 1, H, W), default_intrinsics(H, W) * float("nan"), "intrinsics: expected finite values"),
        (torch.ones(2, 1, H, W), -default_intrinsics(H, W), "intrinsics: expected focal lengths"),
    ],
)
def test_bad_depth_or_camera_matrices_are_refused_at_the_face(depth, intrinsics, match):
    with pytest.raises((TypeError, ValueError), match=match):
        Scene.from_inputs(image(), depth, intrinsics)
    with pytest.raises((TypeError, ValueError), match=match):  # the transform's face is the scene's
        BrightnessPeak(blob_bank())(image(), generator=torch.Generator().manual_seed(1), depth=depth, intrinsics=intrinsics)
