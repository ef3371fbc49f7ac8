"""Replay: one output of a run re-rendered exactly from ``pipeline.json``, its params line and the input."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .depth import estimate_depth, load_depth_model
from .inputs import sha256
from .record import PARAMS_FILE, PIPELINE_FILE, read_header, read_params
from .worker import build_pipeline, one_thread, read_depth, scene

__all__ = ["rerender"]


def rerender(output_dir, relative_path, input_dir=None, depth_dir=None) -> np.ndarray:
    """Re-render output ``relative_path`` of a run exactly: the array its file was encoded from,
    in the input's layout (``(H, W)`` grey, ``(H, W, 3)`` RGB or ``(H, W, 4)`` RGBA; uint8,
    uint16 or float32: see :mod:`daynight_aug.render`). It equals the decoded file for PNG, BMP
    and TIFF; for JPEG, encoding it again gives the file's bytes.

    The pipeline comes from ``OUTPUT_DIR/pipeline.json``, the parameters from the image's line in
    ``params.jsonl``; the input (and depth) are read from the recorded folders, or from
    ``input_dir`` / ``depth_dir`` if given (moved data). Depth that the run's depth model gave is
    estimated again (exact if the model is deterministic). Raises ``ValueError`` if the input file
    changed since it was rendered (SHA-256) or the image was never rendered.
    """
    from ..io import read_image
    from ..pipeline import DayToNightParams

    output_dir = Path(output_dir)
    rel = Path(relative_path).as_posix()
    header = read_header(output_dir / PIPELINE_FILE)
    line = read_params(output_dir).get(rel)
    if line is None:
        raise ValueError(f"relative_path: {rel!r} has no line in {str(output_dir / PARAMS_FILE)!r}")
    source = Path(input_dir or header["input_dir"]) / rel
    if sha256(source) != line["source_sha256"]:
        raise ValueError(f"relative_path: the input {str(source)!r} changed since it was rendered")
    stored = read_image(source)
    shape = tuple(stored.rgb.shape[-2:])
    depth = None
    if line["depth"] is not None:
        depth = read_depth(depth_dir or header["depth_dir"], line["depth"], shape)
    elif line.get("depth_model") is not None:
        with one_thread():
            depth = estimate_depth(load_depth_model(line["depth_model"]), stored.rgb, line["depth_model"])
    pipeline = build_pipeline(header["pipeline"])
    params = DayToNightParams.from_dict(line["params"])
    with one_thread():
        night = pipeline.apply(stored.rgb, params, **scene(header, depth, line.get("intrinsics", header["intrinsics"])))
    return stored.pixels_like(night)
