"""Datasets: synthetic sequences, KITTI raw, a folder of sequences, a stereo pair, night test sets.

Training samples are dicts of tensors:

* ``index``: the dataset index (the key of the compensation is ``(epoch, index)``);
* ``target``: ``(3, H, W)`` sRGB float in [0, 1], the frame whose depth is predicted;
* ``sources``: ``(S, 3, H, W)``, the frames it is reconstructed from (previous and next, or the
  other stereo view);
* ``K``: ``(3, 3)`` intrinsics of the target in pixels of the training size;
* ``depth``: ``(1, H, W)`` ground truth in metres where known (0 where not);
* stereo only: ``pose`` ``(S, 4, 4)`` (``source_T_target``, metres) and ``K_source`` ``(S, 3, 3)``.

Evaluation samples are ``image`` (network size), ``depth`` (ground truth at its own size, after
the test set's pre-crop; 0 = no value) and ``index``.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import torch
from daynight_aug.functional.geometry import resize_intrinsics

CAMERA_HEIGHT = 1.65  # metres (KITTI; the synthetic camera too)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


# -- image helpers -----------------------------------------------------------------------------


def read_rgb(path) -> np.ndarray:
    """HWC uint8 RGB from an image file; ``FileNotFoundError`` naming the path."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"image: cannot read {path}")
    return image[:, :, ::-1]


def to_tensor(image: np.ndarray, size: tuple[int, int] | None = None) -> torch.Tensor:
    """HWC uint8 -> ``(3, H, W)`` float in [0, 1], resized (area) to ``size = (H, W)``."""
    if size is not None and image.shape[:2] != tuple(size):
        image = cv2.resize(np.ascontiguousarray(image), (size[1], size[0]), interpolation=cv2.INTER_AREA)
    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float() / 255.0


def resized_intrinsics(k: np.ndarray, native: tuple[int, int], size: tuple[int, int]) -> torch.Tensor:
    """``(3, 3)`` K of an image of ``native = (H, W)`` pixels resized to ``size``."""
    k = torch.as_tensor(np.asarray(k, dtype=np.float32)[:3, :3])
    return resize_intrinsics(k, native, size)


def check_size(height: int, width: int) -> tuple[int, int]:
    """The network size: positive multiples of 32."""
    for name, v in (("height", height), ("width", width)):
        if not isinstance(v, int) or v <= 0 or v % 32:
            raise ValueError(f"{name}: expected a positive multiple of 32 (the encoder's stride), got {v!r}")
    return height, width


# -- synthetic sequences -----------------------------------------------------------------------


def synthetic_boxes(seed: int = 0, count: int = 40, z_start: float = 0.0) -> torch.Tensor:
    """``(count, 6)`` axis-aligned boxes ``(x0, y0, z0, x1, y1, z1)`` in metres standing on the
    ground (y = CAMERA_HEIGHT, y down) on both sides of a road along z, from ``z_start + 4`` to
    ``z_start + 94`` m."""
    g = torch.Generator().manual_seed(seed)
    side = torch.where(torch.rand(count, generator=g) < 0.5, -1.0, 1.0)
    x0 = side * (2.5 + 4 * torch.rand(count, generator=g))
    width = 1 + 2 * torch.rand(count, generator=g)
    z0 = z_start + 4 + 90 * torch.rand(count, generator=g)
    length = 1 + 4 * torch.rand(count, generator=g)
    height = 1 + 4 * torch.rand(count, generator=g)
    x_lo = torch.minimum(x0, x0 + side * width)
    return torch.stack([x_lo, CAMERA_HEIGHT - height, z0, x_lo + width, torch.full_like(z0, CAMERA_HEIGHT), z0 + length], 1)


def synthetic_camera(t: float) -> tuple[torch.Tensor, torch.Tensor]:
    """World-from-camera rotation ``(3, 3)`` and camera centre ``(3,)`` at frame ``t``:
    0.5 m forward per frame, swaying 0.3 m sideways, yawing up to 3 degrees."""
    yaw = 0.05 * math.sin(0.3 * t)
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return rotation, torch.tensor([0.3 * math.sin(0.2 * t), 0.0, 0.5 * t])


def _texture(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """A smooth grey pattern of two surface coordinates (metres), in [0.1, 0.9]."""
    return 0.5 + 0.2 * torch.sin(2.3 * a) * torch.sin(1.7 * b) + 0.15 * torch.sin(0.61 * a + 0.93 * b + 1.0) + 0.05 * torch.sin(7.1 * a + 5.3 * b)


def render_synthetic(t: float, k: torch.Tensor, size: tuple[int, int], boxes: torch.Tensor,
                     supersample: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    """Image ``(3, H, W)`` and exact depth ``(1, H, W)`` (metres; +inf for sky) of frame ``t``.

    Rays through the pixel centres hit the ground plane and the boxes analytically; the image
    is rendered at ``supersample`` (odd) times the size and box-filtered, the depth at the centres.
    """
    h, w = size
    n = supersample
    v, u = torch.meshgrid(torch.arange(h * n) / n + (1 / n - 1) / 2, torch.arange(w * n) / n + (1 / n - 1) / 2, indexing="ij")
    rays = torch.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], torch.ones_like(u)], -1)  # z = 1
    rotation, centre = synthetic_camera(t)
    d = rays @ rotation.T
    hit = torch.where(d[..., 1] > 1e-6, (CAMERA_HEIGHT - centre[1]) / d[..., 1].clamp(min=1e-6), torch.full_like(u, math.inf))
    which = torch.full_like(u, -1, dtype=torch.long)
    inv = 1.0 / torch.where(d.abs() < 1e-9, torch.full_like(d, 1e-9), d)
    for i, box in enumerate(boxes):  # slab test, one box at a time (a few dozen)
        t0 = (box[:3] - centre) * inv
        t1 = (box[3:] - centre) * inv
        near = torch.minimum(t0, t1).amax(-1)
        far = torch.maximum(t0, t1).amin(-1)
        inside = (near <= far) & (near > 0) & (near < hit)
        hit = torch.where(inside, near, hit)
        which = torch.where(inside, torch.full_like(which, i), which)
    point = centre + hit[..., None] * d
    ground = _texture(point[..., 0], point[..., 2])
    ground_rgb = torch.stack([ground * 0.9, ground * 0.85, ground * 0.75], -1)
    tone = torch.rand(len(boxes), 3, generator=torch.Generator().manual_seed(7)) * 0.6 + 0.4
    box_pattern = _texture(point[..., 0] + point[..., 2], point[..., 1] * 2)[..., None]
    box_rgb = tone[which.clamp(min=0)] * box_pattern
    sky_rgb = torch.stack([0.55 + 0.2 * v / (h * n), 0.7 + 0.1 * v / (h * n), torch.full_like(v, 0.95)], -1)
    far = ~torch.isfinite(hit) | (hit > 200)
    rgb = torch.where((which >= 0)[..., None], box_rgb, ground_rgb)
    rgb = torch.where(far[..., None], sky_rgb, rgb).permute(2, 0, 1)
    image = torch.nn.functional.avg_pool2d(rgb[None], n)[0].clamp(0, 1)
    depth = torch.where(far, torch.full_like(hit, math.inf), hit)[n // 2::n, n // 2::n][None]
    return image, depth


def synthetic_intrinsics(size: tuple[int, int]) -> torch.Tensor:
    """KITTI-like K for the synthetic camera at ``size = (H, W)``: 58 % of the width as focal length."""
    h, w = size
    f = 0.58 * w
    return torch.tensor([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])


class SyntheticSequence(torch.utils.data.Dataset):
    """A textured road with boxes filmed along :func:`synthetic_camera`'s path, exact depth.

    ``frames`` frames are rendered once; sample ``i`` is frame ``i + 1`` with frames ``i`` and
    ``i + 2`` as sources. ``first_frame`` shifts the path (a held-out stretch for evaluation);
    the boxes stand along the sequence's own stretch of road (the camera moves 0.5 m a frame),
    drawn from ``seed + first_frame``, so a held-out stretch has a layout of its own.
    """

    def __init__(self, frames: int = 24, height: int = 64, width: int = 192, seed: int = 0, first_frame: int = 0):
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 3:
            raise ValueError(f"frames: expected an integer >= 3 (a target between two sources), got {frames!r}")
        self.size = check_size(height, width)
        self.K = synthetic_intrinsics(self.size)
        _, start = synthetic_camera(first_frame)
        boxes = synthetic_boxes(seed + first_frame, z_start=float(start[2]))
        rendered = [render_synthetic(first_frame + t, self.K, self.size, boxes) for t in range(frames)]
        self.images = torch.stack([r[0] for r in rendered])
        self.depths = torch.stack([r[1] for r in rendered])

    def __len__(self) -> int:
        return len(self.images) - 2

    def __getitem__(self, index: int) -> dict:
        depth = self.depths[index + 1]
        return {
            "index": index,
            "target": self.images[index + 1],
            "sources": self.images[[index, index + 2]],
            "K": self.K,
            "depth": torch.where(torch.isfinite(depth), depth, torch.zeros(())),
        }


# -- real monocular sequences ------------------------------------------------------------------


class FrameTriplets(torch.utils.data.Dataset):
    """Training triplets from lists of frame paths: target ``t`` with sources ``t - 1``, ``t + 1``.

    ``items``: ``(previous, target, next, K, native_size)`` with K ``(3, 3)`` in pixels of the
    native ``(H, W)`` images. Images are resized to ``(height, width)`` and K with them.
    """

    def __init__(self, items: list, height: int = 256, width: int = 768):
        if not items:
            raise ValueError("items: expected at least one frame with both neighbours, got none")
        self.items, self.size = items, check_size(height, width)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict:
        prev, target, nxt, k = self.items[index]
        frames = [read_rgb(p) for p in (prev, target, nxt)]
        native = frames[1].shape[:2]
        images = [to_tensor(f, self.size) for f in frames]
        return {
            "index": index,
            "target": images[1],
            "sources": torch.stack([images[0], images[2]]),
            "K": resized_intrinsics(k, native, self.size),
            "depth": torch.zeros(1, *self.size),
        }


def _image_file(folder: Path, stem: str) -> Path:
    for suffix in IMAGE_SUFFIXES:
        if (folder / (stem + suffix)).is_file():
            return folder / (stem + suffix)
    raise FileNotFoundError(f"image: no {stem}{{{','.join(IMAGE_SUFFIXES)}}} in {folder}")


def kitti_intrinsics(calib_file: Path, camera: int) -> np.ndarray:
    """``(3, 3)`` K of rectified camera ``camera`` (2 = left colour, 3 = right) from a KITTI raw
    ``calib_cam_to_cam.txt`` (its ``P_rect_0N`` line)."""
    for line in Path(calib_file).read_text().splitlines():
        if line.startswith(f"P_rect_0{camera}:"):
            return np.array(line.split(":")[1].split(), dtype=np.float64).reshape(3, 4)[:, :3]
    raise ValueError(f"calib_file: no P_rect_0{camera} line in {calib_file}")


def kitti_raw(root, split_file, height: int = 256, width: int = 768) -> FrameTriplets:
    """KITTI raw data with a Monodepth2-format split file (e.g. Eigen–Zhou ``train_files.txt``).

    Lines are ``2011_09_26/2011_09_26_drive_0022_sync 473 l``: drive folder, frame number and
    side (``l``: ``image_02``, ``r``: ``image_03``); images are
    ``ROOT/<drive>/image_0N/data/<frame:010d>.png`` (or ``.jpg``), intrinsics from
    ``ROOT/<date>/calib_cam_to_cam.txt``.
    """
    root = Path(root)
    items = []
    for n, line in enumerate(Path(split_file).read_text().split("\n")):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 3 or parts[2] not in ("l", "r"):
            raise ValueError(f"split_file: line {n + 1}: expected '<drive folder> <frame> <l|r>', got {line!r}")
        camera = 2 if parts[2] == "l" else 3
        folder = root / parts[0] / f"image_0{camera}" / "data"
        frame = int(parts[1])
        paths = [_image_file(folder, f"{frame + d:010d}") for d in (-1, 0, 1)]
        k = kitti_intrinsics(root / parts[0].split("/")[0] / "calib_cam_to_cam.txt", camera)
        items.append((*paths, k))
    return FrameTriplets(items, height, width)


def folder_sequences(root, height: int = 256, width: int = 768) -> FrameTriplets:
    """Any video frames: ``ROOT/<sequence>/*.png|jpg`` in name order, with ``intrinsics.txt``
    (a 3x3 matrix in pixels of those images, ``numpy.loadtxt`` format) in the sequence folder
    or in ``ROOT`` for all. Every frame with both neighbours is a sample."""
    root = Path(root)
    items = []
    for seq in sorted(p for p in root.iterdir() if p.is_dir()):
        frames = sorted(p for p in seq.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        k_file = seq / "intrinsics.txt" if (seq / "intrinsics.txt").is_file() else root / "intrinsics.txt"
        if len(frames) < 3:
            continue
        if not k_file.is_file():
            raise FileNotFoundError(f"root: no intrinsics.txt in {seq} or {root}")
        k = np.loadtxt(k_file).reshape(3, 3)
        items += [(frames[i - 1], frames[i], frames[i + 1], k) for i in range(1, len(frames) - 1)]
    return FrameTriplets(items, height, width)


# -- stereo: the Middlebury motorcycle pair ----------------------------------------------------

# Middlebury 2014 "Motorcycle" at the quarter resolution scikit-image ships (741 x 500)
MOTORCYCLE = {"f": 994.978, "baseline": 0.193001, "doffs": 31.086, "cx": 311.193, "cy": 254.877}


def motorcycle_depth() -> np.ndarray:
    """Ground-truth depth (500, 741) in metres of the left view, ``f B / (d + doffs)``; 0 where
    the disparity is unknown."""
    from skimage import data

    disparity = data.stereo_motorcycle()[2].astype(np.float64)
    m = MOTORCYCLE
    depth = m["f"] * m["baseline"] / (disparity + m["doffs"])
    return np.where(np.isfinite(disparity), depth, 0.0)


class StereoPair(torch.utils.data.Dataset):
    """Monodepth2 "S" training on one rectified pair: each view reconstructed from the other.

    Sample 0: left target, right source (``source_T_target`` moves points by ``-baseline`` in x);
    sample 1: the reverse. The two cameras differ in principal point by ``doffs``.
    """

    def __init__(self, height: int = 128, width: int = 192):
        from skimage import data

        self.size = check_size(height, width)
        left, right, _ = data.stereo_motorcycle()
        native = left.shape[:2]
        m = MOTORCYCLE
        k_left = np.array([[m["f"], 0, m["cx"]], [0, m["f"], m["cy"]], [0, 0, 1]])
        k_right = k_left.copy()
        k_right[0, 2] += m["doffs"]
        self.images = [to_tensor(left, self.size), to_tensor(right, self.size)]
        self.K = [resized_intrinsics(k_left, native, self.size), resized_intrinsics(k_right, native, self.size)]
        self.depth = torch.as_tensor(motorcycle_depth(), dtype=torch.float32)[None]

    def __len__(self) -> int:
        return 2

    def __getitem__(self, index: int) -> dict:
        other = 1 - index
        pose = torch.eye(4)
        pose[0, 3] = -MOTORCYCLE["baseline"] if index == 0 else MOTORCYCLE["baseline"]
        return {
            "index": index,
            "target": self.images[index],
            "sources": self.images[other][None],
            "K": self.K[index],
            "K_source": self.K[other][None],
            "pose": pose[None],
            "depth": torch.zeros(1, *self.size),
        }


# -- night test sets ---------------------------------------------------------------------------


class NightTestSet(torch.utils.data.Dataset):
    """Test images with ground truth, pre-cropped as their release does, resized for the net.

    ``items``: ``(image path, depth loader)`` pairs; ``crop(array) -> array`` is applied to both
    image and depth; ``max_depth`` is the evaluation cap (metres).
    """

    def __init__(self, items, crop, max_depth: float, height: int = 256, width: int = 768):
        if not items:
            raise ValueError("items: expected at least one test image, got none")
        self.items, self.crop, self.max_depth = items, crop, max_depth
        self.size = check_size(height, width)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict:
        image_path, load_depth = self.items[index]
        depth = self.crop(load_depth())
        image = to_tensor(self.crop(read_rgb(image_path)), self.size)
        return {"index": index, "image": image, "depth": torch.as_tensor(depth, dtype=torch.float32)[None]}


def _split_lines(split_file) -> list[str]:
    return [line.strip() for line in Path(split_file).read_text().splitlines() if line.strip()]


def robotcar_crop(array: np.ndarray) -> np.ndarray:
    """ADDS's pre-crop of RobotCar's 1280x960 frames: rows 160-800 (1280x640, the bonnet and the
    sky band off). Arrays already 640 high are taken as cropped."""
    return array[160:800] if array.shape[0] == 960 else array


def _png_depth(path: Path) -> np.ndarray:
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16:
        raise ValueError(f"depth: expected a 16-bit PNG (metres x 256), got {path}")
    return raw.astype(np.float32) / 256.0


def robotcar_night(root, split_file=None, height: int = 256, width: int = 768) -> NightTestSet:
    """RobotCar-Night, the ADDS test split (411 frames, ``splits/oxford_night/val_night_files.txt``).

    Lines are ``night_val_411/0000029783``; the image is ``ROOT/night_val_411/0000029783.png``
    and its depth ``ROOT/night_val_411_gt/0000029783.png`` (16-bit, metres x 256, 0 = none).
    Cap: 40 m (the paper's Table 1). ``split_file`` defaults to ``ROOT/val_night_files.txt``.
    """
    root = Path(root)
    split_file = root / "val_night_files.txt" if split_file is None else split_file
    items = []
    for line in _split_lines(split_file):
        folder, frame = line.split("/")[:2]
        items.append((root / folder / f"{frame}.png", lambda p=root / f"{folder}_gt" / f"{frame}.png": _png_depth(p)))
    return NightTestSet(items, robotcar_crop, 40.0, height, width)


def nuscenes_crop(array: np.ndarray) -> np.ndarray:
    """The pre-crop for nuScenes before testing (the paper's appendix "Pre-crop of nuScenes and
    Oxford RobotCar": centre crop of the 1600x900 frames to 1536x768), scaled to the array's own
    size. (Its 512x1536 crop is for the K to N-N image-transfer training, not for testing.)"""
    h, w = array.shape[:2]
    ch, cw = round(h * 768 / 900), round(w * 1536 / 1600)
    top, left = (h - ch) // 2, (w - cw) // 2
    return array[top:top + ch, left:left + cw]


def nuscenes_night(root, split_file=None, height: int = 256, width: int = 768) -> NightTestSet:
    """nuScenes-Night, the RNW test split (500 frames, ``split_files/nuscenes/night_test_split.txt``).

    Lines are sample names such as ``n015-2018-11-21-19-38-26+0800__CAM_FRONT__1542800444912460``;
    the image is ``ROOT/test/color/<name>.jpg`` and its depth ``ROOT/test/gt/<name>.npy``
    (float metres, 0 = none), RNW's layout. Cap: 60 m. ``split_file`` defaults to
    ``ROOT/splits/night_test_split.txt``.
    """
    root = Path(root)
    split_file = root / "splits" / "night_test_split.txt" if split_file is None else split_file
    items = [
        (root / "test" / "color" / f"{name}.jpg", lambda p=root / "test" / "gt" / f"{name}.npy": np.load(p))
        for name in _split_lines(split_file)
    ]
    return NightTestSet(items, nuscenes_crop, 60.0, height, width)
