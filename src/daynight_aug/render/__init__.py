"""``daynight-aug render``: a night copy of a folder of images, resumable and exactly replayable.

Layout
------
``render_folder(INPUT_DIR, OUTPUT_DIR, pipeline)`` finds every image under ``INPUT_DIR``
(recursively; suffixes ``.png .jpg .jpeg .bmp .tif .tiff`` in any case), sorts their relative
POSIX paths (plain string order) and renders image ``index`` of that list with the sample key
``(0, index)``: its night depends on the pipeline seed and its position only, never on the number
of workers, on which worker renders it, or on the engine (this machine's processes, or Ray Data
actors with ``engine="ray"``: :mod:`daynight_aug.integrations.ray`); an image added to the input
folder after a run may take another key when the run resumes (see "Resuming" below). Each
output goes to ``OUTPUT_DIR/<relative path>``
(same folders, file name and extension; JPEG at OpenCV's default quality 95), written atomically
by :func:`daynight_aug.io.save_image`.

Formats are kept: an 8-bit file gives an 8-bit file, 16-bit PNG/TIFF 16-bit, 32-bit float TIFF
float (values must lie in [0, 1]); alpha is copied unchanged; a grey file is rendered as its grey
repeated to RGB and written back grey (BT.601 luma of the night image). What OpenCV cannot keep:
palette and 1/2/4-bit PNGs come out as 8-bit truecolour or grey, grey + alpha PNGs as RGBA, and
EXIF orientation is applied to the pixels (not stored), except for images with alpha (read as
stored). Metadata (EXIF, ICC profiles) is not copied.

Inputs are only read, and nothing is written outside ``OUTPUT_DIR``: it may not be
``INPUT_DIR`` or the depth folder, nor lie inside either, nor hold one (compared resolved).
Symbolic links *below* ``OUTPUT_DIR`` are never written through nor replaced: an image whose
destination passes through one (a linked sub-folder) or is one fails (reported, counted); a
linked ``pipeline.json`` or ``params.jsonl``, or a ``params.jsonl`` with other hard links,
stops the run. ``OUTPUT_DIR`` itself and the folders above it may be links. (Each destination
is checked just before its write; a link swapped in by another program between the check and
the write is not guarded against.)

Files written in ``OUTPUT_DIR``
-------------------------------
``pipeline.json`` (written once, at the first run)::

    {"format": "daynight-aug render 1", "version": "0.1.0", "seed": S, "epoch": 0,
     "pipeline": DayToNight.to_dict(), "input_dir": "/abs/in", "depth_dir": "/abs/depth" | null,
     "intrinsics": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] | {...} | null,
     "camera_height": 1.65 | null, "metric_depth": false, "depth_model": "module:function" | null,
     "intrinsics_size": [H, W]}     # intrinsics_size: only for a matrix without a size

``params.jsonl``: one JSON object per rendered image, appended (by the parent process only)
after the image has been saved::

    {"path": "a/b/x.png", "key": [0, index], "params": DayToNightParams.to_dict(),
     "depth": "a/b/x.npy" | null, "size": [H, W], "source_sha256": "<hex of the input file>"}

``depth`` is relative to the depth folder. Python's ``json`` writes non-finite floats as ``NaN`` /
``Infinity`` (read back by ``json.loads``). If a path appears twice (re-rendered after its output
went missing), the last line wins; both describe the same image.

Resuming and concurrency
------------------------
An image is skipped when its output file exists **and** ``params.jsonl`` has its line **and**
that line's ``source_sha256`` is the input's (a resumed run hashes every input once); anything
else is rendered (again): an input edited since, or another folder's image of the same name, is
rendered again under its recorded key. An image without a line takes its position in the sorted
list of relative paths as key index, unless a recorded line holds it (images added to the input
folder after a run): then a key after every position and recorded key, so keys stay unique in a
folder. A folder that is not a render's (neither ``pipeline.json`` nor ``params.jsonl``) but
already holds files a run would write is refused (``ValueError``). A killed run leaves at most
a partial last line, which the next run drops, and possibly hidden ``.<name>.*.tmp`` files,
which are never read (safe to delete). A
second run into the same folder must use the same pipeline configuration, seed and depth
settings (else ``ValueError``); the input and depth folders may have moved. A ``pipeline.json``
that cannot be parsed (or is missing while ``params.jsonl`` has lines) stops the run with a
``ValueError`` naming the file. One run at a time per output folder: a run holds an exclusive
lock on ``params.jsonl`` (``fcntl.flock``, POSIX; not on Windows), and a second run started
meanwhile stops with a ``ValueError`` before writing anything.

Depth and camera
----------------
With ``depth_dir``, image ``a/b/x.jpg`` takes its depth from ``depth_dir/a/b/x.npy`` (a float
``(H, W)``, ``(1, H, W)`` or ``(H, W, 1)`` array, metres or up to scale) or, if there is none,
``depth_dir/a/b/x.png`` (16-bit single-channel PNG in **millimetres**, ``metres = value / 1000``;
KITTI-style ``/256`` maps must be converted). Values 0, NaN and inf are invalid (no reflection).
The depth must have the image's size. With ``depth_model="module:function"`` (the user's
monocular network, say: ``(3, H, W)`` float sRGB in, ``(1, H, W)`` or ``(H, W)`` depth out), an
image without a depth map (every image, without ``depth_dir``) takes the model's depth
(``"depth": null, "depth_model": "module:function"`` in its line; :mod:`.depth`). Otherwise an
image without a depth map is rendered without reflections (``"depth": null``), with a warning,
and listed in :attr:`RenderSummary.without_depth`; one with depth that still got no reflection
(the light stage did not fire, no ground plane for the metric scale, no light placed) is listed
by reason in :attr:`RenderSummary.no_reflections` (:func:`summarise` gives the same for a whole
``params.jsonl``). ``intrinsics`` (pinhole matrices in pixels, required with depth;
:mod:`.camera`) are one matrix for images of the first image's size (an image of another size
fails, reported, rather than take a wrong K), one with ``"width"``/``"height"`` scaled to each
image by the resize rule, or one per relative image path; a scaled or per-image matrix is
recorded in the image's line (``"intrinsics"``). ``camera_height`` (metres, default 1.65) makes
up-to-scale depth metric from the ground plane; ``camera_height=None`` means the depth is
already metric.

Determinism
-----------
Every render (in this process or in a worker) uses a pipeline rebuilt from the JSON of
``pipeline.to_dict()`` (:class:`~.worker.ImageRenderer`, the per-image worker both engines
run) and runs torch with one intra-op thread, so outputs are bit-identical
whatever ``workers`` is, and :func:`rerender` reproduces any output from ``pipeline.json``, the
stored parameters and the input (and depth) file.
"""

from .camera import DEFAULT_CAMERA_HEIGHT, load_intrinsics
from .depth import find_depth, load_depth
from .folder import render_folder
from .inputs import IMAGE_SUFFIXES, find_images
from .record import EPOCH, FORMAT, PARAMS_FILE, PIPELINE_FILE, read_params
from .replay import rerender
from .summary import RenderSummary, summarise
from .worker import ImageRenderer

__all__ = [
    "DEFAULT_CAMERA_HEIGHT",
    "EPOCH",
    "FORMAT",
    "IMAGE_SUFFIXES",
    "PARAMS_FILE",
    "PIPELINE_FILE",
    "ImageRenderer",
    "RenderSummary",
    "find_depth",
    "find_images",
    "load_depth",
    "load_intrinsics",
    "read_params",
    "render_folder",
    "rerender",
    "summarise",
]
