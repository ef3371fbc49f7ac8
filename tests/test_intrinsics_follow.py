"""Camera intrinsics follow crops, pads, resizes and flips in both adapters.

Geometry is checked against the pixels themselves: Gaussian blobs are rendered where 3-D points
project with K, the image goes through the transforms, and each blob's centroid must land where
the updated K projects the point (mirrored by the flips: a flipped depth map back-projects to
the mirrored scene). Then DayToNight after crop + resize + flip must give the reflections that the
core gives with K transformed by hand.
"""

import os
import pickle

import numpy as np
import pytest
import torch

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")  # no network check on import

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise  # noqa: E402
from daynight_aug.functional.camera import flat_ground_depth  # noqa: E402
from synthetic import blob_bank  # noqa: E402

H, W = 48, 80
K = torch.tensor([[60.0, 0.8, 38.3], [0.0, 55.0, 22.7], [0.0, 0.0, 1.0]], dtype=torch.float64)
PIXELS = [(x, y) for x in (24.0, 40.0, 56.0) for y in (18.0, 30.0)]  # safe inside every crop below
DEPTHS = [3.0, 5.0, 8.0, 4.0, 6.0, 10.0]
SIGMA = 2.0
TOLERANCE_PX = 0.02  # a corner-convention resize would be off by ~0.1-0.25 px here, a W - cx flip by 1 px


def scene_points():
    """3-D points (N, 3), metres, that K projects to PIXELS."""
    homogeneous = torch.tensor([[x, y, 1.0] for x, y in PIXELS], dtype=torch.float64)
    return torch.tensor(DEPTHS, dtype=torch.float64)[:, None] * (torch.linalg.inv(K) @ homogeneous.T).T


def blob_images():
    """One float32 image per point, ``(N, H, W)``: a Gaussian blob at its pixel (centres at integers)."""
    yy, xx = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    return torch.stack([torch.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * SIGMA**2)) for x, y in PIXELS]).float()


def centroids(images: torch.Tensor) -> torch.Tensor:
    """(x, y) mass centre of each ``(N, h, w)`` image, pixel centres at integers."""
    images = images.double()
    h, w = images.shape[-2:]
    mass = images.sum((-2, -1))
    x = (images.sum(-2) * torch.arange(w, dtype=torch.float64)).sum(-1) / mass
    y = (images.sum(-1) * torch.arange(h, dtype=torch.float64)).sum(-1) / mass
    return torch.stack([x, y], -1)


def assert_projects_to_the_blobs(k_new, images, mirror_x: bool, mirror_y: bool):
    points = scene_points() * torch.tensor([-1.0 if mirror_x else 1.0, -1.0 if mirror_y else 1.0, 1.0], dtype=torch.float64)
    projected = (torch.as_tensor(k_new, dtype=torch.float64) @ points.T).T
    expected = projected[:, :2] / projected[:, 2:]
    error = (centroids(images) - expected).abs().max()
    assert error < TOLERANCE_PX, f"blob centroids {error:.4f} px from the projections with the updated K"


# -- torchvision v2 ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tv():
    pytest.importorskip("torchvision")
    from torchvision import tv_tensors
    from torchvision.transforms import v2

    from daynight_aug.integrations import torchvision as adapter

    return v2, tv_tensors, adapter


def torchvision_chains(v2):
    """(name, transforms, horizontal flip, vertical flip)."""
    return [
        ("resized crop + hflip", [v2.RandomResizedCrop((30, 50), scale=(0.6, 0.8), ratio=(1.6, 1.8)), v2.RandomHorizontalFlip(p=1)], True, False),
        ("pad + center crop + resize + vflip", [v2.Pad([3, 1, 2, 4]), v2.CenterCrop((40, 71)), v2.Resize(24), v2.RandomVerticalFlip(p=1)], False, True),
        ("upscale + crop", [v2.Resize((60, 100)), v2.RandomCrop((52, 88))], False, False),
        ("padding center crop + both flips", [v2.CenterCrop((57, 89)), v2.RandomHorizontalFlip(p=1), v2.RandomVerticalFlip(p=1)], True, True),
        ("zoom out + padded crop + resize(max_size)", [v2.RandomZoomOut(side_range=(1.1, 1.3), p=1), v2.RandomCrop((50, 84), padding=[2, 3]), v2.Resize(None, max_size=64)], False, False),
    ]


@pytest.mark.parametrize("index", range(5))
def test_torchvision_intrinsics_follow_the_pixels(tv, index):
    v2, tv_tensors, adapter = tv
    name, transforms, mirror_x, mirror_y = torchvision_chains(v2)[index]
    for seed in range(3):
        torch.manual_seed(seed)
        images, k_new = v2.Compose(transforms)(tv_tensors.Image(blob_images()[:, None]), adapter.Intrinsics(K, canvas_size=(H, W)))
        assert type(k_new) is adapter.Intrinsics and k_new.canvas_size == tuple(images.shape[-2:]), name
        assert_projects_to_the_blobs(k_new.as_subclass(torch.Tensor), images[:, 0], mirror_x, mirror_y)


def test_torchvision_intrinsics_refuse_transforms_they_cannot_follow(tv):
    v2, tv_tensors, adapter = tv
    image, k = tv_tensors.Image(torch.rand(3, H, W)), adapter.Intrinsics(K, canvas_size=(H, W))
    for transform in (v2.RandomRotation(10), v2.RandomAffine(0, translate=(0.1, 0.1)), v2.RandomPerspective(p=1)):
        with pytest.raises(ValueError, match=r"intrinsics: F\.\w+ moves pixels .* cannot follow"):
            transform(image, k)
    with pytest.raises(ValueError, match=r"canvas_size: expected the image size \(H, W\)"):
        adapter.Intrinsics(K, canvas_size=(H,))
    with pytest.raises(ValueError, match=r"intrinsics: expected a \(3, 3\) or \(B, 3, 3\)"):
        adapter.Intrinsics(torch.eye(4), canvas_size=(H, W))
    with pytest.raises(ValueError, match=r"intrinsics: Intrinsics.canvas_size \(40, 80\) does not match the image size \(48, 80\)"):
        adapter.DayToNight(night_pipeline())(image, adapter.Intrinsics(K, canvas_size=(40, W)))


def road_scene():
    """A level road 1.65 m below the camera and a wall on the left, (H, W) metres, for K."""
    depth = flat_ground_depth(K.float()[None], 1.65, 1, (H, W))[0, 0]
    depth = torch.where(torch.isfinite(depth), depth, torch.full((), 30.0)).clamp(max=30.0)
    depth[:, : W // 3] = 4.0
    image = torch.from_numpy(np.random.default_rng(0).random((3, H, W), dtype=np.float32) * 0.6 + 0.2)
    return image, depth


def night_pipeline():
    return DayToNight(BrightnessPeak(blob_bank(), light_resolution=32), ImagingNoise(), 1.0, 0.0, seed=0)


def hand_intrinsics(top, left, crop_size, size, flip_width):
    """K after crop at (top, left) to crop_size, resize to size, horizontal flip, written out."""
    (ch, cw), (h, w) = crop_size, size
    sx, sy = w / cw, h / ch
    fx, skew, cx = K[0, 0].item(), K[0, 1].item(), K[0, 2].item()
    fy, cy = K[1, 1].item(), K[1, 2].item()
    cx, cy = (cx - left + 0.5) * sx - 0.5, (cy - top + 0.5) * sy - 0.5
    return torch.tensor([[fx * sx, -skew * sx, flip_width - 1 - cx], [0.0, fy * sy, cy], [0.0, 0.0, 1.0]])


def spy_on_apply(transform):
    calls = []
    original = transform.pipeline.apply

    def spy(image, params, **aux):
        calls.append((image, params, aux))
        return original(image, params, **aux)

    transform.pipeline.apply = spy
    return calls, original


def assert_reflections_follow(out, calls, original, k_hand):
    """The adapter's night equals the core's with the hand-made K, and differs from a stale K's."""
    image, params, aux = calls[-1]
    assert torch.allclose(torch.as_tensor(aux["intrinsics"], dtype=torch.float32), k_hand, atol=1e-4)
    reference = original(image, params, **{**aux, "intrinsics": k_hand})
    assert torch.allclose(out, reference, atol=1e-5)
    stale = original(image, params, **{**aux, "intrinsics": K.float()})
    assert (stale - reference).abs().max() > 0.02  # a stale K visibly moves the reflections


def test_torchvision_crop_resize_flip_then_daynight_uses_the_transformed_k(tv):
    v2, tv_tensors, adapter = tv

    class RecordedCrop(v2.RandomCrop):
        def make_params(self, flat_inputs):
            self.last = super().make_params(flat_inputs)
            return self.last

    image, depth = road_scene()
    transform = adapter.DayToNight(night_pipeline(), camera_height=None)
    calls, original = spy_on_apply(transform)
    crop = RecordedCrop((36, 60))
    chain = v2.Compose([crop, v2.Resize((24, 40)), v2.RandomHorizontalFlip(p=1), transform])
    torch.manual_seed(4)
    night, depth_out, k_out = chain(tv_tensors.Image(image), adapter.Depth(depth[None]), adapter.Intrinsics(K.float(), canvas_size=(H, W)))
    k_hand = hand_intrinsics(crop.last["top"], crop.last["left"], (36, 60), (24, 40), 40)
    assert k_out.canvas_size == (24, 40) and torch.allclose(k_out.as_subclass(torch.Tensor), k_hand, atol=1e-4)
    assert torch.equal(calls[-1][2]["depth"][0], depth_out.as_subclass(torch.Tensor))
    assert_reflections_follow(night.as_subclass(torch.Tensor), calls, original, k_hand)


# -- Albumentations ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def A():
    return pytest.importorskip("albumentations")


@pytest.fixture(scope="module")
def adapters(A):
    from daynight_aug.integrations import albumentations as adapters

    return adapters


def albumentations_chains(A):
    """(name, transforms, horizontal flip, vertical flip)."""
    return [
        ("crop + resize + hflip", [A.RandomCrop(36, 64), A.Resize(24, 40), A.HorizontalFlip(p=1)], True, False),
        ("pad + center crop + vflip + longest side", [A.PadIfNeeded(56, 96), A.CenterCrop(50, 90), A.VerticalFlip(p=1), A.LongestMaxSize(60)], False, True),
        ("resized crop", [A.RandomResizedCrop((30, 50), scale=(0.6, 0.8), ratio=(1.6, 1.8))], False, False),
        ("crop with pad_if_needed", [A.RandomCrop(52, 86, pad_if_needed=True, pad_position="random")], False, False),
        ("nested shortest side + hflip", [A.OneOf([A.Sequential([A.SmallestMaxSize(96), A.HorizontalFlip(p=1)])], p=1)], True, False),
        ("random scale + pad + both flips", [A.RandomScale(scale_limit=(0.2, 0.4), p=1), A.Pad((1, 2, 3, 4)), A.HorizontalFlip(p=1), A.VerticalFlip(p=1)], True, True),
    ]


@pytest.mark.parametrize("index", range(6))
def test_albumentations_intrinsics_follow_the_pixels(A, adapters, index):
    name, transforms, mirror_x, mirror_y = albumentations_chains(A)[index]
    compose = adapters.follow_intrinsics(A.Compose(transforms, additional_targets={"image2": "image"}, seed=index))
    blobs = blob_images().numpy()
    image, image2 = np.moveaxis(blobs[:3], 0, -1), np.moveaxis(blobs[3:], 0, -1)  # one blob per channel
    for _ in range(3):
        out = compose(image=image, image2=image2, intrinsics=K.numpy())
        assert out["intrinsics"].shape == (3, 3), name
        moved = torch.from_numpy(np.concatenate([out["image"], out["image2"]], -1)).permute(2, 0, 1)
        assert_projects_to_the_blobs(out["intrinsics"], moved, mirror_x, mirror_y)


def test_albumentations_without_follow_intrinsics_the_matrix_is_passed_through(A, adapters):
    out = A.Compose([A.HorizontalFlip(p=1)])(image=np.zeros((H, W, 3), np.float32), intrinsics=K.numpy())
    assert np.array_equal(out["intrinsics"], K.numpy())  # what follow_intrinsics exists for
    followed = adapters.follow_intrinsics(adapters.follow_intrinsics(A.Compose([A.HorizontalFlip(p=1)])))
    assert followed(image=np.zeros((H, W, 3), np.float32), intrinsics=K.numpy())["intrinsics"][0, 2] == pytest.approx(W - 1 - 38.3)


def test_albumentations_followed_pipeline_pickles(A, adapters):
    compose = pickle.loads(pickle.dumps(adapters.follow_intrinsics(A.Compose([A.HorizontalFlip(p=1)]))))
    out = compose(image=np.zeros((H, W, 3), np.float32), intrinsics=K.numpy())
    assert out["intrinsics"][0, 2] == pytest.approx(W - 1 - 38.3)


def test_albumentations_intrinsics_refuse_transforms_they_cannot_follow(A, adapters):
    image = np.zeros((H, W, 3), np.float32)
    for transform in (A.Rotate(p=1), A.Affine(translate_px=3, p=1), A.Transpose(p=1), A.RandomRotate90(p=1)):
        compose = adapters.follow_intrinsics(A.Compose([transform]))
        with pytest.raises(ValueError, match=rf"intrinsics: {type(transform).__name__} moves pixels .* cannot follow"):
            compose(image=image, intrinsics=K.numpy())
        assert compose(image=image)["image"].shape[-1] == 3  # without a matrix nothing is refused
    # geometry-keeping transforms leave it alone
    kept = adapters.follow_intrinsics(A.Compose([A.CoarseDropout(p=1), A.Morphological(p=1)]))(image=image, intrinsics=K.numpy())
    assert np.array_equal(kept["intrinsics"], K.numpy())
    with pytest.raises(ValueError, match=r"intrinsics: expected a \(3, 3\) camera matrix"):
        adapters.follow_intrinsics(A.Compose([A.HorizontalFlip(p=1)]))(image=image, intrinsics=np.eye(4))


def test_albumentations_crop_resize_flip_then_daynight_uses_the_transformed_k(A, adapters):
    image, depth = road_scene()
    transform = adapters.DayToNight(night_pipeline(), camera_height=None)
    calls, original = spy_on_apply(transform)
    crop = A.RandomCrop(36, 60)
    compose = adapters.follow_intrinsics(
        A.Compose([crop, A.Resize(24, 40), A.HorizontalFlip(p=1), transform], additional_targets={"depth": "mask"}, seed=4)
    )
    out = compose(image=image.permute(1, 2, 0).numpy(), depth=depth.numpy(), intrinsics=K.numpy())
    x_min, y_min, _, _ = crop.get_applied_params()["crop_coords"]
    k_hand = hand_intrinsics(y_min, x_min, (36, 60), (24, 40), 40)
    assert np.allclose(out["intrinsics"], k_hand.numpy(), atol=1e-4)
    assert np.array_equal(calls[-1][2]["depth"][0, 0].numpy(), out["depth"])
    assert_reflections_follow(torch.from_numpy(out["image"]).permute(2, 0, 1), calls, original, k_hand)
