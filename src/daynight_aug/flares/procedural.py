"""A seeded bank of wave-optics light sources, rendered once and cached on disk.

Storage
-------
One folder per bank key under the cache directory, named
``v{format}-n{count}-s{size}-seed{seed}-{hash}`` where ``hash`` is the first 16 hex digits of the
SHA-256 of the canonical JSON of ``(format version, count, size, seed, render_kwargs)``. It holds
``meta.json`` (those parameters, for people browsing the cache) and one file per light source,
``00007.npz``: a zip (deflate) holding an array ``image``, ``float16``, shape
``(3, size, size)``, linear light, and ``item``, a 0-d string: the canonical JSON of the bank's
parameters plus ``"index"``. Loading checks ``item``, so a file copied, renamed or moved into the
wrong folder or position is never taken for another item. float16 keeps 3 significant digits over the range that matters
(down to ~6e-5 as normals, ~6e-8 as subnormals), far finer than the 8-bit re-encoding it ends in,
and the mostly black frames compress 2-5x: 0.3-0.8 MB per item at ``size=512``, 0.45 MB on
average with the default render options (1.5 MB as raw float16, 3 MB as float32), ~15 MB for the
default 32 items; loading and checking one takes ~12 ms (once: items stay in memory).

Every file is written to a temporary file in the same folder and moved into place with
``os.replace``, so readers see either no file or a whole one, whatever the number of processes
writing the same bank at once (each writes identical content) or a process killed mid-write.
A file that cannot be read back (or has the wrong shape, dtype, values or ``item``) is
regenerated, with a warning. Temporary files older than an hour (left by killed processes) are
removed.

A cache that cannot be written (read-only folder or file system, no space left: any ``OSError``
while creating the folder or writing a file) is not an error: the items it lacks or holds
corrupt are rendered into memory only, with one ``RuntimeWarning`` per bank, and rendered again
by each new process (a DataLoader worker does not inherit the parent's memory copy).
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import time
import warnings
from io import BytesIO
from pathlib import Path

import numpy as np
import torch

from ..io import write_atomic
from ..optics import random_pupil, render_light_source
from .base import LightSourceBank

__all__ = ["FORMAT_VERSION", "ProceduralBank", "default_cache_dir"]

#: Version of the cache layout *and* of the rendered content. Bump it whenever the files' format
#: or :func:`~daynight_aug.optics.render_light_source`'s output for a seed changes, so that stale
#: caches are not reused.
FORMAT_VERSION = 2  # 2: each file records the item it holds (``item``)

#: Environment variable naming the library's cache directory (banks go in its ``light_sources``).
CACHE_ENV = "DAYNIGHT_AUG_CACHE"

# Keyword arguments render_light_source accepts (taken from the real function at import, so that
# a test's stand-in does not change what is accepted); rng, size and return_params are ours.
_RENDER_KEYWORDS = frozenset(inspect.signature(render_light_source).parameters) - {
    "rng",
    "size",
    "return_params",
}
_PUPIL_KEYWORDS = frozenset(inspect.signature(random_pupil).parameters) - {"n", "rng"}
_STALE_TEMP_SECONDS = 3600.0


def default_cache_dir() -> Path:
    """``$DAYNIGHT_AUG_CACHE/light_sources`` if the variable is set, else the user cache.

    The user cache is ``platformdirs.user_cache_dir("daynight-aug")/light_sources`` (e.g.
    ``~/.cache/daynight-aug/light_sources`` on Linux).
    """
    root = os.environ.get(CACHE_ENV)
    if not root:
        import platformdirs

        root = platformdirs.user_cache_dir("daynight-aug")
    return Path(root).expanduser() / "light_sources"


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(type(value).__name__)


def _normalise_render_kwargs(render_kwargs: dict) -> dict:
    """Check names (``pupil_kwargs``' too) and return the kwargs as plain JSON data (tuples
    become lists): a typo fails here, not at the first render (which a lazy bank defers)."""
    unknown = sorted(set(render_kwargs) - _RENDER_KEYWORDS)
    if unknown:
        raise TypeError(
            f"ProceduralBank: unknown render_light_source keyword(s) {unknown}; "
            f"expected some of {sorted(_RENDER_KEYWORDS)}"
        )
    pupil = render_kwargs.get("pupil_kwargs") or {}
    unknown = sorted(set(pupil) - _PUPIL_KEYWORDS) if isinstance(pupil, dict) else None
    if unknown is None or unknown:
        raise TypeError(
            f"ProceduralBank: pupil_kwargs must be a dict of random_pupil keywords, some of "
            f"{sorted(_PUPIL_KEYWORDS)}; got {pupil!r}"
        )
    normalised = {}
    for key in sorted(render_kwargs):
        try:
            text = json.dumps(render_kwargs[key], default=_json_default, allow_nan=False)
        except (TypeError, ValueError) as error:
            raise TypeError(
                f"ProceduralBank: render keyword {key}={render_kwargs[key]!r} must be plain data "
                f"(numbers, strings, lists, dicts) to key the cache and describe the bank; "
                f"got {type(render_kwargs[key]).__name__} ({error})"
            ) from None
        normalised[key] = json.loads(text)
    return normalised


def _check_int(value, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"ProceduralBank: {name} must be an int, got {type(value).__name__}")
    if value < low:
        raise ValueError(f"ProceduralBank: {name} must be >= {low}, got {value}")
    return int(value)


def _npz(**arrays) -> bytes:
    """``arrays`` as the bytes of a deflate-compressed numpy ``.npz`` file."""
    buffer = BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


class ProceduralBank(LightSourceBank):
    """``count`` wave-optics light sources, deterministic in ``(seed, i)``, cached on disk.

    Light source ``i`` is ``render_light_source(np.random.default_rng([seed, i]), size,
    **render_kwargs)``: the same seed gives the same bank on any machine and in any process, and
    growing ``count`` keeps the first items' content (though a new ``count`` is a new cache
    folder). Missing items are rendered at construction (~0.7 s each at ``size=512``, so ~23 s
    for the default 32 on one core, once) with a progress bar; later constructions only check
    that the files exist. Items are loaded lazily and kept in memory (float16, 1.5 MB each at 512;
    the in-memory copy is not pickled, so DataLoader workers reload from disk). See the module
    docstring for the storage format and its atomic writes.

    Parameters
    ----------
    count : int, default 32
        Number of light sources, >= 1.
    size : int, default 512
        Side of each ``(3, size, size)`` image, >= 8.
    seed : int, default 0
        Bank seed, >= 0.
    cache_dir : str or path, optional
        Folder holding the bank folders. Default :func:`default_cache_dir`:
        ``$DAYNIGHT_AUG_CACHE/light_sources``, else
        ``platformdirs.user_cache_dir("daynight-aug")/light_sources``.
    progress : bool, default True
        Show a tqdm bar while rendering (never shown when nothing is missing).
    lazy : bool, default False
        Render nothing at construction; each missing item is rendered when first accessed
        (for pipelines that may never use the bank, e.g. noise-only presets).
    **render_kwargs
        Passed to :func:`~daynight_aug.optics.render_light_source` (e.g. ``wavelengths=19``,
        ``pupil_kwargs={"defocus_std": 5}``); plain JSON data only (they key the cache).

    Items are ``(3, size, size)`` float32 linear light in [0, 1], core saturated at 1.
    """

    def __init__(
        self,
        count: int = 32,
        size: int = 512,
        seed: int = 0,
        cache_dir=None,
        progress: bool = True,
        lazy: bool = False,
        **render_kwargs,
    ):
        count = _check_int(count, "count", 0)
        self._check_not_empty(count, "ProceduralBank", "count must be >= 1, got 0")
        self.count = count
        self.size = _check_int(size, "size", 8)
        self.seed = _check_int(seed, "seed", 0)
        self.render_kwargs = _normalise_render_kwargs(render_kwargs)
        self._cache_dir_arg = (
            None if cache_dir is None else os.path.abspath(os.path.expanduser(os.fspath(cache_dir)))
        )
        root = default_cache_dir() if cache_dir is None else Path(cache_dir).expanduser()
        self.key = self._key()
        self.folder = root / (
            f"v{FORMAT_VERSION}-n{self.count}-s{self.size}-seed{self.seed}-{self.key}"
        )
        self._memory: dict[int, torch.Tensor] = {}
        self._writable = True
        self.lazy = bool(lazy)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._write_meta()
        except OSError as error:
            self._memory_only(error)
        self._remove_stale_temp_files()
        if not self.lazy:
            self._generate_missing(progress)

    # -- identity --------------------------------------------------------------------------

    def _key_data(self) -> dict:
        return {
            "format_version": FORMAT_VERSION,
            "count": self.count,
            "size": self.size,
            "seed": self.seed,
            "render_kwargs": self.render_kwargs,
        }

    def _key(self) -> str:
        text = json.dumps(self._key_data(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def describe(self) -> dict:
        """``{"type": "procedural", "count", "size", "seed", "cache_dir", **render_kwargs}``, plus
        ``"lazy": True`` for a lazy bank (so that a rebuilt one renders nothing up front either)."""
        lazy = {"lazy": True} if self.lazy else {}
        return {
            "type": "procedural",
            "count": self.count,
            "size": self.size,
            "seed": self.seed,
            "cache_dir": self._cache_dir_arg,
            **lazy,
            **self.render_kwargs,
        }

    def __repr__(self) -> str:
        extra = "".join(f", {k}={v!r}" for k, v in self.render_kwargs.items())
        return (
            f"ProceduralBank(count={self.count}, size={self.size}, seed={self.seed}{extra}) "
            f"at {str(self.folder)!r}"
        )

    # -- files -----------------------------------------------------------------------------

    def path(self, index: int) -> Path:
        """The cache file of item ``index`` (``0 <= index < count``)."""
        return self.folder / f"{index:05d}.npz"

    def _write_meta(self) -> None:
        meta_path = self.folder / "meta.json"
        meta = dict(
            self._key_data(),
            key=self.key,
            item_file="{index:05d}.npz",
            item_format="numpy .npz (deflate), array 'image': float16 (3, size, size), "
            "linear light; item i = render_light_source(default_rng([seed, i]), size, "
            "**render_kwargs)",
        )
        try:
            if json.loads(meta_path.read_text()) == meta:
                return
        except (OSError, ValueError):
            pass
        text = json.dumps(meta, indent=2, sort_keys=True) + "\n"
        write_atomic(meta_path, text.encode())

    def _item_id(self, index: int) -> str:
        """What file ``index`` must record as its ``item``: the bank key data and the index."""
        return json.dumps(dict(self._key_data(), index=index), sort_keys=True, separators=(",", ":"))

    def _memory_only(self, error: OSError) -> None:
        """Keep rendered items in memory from now on (the cache cannot be written), warning once."""
        if self._writable:
            warnings.warn(
                f"ProceduralBank: cannot write the light-source cache {str(self.folder)!r} "
                f"({type(error).__name__}: {error}); light sources it lacks are rendered into memory "
                "only (again in every process). Set DAYNIGHT_AUG_CACHE or cache_dir to a writable folder",
                RuntimeWarning,
                stacklevel=3,
            )
        self._writable = False

    def _remove_stale_temp_files(self) -> None:
        now = time.time()
        for tmp in self.folder.glob(".*.tmp"):
            try:
                if now - tmp.stat().st_mtime > _STALE_TEMP_SECONDS:
                    tmp.unlink()
            except OSError:
                pass  # another process removed or finished it

    def _render(self, index: int) -> np.ndarray:
        image = render_light_source(
            np.random.default_rng([self.seed, index]), self.size, **self.render_kwargs
        )
        image = np.asarray(image, dtype=np.float32)
        if image.shape != (3, self.size, self.size):
            raise ValueError(
                f"ProceduralBank: render_light_source returned shape {image.shape}, "
                f"expected {(3, self.size, self.size)}"
            )
        image = np.clip(np.nan_to_num(image, nan=0.0, posinf=1.0, neginf=0.0), 0.0, None)
        return image.astype(np.float16)

    def _store(self, index: int) -> torch.Tensor:
        """Render item ``index``, write it atomically (if the cache can be written), keep it in
        memory and return it."""
        image = self._render(index)
        if self._writable:
            item = np.array(self._item_id(index))
            try:
                write_atomic(self.path(index), _npz(image=image, item=item))
            except OSError as error:
                self._memory_only(error)
        tensor = torch.from_numpy(image)
        self._memory[index] = tensor
        return tensor

    def _generate_missing(self, progress: bool) -> None:
        missing = [i for i in range(self.count) if not self.path(i).is_file()]
        if not missing:
            return
        # Processes building the same bank at once start at different items, so that they share
        # the work rather than all rendering item 0 first; each item is re-checked just before it
        # is rendered. Content never depends on the order.
        start = os.getpid() % len(missing)
        missing = missing[start:] + missing[:start]
        from tqdm.auto import tqdm

        with tqdm(
            total=len(missing),
            desc=f"Rendering light sources (size {self.size})",
            unit="image",
            disable=not progress,
        ) as bar:
            for i in missing:
                if not self.path(i).is_file():
                    self._store(i)
                bar.update(1)

    def _load(self, index: int) -> torch.Tensor:
        path = self.path(index)
        if self.lazy and not path.is_file():  # a lazy bank renders each item on first use
            return self._store(index)
        try:
            # Open the file ourselves: np.load leaks its handle when the zip is truncated.
            with open(path, "rb") as file, np.load(file, allow_pickle=False) as data:
                image, item = data["image"], str(data["item"]) if "item" in data else None
            expected_item = self._item_id(index)
            if item != expected_item:
                held = "no item" if item is None else f"item {item}"
                raise ValueError(f"it records {held}, expected {expected_item}")
            expected = (3, self.size, self.size)
            if image.dtype != np.float16 or image.shape != expected:
                raise ValueError(
                    f"expected float16 {expected}, got {image.dtype} {image.shape}"
                )
            if not np.isfinite(image).all() or image.min() < 0:
                raise ValueError("expected finite values >= 0")
        except Exception as error:  # any unreadable file: truncated zip, garbage, wrong content
            warnings.warn(
                f"ProceduralBank: cached light source {index} at {str(path)!r} is unreadable "
                f"({type(error).__name__}: {error}); regenerating it",
                RuntimeWarning,
                stacklevel=4,
            )
            return self._store(index)
        tensor = torch.from_numpy(image)
        self._memory[index] = tensor
        return tensor

    def _get(self, index: int) -> torch.Tensor:
        tensor = self._memory.get(index)
        if tensor is None:
            tensor = self._load(index)
        return tensor.to(torch.float32)  # a new tensor: the cached one stays untouched

    def __len__(self) -> int:
        return self.count

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_memory"] = {}  # small on disk, but not worth copying into every worker
        return state
