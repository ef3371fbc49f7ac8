"""The per-image worker of a render, run by both engines (this machine's processes, Ray actors)
and, for replay, by :func:`daynight_aug.render.rerender`.

Every render uses a pipeline rebuilt from the JSON of ``pipeline.to_dict()`` and runs torch (and
the depth model) with one intra-op thread, so an image's night depends on the run's settings,
its key and its input only: not on the engine, the worker or how many there are.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import numpy as np
import torch

from .camera import matrix_for
from .depth import estimate_depth, find_depth, load_depth, load_depth_model
from .inputs import sha256
from .paths import destination
from .record import EPOCH

__all__ = ["ImageRenderer", "build_pipeline", "one_thread", "read_depth", "scene"]


@contextlib.contextmanager
def one_thread():
    """Run the body with one torch intra-op thread (reductions in one fixed order), then restore."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def build_pipeline(config: dict):
    """The :class:`~daynight_aug.DayToNight` of ``config`` (its ``to_dict()``), rebuilt from its JSON
    text as every worker does."""
    from ..pipeline import DayToNight

    return DayToNight.from_dict(json.loads(json.dumps(config)))


def scene(header: dict, depth: np.ndarray | None, matrix) -> dict:
    """The pipeline's depth keywords for one image: ``depth`` ``(H, W)`` (metres or up to scale)
    as ``(1, H, W)``, its 3x3 ``matrix`` (pixels) and the run's camera height; ``{}`` without depth."""
    if depth is None:
        return {}
    return {
        "depth": torch.from_numpy(depth)[None],
        "intrinsics": torch.tensor(matrix, dtype=torch.float32),
        "camera_height": header["camera_height"],
    }


def read_depth(depth_dir, depth_rel: str, shape) -> np.ndarray:
    """The depth map ``depth_dir / depth_rel``, which must have the image's ``shape`` ``(H, W)``."""
    depth = load_depth(Path(depth_dir) / depth_rel)
    if depth.shape != tuple(shape):
        raise ValueError(f"depth: {depth_rel} is {depth.shape[1]}x{depth.shape[0]} px, the image {shape[1]}x{shape[0]} px")
    return depth


class ImageRenderer:
    """Render images of one run: ``renderer(index, rel)`` reads ``INPUT_DIR/rel``, renders it with
    the key ``(0, index)``, saves it atomically at ``OUTPUT_DIR/rel`` and returns its params line.

    Parameters
    ----------
    header : dict
        The run's ``pipeline.json`` contents (:mod:`daynight_aug.render`): the pipeline is built
        from ``header["pipeline"]`` and the depth model loaded from ``header["depth_model"]``, once.
    input_dir, output_dir : str or Path
        The run's folders.
    depth_dir : str or Path, optional
        Depth maps; an image without one takes the depth model's depth, if the run has one, else
        is rendered without reflections (``"depth": None``; the caller warns).
    """

    def __init__(self, header: dict, input_dir, output_dir, depth_dir=None):
        self.pipeline = build_pipeline(header["pipeline"])
        name = header.get("depth_model")
        self.depth_model = None if name is None else load_depth_model(name)
        self.header, self.input_dir, self.output_dir, self.depth_dir = header, Path(input_dir), Path(output_dir), depth_dir

    def __call__(self, index: int, rel: str) -> dict:
        """Render, save, and return the params line; ``{"path", "error"}`` if the image fails
        (one bad file must not stop a run)."""
        from ..io import read_image, save_image

        header, extra = self.header, {}
        try:
            source = self.input_dir / rel
            sha = sha256(source)
            stored = read_image(source)
            shape = tuple(stored.rgb.shape[-2:])
            depth_rel = None if self.depth_dir is None else find_depth(self.depth_dir, rel)
            depth, matrix = None, None
            if depth_rel is not None:
                depth = read_depth(self.depth_dir, depth_rel, shape)
            elif self.depth_model is not None:
                with one_thread():
                    depth = estimate_depth(self.depth_model, stored.rgb, header["depth_model"])
                extra["depth_model"] = header["depth_model"]
            if depth is not None:
                matrix = matrix_for(header["intrinsics"], header.get("intrinsics_size"), rel, shape)
                if not isinstance(header["intrinsics"], list):  # scaled or per image: record the one used
                    extra["intrinsics"] = matrix
            key = [EPOCH, index]
            with one_thread():
                night, params = self.pipeline(stored.rgb, key=tuple(key), return_params=True, **scene(header, depth, matrix))
            save_image(destination(self.output_dir, rel), stored.pixels_like(night))  # checked just before writing
        except Exception as error:  # noqa: BLE001 - one bad file must not stop the run
            return {"path": rel, "error": f"{type(error).__name__}: {error}"}
        line = {"path": rel, "key": key, "params": params.to_dict(), "depth": depth_rel, "size": list(shape), "source_sha256": sha}
        return {**line, **extra}
