"""Train a self-supervised depth network with day-to-night compensation (example consumer).

    python examples/train_depth/train.py --data synthetic --steps 40 --out DIR
    python examples/train_depth/train.py --data kitti --root KITTI_RAW --split train_files.txt --out DIR
    python examples/train_depth/train.py --data folder --root FRAMES --out DIR
    python examples/train_depth/train.py --data stereo --steps 300 --out DIR   # Middlebury pair

See docs/training.md.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from options import parse  # noqa: E402
from trainer import Trainer  # noqa: E402

if __name__ == "__main__":
    Trainer(parse()).train()
