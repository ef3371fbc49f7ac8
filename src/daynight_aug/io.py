"""Image I/O at the boundary: files and numpy arrays <-> torch ``(3, H, W)`` float32 sRGB.

:func:`read_image` decodes a file as it is stored (8- or 16-bit integers or 32-bit float,
grey, RGB or RGBA) and :meth:`StoredImage.pixels_like` turns a rendered ``(3, H, W)`` image back
into that layout, so ``daynight-aug render`` writes every output in its input's format.
"""

from __future__ import annotations

import dataclasses
import os
import secrets
from pathlib import Path

import cv2
import numpy as np
import torch

#: Sample types an image may be read and written as, with the value of full scale (white).
FULL_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0, np.dtype(np.float32): 1.0}
# Suffixes whose writer keeps more than 8 bits (OpenCV silently falls back to 8 bits elsewhere),
# and those that keep an alpha channel (OpenCV's JPEG writer silently drops it).
_WRITES = {np.dtype(np.uint16): (".png", ".tif", ".tiff"), np.dtype(np.float32): (".tif", ".tiff")}
_WRITES_ALPHA = (".png", ".tif", ".tiff", ".bmp", ".webp")
# ITU-R BT.601 luma weights, the ones OpenCV's RGB2GRAY uses
_LUMA = (0.299, 0.587, 0.114)


def luma(image: torch.Tensor) -> torch.Tensor:
    """BT.601 luma ``0.299 R + 0.587 G + 0.114 B`` (OpenCV's RGB2GRAY weights) of sRGB-encoded
    ``(..., 3, H, W)`` values, computed on the encoded values as OpenCV does; ``(..., H, W)``
    float32."""
    weights = torch.tensor(_LUMA, dtype=torch.float32, device=image.device)
    return (image.float() * weights[:, None, None]).sum(-3)


def to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """HWC uint8 (or float in [0, 1]) RGB array -> ``(3, H, W)`` float32 sRGB in [0, 1]."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb: expected an (H, W, 3) array, got shape {rgb.shape}")
    array = rgb.astype(np.float32) / 255.0 if rgb.dtype == np.uint8 else rgb.astype(np.float32)
    return torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1)))


def quantise(image: torch.Tensor, dtype=np.uint8) -> np.ndarray:
    """``(C, H, W)`` (or ``(H, W)``) values in [0, 1] -> channels-last array of ``dtype``.

    Integer types are rounded from ``value * full scale`` (255 or 65535); float32 is clamped to
    [0, 1] only.
    """
    dtype = np.dtype(dtype)
    scaled = image.detach().float().clamp(0, 1)
    if dtype != np.float32:
        scaled = scaled.mul(FULL_SCALE[dtype]).round()
    array = scaled.cpu().numpy().astype(dtype)
    return array if array.ndim == 2 else array.transpose(1, 2, 0)


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """``(3, H, W)`` sRGB in [0, 1] -> HWC uint8 RGB array (rounded)."""
    return quantise(image, np.uint8)


@dataclasses.dataclass(frozen=True)
class StoredImage:
    """An image file decoded for rendering, and what writing a result back in its format needs.

    Attributes
    ----------
    rgb : torch.Tensor
        ``(3, H, W)`` float32 sRGB in [0, 1]: samples divided by full scale (255 or 65535; float
        files as stored); a grey file's channel repeated three times.
    dtype : numpy.dtype
        The file's sample type: uint8, uint16 or float32.
    grey : bool
        The file holds one colour channel.
    alpha : numpy.ndarray or None
        ``(H, W)`` alpha channel in the file's sample type, passed through unchanged.
    """

    rgb: torch.Tensor
    dtype: np.dtype
    grey: bool
    alpha: np.ndarray | None

    def pixels_like(self, image: torch.Tensor) -> np.ndarray:
        """A rendered ``(3, H, W)`` sRGB image in [0, 1] -> an array in this file's layout.

        ``(H, W)`` for grey files (BT.601 luma of ``image``: 0.299 R + 0.587 G + 0.114 B),
        ``(H, W, 3)`` RGB, or ``(H, W, 4)`` RGBA with this file's alpha; this file's dtype.
        """
        if self.grey:
            image = luma(image)
        pixels = quantise(image, self.dtype)
        if self.alpha is not None:
            pixels = np.dstack([pixels, self.alpha])
        return pixels


def read_image(path) -> StoredImage:
    """Decode an image file (PNG, JPEG, BMP, TIFF, ...) keeping its bit depth, grey and alpha.

    EXIF orientation is applied, except to images with alpha (OpenCV reads those as stored).
    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` for a folder, an undecodable
    file or an unsupported layout (sample types other than uint8, uint16, float32).
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"path: expected an image file, got the folder {str(path)!r}")
    try:
        data = np.fromfile(path, np.uint8)
    except FileNotFoundError:
        raise FileNotFoundError(f"path: image file not found: {str(path)!r}") from None
    stored = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if stored is None:
        raise ValueError(f"path: cannot read an image from {str(path)!r}")
    alpha = None
    if stored.ndim == 3 and stored.shape[2] == 4:
        colour, alpha = stored[..., :3], stored[..., 3]
    else:  # decoded again: IMREAD_UNCHANGED ignores EXIF orientation, these flags apply it
        colour = cv2.imdecode(data, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
    if colour.dtype not in FULL_SCALE or not (colour.ndim == 2 or colour.shape[2] == 3):
        channels = 1 if colour.ndim == 2 else colour.shape[2]
        raise ValueError(
            f"path: expected grey, RGB or RGBA samples of uint8, uint16 or float32 in {str(path)!r}, "
            f"got {channels} channel(s) of {colour.dtype}"
        )
    grey = colour.ndim == 2
    rgb = np.repeat(colour[..., None], 3, axis=2) if grey else cv2.cvtColor(colour, cv2.COLOR_BGR2RGB)
    array = rgb.astype(np.float32) / np.float32(FULL_SCALE[colour.dtype])
    tensor = torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1)))
    return StoredImage(tensor, colour.dtype, grey, alpha)


def load_image(path) -> torch.Tensor:
    """Read an image file as ``(3, H, W)`` float32 sRGB in [0, 1] (see :func:`read_image`;
    grey is repeated to three channels, alpha is dropped)."""
    return read_image(path).rgb


def check_writable(path, dtype=np.uint8, channels: int = 3) -> None:
    """Raise ``ValueError`` unless :func:`save_image` can write ``channels`` (1, 3 or 4) channels
    of ``dtype`` to ``path``'s format (its suffix; none: PNG) without losing any of them."""
    suffix = Path(path).suffix.lower() or ".png"
    dtype = np.dtype(dtype)
    if not cv2.haveImageWriter("image" + suffix):
        raise ValueError(f"path: cannot write images as {suffix!r}; use .png, .jpg, .bmp or .tif ({str(path)!r})")
    if dtype not in FULL_SCALE:
        raise ValueError(f"dtype: expected uint8, uint16 or float32 pixels, got {dtype}")
    if dtype != np.uint8 and suffix not in _WRITES[dtype]:
        raise ValueError(f"path: {suffix!r} files cannot hold {dtype} samples; use one of {_WRITES[dtype]}")
    if channels not in (1, 3, 4):
        raise ValueError(f"channels: expected 1 (grey), 3 (RGB) or 4 (RGBA), got {channels}")
    if channels == 4 and suffix not in _WRITES_ALPHA:
        raise ValueError(f"path: {suffix!r} files cannot hold an alpha channel; use one of {_WRITES_ALPHA}")


def save_image(path, pixels: np.ndarray) -> Path:
    """Write an image atomically (temporary file, then rename); returns the path.

    ``pixels``: ``(H, W)`` grey, ``(H, W, 3)`` RGB or ``(H, W, 4)`` RGBA, uint8 (any format),
    uint16 (PNG, TIFF) or float32 (TIFF); see :func:`check_writable`.
    """
    path = Path(path)
    if not isinstance(pixels, np.ndarray) or pixels.ndim not in (2, 3):
        shape = getattr(pixels, "shape", type(pixels).__name__)
        raise ValueError(f"pixels: expected an (H, W), (H, W, 3) or (H, W, 4) array, got {shape}")
    channels = 1 if pixels.ndim == 2 else pixels.shape[2]
    check_writable(path, pixels.dtype, channels)
    order = {1: None, 3: cv2.COLOR_RGB2BGR, 4: cv2.COLOR_RGBA2BGRA}[channels]
    ok, encoded = cv2.imencode(path.suffix or ".png", pixels if order is None else cv2.cvtColor(pixels, order))
    if not ok:
        raise ValueError(f"path: cannot encode an image as {path.suffix!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, encoded.tobytes())
    return path


def write_atomic(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: readers see the old file or the whole new one.

    The bytes go to a new hidden file next to ``path``, ``.<name>.<pid>.<random>.tmp``, created
    exclusively (so never through a link) with the usual mode (``0o666`` less the umask, as any
    new file: a file shared between users stays readable to them), flushed to disk, then renamed
    onto ``path``. A process killed meanwhile leaves only that temporary file. The one writer of
    the package: rendered images, ``pipeline.json`` and the light-source cache.
    """
    path = Path(path)
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(6)}.tmp"
    f = _create(tmp)
    try:
        with f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _create(path: Path):
    """A new file opened for binary writing (``FileExistsError`` if ``path`` exists)."""
    return open(path, "xb")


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
