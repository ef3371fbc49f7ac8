"""Ray Data: a folder rendered by actors on a Ray cluster (``daynight-aug render --engine ray``).

>>> import ray
>>> from daynight_aug.integrations.ray import RenderImages, image_rows
>>> rows = ray.data.from_items(image_rows(todo))                 # {"index", "path"} per image
>>> lines = rows.map_batches(RenderImages, fn_constructor_args=(header, input_dir, output_dir),
...                          concurrency=8, num_cpus=1, batch_size=8)

Most users call :func:`daynight_aug.render.render_folder` with ``engine="ray"`` (or the command
line), which builds ``header`` and ``todo``, appends the lines and resumes exactly as the local
engine does; this module is what it runs.

:class:`RenderImages` is a Ray Data ``map_batches`` callable class: each Ray actor holds one
:class:`~daynight_aug.DayToNight`, rebuilt once from ``pipeline.to_dict()`` (as stored in the run's
``pipeline.json``), and renders every image of its batches through the same per-image worker as
the local engine (:class:`daynight_aug.render.ImageRenderer`: read, render with one torch thread,
save atomically inside ``OUTPUT_DIR``). An
image's key is ``(0, index)``, ``index`` being the position of its relative path (its stable id)
in the sorted listing of ``INPUT_DIR`` (:func:`daynight_aug.render.find_images`): outputs are
byte-identical to ``engine="local"`` whatever the number of actors or nodes.

The actors write the images; the driver (the process that called ``render_folder``) writes
``pipeline.json`` and appends each ``params.jsonl`` line once the actor has saved its image, so
every node must see ``INPUT_DIR``, ``OUTPUT_DIR`` (and the depth folder) at the same paths: a
shared file system. ``daynight-aug`` must be installed on every node, and a run's depth model
(``depth_model="module:function"``) importable there: each actor loads it by that name.

Ray is not a dependency of ``daynight-aug``: importing this module raises an ``ImportError`` naming
the ``[ray]`` extra when Ray Data is missing or older than 2.31.
"""

from __future__ import annotations

import json
import warnings

import numpy as np

from . import missing, older_than
from ..render.worker import ImageRenderer

MIN_VERSION = (2, 31)  # the lowest Ray tested here (NumPy 2); map_batches(concurrency=) needs 2.9

try:
    import ray
    import ray.data
except ImportError as error:
    raise missing(
        "ray", "Ray Data (ray[data]>=2.31)",
        "'ray[data]>=2.31' (or, in a checkout of daynight-aug, pip install -e '.[ray]')",
    ) from error
if older_than(ray.__version__, MIN_VERSION):
    raise missing("ray", f"Ray Data (ray[data]>=2.31, found {ray.__version__})", "-U 'ray[data]>=2.31'")

__all__ = ["RenderImages", "image_rows", "render_todo"]

# Rows per Ray Data block at most: small enough to spread a folder over the actors, large enough
# that scheduling a block (milliseconds) stays small beside rendering it (~0.1 s per image).
BLOCK_ROWS = 64


def _blocks(images: int, actors: int) -> tuple[int, int]:
    """``(blocks, batch size)`` for ``images`` rows on ``actors`` actors: about four blocks per
    actor (so a slow one is not waited for long), at most :data:`BLOCK_ROWS` rows each. The batch
    size is the smallest block's row count: Ray Data bundles blocks until a batch is full, and a
    larger batch would merge blocks (fewer, uneven tasks)."""
    rows = min(max(images // (4 * actors), 1), BLOCK_ROWS)
    blocks = -(-images // rows)
    return blocks, images // blocks


def image_rows(todo) -> list[dict]:
    """``(index, relative path)`` pairs -> Ray Data rows ``{"index": int, "path": str}``."""
    return [{"index": int(index), "path": str(rel)} for index, rel in todo]


class RenderImages:
    """``map_batches`` callable class: render and save the images of a batch of a render run.

    Parameters
    ----------
    header : dict
        The run's ``pipeline.json`` contents; ``header["pipeline"]`` (``DayToNight.to_dict()``)
        builds this actor's pipeline, once.
    input_dir, output_dir : str
        The run's folders, as seen from every node.
    depth_dir : str, optional
        Depth maps (see :mod:`daynight_aug.render`).

    A batch holds ``"index"`` (position in the sorted listing: the key is ``(0, index)``) and
    ``"path"`` (relative POSIX path) columns; the result has one ``"line"`` column: per image the
    JSON text of its ``params.jsonl`` line, or of ``{"path", "error"}`` if it failed (one bad
    file never fails the batch).
    """

    def __init__(self, header: dict, input_dir: str, output_dir: str, depth_dir: str | None = None):
        self.render = ImageRenderer(header, input_dir, output_dir, depth_dir)

    def __call__(self, batch: dict) -> dict:
        lines = [json.dumps(self.render(int(index), str(rel))) for index, rel in zip(batch["index"], batch["path"])]
        return {"line": np.array(lines, dtype=object)}


def render_todo(todo, header, input_dir, output_dir, depth_dir, take, workers=0, address=None, progress=True) -> None:
    """Render ``todo`` (``(index, relative path)`` pairs) with Ray Data actors; ``take(result)``
    is called in this process for each image as its batch completes (any order).

    Joins the Ray cluster at ``address`` (``"auto"``: the one ``ray start`` runs here) unless Ray
    is initialised already; with neither, starts a local instance, and shuts down what it started.
    ``workers`` actors of one CPU each (0, or more than the cluster has CPUs: one per CPU of the
    cluster). ``progress``: Ray Data's progress bars on stderr.
    """
    started = not ray.is_initialized()
    if started:
        ray.init(address=address)
    context = ray.data.DataContext.get_current()
    bars = context.enable_progress_bars
    context.enable_progress_bars = bool(progress)
    try:
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        if workers > cpus:  # actors of one CPU each beyond the cluster's would wait forever
            warnings.warn(f"workers: {workers} actors asked, the Ray cluster has {cpus} CPUs: using {cpus}", RuntimeWarning, stacklevel=2)
        actors = min(workers or cpus, cpus, len(todo))
        blocks, batch = _blocks(len(todo), actors)
        rows = ray.data.from_items(image_rows(todo), override_num_blocks=blocks)
        args = (header, str(input_dir), str(output_dir), None if depth_dir is None else str(depth_dir))
        lines = rows.map_batches(
            RenderImages, fn_constructor_args=args, concurrency=actors, num_cpus=1, batch_size=batch
        )
        for row in lines.iter_rows():
            take(json.loads(row["line"]))
    finally:
        context.enable_progress_bars = bars
        if started:
            ray.shutdown()
