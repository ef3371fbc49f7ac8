"""Light sources read from Flare7K / Flare7K++ folders (Dai et al., NeurIPS 2022).

Expected layout (only the subsets asked for need to exist)::

    <root>/Flare7K/Scattering_Flare/Compound_Flare/*.png   (the default subset)
    <root>/Flare7K/Scattering_Flare/{Light_Source, Glare_with_shimmer, Core, Streak}/*.png
    <root>/Flare-R/{Compound_Flare, Light_Source}/*.png     (Flare7K++ real flares)
"""

from __future__ import annotations

import functools
import os
import warnings
from pathlib import Path

import cv2
import numpy as np
import torch

from .base import LightSourceBank

__all__ = ["DEFAULT_SUBSETS", "Flare7KBank", "IMAGE_SUFFIXES"]

DEFAULT_SUBSETS = ("Flare7K/Scattering_Flare/Compound_Flare",)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_LAYOUT = (
    "expected the Flare7K layout <root>/Flare7K/Scattering_Flare/Compound_Flare/*.png "
    "(other subsets: Flare7K/Scattering_Flare/Light_Source, Flare-R/Compound_Flare, ...), "
    "with images named *.png, *.jpg or *.jpeg"
)
#: Encoding gamma of the 8-bit files: linear = encoded ** GAMMA.
GAMMA = 2.2


@functools.lru_cache(maxsize=2)
def _decoding_lut(levels: int) -> np.ndarray:
    lut = np.power(np.arange(levels, dtype=np.float64) / (levels - 1), GAMMA).astype(np.float32)
    lut.setflags(write=False)  # shared by every bank
    return lut


_LUT8 = _decoding_lut(256)


def _channel_percentiles(codes: np.ndarray, percentile: float) -> np.ndarray:
    """Per-channel percentile (``lower`` interpolation) of an ``(H, W, 3)`` integer image.

    From a histogram per channel instead of a sort: linear time, ~2 ms at 1440 x 1440.
    """
    n = codes.shape[0] * codes.shape[1]
    rank = int(np.floor(percentile / 100.0 * (n - 1)))  # 0-based rank in sorted order
    levels = 65536 if codes.dtype == np.uint16 else 256
    out = np.empty(3, dtype=np.int64)
    for c in range(3):
        if n < 2**24:  # float32 bin counts are exact
            counts = cv2.calcHist([codes], [c], None, [levels], [0, levels]).ravel()
        else:
            counts = np.bincount(codes[..., c].ravel(), minlength=levels)
        cumulative = np.cumsum(counts, dtype=np.float64)
        out[c] = int(np.searchsorted(cumulative, rank, side="right"))
    return out


class Flare7KBank(LightSourceBank):
    """Light-source images from a Flare7K / Flare7K++ dataset folder, read lazily with OpenCV.

    Each image (8- or 16-bit PNG/JPEG; grey is expanded to RGB, alpha dropped) becomes:

    1. encoded ``E`` in [0, 1] -> linear light ``L = E ** 2.2`` (this library's convention for
       8-bit light sources; the compositing re-encodes with its own gamma);
    2. per-channel background subtraction: ``L_c - P_c`` clipped at 0, where ``P_c`` is the
       ``background_percentile``-th percentile of channel ``c`` (1st by default; 0 is the
       minimum). Why a low percentile rather than the minimum: the light source is *added* to the
       night image, often several times, so any pedestal left in the frame becomes a veil over
       the whole image. Flare7K's synthetic flares have a near-zero background, where both agree,
       but the captured ones (Flare-R) have sensor noise, hot/dead pixels and compression noise;
       a single dark outlier pixel makes the minimum ~0 and leaves the whole pedestal, while the
       1st percentile ignores the darkest 1 % of the pixels and still sits at or below the
       background level as long as more than 1 % of the frame is background (every flare image
       has dark corners). Values of the noise below it are clipped to 0;
    3. centred zero padding to a square (the long side);
    4. with ``size``, resizing to ``size`` x ``size`` in linear light (``cv2.INTER_AREA`` when
       shrinking, which averages; ``cv2.INTER_LINEAR`` when enlarging, where INTER_AREA would
       only replicate pixels).

    Files are listed at construction (sorted by name within each subset, subsets in the given
    order; folders are not searched recursively) and files that OpenCV cannot recognise as an
    image (``cv2.haveImageReader``: wrong signature, empty) are skipped. A file that passes that
    check but fails to decode later (truncated) is replaced, deterministically, by the next item
    that decodes (cyclically), so ``len()`` never changes. Skips are reported by one warning at
    construction and one at the first decode failure, each counting the files skipped so far and
    naming the first; :attr:`skipped` lists them all.

    Parameters
    ----------
    root : str or path
        Dataset root, the folder holding ``Flare7K`` (and ``Flare-R`` for Flare7K++).
    subsets : str or sequence of str, default ("Flare7K/Scattering_Flare/Compound_Flare",)
        Folders relative to ``root`` whose images form the bank.
    size : int, optional
        Output side; default: each image's own long side.
    background_percentile : float, default 1.0
        Percentile in [0, 50] used as the background level of each channel (0: minimum).

    Raises
    ------
    FileNotFoundError
        ``root`` or a subset folder does not exist (the message gives the path and the layout).
    ValueError
        A subset folder holds no readable image.
    """

    def __init__(
        self,
        root,
        subsets=DEFAULT_SUBSETS,
        size: int | None = None,
        *,
        background_percentile: float = 1.0,
    ):
        self.root = Path(root).expanduser().absolute()
        if isinstance(subsets, (str, os.PathLike)):
            subsets = (subsets,)
        self.subsets = tuple(os.fspath(s) for s in subsets)
        if not self.subsets:
            raise ValueError(f"Flare7KBank: subsets is empty; {_LAYOUT}")
        if size is not None:
            if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
                raise ValueError(f"Flare7KBank: size must be None or an int >= 1, got {size!r}")
            size = int(size)
        self.size = size
        percentile = float(background_percentile)
        if not 0.0 <= percentile <= 50.0:
            raise ValueError(
                f"Flare7KBank: background_percentile must be in [0, 50], got {percentile}"
            )
        self.background_percentile = percentile
        if not self.root.is_dir():
            raise FileNotFoundError(
                f"Flare7KBank: root folder {str(self.root)!r} not found; {_LAYOUT}"
            )

        self.skipped: list[Path] = []
        self.files: list[Path] = []
        for subset in self.subsets:
            folder = self.root / subset
            if not folder.is_dir():
                raise FileNotFoundError(
                    f"Flare7KBank: folder {str(folder)!r} (subset {subset!r}) not found; {_LAYOUT}"
                )
            candidates = sorted(
                p for p in folder.iterdir()
                if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()
            )
            readable = [p for p in candidates if cv2.haveImageReader(str(p))]
            self.skipped.extend(sorted(set(candidates) - set(readable)))
            if not readable:
                why = (
                    f"its {len(candidates)} image file(s) are all unreadable"
                    if candidates
                    else "it holds no *.png, *.jpg or *.jpeg file"
                )
                self._check_not_empty(0, "Flare7KBank", f"folder {str(folder)!r} {why}; {_LAYOUT}")
            self.files.extend(readable)
        if self.skipped:
            self._warn_skipped("at construction")
        self._substitute: dict[int, int] = {}  # index that failed to decode -> index used instead
        self._warned_decode = False

    def _warn_skipped(self, when: str) -> None:
        warnings.warn(
            f"Flare7KBank: skipped {len(self.skipped)} unreadable file(s) so far ({when}), "
            f"first {str(self.skipped[0])!r}; see bank.skipped for the list",
            RuntimeWarning,
            stacklevel=3 if when == "at construction" else 5,
        )

    def __len__(self) -> int:
        return len(self.files)

    def describe(self) -> dict:
        """``{"type": "flare7k", "root", "subsets", "size", "background_percentile"}``."""
        return {
            "type": "flare7k",
            "root": str(self.root),
            "subsets": list(self.subsets),
            "size": self.size,
            "background_percentile": self.background_percentile,
        }

    def __repr__(self) -> str:
        return (
            f"Flare7KBank(root={str(self.root)!r}, subsets={list(self.subsets)}, "
            f"size={self.size}) with {len(self)} images"
        )

    # -- reading ---------------------------------------------------------------------------

    def _read(self, index: int) -> np.ndarray | None:
        """Decode file ``index`` to ``(H, W, 3)`` RGB codes (uint8 or uint16), None if it fails."""
        path = self.files[index]
        try:
            data = np.fromfile(path, dtype=np.uint8)  # also handles non-ASCII paths
            image = cv2.imdecode(data, cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH)
        except (OSError, cv2.error):
            return None
        if image is None or image.ndim != 3 or image.shape[2] != 3 or image.size == 0:
            return None
        if image.dtype not in (np.uint8, np.uint16):
            return None
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

    def _decode(self, index: int) -> np.ndarray:
        """Codes of item ``index``, substituting the next decodable file after a failure."""
        if index in self._substitute:
            return self._read(self._substitute[index])
        n = len(self.files)
        for step in range(n):
            j = (index + step) % n
            codes = self._read(j)
            if codes is not None:
                for k in range(step):  # every file that failed on the way maps to j
                    self._substitute[(index + k) % n] = j
                return codes
            if self.files[j] not in self.skipped:
                self.skipped.append(self.files[j])
                if not self._warned_decode:
                    self._warned_decode = True
                    self._warn_skipped(f"file {str(self.files[j])!r} failed to decode")
        raise RuntimeError(f"Flare7KBank: none of the {n} files under {str(self.root)!r} decodes")

    def linearise(self, codes: np.ndarray) -> np.ndarray:
        """``(H, W, 3)`` uint8/uint16 codes -> background-subtracted linear light, float32."""
        lut = _LUT8 if codes.dtype == np.uint8 else _decoding_lut(65536)
        background = _channel_percentiles(codes, self.background_percentile)
        # E ** 2.2 by table lookup (cv2.LUT is ~5x faster than numpy indexing for 8 bits).
        linear = cv2.LUT(codes, lut) if codes.dtype == np.uint8 else lut[codes]
        linear -= lut[background][None, None, :]
        np.maximum(linear, 0.0, out=linear)
        return linear

    def _get(self, index: int) -> torch.Tensor:
        codes = self._decode(index)
        if codes is None:  # a substitute that decoded before fails now (file changed on disk)
            self._substitute.pop(index, None)
            codes = self._decode(index)
        linear = self.linearise(codes)
        h, w = linear.shape[:2]
        side = max(h, w)
        if h != w:
            square = np.zeros((side, side, 3), dtype=np.float32)
            top, left = (side - h) // 2, (side - w) // 2
            square[top : top + h, left : left + w] = linear
            linear = square
        if self.size is not None and self.size != side:
            method = cv2.INTER_AREA if self.size < side else cv2.INTER_LINEAR
            linear = cv2.resize(linear, (self.size, self.size), interpolation=method)
            np.maximum(linear, 0.0, out=linear)
        return torch.from_numpy(np.ascontiguousarray(linear.transpose(2, 0, 1)))
