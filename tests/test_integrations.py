"""Albumentations and torchvision v2 adapters: dtypes, seeding, depth routing, serialization."""

import importlib
import json
import os
import re
import sys

import warnings

import numpy as np
import pytest
import torch

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")  # no network check on import

from daynight_aug import BrightnessPeak, DayToNight, ImagingNoise  # noqa: E402
from daynight_aug.functional.camera import default_intrinsics, flat_ground_depth  # noqa: E402
from synthetic import blob_bank  # noqa: E402

H, W = 48, 96


def make_pipeline(bank=None, ing_probability=1.0):
    return DayToNight(BrightnessPeak(blob_bank() if bank is None else bank), ImagingNoise(), 1.0, ing_probability, seed=0)


def day_image(dtype=np.uint8, seed=0):
    image = np.random.default_rng(seed).random((H, W, 3)) * 0.6 + 0.2
    return (image * 255).round().astype(np.uint8) if dtype == np.uint8 else image.astype(dtype)


def road_depth(wall_left=False):
    """Level road 1.65 m below the camera, a wall at 30 m above the horizon; (H, W) metres."""
    k = default_intrinsics(H, W)
    depth = flat_ground_depth(k, 1.65, 1, (H, W))
    depth = torch.where(torch.isfinite(depth), depth, torch.full((), 30.0)).clamp(max=30.0)
    if wall_left:  # left-right asymmetric, so a flip is visible
        depth[..., : W // 3] = 4.0
    return depth[0, 0].numpy(), k[0].numpy()


# -- Albumentations --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def A():
    return pytest.importorskip("albumentations")


@pytest.fixture(scope="module")
def adapters(A):
    return importlib.import_module("daynight_aug.integrations.albumentations")


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_albumentations_dtype_shape_and_seeding(A, adapters, dtype):
    transform = adapters.DayToNight(make_pipeline())
    image = day_image(dtype)

    def run(seed):
        return A.Compose([transform], seed=seed)(image=image)["image"]

    out = run(7)
    assert out.dtype == dtype and out.shape == image.shape
    if dtype == np.float32:
        assert np.isfinite(out).all() and out.min() >= 0 and out.max() <= 1
    assert np.array_equal(run(7), out)
    assert not np.array_equal(run(8), out)
    assert not np.array_equal(out, image)


@pytest.mark.parametrize("dtype", [np.uint8, np.float32, np.float64])
@pytest.mark.parametrize("batched", [False, True])
def test_albumentations_layout_conversions_equal_the_plain_formulas(adapters, dtype, batched):
    images = np.stack([day_image(dtype, seed) for seed in range(2)])
    images = images[:, :, ::-1]  # a negative-stride view: not contiguous
    img = images if batched else images[0]
    tensor = adapters._image_to_tensor(img, "image", batched)
    plain = torch.from_numpy(np.ascontiguousarray(img).astype(np.float32)).movedim(-1, -3)
    expected = plain / 255.0 if dtype == np.uint8 else plain
    assert tensor.is_contiguous() and tensor.dtype == torch.float32 and torch.equal(tensor, expected)
    back = adapters._tensor_to_image(tensor, dtype)
    moved = tensor.movedim(-3, -1)
    expected_back = moved.mul(255.0).round().clamp(0, 255).to(torch.uint8).numpy() if dtype == np.uint8 else moved.numpy().astype(dtype)
    assert back.dtype == dtype and back.flags["C_CONTIGUOUS"] and np.array_equal(back, expected_back)
    if dtype == np.uint8:
        assert np.array_equal(back, img)  # uint8 -> float -> uint8 is lossless


def test_albumentations_pipeline_seed_changes_the_nights(A, adapters):
    image = day_image()

    def run(pipeline_seed):
        pipeline = DayToNight(BrightnessPeak(blob_bank()), ImagingNoise(), 1.0, 1.0, seed=pipeline_seed)
        return A.Compose([adapters.DayToNight(pipeline)], seed=7)(image=image)["image"]

    assert np.array_equal(run(0), run(0))
    assert not np.array_equal(run(0), run(1))


@pytest.mark.parametrize("seed_kwarg", [{}, {"seed": None}])
def test_albumentations_without_a_seed_follows_compose_seed(A, adapters, seed_kwarg):
    """Albumentations' convention (its ISONoise draws from Compose(seed=)'s generator): with no
    pipeline seed, two fresh composes with one seed give the same nights, another seed others."""
    image = day_image()

    def run(compose_seed):
        transform = adapters.DayToNight(p=1.0, bpg=BrightnessPeak(blob_bank()), bpg_probability=1.0, ing_probability=1.0, **seed_kwarg)
        return A.Compose([transform], seed=compose_seed)(image=image)["image"]

    assert np.array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


@pytest.mark.parametrize("shape", [(H, W), (H, W, 1)])
def test_albumentations_grey_image_is_the_luma_of_its_rgb_night(A, adapters, shape):
    """A grey image is rendered as the CLI renders grey files: repeated to RGB, returned as the
    BT.601 luma of the night, in the input's shape and dtype."""
    from daynight_aug.io import luma

    grey = day_image(np.float32)[..., 1]

    def run(image):
        return A.Compose([adapters.DayToNight(make_pipeline())], seed=4)(image=image)["image"]

    night = run(grey.reshape(shape))
    rgb_night = run(np.repeat(grey[..., None], 3, axis=2))
    assert night.shape == shape and night.dtype == np.float32
    expected = luma(torch.from_numpy(rgb_night).permute(2, 0, 1)).numpy()
    np.testing.assert_allclose(night.reshape(H, W), expected, atol=1e-6)
    assert not np.allclose(night.reshape(H, W), grey, atol=0.01)  # a night, not the input
    batch = A.Compose([adapters.DayToNight(make_pipeline())], seed=4)(images=np.stack([day_image()[..., 0]] * 2))["images"]
    assert batch.shape == (2, H, W) and batch.dtype == np.uint8 and not np.array_equal(batch[0], batch[1])


def test_albumentations_images_target_gives_each_image_its_own_night(A, adapters):
    images = np.stack([day_image()] * 2)
    out = A.Compose([adapters.DayToNight(make_pipeline())], seed=1)(images=images)["images"]
    assert out.shape == images.shape and out.dtype == np.uint8
    assert not np.array_equal(out[0], out[1])


def test_albumentations_depth_through_additional_targets_reaches_bpg(A, adapters):
    depth, k = road_depth()
    transform = adapters.DayToNight(make_pipeline(ing_probability=0.0), intrinsics=k, camera_height=None)
    image = day_image(np.float32)
    # (a transform takes its random state from the Compose built last: build each before use)
    plain = A.Compose([transform], seed=3)(image=image)["image"]
    lit = A.Compose([transform], additional_targets={"depth": "mask"}, seed=3)(image=image, depth=depth)["image"]
    assert (lit >= plain - 1e-6).all() and (lit - plain).max() > 1e-3  # reflections only add light
    # intrinsics from the data dict give the same result as the constructor's
    by_key = adapters.DayToNight(make_pipeline(ing_probability=0.0), camera_height=None)
    keyed = A.Compose([by_key], additional_targets={"depth": "mask"}, seed=3)(image=image, depth=depth, intrinsics=k)["image"]
    assert np.array_equal(keyed, lit)


def test_albumentations_depth_follows_a_flip(A, adapters):
    depth, k = road_depth(wall_left=True)
    seen = []
    transform = adapters.DayToNight(make_pipeline(ing_probability=0.0), intrinsics=k, camera_height=None)
    original_apply = transform.pipeline.apply

    def spy(image, params, **aux):
        seen.append(aux["depth"])
        return original_apply(image, params, **aux)

    transform.pipeline.apply = spy
    compose = A.Compose([A.HorizontalFlip(p=1.0), transform], additional_targets={"depth": "mask"}, seed=0)
    out = compose(image=day_image(), depth=depth)
    assert np.array_equal(out["depth"], depth[:, ::-1])
    assert torch.equal(seen[0][0, 0], torch.from_numpy(depth[:, ::-1].copy()))


def test_albumentations_warns_of_a_depth_map_geometric_transforms_do_not_move(A, adapters):
    depth, k = road_depth(wall_left=True)
    transform = adapters.DayToNight(make_pipeline(ing_probability=0.0), intrinsics=k, camera_height=None)
    with pytest.warns(UserWarning, match=r"depth: the depth map is not a mask target.*additional_targets=\{'depth': 'mask'\}"):
        A.Compose([A.HorizontalFlip(p=1.0), transform], seed=0)(image=day_image(), depth=depth)
    mask = np.arange(H * W, dtype=np.int32).reshape(H, W)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = A.Compose([transform], additional_targets={"depth": "mask"}, seed=0)(image=day_image(), depth=depth, mask=mask)
    assert np.array_equal(out["mask"], mask) and np.array_equal(out["depth"], depth)  # passed through


def test_albumentations_bad_depth_and_image_fail_early(A, adapters):
    transform = adapters.DayToNight(make_pipeline(), intrinsics=default_intrinsics(H, W)[0])
    with pytest.raises(ValueError, match="depth"):
        A.Compose([transform], additional_targets={"depth": "mask"}, is_check_shapes=False)(image=day_image(), depth=np.ones((H, W + 1), np.float32))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        A.Compose([transform])(image=np.zeros((H, W, 4), np.uint8))
    with pytest.raises(TypeError, match="pipeline"):
        adapters.DayToNight(make_pipeline(), bpg_probability=0.5)


def test_albumentations_to_dict_from_dict_round_trip(A, adapters, tmp_path):
    from daynight_aug.flares import ProceduralBank

    bank = ProceduralBank(count=2, size=64, seed=0, cache_dir=tmp_path, progress=False, wavelengths=5)
    depth, k = road_depth()
    compose = A.Compose(
        [adapters.DayToNight(make_pipeline(bank), p=0.9, intrinsics=k, camera_height=None)],
        additional_targets={"depth": "mask"},
    )
    text = json.dumps(A.to_dict(compose))  # JSON-safe
    restored = A.from_dict(json.loads(text))
    got, want = restored.transforms[0], compose.transforms[0]
    assert isinstance(got, adapters.DayToNight) and got.p == 0.9 and got.camera_height is None
    assert torch.equal(got.intrinsics, want.intrinsics) and got.pipeline.to_dict() == want.pipeline.to_dict()
    image = day_image()
    compose.set_random_seed(5)
    restored.set_random_seed(5)
    assert np.array_equal(restored(image=image, depth=depth)["image"], compose(image=image, depth=depth)["image"])


def test_albumentations_replay_reproduces_exactly(A, adapters):
    depth, k = road_depth()
    transform = adapters.DayToNight(make_pipeline(), intrinsics=k, camera_height=None)
    replay = A.ReplayCompose([transform], additional_targets={"depth": "mask"})
    image = day_image()
    result = replay(image=image, depth=depth)
    record = result["replay"]["transforms"][0]
    assert record["applied"] and "daynight_params" in record["params"]
    again = A.ReplayCompose.replay(result["replay"], image=image, depth=depth)
    assert np.array_equal(again["image"], result["image"])
    # a second call draws a different night; replaying the first record still gives the first
    other = replay(image=image, depth=depth)["image"]
    assert not np.array_equal(other, result["image"])
    assert np.array_equal(A.ReplayCompose.replay(result["replay"], image=image, depth=depth)["image"], result["image"])


# objects for avoid_labels: a box (xyxy px) and a mask's columns
LABEL_BOX, MASK_COLUMNS = (8, 4, 60, 40), slice(72, None)


def labelled_centres(record):
    """(lights, inside): the lit centres of a DayToNightParams and how many are on the objects."""
    xy = record.bpg.light_xy[record.bpg.light_mask] * torch.tensor([W, H])
    x0, y0, x1, y1 = LABEL_BOX
    in_box = (xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1)
    return len(xy), int((in_box | (xy[:, 0] >= MASK_COLUMNS.start)).sum())


def label_mask(dtype=np.uint8):
    mask = np.zeros((H, W), dtype)
    mask[:, MASK_COLUMNS] = 3
    return mask


@pytest.mark.parametrize("avoid_labels", [False, True])
def test_albumentations_avoid_labels_routes_bboxes_and_masks(A, adapters, avoid_labels):
    """On request the lights spare the boxes (any bbox_params format) and the masks' objects;
    the labels pass through, and the recorded params replay without them. Off by default."""
    from daynight_aug import DayToNightParams

    transform = adapters.DayToNight(make_pipeline(ing_probability=0.0), avoid_labels=avoid_labels)
    x0, y0, x1, y1 = LABEL_BOX
    compose = A.ReplayCompose([transform], bbox_params=A.BboxParams(format="coco", label_fields=["labels"]))
    compose.set_random_seed(1)
    image, mask, lights, inside = day_image(), label_mask(), 0, 0
    for _ in range(12):
        out = compose(image=image, bboxes=[[x0, y0, x1 - x0, y1 - y0]], labels=[1], masks=[mask])
        count, on = labelled_centres(DayToNightParams.from_dict(transform.params["daynight_params"]))
        lights, inside = lights + count, inside + on
        assert np.allclose(out["bboxes"], [[x0, y0, x1 - x0, y1 - y0]], atol=1e-4) and np.array_equal(out["masks"][0], mask)
        assert np.array_equal(A.ReplayCompose.replay(out["replay"], image=image, bboxes=[], labels=[])["image"], out["image"])
    assert lights > 12 and (inside == 0 if avoid_labels else inside > 0)


def test_albumentations_avoid_labels_reads_a_mask_and_needs_bbox_params_for_boxes(A, adapters):
    from daynight_aug import DayToNightParams

    transform = adapters.DayToNight(make_pipeline(ing_probability=0.0), avoid_labels=True)
    compose = A.Compose([transform], seed=2)
    for _ in range(6):
        compose(image=day_image(), mask=label_mask()[..., None])  # (H, W, 1)
        record = DayToNightParams.from_dict(transform.params["daynight_params"])
        xy = record.bpg.light_xy[record.bpg.light_mask] * W
        assert (xy[:, 0] < MASK_COLUMNS.start).all()
    for _ in range(3):  # images: one set of labels for all of them
        compose(images=np.stack([day_image(), day_image(seed=1)]), mask=label_mask())
        record = DayToNightParams.from_dict(transform.params["daynight_params"])
        assert record.batch_size == 2 and (record.bpg.light_xy[record.bpg.light_mask][:, 0] * W < MASK_COLUMNS.start).all()
    with pytest.raises(ValueError, match="bbox_params"):
        compose(image=day_image(), bboxes=np.array([[1.0, 2.0, 10.0, 12.0]]))
    assert "avoid_labels=True" in repr(transform) and A.from_dict(A.to_dict(compose)).transforms[0].avoid_labels


# -- torchvision v2 ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tv():
    pytest.importorskip("torchvision")
    from torchvision import tv_tensors
    from torchvision.transforms import v2

    from daynight_aug.integrations import torchvision as adapter

    return v2, tv_tensors, adapter


def uint8_chw(seed=0):
    return torch.from_numpy(day_image(seed=seed)).permute(2, 0, 1).contiguous()


def test_torchvision_compose_with_to_image_and_to_dtype(tv):
    v2, tv_tensors, adapter = tv
    compose = v2.Compose([v2.ToImage(), v2.ToDtype(torch.float32, scale=True), adapter.DayToNight(make_pipeline())])
    out = compose(uint8_chw())
    assert isinstance(out, tv_tensors.Image) and out.dtype == torch.float32 and out.shape == (3, H, W)
    assert torch.isfinite(out).all() and out.min() >= 0 and out.max() <= 1


def test_torchvision_seed_fixes_the_nights(tv):
    """seed= reaches the per-call seeds (it used to be ignored): the same seed repeats a run,
    another seed changes it, and torch's global RNG plays no part."""
    v2, tv_tensors, adapter = tv
    image = tv_tensors.Image(uint8_chw())

    def run(seed, global_seed=100):
        transform = adapter.DayToNight(bpg=BrightnessPeak(blob_bank()), ing=ImagingNoise(), bpg_probability=1.0, ing_probability=1.0, seed=seed)
        torch.manual_seed(global_seed)
        return [transform(image) for _ in range(2)]

    first = run(0)
    assert all(torch.equal(a, b) for a, b in zip(run(0, global_seed=200), first))
    assert not torch.equal(first[0], first[1])  # successive calls draw new nights
    other = run(1)
    assert not torch.equal(other[0], first[0]) and not torch.equal(other[1], first[1])


def test_torchvision_types_and_dtypes_are_preserved(tv):
    v2, tv_tensors, adapter = tv
    transform = adapter.DayToNight(make_pipeline(), generator=torch.Generator().manual_seed(4))
    image = uint8_chw()
    out = transform(tv_tensors.Image(image))
    assert type(out) is tv_tensors.Image and out.dtype == torch.uint8 and out.shape == image.shape
    plain = transform(image)
    assert type(plain) is torch.Tensor and plain.dtype == torch.uint8
    batch = transform(tv_tensors.Image(torch.stack([image, image]).float() / 255))
    assert batch.shape == (2, 3, H, W) and batch.dtype == torch.float32 and not torch.equal(batch[0], batch[1])
    # the generator argument makes it reproducible without the global RNG
    again = adapter.DayToNight(make_pipeline(), generator=torch.Generator().manual_seed(4))
    assert torch.equal(again(tv_tensors.Image(image)), out)
    assert transform.last_params is not None and transform.last_params.batch_size == 2


def test_torchvision_pil_images_rgb_only(tv):
    PIL = pytest.importorskip("PIL.Image")
    v2, tv_tensors, adapter = tv
    transform = adapter.DayToNight(make_pipeline(), generator=torch.Generator().manual_seed(4))
    rgb = PIL.fromarray(day_image())
    out = transform(rgb)
    again = adapter.DayToNight(make_pipeline(), generator=torch.Generator().manual_seed(4))
    assert isinstance(out, PIL.Image) and out.mode == "RGB" and out.size == rgb.size
    assert torch.equal(torch.from_numpy(np.array(out)).permute(2, 0, 1), again(uint8_chw()))
    sixteen_bit = PIL.fromarray(np.full((H, W), 20_000, np.uint16))  # convert("RGB") would clip it to white
    for image in (sixteen_bit, rgb.convert("RGBA"), rgb.convert("L")):
        with pytest.raises(ValueError, match=rf"image: expected an RGB PIL image \(mode 'RGB'\), got mode '{image.mode}'"):
            transform(image)


def test_torchvision_depth_is_flipped_with_the_image_and_reaches_the_transform(tv):
    v2, tv_tensors, adapter = tv
    depth_np, k = road_depth(wall_left=True)
    depth = adapter.Depth(torch.from_numpy(depth_np)[None])
    generator = torch.Generator()
    transform = adapter.DayToNight(make_pipeline(ing_probability=0.0), intrinsics=k, camera_height=None, generator=generator)
    seen = []
    original_apply = transform.pipeline.apply

    def spy(image, params, **aux):
        seen.append(aux["depth"])
        return original_apply(image, params, **aux)

    transform.pipeline.apply = spy
    compose = v2.Compose([v2.ToImage(), v2.RandomHorizontalFlip(p=1.0), v2.ToDtype(torch.float32, scale=True), transform])
    generator.manual_seed(2)
    out, out_depth = compose(uint8_chw(), depth)
    assert isinstance(out_depth, adapter.Depth) and out_depth.dtype == torch.float32
    assert torch.equal(out_depth, depth.flip(-1))
    assert torch.equal(seen[0][0], depth.flip(-1).as_subclass(torch.Tensor))
    # the same as running on the flipped inputs directly, and different from running without depth
    generator.manual_seed(2)
    flipped = v2.ToDtype(torch.float32, scale=True)(tv_tensors.Image(uint8_chw().flip(-1)))
    direct, _ = transform(flipped, adapter.Depth(depth.flip(-1)))
    assert torch.equal(direct, out)
    generator.manual_seed(2)
    assert (transform(flipped) - out).abs().max() > 0.01


def test_torchvision_bad_depth_fails_early(tv):
    v2, tv_tensors, adapter = tv
    transform = adapter.DayToNight(make_pipeline(), intrinsics=default_intrinsics(H, W)[0])
    with pytest.raises(ValueError, match=rf"depth: expected a Depth of shape .* matching the image, got \(1, {H}, {W + 1}\)"):
        transform(tv_tensors.Image(uint8_chw()), adapter.Depth(torch.ones(1, H, W + 1)))


def test_torchvision_batched_depth_with_or_without_its_channel_gives_the_same_night(tv):
    v2, tv_tensors, adapter = tv
    depth, k = road_depth()
    images = tv_tensors.Image(torch.stack([uint8_chw(0), uint8_chw(1)]))
    nights = []
    for shape in ((2, H, W), (2, 1, H, W)):
        transform = adapter.DayToNight(make_pipeline(ing_probability=0.0), intrinsics=k, camera_height=None, generator=torch.Generator().manual_seed(5))
        night, _ = transform(images, adapter.Depth(torch.from_numpy(depth).expand(*shape).clone()))
        nights.append(night)
    assert torch.equal(nights[0], nights[1])


INTEGER_DTYPES = [torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64, torch.uint16, torch.uint32, torch.uint64]


@pytest.mark.parametrize("dtype", INTEGER_DTYPES, ids=str)
def test_torchvision_integer_images_keep_their_range(tv, dtype):
    """0 is black and the dtype's maximum white, in and out (int32 white used to come back as INT_MIN)."""
    v2, tv_tensors, adapter = tv
    top = torch.iinfo(dtype).max
    levels = [0, 1, top // 3, top // 2, top - 1, top]
    image = torch.tensor([[levels] * 5] * 3, dtype=dtype)
    identity = adapter.DayToNight(DayToNight(BrightnessPeak(blob_bank()), ImagingNoise(), 0.0, 0.0, seed=0))
    out = identity(tv_tensors.Image(image))
    assert type(out) is tv_tensors.Image and out.dtype == dtype and out.shape == image.shape
    got, want = out.as_subclass(torch.Tensor).tolist(), image.tolist()
    if torch.iinfo(dtype).bits <= 16:
        assert got == want  # exact through the float32 pipeline
    else:  # float32 carries 24 bits: black and white exact, the rest to float32 precision
        assert all(row[0] == 0 and row[-1] == top for row in got[0])
        assert all(abs(g - w) <= top * 2.0**-23 for g, w in zip(np.ravel(got), np.ravel(want)))


@pytest.mark.parametrize("dtype", [torch.int16, torch.int32], ids=str)
def test_torchvision_integer_night_is_the_float_night_scaled(tv, dtype):
    v2, tv_tensors, adapter = tv
    top = torch.iinfo(dtype).max
    image = (torch.from_numpy(day_image(np.float64)).permute(2, 0, 1) * top).round().to(dtype)
    as_float = (image.double() / top).float()

    def night(x):
        return adapter.DayToNight(make_pipeline(), generator=torch.Generator().manual_seed(3))(x)

    out, reference = night(image), night(as_float)
    assert out.dtype == dtype and int(out.min()) >= 0
    assert torch.equal(out, (reference.double() * top).round().to(dtype))
    assert not torch.equal(out, image)


def test_torchvision_negative_integer_images_are_refused(tv):
    v2, tv_tensors, adapter = tv
    image = torch.full((3, 4, 5), 7, dtype=torch.int16)
    image[0, 0, 0] = -3
    with pytest.raises(ValueError, match=r"image: expected torch.int16 values in \[0, 32767\].*minimum of -3"):
        adapter.DayToNight(make_pipeline())(image)


def test_torchvision_plain_tensor_depth_is_refused_not_ignored(tv):
    """A plain tensor is passed through unmoved by every v2 transform, so as depth it would be
    silently stale or ignored: refused with a pointer to Depth. Other plain tensors still pass."""
    v2, tv_tensors, adapter = tv
    depth_np, k = road_depth()
    transform = adapter.DayToNight(make_pipeline(ing_probability=0.0), intrinsics=k, camera_height=None)
    image = tv_tensors.Image(uint8_chw())
    for depth in (torch.from_numpy(depth_np), torch.from_numpy(depth_np)[None]):
        with pytest.raises(TypeError, match=rf"depth: got a plain tensor of shape \({'1, ' if depth.ndim == 3 else ''}{H}, {W}\).*Depth"):
            transform(image, depth)
    with pytest.raises(TypeError, match="Depth"):
        transform(uint8_chw(), torch.from_numpy(depth_np))  # plain image, plain depth
    out, label = transform(image, torch.tensor([3, 1]))
    assert out.shape == image.shape and torch.equal(label, torch.tensor([3, 1]))


@pytest.mark.parametrize("avoid_labels", [False, True])
def test_torchvision_avoid_labels_routes_boxes_and_masks(tv, avoid_labels):
    """On request the lights spare the sample's BoundingBoxes (any format) and Mask objects, not
    its Depth; the labels pass through, and last_params replays without them. Off by default."""
    v2, tv_tensors, adapter = tv
    k = default_intrinsics(H, W)[0]
    transform = adapter.DayToNight(make_pipeline(ing_probability=0.0), intrinsics=k, camera_height=None, avoid_labels=avoid_labels)
    x0, y0, x1, y1 = LABEL_BOX
    boxes = tv_tensors.BoundingBoxes([[(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0]], format="CXCYWH", canvas_size=(H, W))
    mask = tv_tensors.Mask(torch.from_numpy(label_mask()))
    depth = adapter.Depth(torch.full((H, W), 10.0))
    image = tv_tensors.Image(uint8_chw().float() / 255)
    lights = inside = 0
    for _ in range(12):
        out, got_boxes, got_mask, _ = transform(image, boxes, mask, depth)
        count, on = labelled_centres(transform.last_params)
        lights, inside = lights + count, inside + on
        assert torch.equal(got_boxes, boxes) and torch.equal(got_mask, mask)
        plain = image.as_subclass(torch.Tensor)
        replay = transform.pipeline.apply(plain, transform.last_params, depth=depth.as_subclass(torch.Tensor)[None, None], intrinsics=k, camera_height=None)
        assert torch.equal(replay, out.as_subclass(torch.Tensor))
    assert lights > 12 and (inside == 0 if avoid_labels else inside > 0)


def test_torchvision_avoid_labels_batches_take_masks_per_image_not_boxes(tv):
    v2, tv_tensors, adapter = tv
    transform = adapter.DayToNight(make_pipeline(ing_probability=0.0), avoid_labels=True)
    batch = torch.stack([uint8_chw(0), uint8_chw(1)]).float() / 255
    masks = torch.zeros(2, H, W, dtype=torch.bool)
    masks[0, :, : W // 2], masks[1, :, W // 2 :] = True, True  # image 0: left half, image 1: right half
    transform(tv_tensors.Image(batch), tv_tensors.Mask(masks))
    xy = transform.last_params.bpg.light_xy * W
    lit = transform.last_params.bpg.light_mask
    assert (xy[0][lit[0]][:, 0] >= W // 2).all() and (xy[1][lit[1]][:, 0] < W // 2).all()
    boxes = tv_tensors.BoundingBoxes([[0, 0, 4, 4]], format="XYXY", canvas_size=(H, W))
    with pytest.raises(ValueError, match="avoid_labels: BoundingBoxes name no image"):
        transform(tv_tensors.Image(batch), boxes)
    with pytest.raises(ValueError, match="avoid_labels: expected a Mask of shape"):
        transform(tv_tensors.Image(batch), tv_tensors.Mask(masks[:1]))


def test_torchvision_avoid_labels_takes_rotated_boxes_by_their_hull(tv):
    v2, tv_tensors, adapter = tv
    if not hasattr(tv_tensors.BoundingBoxFormat, "XYWHR"):
        pytest.skip("torchvision without rotated boxes")
    transform = adapter.DayToNight(make_pipeline(ing_probability=0.0), avoid_labels=True)
    # a 40 x 30 box turned 90 degrees about its first corner (10, 40): corners x 10..40, y 0..40
    boxes = tv_tensors.BoundingBoxes([[10.0, 40.0, 40.0, 30.0, 90.0]], format="XYWHR", canvas_size=(H, W))
    image = tv_tensors.Image(uint8_chw().float() / 255)
    lights = 0
    for _ in range(12):
        transform(image, boxes)
        xy = transform.last_params.bpg.light_xy[transform.last_params.bpg.light_mask] * torch.tensor([W, H])
        lights += len(xy)
        assert not ((xy[:, 0] >= 10) & (xy[:, 0] < 40) & (xy[:, 1] < 40)).any()
    assert lights > 12


# -- optional dependencies ------------------------------------------------------------------------


@pytest.mark.parametrize("module, package", [("albumentations", "albumentations"), ("torchvision", "torchvision")])
def test_missing_package_says_what_to_install(monkeypatch, module, package):
    monkeypatch.setitem(sys.modules, package, None)
    monkeypatch.delitem(sys.modules, f"daynight_aug.integrations.{module}", raising=False)
    with pytest.raises(ImportError, match=rf"daynight_aug\.integrations\.{module} needs {package}.*pip install {package}"):
        importlib.import_module(f"daynight_aug.integrations.{module}")


@pytest.mark.parametrize("module, package, old", [("albumentations", "albumentations", "2.0.7"), ("torchvision", "torchvision", "0.20.1+cpu")])
def test_a_too_old_package_is_refused_with_its_version(monkeypatch, module, package, old):
    library = pytest.importorskip(package)
    monkeypatch.setattr(library, "__version__", old)
    monkeypatch.delitem(sys.modules, f"daynight_aug.integrations.{module}", raising=False)
    with pytest.raises(ImportError, match=rf"needs {package}>=[0-9.]+ \(found {re.escape(old)}\).*pip install -U {package}"):
        importlib.import_module(f"daynight_aug.integrations.{module}")


def test_older_than_compares_release_numbers():
    from daynight_aug.integrations import older_than

    assert older_than("0.20.1+cpu", (0, 21)) and not older_than("0.21.0+cu130", (0, 21)) and not older_than("0.29.1", (0, 21))
    assert older_than("2.0.7", (2, 0, 8)) and not older_than("2.0.8", (2, 0, 8)) and not older_than("2.1.0rc1", (2, 0, 8))
    assert older_than("1.4", (2, 0, 8)) and not older_than("10.0", (2, 0, 8))
