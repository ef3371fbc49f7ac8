"""Command line: ``daynight-aug demo``, ``daynight-aug render`` and ``daynight-aug calibrate``."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import __version__

SEED_LIMIT = 2**64  # seeds are 64-bit: [0, 2**64)


def _number(text: str, kind, expected: str):
    """``kind(text)`` (int or float), or the argparse error ``expected <expected>``."""
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None


def _seed(text: str) -> int:
    """argparse type: an integer seed in [0, 2**64)."""
    value = _number(text, int, "an integer")
    if not 0 <= value < SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"expected an integer in [0, 2**64) (64 bits), got {value}")
    return value


def _metres(text: str) -> float:
    """argparse type: a finite length in metres > 0."""
    value = _number(text, float, "metres")
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected finite metres > 0, got {text}")
    return value


def _bit_depth(text: str) -> int:
    """argparse type: a raw bit depth in [1, 24]."""
    value = _number(text, int, "an integer")
    if not 1 <= value <= 24:
        raise argparse.ArgumentTypeError(f"expected a bit depth in [1, 24], got {value}")
    return value


def _image_out(text: str) -> Path:
    """argparse type: a path whose suffix names a format an 8-bit RGB image can be written in."""
    from .io import check_writable

    try:
        check_writable(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix("path: ")) from None
    return Path(text)


def _demo(args) -> int:
    from .demo import build_panels, contact_sheet
    from .flares import Flare7KBank, ProceduralBank
    from .io import default_depth, default_photo, load_image, save_image

    image = load_image(args.image) if args.image else default_photo()
    depth, intrinsics = (None, None) if args.image else default_depth()
    bank = Flare7KBank(args.flare7k) if args.flare7k else ProceduralBank(count=args.bank_count, size=args.bank_size)
    sheet = contact_sheet(build_panels(image, seed=args.seed, bank=bank, depth=depth, intrinsics=intrinsics))
    path = save_image(args.out, sheet)
    source = args.image or "scikit-image's Middlebury motorcycle photo"
    print(f"wrote {path} ({sheet.shape[1]}x{sheet.shape[0]} px) from {source}")
    return 0


def _render(args) -> int:
    from .flares import Flare7KBank, ProceduralBank
    from .pipeline import LIGHT_PRESETS, DayToNight
    from .render import DEFAULT_CAMERA_HEIGHT, load_intrinsics, render_folder
    from . import BrightnessPeak

    uses_depth = args.depth_dir is not None or args.depth_model is not None
    if not uses_depth and (args.intrinsics or args.camera_height is not None or args.metric_depth):
        raise ValueError("--intrinsics, --camera-height and --metric-depth only apply with --depth-dir or --depth-model")
    if uses_depth and args.intrinsics is None:
        which = "--depth-dir" if args.depth_dir is not None else "--depth-model"
        raise ValueError(f"{which} needs --intrinsics FILE (the camera matrix of the images)")
    intrinsics = load_intrinsics(args.intrinsics, "--intrinsics") if args.intrinsics else None
    depth_model = _depth_model(args.depth_model)  # before the bank is built: fail early
    height = None if args.metric_depth else (DEFAULT_CAMERA_HEIGHT if args.camera_height is None else args.camera_height)
    bank = None
    if args.preset is None or args.preset in LIGHT_PRESETS:  # the noise-only presets never place light sources
        bank = Flare7KBank(args.flare7k) if args.flare7k else ProceduralBank(count=args.bank_count, size=args.bank_size, progress=not args.no_progress)
    elif args.flare7k:
        bank = Flare7KBank(args.flare7k)
    if args.preset is None:  # DayToNight()'s defaults, with this command's light-source bank
        pipeline = DayToNight(BrightnessPeak(bank), seed=args.seed)
    else:
        pipeline = DayToNight.preset(args.preset, seed=args.seed, bank=bank)
    workers = args.workers if args.workers is not None else (0 if args.engine == "ray" else 1)  # 0: every CPU
    summary = render_folder(
        args.input_dir, args.output_dir, pipeline, depth_dir=args.depth_dir, intrinsics=intrinsics,
        camera_height=height, workers=workers, progress=not args.no_progress, engine=args.engine, address=args.address,
        depth_model=depth_model,
    )
    print(f"daynight-aug render: {summary} -> {args.output_dir}")
    if summary.failed:
        print("failed: " + ", ".join(path for path, _ in summary.failed), file=sys.stderr)
    if summary.total == 0:
        print(f"daynight-aug render: no images (png, jpg, jpeg, bmp, tif, tiff) under {args.input_dir}", file=sys.stderr)
    return summary.exit_code


def _depth_model(name: str | None) -> str | None:
    """``--depth-model`` checked (importable, callable), its module looked up from the current
    folder first, as ``python -m`` does; ``ValueError`` naming the option."""
    from .render.depth import load_depth_model

    if name is None:
        return None
    if "" not in sys.path and str(Path.cwd()) not in sys.path:
        sys.path.insert(0, str(Path.cwd()))
    load_depth_model(name, "--depth-model")
    return name


def _calibrate(args) -> int:
    from tqdm import tqdm

    from .cameras import calibrate_isos, frames_by_iso, profile_from_isos, save_profile, write_plots

    if args.out.suffix.lower() not in (".toml", ".json"):
        raise ValueError(f"-o: expected a .toml or .json profile path, got {str(args.out)!r}")
    frames, depths = {}, []
    for kind, folder in (("dark", args.dark), ("flat", args.flat)):
        with tqdm(desc=f"reading {kind} frames", unit="file", disable=args.no_progress) as bar:
            frames[kind], depth = frames_by_iso(folder, progress=lambda _: bar.update())
        depths.append(depth)
    odd = sorted(iso for iso, stack in frames["flat"].items() if len(stack) % 2)
    if odd:
        raise ValueError(f"--flat: expected pairs (an even number of files) per ISO, got an odd number at ISO {odd}")
    flats = {iso: list(stack.reshape(-1, 2, *stack.shape[1:])) for iso, stack in frames["flat"].items()}
    bit_depth = args.bit_depth or max(depths)
    if bit_depth < max(depths):
        raise ValueError(f"--bit-depth: the files hold values of {max(depths)} bits, more than --bit-depth {bit_depth}")
    with tqdm(total=len(frames["dark"]), desc="calibrating", unit="ISO", disable=args.no_progress) as bar:
        isos = calibrate_isos(frames["dark"], flats, bit_depth, progress=lambda _: bar.update())
    profile = profile_from_isos(isos, bit_depth, args.name or args.out.stem)
    path = save_profile(profile, args.out)
    plots = write_plots(isos, args.out.with_suffix(""))
    gains = ", ".join(f"ISO {r.iso:g}: K={r.gain:.3g}" for r in isos)
    print(f"daynight-aug calibrate: wrote {path} ({bit_depth}-bit; {gains}) and {', '.join(plots)}")
    return 0


CALIBRATE_EPILOG = """\
DARK holds bias frames (lens capped, shortest exposure), at least two per ISO; FLAT holds flat-field
pairs (two frames per exposure, several exposures up to 70 % of saturation) per ISO, paired in
sorted file-name order. The ISO of a file comes from its metadata, else from a folder named
ISO<N> (e.g. DARK/ISO800/0001.dng). Writes the profile (load it with
daynight_aug.cameras.load_profile or pass the path to ImagingNoise(cameras=...)) and beside it
<PROFILE stem>_photon_transfer.png and <PROFILE stem>_ppcc.png. See docs/cameras.md."""


RENDER_EPILOG = """\
outputs: OUTPUT_DIR/<relative path of each input> (same name, extension and format: 8/16-bit,
  float TIFF, grey and alpha are kept; palette PNGs come out truecolour), plus
  pipeline.json  the pipeline (DayToNight.to_dict()), seed and depth settings of the run
  params.jsonl   one line per rendered image: {"path", "key": [0, index], "params", "depth",
                 "size", "source_sha256"}; daynight_aug.render.rerender(OUTPUT_DIR, path)
                 re-renders any output exactly from them
The key index is the image's position in the sorted list of relative paths, so results do not
depend on --workers or --engine. Re-running resumes: images whose output and params line exist and
whose input is unchanged (SHA-256) are skipped; an image added since takes its position, or a key
after all recorded ones where a recorded image holds that position.
A folder without pipeline.json that holds files the run would write is refused.
Nothing is written outside OUTPUT_DIR: symbolic links inside it are never followed or replaced
(such an image fails), and one render at a time may write into it.
Depth: DEPTH_DIR/<relative path stem>.npy (float, metres or up to scale) or .png (16-bit, mm),
else --depth-model's estimate; an image with neither is rendered without reflections, with a
warning. The summary counts the images with depth that got no reflections, and why (light stage
did not fire, no ground plane for the metric scale, no light placed). An image whose size differs
from the first image's is refused unless --intrinsics gives its size ("width", "height": K is
then scaled) or its own matrix.
Exit status: 0 (bad images are reported and skipped), 2 if nothing could be rendered or on a
usage error."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="daynight-aug", description="Physically based day-to-night augmentation.")
    parser.add_argument("--version", action="version", version=f"daynight-aug {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="write a contact sheet of night renderings of one photo")
    demo.add_argument("image", nargs="?", help="an image file (default: a real photo shipped by scikit-image)")
    demo.add_argument("--out", type=_image_out, default=Path("daynight_demo.png"), help="output image, .png, .jpg, .bmp or .tif (default: %(default)s)")
    demo.add_argument("--seed", type=_seed, default=0, help="random seed, 0 <= seed < 2**64 (default: %(default)s)")
    demo.add_argument("--flare7k", metavar="ROOT", help="use Flare7K/Flare7K++ light sources from this dataset root")
    demo.add_argument("--bank-count", type=int, default=32, help="procedural light sources to render and cache (default: %(default)s)")
    demo.add_argument("--bank-size", type=int, default=512, help="procedural light-source side in px (default: %(default)s)")
    demo.set_defaults(func=_demo)

    from .pipeline import PRESETS

    render = sub.add_parser(
        "render", help="render a night copy of a folder of images (resumable, replayable)",
        description="Render a night copy of every image under INPUT_DIR into OUTPUT_DIR.",
        epilog=RENDER_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    render.add_argument("input_dir", type=Path, metavar="INPUT_DIR", help="folder of day images (recursive; never modified)")
    render.add_argument("output_dir", type=Path, metavar="OUTPUT_DIR", help="where the night images go (not inside INPUT_DIR)")
    render.add_argument("--depth-dir", type=Path, metavar="D", help="depth maps at the same relative path stem (.npy metres/up to scale, or 16-bit .png in mm)")
    render.add_argument(
        "--intrinsics", type=Path, metavar="FILE",
        help='JSON {"fx", "fy", "cx", "cy"} or a 3x3 list, pixels, for images of the first image\'s size; with "width" and '
        '"height" (e.g. {"matrix": [[...]], "width": W, "height": H}) scaled to each image\'s size; or {"images": '
        '{"rel/path.png": K, ...}} per image (required with --depth-dir or --depth-model)',
    )
    render.add_argument(
        "--depth-model", metavar="MODULE:FUNCTION",
        help="a callable (3, H, W) float sRGB tensor -> (1, H, W) or (H, W) depth (metres or up to scale), e.g. your "
        "monocular network, run for each image without a depth map (every image without --depth-dir); the module is "
        "imported from the current folder or the Python path",
    )
    scale = render.add_mutually_exclusive_group()
    scale.add_argument("--camera-height", type=_metres, metavar="M", help="camera height in metres making up-to-scale depth metric (default: 1.65)")
    scale.add_argument("--metric-depth", action="store_true", help="the depth maps are already in metres")
    render.add_argument("--seed", type=_seed, default=0, help="pipeline seed, 0 <= seed < 2**64 (default: %(default)s)")
    render.add_argument("--workers", type=int, help="processes (--engine ray: Ray actors); 0: one per CPU (of the cluster) (default: 1 local, 0 ray)")
    render.add_argument("--engine", choices=("local", "ray"), default="local", help="local: this machine's processes; ray: Ray Data actors, same outputs (extra [ray]) (default: %(default)s)")
    render.add_argument("--address", metavar="ADDR", help="with --engine ray: the Ray cluster to join, e.g. auto (the one `ray start` runs here); default: a new local instance")
    render.add_argument("--preset", choices=PRESETS, help="DayToNight preset (default: DayToNight()'s defaults, as the physical preset)")
    render.add_argument("--flare7k", metavar="ROOT", help="use Flare7K/Flare7K++ light sources from this dataset root")
    render.add_argument("--bank-count", type=int, default=32, help="procedural light sources to render and cache (default: %(default)s)")
    render.add_argument("--bank-size", type=int, default=512, help="procedural light-source side in px (default: %(default)s)")
    render.add_argument("--no-progress", action="store_true", help="no progress bar")
    render.set_defaults(func=_render)

    calibrate = sub.add_parser(
        "calibrate", help="calibrate your camera's noise profile from dark and flat-field raw files",
        description="Measure a noise profile (ELD's procedure) from raw dark frames and flat-field pairs.",
        epilog=CALIBRATE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    calibrate.add_argument("--dark", type=Path, required=True, metavar="DIR", help="folder of dark (bias) raw files")
    calibrate.add_argument("--flat", type=Path, required=True, metavar="DIR", help="folder of flat-field raw file pairs")
    calibrate.add_argument("-o", "--out", type=Path, required=True, metavar="PROFILE", help="profile to write, .toml or .json")
    calibrate.add_argument("--name", help="camera name stored in the profile (default: the profile's file name)")
    calibrate.add_argument("--bit-depth", type=_bit_depth, help="raw bit depth (default: the smallest holding the files' white level)")
    calibrate.add_argument("--no-progress", action="store_true", help="no progress bar")
    calibrate.set_defaults(func=_calibrate)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, TypeError, OSError, ImportError) as error:  # ImportError: an extra is missing
        print(f"daynight-aug: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        resume = "; run the same command again to resume" if args.command == "render" else ""
        print(f"daynight-aug: interrupted{resume}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
