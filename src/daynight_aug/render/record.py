"""The two files a render keeps in ``OUTPUT_DIR``: ``pipeline.json`` (the run's settings, written
once) and ``params.jsonl`` (one line per rendered image, appended under an exclusive lock)."""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from .paths import destination

try:
    import fcntl
except ImportError:  # Windows: no advisory locks, one run per output folder is not enforced
    fcntl = None

__all__ = ["EPOCH", "FORMAT", "PARAMS_FILE", "PIPELINE_FILE", "append_line", "open_output", "read_header", "read_params"]

PARAMS_FILE = "params.jsonl"
PIPELINE_FILE = "pipeline.json"
FORMAT = "daynight-aug render 1"
EPOCH = 0
# header keys that must match when a run resumes into an existing output folder
_MUST_MATCH = ("format", "seed", "epoch", "pipeline", "intrinsics", "camera_height", "metric_depth", "uses_depth", "depth_model")
# header keys a resumed run takes from the folder's pipeline.json (fixed by its first run)
_KEPT = ("intrinsics_size",)


def read_params(output_dir) -> dict[str, dict]:
    """``{relative path: its last params line}`` from ``OUTPUT_DIR/params.jsonl`` (unparsable
    lines, e.g. a partial last line, are ignored)."""
    path = Path(output_dir) / PARAMS_FILE
    lines = {}
    if not path.exists():
        return lines
    with open(path, encoding="utf-8") as f:
        for text in f:
            try:
                line = json.loads(text)
            except json.JSONDecodeError:
                continue
            if isinstance(line, dict) and "path" in line and "params" in line:
                lines[line["path"]] = line
    return lines


def read_header(path: Path) -> dict:
    """The ``pipeline.json`` at ``path``; ``ValueError`` naming the file if it is not one."""
    try:
        header = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        header, detail = None, f" ({error})"
    else:
        detail = ""
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(
            f"output_dir: {str(path)!r} is not a {FORMAT!r} {PIPELINE_FILE}{detail}; it records the "
            "settings of the run in that folder: restore it, or render into a new folder"
        )
    return header


@contextlib.contextmanager
def open_output(output_dir: Path, header: dict):
    """Create or resume ``output_dir``: yields ``(params.jsonl's locked descriptor, header)``, the
    header being ``header`` with what the folder's first run fixed (``intrinsics_size``).

    Refuses (``ValueError``) a linked ``pipeline.json`` or ``params.jsonl``, a render already
    running there, an unreadable ``pipeline.json``, or one from a run with other settings.
    """
    from ..io import write_atomic

    output_dir.mkdir(parents=True, exist_ok=True)
    header_path, params_path = destination(output_dir, PIPELINE_FILE), destination(output_dir, PARAMS_FILE)
    had_lines = params_path.exists() and params_path.stat().st_size > 0
    with _locked_record(params_path) as record:
        if header_path.exists():
            previous = read_header(header_path)
            changed = [k for k in _MUST_MATCH if previous.get(k) != header.get(k)]
            if changed:
                raise ValueError(
                    f"output_dir: {str(output_dir)!r} holds a run with different settings ({', '.join(changed)}); "
                    "use a new output folder or the same settings"
                )
            header = {**header, **{k: previous[k] for k in _KEPT if k in previous}}
        elif had_lines:
            raise ValueError(
                f"output_dir: {str(params_path)!r} has lines but {PIPELINE_FILE} is missing, so the settings "
                "of those renders are unknown: restore it, or render into a new folder"
            )
        else:
            write_atomic(header_path, (json.dumps(header, indent=2) + "\n").encode("utf-8"))
        _drop_partial_line(params_path)
        yield record, header


def _drop_partial_line(path: Path) -> None:
    """Cut a trailing line without its newline (a run killed while appending)."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


@contextlib.contextmanager
def _locked_record(path: Path):
    """``params.jsonl`` open for appending (an OS file descriptor), locked for this run alone.

    Raises ``ValueError`` if another process holds the lock (a render into the same folder), or
    if the file has other hard links (appending would change them too).
    """
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o666)
    try:
        if os.fstat(fd).st_nlink != 1:
            raise ValueError(
                f"output_dir: {str(path)!r} has {os.fstat(fd).st_nlink - 1} other hard link(s); render "
                "appends to it in place, so it must be the only name of its file"
            )
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise ValueError(
                    f"output_dir: another daynight-aug render is writing into {str(path.parent)!r}; "
                    "wait for it to finish (then rerun to resume) or use another output folder"
                ) from None
        yield fd
    finally:
        os.close(fd)  # releases the lock


def append_line(fd: int, line: dict) -> None:
    """Append one JSON line through ``fd`` (opened with ``O_APPEND``)."""
    data = (json.dumps(line) + "\n").encode("utf-8")
    while data:
        data = data[os.write(fd, data) :]
