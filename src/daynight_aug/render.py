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
     "intrinsics": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] | null,
     "camera_height": 1.65 | null, "metric_depth": false}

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

Depth
-----
With ``depth_dir``, image ``a/b/x.jpg`` takes its depth from ``depth_dir/a/b/x.npy`` (a float
``(H, W)``, ``(1, H, W)`` or ``(H, W, 1)`` array, metres or up to scale) or, if there is none,
``depth_dir/a/b/x.png`` (16-bit single-channel PNG in **millimetres**, ``metres = value / 1000``;
KITTI-style ``/256`` maps must be converted). Values 0, NaN and inf are invalid (no reflection).
The depth must have the image's size. An image without a depth map is rendered without
reflections (``"depth": null`` in its line), with a warning, and listed in
:attr:`RenderSummary.without_depth`. ``intrinsics`` (a ``(3, 3)`` pinhole matrix in pixels of
the images) apply to every image and are required with depth. ``camera_height`` (metres, default 1.65) makes up-to-scale depth metric from the ground
plane; ``camera_height=None`` means the depth is already metric.

Determinism
-----------
Every render (in this process or in a worker) uses a pipeline rebuilt from the JSON of
``pipeline.to_dict()`` and runs torch with one intra-op thread, so outputs are bit-identical
whatever ``workers`` is, and :func:`rerender` reproduces any output from ``pipeline.json``, the
stored parameters and the input (and depth) file.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import sys
import threading
import time
import warnings
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path, PurePosixPath

import cv2
import numpy as np
import torch

try:
    import fcntl
except ImportError:  # Windows: no advisory locks, one run per output folder is not enforced
    fcntl = None

__all__ = [
    "IMAGE_SUFFIXES",
    "PARAMS_FILE",
    "PIPELINE_FILE",
    "RenderSummary",
    "find_images",
    "load_depth",
    "load_intrinsics",
    "read_params",
    "render_folder",
    "rerender",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
PARAMS_FILE = "params.jsonl"
PIPELINE_FILE = "pipeline.json"
FORMAT = "daynight-aug render 1"
EPOCH = 0
DEFAULT_CAMERA_HEIGHT = 1.65
_DEPTH_SUFFIXES = (".npy", ".png")
# header keys that must match when a run resumes into an existing output folder
_MUST_MATCH = ("format", "seed", "epoch", "pipeline", "intrinsics", "camera_height", "metric_depth", "uses_depth")


@dataclasses.dataclass
class RenderSummary:
    """Counts of one run: ``total`` images found, ``rendered`` now, ``skipped`` (done before),
    ``failed`` as ``(relative path, message)`` pairs, and ``without_depth``: the relative paths
    rendered now without reflections because the depth folder had no map for them."""

    total: int = 0
    rendered: int = 0
    skipped: int = 0
    failed: list = dataclasses.field(default_factory=list)
    without_depth: list = dataclasses.field(default_factory=list)

    @property
    def exit_code(self) -> int:
        """0, unless nothing could be rendered (no images, or every image left failed): 2."""
        if self.total == 0 or (self.failed and self.rendered == 0 and self.skipped == 0):
            return 2
        return 0

    def __str__(self) -> str:
        no_depth = f" ({len(self.without_depth)} without a depth map: no reflections)" if self.without_depth else ""
        return (
            f"rendered {self.rendered}{no_depth}, skipped {self.skipped} (already done), "
            f"failed {len(self.failed)} of {self.total} image(s)"
        )


# -- inputs -----------------------------------------------------------------------------------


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


def load_intrinsics(path) -> list[list[float]]:
    """A JSON file holding ``{"fx", "fy", "cx", "cy"}`` or a 3x3 list -> the 3x3 matrix (lists)."""
    try:
        data = json.loads(Path(path).read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"intrinsics: {str(path)!r} is not valid JSON ({error})") from None
    if isinstance(data, dict):
        missing = [k for k in ("fx", "fy", "cx", "cy") if k not in data]
        if missing:
            raise ValueError(f"intrinsics: {str(path)!r} lacks {missing}; expected {{fx, fy, cx, cy}} or a 3x3 list")
        fx, fy, cx, cy = (data[k] for k in ("fx", "fy", "cx", "cy"))
        data = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    return _check_intrinsics(data, f"intrinsics ({path})")


def _check_intrinsics(matrix, name: str) -> list[list[float]]:
    try:
        k = np.asarray(matrix, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected numbers, got {matrix!r}") from None
    if k.shape != (3, 3) or not np.isfinite(k).all():
        raise ValueError(f"{name}: expected a finite 3x3 matrix or {{fx, fy, cx, cy}}, got {matrix!r}")
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise ValueError(f"{name}: expected focal lengths fx, fy > 0 (pixels), got {k[0, 0]}, {k[1, 1]}")
    return k.tolist()


def find_depth(depth_dir, relative_path: str) -> str | None:
    """Relative path (in ``depth_dir``) of the depth map of image ``relative_path``, or None."""
    stem = Path(relative_path).with_suffix("").as_posix()
    for suffix in _DEPTH_SUFFIXES:
        candidate = Path(stem + suffix)
        if (Path(depth_dir) / candidate).is_file():
            return candidate.as_posix()
    return None


def load_depth(path) -> np.ndarray:
    """``(H, W)`` float32 depth from ``.npy`` (as stored) or a 16-bit PNG in millimetres (/ 1000)."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise ValueError(f"depth: cannot read {str(path)!r} ({error})") from None
        if depth.ndim == 3 and 1 in (depth.shape[0], depth.shape[-1]):
            depth = depth.reshape(depth.shape[1:] if depth.shape[0] == 1 else depth.shape[:-1])
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.number):
            raise ValueError(f"depth: expected an (H, W) numeric array in {str(path)!r}, got {depth.dtype} {depth.shape}")
        return depth.astype(np.float32)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"depth: cannot read {str(path)!r}")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise ValueError(f"depth: expected a 16-bit single-channel PNG (millimetres) in {str(path)!r}, got {raw.dtype} {raw.shape}")
    return raw.astype(np.float32) / 1000.0


def _sha256(path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# -- rendering one image (shared by the parent, the workers and rerender) ---------------------


@contextlib.contextmanager
def _one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _build(config: dict):
    from .pipeline import DayToNight

    return DayToNight.from_dict(json.loads(json.dumps(config)))


def _aux(header: dict, depth_dir, depth_rel, shape) -> dict:
    if depth_rel is None:
        return {}
    depth = load_depth(Path(depth_dir) / depth_rel)
    if depth.shape != tuple(shape):
        raise ValueError(f"depth: {depth_rel} is {depth.shape[1]}x{depth.shape[0]} px, the image {shape[1]}x{shape[0]} px")
    return {
        "depth": torch.from_numpy(depth)[None],
        "intrinsics": torch.tensor(header["intrinsics"], dtype=torch.float32),
        "camera_height": header["camera_height"],
    }


def _destination(output_dir: Path, rel: str) -> Path:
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


def _render_one(pipeline, header: dict, input_dir, output_dir, depth_dir, index: int, rel: str) -> dict:
    """Render, save, and return the params line; ``{"path", "error"}`` if the image fails.

    With a depth folder that has no map for ``rel``, the image is rendered without reflections
    (``"depth": None``; the caller warns).
    """
    from .io import read_image, save_image

    try:
        source = Path(input_dir) / rel
        sha = _sha256(source)
        stored = read_image(source)
        depth_rel = None if depth_dir is None else find_depth(depth_dir, rel)
        shape = tuple(stored.rgb.shape[-2:])
        aux = _aux(header, depth_dir, depth_rel, shape)
        key = [EPOCH, index]
        with _one_thread():
            night, params = pipeline(stored.rgb, key=tuple(key), return_params=True, **aux)
        save_image(_destination(Path(output_dir), rel), stored.pixels_like(night))  # checked just before writing
    except Exception as error:  # noqa: BLE001 - one bad file must not stop the run
        return {"path": rel, "error": f"{type(error).__name__}: {error}"}
    return {"path": rel, "key": key, "params": params.to_dict(), "depth": depth_rel, "size": list(shape), "source_sha256": sha}


_WORKER: dict = {}


def _worker_init(config: dict, header: dict, input_dir: str, output_dir: str, depth_dir, parent: int) -> None:
    torch.set_num_threads(1)
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    _WORKER.update(pipeline=_build(config), header=header, input_dir=input_dir, output_dir=output_dir, depth_dir=depth_dir)


def _exit_with_parent(parent: int) -> None:
    """A worker whose parent was killed (SIGKILL: no clean shutdown) exits instead of lingering."""
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


def _worker_render(index: int, rel: str) -> dict:
    w = _WORKER
    return _render_one(w["pipeline"], w["header"], w["input_dir"], w["output_dir"], w["depth_dir"], index, rel)


# -- the run ----------------------------------------------------------------------------------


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


def _drop_partial_line(path: Path) -> None:
    """Cut a trailing line without its newline (a run killed while appending)."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def _check_separate(folder: Path, output_dir: Path, name: str) -> None:
    """Refuse an ``output_dir`` equal to ``folder`` (an input), inside it, or holding it."""
    a, b = folder.resolve(), output_dir.resolve()
    if a == b or a in b.parents or b in a.parents:
        raise ValueError(f"output_dir: must not be the {name}, nor inside it or hold it ({str(b)!r} vs {str(a)!r})")


def _write_json_atomic(path: Path, data: dict) -> None:
    from .io import write_atomic

    write_atomic(path, (json.dumps(data, indent=2) + "\n").encode("utf-8"))


def _read_header(path: Path) -> dict:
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


def _append_line(fd: int, line: dict) -> None:
    """Append one JSON line through ``fd`` (opened with ``O_APPEND``)."""
    data = (json.dumps(line) + "\n").encode("utf-8")
    while data:
        data = data[os.write(fd, data) :]


def _header(pipeline, input_dir, depth_dir, intrinsics, camera_height) -> dict:
    from . import __version__

    config = json.loads(json.dumps(pipeline.to_dict()))
    return {
        "format": FORMAT,
        "version": __version__,
        "seed": config["seed"],
        "epoch": EPOCH,
        "pipeline": config,
        "input_dir": str(Path(input_dir).resolve()),
        "depth_dir": None if depth_dir is None else str(Path(depth_dir).resolve()),
        "uses_depth": depth_dir is not None,
        "intrinsics": intrinsics,
        "camera_height": camera_height if depth_dir is not None else None,
        "metric_depth": depth_dir is not None and camera_height is None,
    }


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
) -> RenderSummary:
    """Render a night copy of every image under ``input_dir`` into ``output_dir``.

    Parameters
    ----------
    pipeline : DayToNight
        Its bank must be describable (ProceduralBank, Flare7KBank): the run is recorded as
        ``pipeline.to_dict()`` and every worker rebuilds it from that.
    depth_dir : path, optional
        Depth maps (module docstring); needs ``intrinsics``.
    intrinsics : 3x3 matrix (nested lists, array or tensor) or a path to its JSON file
        Pinhole matrix in pixels, shared by every image.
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

    Returns a :class:`RenderSummary`; bad images are reported, counted and skipped.
    """
    log = sys.stderr if log is None else log
    # absolute: Ray workers, possibly on other machines, resolve paths in their own directory
    input_dir, output_dir = Path(input_dir).absolute(), Path(output_dir).absolute()
    _check_separate(input_dir, output_dir, "input folder")
    rels = find_images(input_dir)
    if depth_dir is not None:
        depth_dir = Path(depth_dir).absolute()
        if not depth_dir.is_dir():
            raise ValueError(f"depth_dir: not a folder: {str(depth_dir)!r}")
        _check_separate(depth_dir, output_dir, "depth folder")
        if intrinsics is None:
            raise ValueError("intrinsics: rendering with depth needs the camera matrix (--intrinsics FILE)")
        if isinstance(intrinsics, (str, os.PathLike)):
            intrinsics = load_intrinsics(intrinsics)
        intrinsics = _check_intrinsics(intrinsics, "intrinsics")
        if camera_height is not None and not float(camera_height) > 0:
            raise ValueError(f"camera_height: expected metres > 0 (or None for metric depth), got {camera_height}")
        camera_height = None if camera_height is None else float(camera_height)
    elif intrinsics is not None:
        raise ValueError("intrinsics: only used with a depth folder (--depth-dir)")
    if engine not in ("local", "ray"):
        raise ValueError(f"engine: expected 'local' or 'ray', got {engine!r}")
    if address is not None and engine != "ray":
        raise ValueError(f"address: only used with engine='ray', got address={address!r} with engine={engine!r}")
    if engine == "ray":
        from .integrations import ray as ray_engine  # ImportError naming the [ray] extra
    workers = (os.cpu_count() or 1) if workers == 0 and engine == "local" else int(workers)
    if workers < (1 if engine == "local" else 0):
        raise ValueError(f"workers: expected >= 1 (or 0 for one per CPU), got {workers}")

    if not rels:  # nothing to do: leave no output folder behind
        return RenderSummary()
    _check_no_clobbering(output_dir, rels)
    header = _header(pipeline, input_dir, depth_dir, intrinsics, camera_height)
    summary = RenderSummary(total=len(rels))
    with _open_output(output_dir, header) as record:
        todo, summary.skipped = _plan(rels, read_params(output_dir), input_dir, output_dir, progress)
        if todo and engine == "ray":
            take = _recorder(header, depth_dir, record, summary, lambda message: print(message, file=log))
            ray_engine.render_todo(todo, header, input_dir, output_dir, depth_dir, take, workers, address, progress)
        elif todo:
            _render_todo(todo, header, input_dir, output_dir, depth_dir, workers, record, summary, progress, log)
    return summary


def _check_no_clobbering(output_dir: Path, rels: list[str]) -> None:
    """Refuse a folder that is not a render's (neither ``pipeline.json`` nor ``params.jsonl``)
    but holds files a run would overwrite: they are not ours to replace."""
    if not output_dir.is_dir() or any((output_dir / name).exists() for name in (PIPELINE_FILE, PARAMS_FILE)):
        return  # a render's folder (:func:`_open_output` checks it)
    taken = [rel for rel in rels if _would_replace(output_dir, rel)]
    if taken:
        raise ValueError(
            f"output_dir: {str(output_dir)!r} is not a render's folder (no {PIPELINE_FILE}) but holds "
            f"{len(taken)} file(s) this run would overwrite ({', '.join(taken[:3])}{', ...' if len(taken) > 3 else ''}); "
            "use an empty or new folder"
        )


def _would_replace(output_dir: Path, rel: str) -> bool:
    """Whether saving ``rel`` would replace a file (not a link, nor through one: those images
    fail on their own, :func:`_destination`)."""
    try:
        return _destination(output_dir, rel).exists()
    except ValueError:
        return False


def _plan(rels: list[str], done: dict, input_dir: Path, output_dir: Path, progress: bool) -> tuple[list, int]:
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

    used = {k for k in map(_key_index, done.values()) if k is not None}
    spare = max(len(rels) - 1, *used, -1) + 1
    todo, skipped = [], 0
    check = tqdm(list(enumerate(rels)), unit="img", desc="resume: checking inputs", file=sys.stderr, disable=not (progress and done))
    for position, rel in check:
        line = done.get(rel)
        key = None if line is None else _key_index(line)
        if key is None:
            key = position if position not in used else spare
            if key == spare:
                spare += 1
            used.add(key)
            todo.append((key, rel))
        elif (output_dir / rel).is_file() and line.get("source_sha256") == _source_sha256(input_dir / rel):
            skipped += 1
        else:
            todo.append((key, rel))
    return todo, skipped


def _source_sha256(path: Path) -> str | None:
    """The input's SHA-256, None if it cannot be read (the render then reports the image)."""
    try:
        return _sha256(path)
    except OSError:
        return None


def _key_index(line: dict) -> int | None:
    """The key index of a params line (``"key": [epoch, index]``), None if it has none."""
    key = line.get("key")
    if isinstance(key, list) and len(key) == 2 and isinstance(key[1], int) and not isinstance(key[1], bool) and key[1] >= 0:
        return key[1]
    return None


@contextlib.contextmanager
def _open_output(output_dir: Path, header: dict):
    """Create or resume ``output_dir``: yields ``params.jsonl``'s locked descriptor.

    Refuses (``ValueError``) a linked ``pipeline.json`` or ``params.jsonl``, a render already
    running there, an unreadable ``pipeline.json``, or one from a run with other settings.
    """
    output_dir.mkdir(parents=True, exist_ok=True)
    header_path, params_path = _destination(output_dir, PIPELINE_FILE), _destination(output_dir, PARAMS_FILE)
    had_lines = params_path.exists() and params_path.stat().st_size > 0
    with _locked_record(params_path) as record:
        if header_path.exists():
            previous = _read_header(header_path)
            changed = [k for k in _MUST_MATCH if previous.get(k) != header[k]]
            if changed:
                raise ValueError(
                    f"output_dir: {str(output_dir)!r} holds a run with different settings ({', '.join(changed)}); "
                    "use a new output folder or the same settings"
                )
        elif had_lines:
            raise ValueError(
                f"output_dir: {str(params_path)!r} has lines but {PIPELINE_FILE} is missing, so the settings "
                "of those renders are unknown: restore it, or render into a new folder"
            )
        else:
            _write_json_atomic(header_path, header)
        _drop_partial_line(params_path)
        yield record


def _render_todo(todo, header, input_dir, output_dir, depth_dir, workers, record, summary, progress, log) -> None:
    """Render ``todo`` (``(index, rel)`` pairs), append their lines to ``record``, count them."""
    from tqdm import tqdm

    config = header["pipeline"]
    args = (config, header, str(input_dir), str(output_dir), None if depth_dir is None else str(depth_dir))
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
            pipe = _build(config)
            for index, rel in todo:
                take(_render_one(pipe, header, *args[2:], index, rel))
        else:
            _render_pool(todo, args, min(workers, len(todo)), take)


def _recorder(header: dict, depth_dir, record: int, summary: RenderSummary, report):
    """``take(result)``, which counts one image's result (of :func:`_render_one`) in ``summary``:
    a failure is reported through ``report(message)``, a saved image gets its line appended to
    ``record`` (then, if it had no depth map, a warning)."""

    def take(result: dict) -> None:
        if "error" in result:
            summary.failed.append((result["path"], result["error"]))
            report(f"daynight-aug render: skipped {result['path']}: {result['error']}")
        else:  # the image is saved: now record it
            _append_line(record, result)
            summary.rendered += 1
            if header["uses_depth"] and result["depth"] is None:
                summary.without_depth.append(result["path"])
                stem = Path(result["path"]).with_suffix("").as_posix()
                report(
                    f"daynight-aug render: warning: no depth map {stem}.npy or .png in {str(depth_dir)!r}: "
                    f"rendered {result['path']} without reflections"
                )

    return take


def _render_pool(todo, args, workers: int, take) -> None:
    """Render ``todo`` in ``workers`` spawned processes, at most 4 images in flight per worker."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # fork is unsafe with torch's thread pools
    pending = iter(todo)
    initargs = (*args, os.getpid())
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_init, initargs=initargs) as pool:
        running = set()
        try:
            while True:
                while len(running) < 4 * workers:
                    item = next(pending, None)
                    if item is None:
                        break
                    running.add(pool.submit(_worker_render, *item))
                if not running:
                    break
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    take(future.result())
        except BaseException:
            for future in running:
                future.cancel()
            raise


# -- replay -----------------------------------------------------------------------------------


def rerender(output_dir, relative_path, input_dir=None, depth_dir=None) -> np.ndarray:
    """Re-render output ``relative_path`` of a run exactly: the array its file was encoded from,
    in the input's layout (``(H, W)`` grey, ``(H, W, 3)`` RGB or ``(H, W, 4)`` RGBA; uint8,
    uint16 or float32: see the module docstring). It equals the decoded file for PNG, BMP and
    TIFF; for JPEG, encoding it again gives the file's bytes.

    The pipeline comes from ``OUTPUT_DIR/pipeline.json``, the parameters from the image's line in
    ``params.jsonl``; the input (and depth) are read from the recorded folders, or from
    ``input_dir`` / ``depth_dir`` if given (moved data). Raises ``ValueError`` if the input file
    changed since it was rendered (SHA-256) or the image was never rendered.
    """
    from .io import read_image
    from .pipeline import DayToNightParams

    output_dir = Path(output_dir)
    rel = Path(relative_path).as_posix()
    header = _read_header(output_dir / PIPELINE_FILE)
    line = read_params(output_dir).get(rel)
    if line is None:
        raise ValueError(f"relative_path: {rel!r} has no line in {str(output_dir / PARAMS_FILE)!r}")
    source = Path(input_dir or header["input_dir"]) / rel
    if _sha256(source) != line["source_sha256"]:
        raise ValueError(f"relative_path: the input {str(source)!r} changed since it was rendered")
    stored = read_image(source)
    aux = _aux(header, depth_dir or header["depth_dir"], line["depth"], tuple(stored.rgb.shape[-2:]))
    pipeline = _build(header["pipeline"])
    params = DayToNightParams.from_dict(line["params"])
    with _one_thread():
        night = pipeline.apply(stored.rgb, params, **aux)
    return stored.pixels_like(night)
