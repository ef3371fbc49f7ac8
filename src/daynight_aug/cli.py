"""Command line: ``daynight-aug demo``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="daynight-aug", description="Physically based day-to-night augmentation.")
    parser.add_argument("--version", action="version", version=f"daynight-aug {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="write a contact sheet of night renderings of one photo")
    demo.add_argument("image", nargs="?", help="an 8-bit image file (default: a real photo shipped by scikit-image)")
    demo.add_argument("--out", type=Path, default=Path("daynight_demo.png"), help="output PNG (default: %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    demo.add_argument("--flare7k", metavar="ROOT", help="use Flare7K/Flare7K++ light sources from this dataset root")
    demo.add_argument("--bank-count", type=int, default=32, help="procedural light sources to render and cache (default: %(default)s)")
    demo.add_argument("--bank-size", type=int, default=512, help="procedural light-source side in px (default: %(default)s)")
    demo.set_defaults(func=_demo)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, TypeError, OSError) as error:
        print(f"daynight-aug: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
