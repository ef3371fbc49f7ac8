"""Resuming: which images of a run are done, and the key each of the others renders with."""

from __future__ import annotations

import sys
from pathlib import Path

from .inputs import source_sha256

__all__ = ["key_index", "plan"]


def plan(rels: list[str], done: dict, input_dir: Path, output_dir: Path, progress: bool) -> tuple[list, int]:
    """``(todo, skipped)``: the ``(key index, relative path)`` pairs to render and how many
    images are done already.

    An image is done when its output exists and its params line records this input's SHA-256;
    one whose input changed since (edited, or another folder's file of that name) is rendered
    again under its recorded key. An image without a line takes its position in the sorted list
    (so a new folder, or a line lost to a killed run, gives the same nights), unless a recorded
    line holds that key (images added since): then the next key after every position and every
    recorded key, so no two images of a folder share one.
    """
    from tqdm import tqdm

    used = {k for k in map(key_index, done.values()) if k is not None}
    spare = max(len(rels) - 1, *used, -1) + 1
    todo, skipped = [], 0
    check = tqdm(list(enumerate(rels)), unit="img", desc="resume: checking inputs", file=sys.stderr, disable=not (progress and done))
    for position, rel in check:
        line = done.get(rel)
        key = None if line is None else key_index(line)
        if key is None:
            key = position if position not in used else spare
            if key == spare:
                spare += 1
            used.add(key)
            todo.append((key, rel))
        elif (output_dir / rel).is_file() and line.get("source_sha256") == source_sha256(input_dir / rel):
            skipped += 1
        else:
            todo.append((key, rel))
    return todo, skipped


def key_index(line: dict) -> int | None:
    """The key index of a params line (``"key": [epoch, index]``), None if it has none."""
    key = line.get("key")
    if isinstance(key, list) and len(key) == 2 and isinstance(key[1], int) and not isinstance(key[1], bool) and key[1] >= 0:
        return key[1]
    return None
