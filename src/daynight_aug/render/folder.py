"""A night copy of a folder: :func:`render_folder`, which checks the settings, plans the run
(resuming), hands the images to an engine and records each result."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from .camera import DEFAULT_CAMERA_HEIGHT, check_intrinsics, load_intrinsics, needs_first_size
from .depth import model_name
from .inputs import find_images
from .paths import check_no_clobbering, check_separate
from .plan import plan
from .pool import render_pool
from .record import EPOCH, FORMAT, PARAMS_FILE, PIPELINE_FILE, append_line, open_output, read_params
from .summary import RenderSummary, lacks_depth
from .worker import ImageRenderer

__all__ = ["render_folder"]


def render_folder(
    input_dir,
    output_dir,
    pipeline,
    depth_dir=None,
    intrinsics=None,
    camera_height=DEFAULT_CAMERA_HEIGHT,
    workers: int = 1,
    progress: bool = True,
    log=None,
    engine: str = "local",
    address: str | None = None,
    depth_model=None,
) -> RenderSummary:
    """Render a night copy of every image under ``input_dir`` into ``output_dir``.

    Parameters
    ----------
    pipeline : DayToNight
        Its bank must be describable (ProceduralBank, Flare7KBank): the run is recorded as
        ``pipeline.to_dict()`` and every worker rebuilds it from that.
    depth_dir : path, optional
        Depth maps (:mod:`daynight_aug.render.depth`); needs ``intrinsics``.
    intrinsics : matrix, dict or a path to its JSON file
        Pinhole matrices in pixels (:mod:`daynight_aug.render.camera`): one for images of the
        first image's size, one with its ``width``/``height`` scaled to each image, or one per
        image path. Required with depth.
    camera_height : float or None
        Metres, to make up-to-scale depth metric; None: the depth is metric.
    workers : int
        Processes (1: render in this process; 0: one per CPU). With ``engine="ray"``: Ray actors
        (0: one per CPU of the cluster). Outputs do not depend on it.
    progress : bool
        Progress on stderr: a tqdm bar (images, rate, ETA), or Ray Data's own progress bars.
    log : file, optional
        Where failures are reported, one line each (default ``sys.stderr``).
    engine : {"local", "ray"}
        ``"local"``: this machine's processes; ``"ray"``: Ray Data actors
        (:mod:`daynight_aug.integrations.ray`, extra ``[ray]``). Same files, byte for byte.
    address : str, optional
        With ``engine="ray"``, the cluster to join (``"auto"``: the one ``ray start`` runs
        here); None: an already initialised Ray, or a new local instance.
    depth_model : str or callable, optional
        ``"module:function"`` (or a module-level function): image ``(3, H, W)`` sRGB -> depth
        ``(1, H, W)`` or ``(H, W)``, called for each image without a depth map (every image
        without ``depth_dir``); needs ``intrinsics``. Every worker imports it by that name.

    Returns a :class:`RenderSummary`; bad images are reported, counted and skipped.
    """
    log = sys.stderr if log is None else log
    # absolute: Ray workers, possibly on other machines, resolve paths in their own directory
    input_dir, output_dir = Path(input_dir).absolute(), Path(output_dir).absolute()
    check_separate(input_dir, output_dir, "input folder")
    rels = find_images(input_dir)
    if depth_dir is not None:
        depth_dir = Path(depth_dir).absolute()
        if not depth_dir.is_dir():
            raise ValueError(f"depth_dir: not a folder: {str(depth_dir)!r}")
        check_separate(depth_dir, output_dir, "depth folder")
    depth_model = None if depth_model is None else model_name(depth_model)
    uses_depth = depth_dir is not None or depth_model is not None
    if uses_depth:
        if intrinsics is None:
            raise ValueError("intrinsics: rendering with depth needs the camera matrix (--intrinsics FILE)")
        intrinsics = load_intrinsics(intrinsics) if isinstance(intrinsics, (str, os.PathLike)) else check_intrinsics(intrinsics)
        if camera_height is not None and not float(camera_height) > 0:
            raise ValueError(f"camera_height: expected metres > 0 (or None for metric depth), got {camera_height}")
        camera_height = None if camera_height is None else float(camera_height)
    elif intrinsics is not None:
        raise ValueError("intrinsics: only used with a depth folder (--depth-dir) or a depth model (--depth-model)")
    if engine not in ("local", "ray"):
        raise ValueError(f"engine: expected 'local' or 'ray', got {engine!r}")
    if address is not None and engine != "ray":
        raise ValueError(f"address: only used with engine='ray', got address={address!r} with engine={engine!r}")
    if engine == "ray":
        from ..integrations import ray as ray_engine  # ImportError naming the [ray] extra
    workers = (os.cpu_count() or 1) if workers == 0 and engine == "local" else int(workers)
    if workers < (1 if engine == "local" else 0):
        raise ValueError(f"workers: expected >= 1 (or 0 for one per CPU), got {workers}")

    if not rels:  # nothing to do: leave no output folder behind
        return RenderSummary()
    check_no_clobbering(output_dir, rels, (PIPELINE_FILE, PARAMS_FILE))
    header = _header(pipeline, input_dir, depth_dir, intrinsics, camera_height, depth_model)
    if uses_depth and needs_first_size(intrinsics):
        header["intrinsics_size"] = _first_size(input_dir, rels)
    summary = RenderSummary(total=len(rels))
    with open_output(output_dir, header) as (record, header):
        todo, summary.skipped = plan(rels, read_params(output_dir), input_dir, output_dir, progress)
        if todo and engine == "ray":
            take = _recorder(header, depth_dir, record, summary, lambda message: print(message, file=log))
            ray_engine.render_todo(todo, header, input_dir, output_dir, depth_dir, take, workers, address, progress)
        elif todo:
            _render_todo(todo, header, input_dir, output_dir, depth_dir, workers, record, summary, progress, log)
    return summary


def _header(pipeline, input_dir, depth_dir, intrinsics, camera_height, depth_model) -> dict:
    from .. import __version__

    config = json.loads(json.dumps(pipeline.to_dict()))
    uses_depth = depth_dir is not None or depth_model is not None
    return {
        "format": FORMAT,
        "version": __version__,
        "seed": config["seed"],
        "epoch": EPOCH,
        "pipeline": config,
        "input_dir": str(Path(input_dir).resolve()),
        "depth_dir": None if depth_dir is None else str(Path(depth_dir).resolve()),
        "uses_depth": uses_depth,
        "intrinsics": intrinsics,
        "camera_height": camera_height if uses_depth else None,
        "metric_depth": uses_depth and camera_height is None,
        "depth_model": depth_model,
    }


def _first_size(input_dir: Path, rels: list[str]) -> list[int] | None:
    """``[H, W]`` of the first readable image of ``rels`` (the size a matrix without one is for)."""
    from ..io import read_image

    for rel in rels:
        try:
            return list(read_image(input_dir / rel).rgb.shape[-2:])
        except (OSError, ValueError):
            continue
    return None


def _render_todo(todo, header, input_dir, output_dir, depth_dir, workers, record, summary, progress, log) -> None:
    """Render ``todo`` (``(index, rel)`` pairs), append their lines to ``record``, count them."""
    from tqdm import tqdm

    args = (header, str(input_dir), str(output_dir), None if depth_dir is None else str(depth_dir))
    bar = tqdm(total=len(todo), unit="img", desc="render", file=sys.stderr, disable=not progress, dynamic_ncols=True)

    def report(message: str) -> None:
        if progress and log is sys.stderr:
            tqdm.write(message, file=sys.stderr)
        else:
            print(message, file=log)

    record_one = _recorder(header, depth_dir, record, summary, report)

    def take(result: dict) -> None:
        record_one(result)
        bar.update(1)

    with bar:
        if workers == 1 or len(todo) == 1:
            renderer = ImageRenderer(*args)
            for index, rel in todo:
                take(renderer(index, rel))
        else:
            render_pool(todo, args, min(workers, len(todo)), take)


def _recorder(header: dict, depth_dir, record: int, summary: RenderSummary, report):
    """``take(result)``, which counts one image's result (of :class:`ImageRenderer`) in ``summary``:
    a failure is reported through ``report(message)``, a saved image gets its line appended to
    ``record`` (then, if it had no depth although the run uses depth, a warning)."""

    def take(result: dict) -> None:
        if "error" in result:
            summary.failed.append((result["path"], result["error"]))
            report(f"daynight-aug render: skipped {result['path']}: {result['error']}")
            return
        append_line(record, result)  # the image is saved: now record it
        summary.count(result, header["uses_depth"])
        if lacks_depth(result, header["uses_depth"]):
            stem = Path(result["path"]).with_suffix("").as_posix()
            report(
                f"daynight-aug render: warning: no depth map {stem}.npy or .png in {str(depth_dir)!r}: "
                f"rendered {result['path']} without reflections"
            )

    return take
