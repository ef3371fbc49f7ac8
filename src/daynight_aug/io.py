"""Image I/O at the boundary: files and numpy HWC uint8 <-> torch (3, H, W) float32 sRGB."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
import torch


def to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """HWC uint8 (or float in [0, 1]) RGB array -> ``(3, H, W)`` float32 sRGB in [0, 1]."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb: expected an (H, W, 3) array, got shape {rgb.shape}")
    array = rgb.astype(np.float32) / 255.0 if rgb.dtype == np.uint8 else rgb.astype(np.float32)
    return torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1)))


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """``(3, H, W)`` sRGB in [0, 1] -> HWC uint8 RGB array (rounded)."""
    array = image.detach().float().clamp(0, 1).mul(255).round().to(torch.uint8).cpu().numpy()
    return array.transpose(1, 2, 0)


def load_image(path) -> torch.Tensor:
    """Read an 8-bit image file as ``(3, H, W)`` float32 sRGB in [0, 1]."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"path: cannot read an image from {str(path)!r}")
    return to_tensor(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def save_image(path, rgb: np.ndarray) -> Path:
    """Write an HWC uint8 RGB array atomically (temporary file, then rename); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, encoded = cv2.imencode(path.suffix or ".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"path: cannot encode an image as {path.suffix!r}")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(encoded.tobytes())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def default_photo() -> torch.Tensor:
    """The left view of the Middlebury 2014 "motorcycle" stereo pair, shipped by scikit-image.

    A real daytime-lit photo, available offline; ``(3, 500, 741)`` float32 sRGB. Its disparity
    (``skimage.data.stereo_motorcycle()[2]``) gives real depth for the re-rendering examples.
    """
    from skimage.data import stereo_motorcycle

    left, _, _ = stereo_motorcycle()
    return to_tensor(left)


# Middlebury 2014 "Motorcycle" calibration at scikit-image's resolution (from the dataset's calib.txt)
MOTORCYCLE_FOCAL_PX = 994.978
MOTORCYCLE_BASELINE_M = 0.193001
MOTORCYCLE_DOFFS_PX = 31.086


def default_depth() -> tuple[torch.Tensor, torch.Tensor]:
    """Metric depth and intrinsics of :func:`default_photo`, from its stereo disparity.

    ``depth = f B / (d + doffs)`` in metres with ``f = 994.978`` px, ``B = 0.193001`` m and
    ``doffs = 31.086`` px; invalid disparity (+inf) gives depth 0 (invalid). Returns depth
    ``(1, 500, 741)`` and the ``(3, 3)`` pinhole matrix, principal point at the image centre
    (``((W - 1) / 2, (H - 1) / 2)``, an approximation: the calibration's is near it).
    """
    from skimage.data import stereo_motorcycle

    _, _, disparity = stereo_motorcycle()
    valid = np.isfinite(disparity)
    depth = np.zeros(disparity.shape, np.float32)
    depth[valid] = MOTORCYCLE_FOCAL_PX * MOTORCYCLE_BASELINE_M / (disparity[valid] + MOTORCYCLE_DOFFS_PX)
    h, w = disparity.shape
    f = MOTORCYCLE_FOCAL_PX
    k = torch.tensor([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return torch.from_numpy(depth)[None], k
