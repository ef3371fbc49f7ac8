"""``python -m daynight_aug``: the ``daynight-aug`` command line (see :mod:`daynight_aug.cli`)."""

from .cli import main

if __name__ == "__main__":
    raise SystemExit(main())
