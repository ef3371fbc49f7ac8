"""avoid=: light centres off labelled objects, a core radius clear of them, fewer lights where
no room is left; deterministic per key, batched as per sample, replayed without the labels."""

import dataclasses
import json
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from daynight_aug import BrightnessPeak, BrightnessPeakParams, DayToNight, ImagingNoise
from daynight_aug.functional import clearance
from synthetic import blob_bank
from test_rerender import scene

H, W = 48, 64
BOX = (13.0, 12.0, 51.0, 36.0)  # xyxy px: 38 x 24 = 912 of 3072 pixels, 29.7 % of the frame


def pipeline(seed=3):
    return DayToNight(BrightnessPeak(blob_bank()), ImagingNoise(), 1.0, 1.0, seed=seed)


def day(batch=1, seed=0):
    return torch.rand(batch, 3, H, W, generator=torch.Generator().manual_seed(seed)) * 0.6 + 0.2


def box_mask(batch=1, box=BOX):
    x0, y0, x1, y1 = (int(v) for v in box)
    mask = torch.zeros(batch, 1, H, W, dtype=torch.bool)
    mask[..., y0:y1, x0:x1] = True
    return mask


def centres_px(record):
    """(M, 2) pixel positions of the lit slots, as BrightnessPeak places them."""
    return record.light_xy[record.light_mask] * torch.tensor([W, H], dtype=torch.float32)


def distance_to_objects(points, objects):
    """(M,) float64 distance from each point (x, y px) to the nearest point of any object pixel
    (pixel (x, y) is the square [x, x + 1) x [y, y + 1)): brute force, no distance transform."""
    ys, xs = torch.nonzero(objects, as_tuple=True)
    p = points.double()[:, None, :]
    dx = torch.clamp(torch.maximum(xs.double() - p[..., 0], p[..., 0] - (xs.double() + 1)), min=0)
    dy = torch.clamp(torch.maximum(ys.double() - p[..., 1], p[..., 1] - (ys.double() + 1)), min=0)
    return torch.hypot(dx, dy).amin(1)


def test_light_centres_spare_a_30_percent_object_over_many_keys():
    """<= 2 % of light centres inside an object covering 29.7 % of the frame (issue 18); the
    rule guarantees none, and every core (radius CORE_RADIUS s_F max(H, W)) clear of it."""
    d, n = pipeline(), 256
    keys = torch.stack([torch.zeros(n, dtype=torch.long), torch.arange(n)], 1)
    mask = box_mask(n)
    plain = d.sample_params_for_keys(keys)  # what d(image, key=keys, avoid=mask) records, without the images
    spared = dataclasses.replace(plain, bpg=d.bpg.resolve(plain.bpg, day(n), avoid=mask))
    before = plain.bpg.light_mask & mask[:, 0].flatten(1)[torch.arange(n)[:, None], _flat_pixel(plain.bpg)]
    after = spared.bpg.light_mask & mask[:, 0].flatten(1)[torch.arange(n)[:, None], _flat_pixel(spared.bpg)]
    lights = int(spared.bpg.light_mask.sum())
    print(f"centres inside the object: {int(before.sum())} of {int(plain.bpg.light_mask.sum())} without avoid, {int(after.sum())} of {lights} with it")
    assert lights == int(plain.bpg.light_mask.sum())  # ample room: the paper's count everywhere
    assert int(before.sum()) > 0.2 * lights  # the unspared draws do land on it (about 30 %)
    assert int(after.sum()) <= 0.02 * lights
    radius = clearance.core_radius(spared.bpg.scale, (H, W))
    for b in range(n):
        record = spared.bpg.select(torch.tensor([b]))
        gap = distance_to_objects(centres_px(record), mask[b, 0])
        assert (gap >= radius[b]).all(), (b, gap, radius[b])


def _flat_pixel(record):
    """(B, N) flat pixel index of every slot's centre (clamped into the frame for padded slots)."""
    xy = (record.light_xy * torch.tensor([W, H])).floor().long()
    return xy[..., 1].clamp(0, H - 1) * W + xy[..., 0].clamp(0, W - 1)


def test_lights_outside_the_objects_stay_and_moved_ones_spread_over_the_free_area():
    """A light already clear of the objects keeps its exact draw; the moved ones are uniform over
    the allowed pixels (objects: the left 30 % of columns; mean x within 4 sigma)."""
    n, slots = 250, 16  # 4000 lights
    xy = torch.rand(n, slots, 2, generator=torch.Generator().manual_seed(0))
    objects = torch.zeros(n, H, W, dtype=torch.bool)
    objects[..., : int(0.3 * W)] = True
    scale = torch.full((n,), 0.5)
    moved, lit = clearance.spare_objects(xy, torch.ones(n, slots, dtype=torch.bool), scale, objects)
    assert lit.all()
    allowed = torch.from_numpy(clearance.allowed_pixels(objects[0].numpy(), float(clearance.core_radius(scale[:1], (H, W))[0])))
    first_x = int(torch.nonzero(allowed[0])[0])  # the allowed area: columns first_x .. W - 1
    was_allowed = allowed[(xy[..., 1] * H).long(), (xy[..., 0] * W).long()]
    assert torch.equal(moved[was_allowed], xy[was_allowed])
    x = moved[~was_allowed][:, 0] * W
    assert (x >= first_x).all()
    mean, sigma = (first_x + W) / 2, (W - first_x) / math.sqrt(12 * len(x))
    assert abs(float(x.mean()) - mean) < 4 * sigma


def test_placement_is_deterministic_per_key_and_batched_equals_per_sample():
    d = pipeline()
    keys = [(0, i) for i in range(5)]
    mask = box_mask(5)
    mask[1] = False  # one image without objects
    mask[3, ..., :, :40] = True  # another with more
    image = day(5)
    out, record = d(image, key=keys, return_params=True, avoid=mask)
    again, twice = d(image, key=keys, return_params=True, avoid=mask)
    assert torch.equal(out, again) and torch.equal(record.bpg.light_xy, twice.bpg.light_xy)
    for i, key in enumerate(keys):
        one, alone = d(image[i : i + 1], key=key, return_params=True, avoid=mask[i])
        assert torch.equal(one, out[i : i + 1])
        for field in ("light_xy", "light_mask", "light_intensity"):
            got = getattr(alone.bpg, field)
            assert torch.equal(got, getattr(record.bpg, field)[i : i + 1, : got.shape[1]]), (i, field)
    _, other = d(image, key=[(1, i) for i in range(5)], return_params=True, avoid=mask)
    assert not torch.equal(other.bpg.light_xy[:, :1], record.bpg.light_xy[:, :1])


def test_boxes_give_the_same_placement_as_their_mask():
    bp = BrightnessPeak(blob_bank())
    params = bp.sample_params(2, torch.Generator().manual_seed(4))
    boxes = [torch.tensor([BOX]), torch.tensor([[12.6, 11.2, 50.4, 35.5]])]  # partial pixels are covered
    by_boxes = bp.resolve(params, day(2), avoid=boxes)
    by_mask = bp.resolve(params, day(2), avoid=box_mask(2))
    assert torch.equal(by_boxes.light_xy, by_mask.light_xy) and torch.equal(by_boxes.light_mask, by_mask.light_mask)
    one = bp.resolve(params.select(torch.tensor([0])), day(1), avoid=boxes[0])  # one image: one tensor
    assert torch.equal(one.light_xy, by_mask.light_xy[:1, : one.light_xy.shape[1]])


def test_replay_without_avoid_is_bit_identical_with_and_without_depth():
    bp = BrightnessPeak(blob_bank())
    image, depth, k = scene(batch=2)
    mask = torch.zeros(2, 1, *image.shape[-2:], dtype=torch.bool)
    mask[..., 4:20, 10:70] = True
    for aux in ({}, {"depth": depth, "intrinsics": k, "camera_height": None}):
        out, record = bp(image, generator=torch.Generator().manual_seed(2), return_params=True, avoid=mask, **aux)
        assert torch.equal(bp.apply(image, record, **aux), out)
        restored = BrightnessPeakParams.from_dict(json.loads(json.dumps(record.to_dict(), allow_nan=False)))
        assert torch.equal(bp.apply(image, restored, **aux), out)
        again = bp.resolve(record, image, avoid=mask)  # the rule leaves a spared record as it is
        assert torch.equal(again.light_xy, record.light_xy) and torch.equal(again.light_mask, record.light_mask)
    d = pipeline()
    out, record = d(image, key=[(0, 0), (0, 1)], return_params=True, avoid=mask, depth=depth, intrinsics=k, camera_height=None)
    assert torch.equal(d.apply(image, record, depth=depth, intrinsics=k, camera_height=None), out)


def test_no_objects_change_nothing():
    bp = BrightnessPeak(blob_bank())
    image = day(2)
    plain, p = bp(image, generator=torch.Generator().manual_seed(5), return_params=True)
    spared, q = bp(image, generator=torch.Generator().manual_seed(5), return_params=True, avoid=[torch.zeros(0, 4)] * 2)
    assert torch.equal(spared, plain) and torch.equal(q.light_xy, p.light_xy) and torch.equal(q.light_mask, p.light_mask)


def test_too_little_free_area_means_fewer_lights_recorded():
    """Free area for fewer cores than lights: only that many lights stay (recorded in
    light_mask and light_intensity, replayed); none at all: no light, the darkened day image."""
    bp = BrightnessPeak(blob_bank(), scale_range=(1.0, 1.0), intensity_range=(4.0, 4.0))  # 4 lights, core r = 2 px
    params = bp.sample_params(1, torch.Generator().manual_seed(0))
    assert int(params.light_count) == 4
    radius = float(clearance.core_radius(params.scale, (H, W))[0])
    mask = torch.ones(1, 1, H, W, dtype=torch.bool)
    mask[..., :9, :9] = False  # a free corner: 9 x 9 px, allowed where >= r + sqrt(2) from the objects
    spared = bp.resolve(params, day(), avoid=mask)
    room = clearance.allowed_pixels(mask[0, 0].numpy(), radius).sum() / (math.pi * radius**2)
    assert 1 <= room < 4 and int(spared.light_count) == int(room)
    assert torch.equal(spared.light_intensity[~spared.light_mask], torch.zeros(4 - int(room)))
    out = bp.apply(day(), spared)
    assert torch.equal(out, bp(day(), generator=torch.Generator().manual_seed(0), avoid=mask))
    none = bp.resolve(params, day(), avoid=torch.ones(1, 1, H, W, dtype=torch.bool))
    assert int(none.light_count) == 0
    dark = bp.apply(day(), none)
    expected = torch.clamp(day() * none.darken, 0, 1)  # Eq. 4 without lights: (s_d I ** g) ** (1 / g)
    assert torch.allclose(dark, expected, atol=1e-5)


@pytest.mark.parametrize(
    "avoid, error, words",
    [
        (torch.zeros(1, 1, H, W, dtype=torch.uint8), TypeError, "avoid: expected a bool mask"),
        (torch.zeros(1, 1, H, W + 1, dtype=torch.bool), ValueError, "avoid: expected a bool mask of shape"),
        ([torch.tensor([[0.0, 0.0, 4.0, 4.0]])] * 2, ValueError, "avoid: expected boxes for each of the 1 images"),
        ([torch.tensor([[0.0, 0.0, 4.0]])], ValueError, "avoid[0]: expected a floating-point (N, 4)"),
        ([torch.tensor([[5.0, 0.0, 4.0, 4.0]])], ValueError, "x0 <= x1"),
        ([torch.tensor([[0.0, math.nan, 4.0, 4.0]])], ValueError, "finite"),
        ("boxes", TypeError, "avoid: expected"),
    ],
)
def test_bad_avoid_fails_early_naming_it(avoid, error, words):
    bp = BrightnessPeak(blob_bank())
    with pytest.raises(error, match=words.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[").replace("]", r"\]")):
        bp(day(), avoid=avoid)


def test_one_box_tensor_for_a_batch_is_refused_and_apply_takes_no_avoid():
    bp = BrightnessPeak(blob_bank())
    with pytest.raises(TypeError, match="list of B"):
        bp(day(2), avoid=torch.tensor([[0.0, 0.0, 4.0, 4.0]]))
    with pytest.raises(TypeError, match="avoid: apply replays a record"):  # resolve places the lights
        bp.apply(day(), bp.sample_params(1), avoid=box_mask())
    d = DayToNight(BrightnessPeak(blob_bank()), ImagingNoise(), 0.0, 1.0, seed=0)  # refused even where BPG does not fire
    with pytest.raises(TypeError, match="avoid: apply replays a record"):
        d.apply(day(), d.sample_params(1), avoid=box_mask())


@st.composite
def placements(draw):
    """A small batch: random object boxes, light draws, slots and scales."""
    b, n = draw(st.integers(1, 3)), draw(st.integers(1, 4))
    h, w = draw(st.integers(4, 24)), draw(st.integers(4, 24))
    objects = torch.zeros(b, h, w, dtype=torch.bool)
    for i in range(b):
        for _ in range(draw(st.integers(0, 3))):
            y0, x0 = draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1))
            objects[i, y0 : draw(st.integers(y0 + 1, h)), x0 : draw(st.integers(x0 + 1, w))] = True
    seed = draw(st.integers(0, 2**31 - 1))
    xy = torch.rand(b, n, 2, generator=torch.Generator().manual_seed(seed))
    mask = torch.tensor([[draw(st.booleans()) for _ in range(n)] for _ in range(b)])
    scale = torch.tensor([draw(st.floats(0.05, 2.0)) for _ in range(b)], dtype=torch.float32)
    return xy, mask, scale, objects


@settings(max_examples=60, derandomize=True, database=None, deadline=None)
@given(placements())
def test_spare_objects_properties(case):
    """Kept lights sit in allowed pixels, their cores clear of every object pixel; lights already
    allowed keep their draw; only trailing lit slots are dropped, to the room the rule gives; the
    rule is idempotent and a batch equals its samples."""
    xy, mask, scale, objects = case
    h, w = objects.shape[-2:]
    moved, kept = clearance.spare_objects(xy, mask, scale, objects)
    radius = clearance.core_radius(scale, (h, w))
    for b in range(len(xy)):
        allowed = torch.from_numpy(clearance.allowed_pixels(objects[b].numpy(), float(radius[b])))
        room = int(allowed.sum() / max(math.pi * float(radius[b]) ** 2, 1.0)) if not allowed.all() else mask.shape[1]
        lit = torch.nonzero(mask[b]).flatten()
        assert torch.equal(torch.nonzero(kept[b]).flatten(), lit[: min(len(lit), room)])
        pixel = (moved[b][kept[b]] * torch.tensor([w, h])).floor().long()
        assert allowed[pixel[:, 1], pixel[:, 0]].all()
        if objects[b].any() and kept[b].any():
            points = moved[b][kept[b]] * torch.tensor([w, h])
            assert (distance_to_objects(points, objects[b]) >= radius[b] - 1e-9).all()
        drawn = (xy[b] * torch.tensor([w, h])).floor().long()
        stays = kept[b] & allowed[drawn[:, 1], drawn[:, 0]]
        assert torch.equal(moved[b][stays], xy[b][stays])
        one = clearance.spare_objects(xy[b : b + 1], mask[b : b + 1], scale[b : b + 1], objects[b : b + 1])
        assert torch.equal(one[0], moved[b : b + 1]) and torch.equal(one[1], kept[b : b + 1])
    again = clearance.spare_objects(moved, kept, scale, objects)
    assert torch.equal(again[0], moved) and torch.equal(again[1], kept)
