"""Where a render may write: only inside ``OUTPUT_DIR``, never through a link inside it, never
over files of a folder that is not a render's."""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath

__all__ = ["check_no_clobbering", "check_separate", "destination"]


def destination(output_dir: Path, rel: str) -> Path:
    """``output_dir / rel``, refusing a symbolic link anywhere below ``output_dir`` on the way.

    A link inside the output folder (a sub-folder, or the file itself) may lead anywhere, the
    input folder included, so the render neither writes through one nor replaces one.
    Links in ``output_dir``'s own path are the user's choice and allowed; ``rel`` is a relative
    POSIX path.
    """
    path = output_dir
    for part in PurePosixPath(rel).parts:
        path = path / part
        if path.is_symlink():
            raise ValueError(
                f"output_dir: {str(path)!r} is a symbolic link (to {os.readlink(path)!r}); "
                "render never writes through or over links inside OUTPUT_DIR"
            )
    return path


def check_separate(folder: Path, output_dir: Path, name: str) -> None:
    """Refuse an ``output_dir`` equal to ``folder`` (an input), inside it, or holding it."""
    a, b = folder.resolve(), output_dir.resolve()
    if a == b or a in b.parents or b in a.parents:
        raise ValueError(f"output_dir: must not be the {name}, nor inside it or hold it ({str(b)!r} vs {str(a)!r})")


def check_no_clobbering(output_dir: Path, rels: list[str], run_files) -> None:
    """Refuse a folder that is not a render's (none of ``run_files``: ``pipeline.json``,
    ``params.jsonl``) but holds files a run would overwrite: they are not ours to replace."""
    if not output_dir.is_dir() or any((output_dir / name).exists() for name in run_files):
        return  # a render's folder (record.open_output checks it)
    taken = [rel for rel in rels if _would_replace(output_dir, rel)]
    if taken:
        raise ValueError(
            f"output_dir: {str(output_dir)!r} is not a render's folder (no {run_files[0]}) but holds "
            f"{len(taken)} file(s) this run would overwrite ({', '.join(taken[:3])}{', ...' if len(taken) > 3 else ''}); "
            "use an empty or new folder"
        )


def _would_replace(output_dir: Path, rel: str) -> bool:
    """Whether saving ``rel`` would replace a file (not a link, nor through one: those images
    fail on their own, :func:`destination`)."""
    try:
        return destination(output_dir, rel).exists()
    except ValueError:
        return False
