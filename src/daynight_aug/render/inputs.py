"""The images of a render: discovery under the input folder and the SHA-256 that identifies an input."""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path

__all__ = ["IMAGE_SUFFIXES", "find_images", "sha256", "source_sha256"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def find_images(input_dir) -> list[str]:
    """Sorted relative POSIX paths of the images under ``input_dir`` (recursive). Hidden files
    and folders (names starting with ``.``) are skipped; linked folders are not followed (a
    warning names them), linked files are read."""
    root = Path(input_dir)
    if not root.is_dir():
        raise ValueError(f"input_dir: not a folder: {str(root)!r}")
    found, linked = [], []
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        linked += [(Path(folder) / d).relative_to(root).as_posix() for d in dirs if (Path(folder) / d).is_symlink()]
        for name in files:
            if Path(name).suffix.lower() in IMAGE_SUFFIXES and not name.startswith("."):
                found.append((Path(folder) / name).relative_to(root).as_posix())
    if linked:
        warnings.warn(f"input_dir: linked folder(s) not followed, their images are not rendered: {', '.join(linked)}", UserWarning, stacklevel=2)
    return sorted(found)


def sha256(path) -> str:
    """Hex SHA-256 of the file at ``path`` (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def source_sha256(path) -> str | None:
    """The input's SHA-256, None if it cannot be read (the render then reports the image)."""
    try:
        return sha256(path)
    except OSError:
        return None
